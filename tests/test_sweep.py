"""``gridnav.experiments.sweep``: a 2x2 sweep of tiny studies on the local executor and on Ray.

Every cell runs ``random`` and ``astar`` on a 4x4 ASCII map with 2 experiments of 3 episodes.
The local sweep is shared through a module fixture; the Ray sweep must merge to the same table.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from gridnav.experiments.sweep import (
    MAX_CELLS,
    cell_id,
    load_sweep,
    parse_sweep,
    run_sweep,
    sweep_status,
)

TINY = """\
...G
.#..
....
S...
"""


def write_sweep(
    folder: Path, axes: str | None = None, extra: str = "", methods: str = '["random", "astar"]'
) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "tiny.txt").write_text(TINY)
    axes = axes or '"world.collision_penalty" = [0.1, 0.5]\n"protocol.seed" = [0, 1]\n'
    text = (
        'metric = "train_collisions"\n'
        "[base]\n"
        'map = "tiny.txt"\n'
        f"methods = {methods}\n"
        "[base.protocol]\n"
        "experiments = 2\n"
        "episodes = 3\n"
        f"[axes]\n{axes}{extra}"
    )
    path = folder / "sweep.toml"
    path.write_text(text)
    return path


def quiet(*args, **kwargs):
    pass


def same_table(a, b) -> bool:
    """Equal schemas and values, NaN equal to NaN (``Table.equals`` says NaN != NaN)."""

    def rows(t):
        return [
            {k: ("nan" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()}
            for r in t.to_pylist()
        ]

    return a.schema.equals(b.schema) and rows(a) == rows(b)


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    """``(sweep file, sweep folder, result, wall seconds)`` of the 2x2 sweep run locally."""
    base = tmp_path_factory.mktemp("sweep")
    path = write_sweep(base)
    t0 = time.perf_counter()
    result = run_sweep(path, base / "out", executor="local", progress=False, log=quiet)
    return path, base / "out", result, time.perf_counter() - t0


@pytest.mark.slow
def test_local_sweep_writes_cells_merge_and_report(local_sweep):
    path, out, result, wall = local_sweep
    print(f"local 2x2 sweep: {wall:.1f} s")
    assert (result.done, result.failed, result.skipped) == (4, 0, 0)
    index = json.loads((out / "cells.json").read_text())
    assert [c["status"] for c in index["cells"]] == ["done"] * 4
    ids = [c["cell_id"] for c in index["cells"]]
    assert ids == [cell_id(c["overrides"]) for c in index["cells"]]
    assert len(set(ids)) == 4
    for cid in ids:
        assert (out / "cells" / cid / "manifest.json").is_file()
    manifest = json.loads((out / "manifest.json").read_text())  # the sweep's own provenance
    for key in ("git_revision", "packages", "machine", "created", "config"):
        assert key in manifest, key
    assert sorted(manifest["cells"]) == sorted(ids)
    assert all(c["status"] == "done" for c in manifest["cells"].values())
    table = pq.read_table(out / "sweep.parquet")
    # 4 cells x (random: 2 experiments + astar: 1 path)
    assert table.num_rows == 4 * 3
    assert {"world.collision_penalty", "protocol.seed", "train_collisions", "spl"} <= set(
        table.column_names
    )
    assert sorted(set(table.column("world.collision_penalty").to_pylist())) == [0.1, 0.5]
    astar = [r for r in table.to_pylist() if r["algorithm"] == "astar"]
    assert all(r["success"] and r["length_ratio"] == 1.0 for r in astar)
    summary = (out / "sweep_summary.csv").read_text().splitlines()
    assert summary[0] == "field,value,algorithm,metric,n,mean,mean_lo,mean_hi"
    # 2 fields x 2 values x 2 methods
    assert len(summary) == 1 + 8
    head = "world.collision_penalty,0.1,random,train_collisions,4,"
    assert any(line.startswith(head) for line in summary)
    for name in ("sweep_world.collision_penalty.png", "sweep_protocol.seed.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sweep_status(out) == {"total": 4, "done": 4, "running": 0, "failed": 0, "pending": 0}


@pytest.mark.slow
def test_rerun_skips_every_finished_cell(local_sweep):
    path, out, _, _ = local_sweep
    before = {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("*") if p.is_file()}
    table = pq.read_table(out / "sweep.parquet")
    result = run_sweep(path, out, progress=False, log=quiet)
    assert (result.done, result.skipped, result.failed) == (4, 4, 0)
    after = {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("*") if p.is_file()}
    assert after == before
    assert same_table(pq.read_table(out / "sweep.parquet"), table)


@pytest.mark.slow
def test_ray_sweep_gives_the_same_table(local_sweep, tmp_path):
    ray = pytest.importorskip("ray")
    path, out, _, _ = local_sweep
    copy = write_sweep(tmp_path / "ray")
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        t0 = time.perf_counter()
        result = run_sweep(
            copy, tmp_path / "ray" / "out", executor="ray", progress=False, log=quiet
        )
        print(f"ray 2x2 sweep: {time.perf_counter() - t0:.1f} s")
    finally:
        ray.shutdown()
    assert (result.done, result.failed) == (4, 0)
    local = pq.read_table(out / "sweep.parquet")
    remote = pq.read_table(tmp_path / "ray" / "out" / "sweep.parquet")
    assert remote.num_rows == 12
    assert same_table(remote, local)


@pytest.mark.slow
def test_unreachable_ray_address_fails_fast(tmp_path):
    pytest.importorskip("ray")
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    path = write_sweep(tmp_path)
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=rf"address: got '127.0.0.1:{port}', but nothing answers"):
        run_sweep(path, tmp_path / "out", executor="ray", address=f"127.0.0.1:{port}", log=quiet)
    # Fast means seconds, not Ray's minutes of retries; the bound is loose for a loaded machine.
    assert time.perf_counter() - t0 < 60
    with pytest.raises(ValueError, match="address: got 'nohost', allowed auto or HOST:PORT"):
        run_sweep(path, tmp_path / "out", executor="ray", address="nohost", log=quiet)
    assert not (tmp_path / "out").exists()  # refused before the sweep folder is made


def test_a_failed_cell_is_recorded_and_the_others_run(tmp_path):
    # A map file that validates as a name but whose cell fails when it runs: a missing file.
    path = write_sweep(tmp_path, axes='map = ["tiny.txt", "missing.txt"]\n', methods='["astar"]')
    result = run_sweep(path, tmp_path / "out", progress=False, log=quiet)
    assert (result.done, result.failed) == (1, 1)
    cells = json.loads((tmp_path / "out" / "cells.json").read_text())["cells"]
    assert [c["status"] for c in cells] == ["done", "failed"]
    assert "missing.txt" in cells[1]["error"] and cells[0]["error"] is None
    assert sweep_status(tmp_path / "out")["failed"] == 1
    table = pq.read_table(tmp_path / "out" / "sweep.parquet")
    assert set(table.column("cell_id").to_pylist()) == {cells[0]["cell_id"]}


@pytest.mark.slow
def test_status_counts_a_partial_cell_as_running(local_sweep, tmp_path):
    path, _, _, _ = local_sweep
    sweep = load_sweep(path)
    out = tmp_path / "out"
    (out / "cells").mkdir(parents=True)
    from gridnav.experiments.sweep import _write_index

    _write_index(out, sweep, {})
    (out / "cells" / f".{sweep.cells[0].cell_id}.partial").mkdir()
    assert sweep_status(out) == {"total": 4, "done": 0, "running": 1, "failed": 0, "pending": 3}


def test_sample_is_seeded_and_multiplies_the_grid(tmp_path):
    extra = (
        "[sample]\n"
        '"algos.qlearning.alpha" = {low = 0.01, high = 0.9, n = 3, log = true, seed = 4}\n'
    )
    path = write_sweep(tmp_path, axes='"world.shaping" = [0.0, 0.2]\n', extra=extra)
    a, b = load_sweep(path), load_sweep(path)
    assert len(a.cells) == 6
    assert [c.overrides for c in a.cells] == [c.overrides for c in b.cells]
    alphas = {c.overrides["algos.qlearning.alpha"] for c in a.cells}
    assert len(alphas) == 3 and all(0.01 <= x <= 0.9 for x in alphas)
    first = a.cells[0]
    assert first.config.algos["qlearning"].alpha == first.overrides["algos.qlearning.alpha"]
    assert a.fields == ("world.shaping", "algos.qlearning.alpha")


@pytest.mark.parametrize(
    ("axes", "message"),
    [
        (
            '"world.colision_penalty" = [0.1]\n',
            "axes: unknown field 'world.colision_penalty' "
            "(did you mean 'world.collision_penalty'?)",
        ),
        ('"algos.dqn.lrr" = [0.1]\n', "(did you mean 'algos.dqn.lr'?)"),
        ('"world.shaping" = []\n', "axes.world.shaping: got an empty list, allowed one or more"),
        ('"world.shaping" = 0.2\n', "axes.world.shaping: got 0.2, allowed a list of values"),
        (
            '"protocol.experiments" = [2, 2.5]\n',
            "axes.protocol.experiments: value 2.5 is refused (experiments: got 2.5, allowed an "
            "integer >= 1",
        ),
        (
            '"algos.dqn.lr" = ["fast"]\n',
            "axes.algos.dqn.lr: value 'fast' is refused (lr: got 'fast', allowed a finite number",
        ),
        ('"world.shaping" = [0.1, 0.1]\n', "allowed each value at most once"),
        (
            '"algos.dqn.lr+algos.ppo.lr" = [[0.1, 0.2], [0.3]]\n',
            "axes.algos.dqn.lr+algos.ppo.lr: got [0.3], allowed a list of 2 values",
        ),
        ('"algos.dqn.lr+algos.ppo.lrr" = [[0.1, 0.2]]\n', "(did you mean 'algos.ppo.lr'?)"),
        ("", "axes: got none, allowed one or more dotted fields"),
    ],
)
def test_bad_axes_are_refused_before_anything_runs(tmp_path, axes, message):
    path = write_sweep(tmp_path, axes=axes or "# none\n")
    with pytest.raises(ValueError) as e:
        run_sweep(path, tmp_path / "out", progress=False, log=quiet)
    assert message in str(e.value)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("{low = 0.1, high = 0.01, n = 2}", "allowed low < high"),
        ("{low = 0.0, high = 0.5, n = 2, log = true}", "allowed a number > 0 when log = true"),
        ("{low = 0.1, high = 0.5, n = 0}", "sample.algos.qlearning.alpha.n: got 0"),
        ("{low = 0.1, high = 0.5, n = 2, sead = 1}", "(did you mean 'seed'?)"),
        ("{low = 0.1, n = 2}", "sample.algos.qlearning.alpha.high: missing"),
    ],
)
def test_bad_samples_are_refused(tmp_path, spec, message):
    extra = f'[sample]\n"algos.qlearning.alpha" = {spec}\n'
    path = write_sweep(tmp_path, extra=extra)
    with pytest.raises(ValueError) as e:
        load_sweep(path)
    assert message in str(e.value)


def test_too_many_cells_need_yes(tmp_path):
    n = MAX_CELLS + 1
    path = write_sweep(tmp_path, axes=f'"protocol.seed" = {list(range(n))}\n')
    with pytest.raises(ValueError, match=rf"cells: the sweep has {n} cells, allowed at most"):
        run_sweep(path, tmp_path / "out", progress=False, log=quiet)
    assert not (tmp_path / "out").exists()


def test_unknown_sweep_key_and_bad_base(tmp_path):
    with pytest.raises(ValueError, match=r"sweep.axis: unknown setting \(did you mean 'axes'\?\)"):
        parse_sweep({"axis": {}})
    with pytest.raises(ValueError, match=r"base: observation: got 'pixels'"):
        parse_sweep({"base": {"observation": "pixels"}, "axes": {"world.shaping": [0.0]}})
    with pytest.raises(ValueError, match="base: config: .* does not exist"):
        parse_sweep({"base": "nope.toml", "axes": {"world.shaping": [0.0]}}, here=tmp_path)
    with pytest.raises(ValueError, match="metric: got 'colisions'"):
        parse_sweep({"metric": "colisions", "axes": {"world.shaping": [0.0]}})


def test_tied_axes_change_together_and_multiply_the_rest():
    sweep = parse_sweep(
        {
            "base": {"methods": ["dqn", "ppo"]},
            "axes": {
                "map": ["paper", "maze"],
                "algos.dqn.count_bonus+algos.ppo.count_bonus": [[0.0, 0.0], [0.1, 0.2]],
            },
        }
    )
    assert sweep.fields == ("map", "algos.dqn.count_bonus", "algos.ppo.count_bonus")
    got = [
        (c.overrides["map"], c.config.algos["dqn"].count_bonus, c.config.algos["ppo"].count_bonus)
        for c in sweep.cells
    ]
    assert got == [
        ("paper", 0.0, 0.0),
        ("paper", 0.1, 0.2),
        ("maze", 0.0, 0.0),
        ("maze", 0.1, 0.2),
    ]


def test_base_from_a_config_file(tmp_path):
    (tmp_path / "tiny.txt").write_text(TINY)
    (tmp_path / "base.toml").write_text('map = "tiny.txt"\nmethods = ["astar"]\n')
    sweep = parse_sweep({"base": "base.toml", "axes": {"connectivity": [4, 8]}}, here=tmp_path)
    assert [c.config.connectivity for c in sweep.cells] == [4, 8]
    assert sweep.cells[0].config.map == str((tmp_path / "tiny.txt").resolve())
    assert sweep.cells[0].config.methods == ("astar",)


def test_ctrl_c_stops_the_sweep_and_keeps_finished_cells(tmp_path, monkeypatch):
    from gridnav.experiments import study

    path = write_sweep(tmp_path, axes='"world.shaping" = [0.0, 0.2]\n', methods='["astar"]')
    real = study.run_study
    calls = []

    def interrupted_second(config, out, **kw):
        calls.append(out)
        if len(calls) == 2:
            raise study.StudyInterrupted("interrupted")
        return real(config, out, **kw)

    monkeypatch.setattr(study, "run_study", interrupted_second)
    with pytest.raises(study.StudyInterrupted):
        run_sweep(path, tmp_path / "out", progress=False, log=quiet)
    cells = json.loads((tmp_path / "out" / "cells.json").read_text())["cells"]
    assert [c["status"] for c in cells] == ["done", "pending"]
    monkeypatch.setattr(study, "run_study", real)
    result = run_sweep(path, tmp_path / "out", progress=False, log=quiet)
    assert (result.done, result.skipped, result.failed) == (2, 1, 0)


def test_a_sweep_folder_of_another_base_is_refused(tmp_path):
    path = write_sweep(tmp_path, axes='"world.shaping" = [0.0]\n', methods='["astar"]')
    run_sweep(path, tmp_path / "out", progress=False, log=quiet)
    axes = '"world.shaping" = [0.0]\n'
    other = write_sweep(tmp_path / "b", axes=axes, methods='["fewest_turns"]')
    with pytest.raises(ValueError, match=r"out: .* holds a sweep of a different base config"):
        run_sweep(other, tmp_path / "out", progress=False, log=quiet)
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "x").write_text("x")
    with pytest.raises(ValueError, match=r"out: .* is not empty and holds no sweep"):
        run_sweep(path, tmp_path / "junk", progress=False, log=quiet)


ROOT = Path(__file__).resolve().parents[1]
# examples/sweep.toml and the studies' sweeps (docs/studies/configs/)
SWEEP_FILES = {
    p.stem: p
    for folder in ("examples", "docs/studies/configs")
    for p in (ROOT / folder).glob("*.toml")
    if "[axes]" in p.read_text()
}
SWEEP_EXAMPLES = sorted(SWEEP_FILES)


@pytest.mark.parametrize("name", SWEEP_EXAMPLES)
def test_example_sweep_files_are_valid(name):
    from gridnav.experiments.sweep import load_sweep

    sweep = load_sweep(SWEEP_FILES[name])
    assert sweep.cells  # every cell's config was built and validated


def test_the_example_sweeps_are_found():
    assert {"sweep", "ablation", "nstep", "smoothness-warmup"} <= set(SWEEP_EXAMPLES)


@pytest.mark.slow
def test_sigkill_a_sweep_three_times_then_rerun_gives_the_same_tables(tmp_path):
    """A local sweep killed (SIGKILL) right after each finished cell, then rerun, merges to
    byte-identical tables: finished cells are kept, the unfinished one restarts."""
    import os
    import signal
    import subprocess
    import sys

    axes = '"world.collision_penalty" = [0.1, 0.3, 0.5, 0.7]\n'
    path = write_sweep(tmp_path / "files", axes=axes, methods='["qlearning", "astar"]')

    def command(out):
        return [sys.executable, "-m", "gridnav.cli", "sweep", str(path), "--out", str(out),
                "--no-progress"]  # fmt: skip

    # The reference run fills an empty XLA cache and the killed runs load from it, as a
    # rerun would; each kill still waits for work done after the process started.
    env = {**os.environ, "GRIDNAV_CACHE_DIR": str(tmp_path / "xla")}
    reference = tmp_path / "reference"
    done = subprocess.run(command(reference), env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    out = tmp_path / "out"
    kills = 0
    for _ in range(3):
        finished = set((out / "cells").glob("*/manifest.json")) if out.exists() else set()
        proc = subprocess.Popen(command(out), env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)  # fmt: skip
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            if set((out / "cells").glob("*/manifest.json")) - finished:
                break  # one more cell finished: kill during the next one
            time.sleep(0.01)
        if proc.poll() is not None:
            break  # it finished every cell before the kill
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        kills += 1
    assert kills >= 2, f"only {kills} kills landed"
    done = subprocess.run(command(out), env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    for name in ("sweep.parquet", "sweep_summary.csv", "sweep_cells.csv"):
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name
