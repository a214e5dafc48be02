"""Tests of ``gridnav.experiments.study.run_study`` (the run folder) and of ``StudyConfig``.

Every study runs on a 5x5 ASCII map written into the test's temporary folder, with 2 experiments
of 5 episodes; runs are shared through module fixtures (each learner compiles afresh).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from gridnav import runfolder
from gridnav.agents.dqn import DQNConfig
from gridnav.agents.ppo import PPOConfig
from gridnav.experiments.config import ProtocolConfig, StudyConfig
from gridnav.experiments.study import RESULT_FILES, run_study
from gridnav.world.env import WorldConfig
from gridnav.world.mapfiles import parse_ascii

TINY = """\
....G
.#...
.#.#.
.....
S....
"""
N, M = 2, 5


def write_map(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "tiny.txt"
    path.write_text(TINY)
    return path


def tiny_config(map_path, methods=("dqn", "random", "astar"), seed=0, **kw) -> StudyConfig:
    return StudyConfig(
        map=str(map_path), methods=methods, protocol=ProtocolConfig(N, M, seed), **kw
    )


def snapshot(folder: Path) -> dict:
    """``{relative path: (bytes, mtime_ns)}`` of every file under ``folder``."""
    return {
        str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns)
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """One finished run of dqn, random and astar: ``(config, run folder, log lines)``."""
    base = tmp_path_factory.mktemp("study")
    config = tiny_config(write_map(base))
    lines = []
    out = run_study(config, base / "run", progress=False, log=lines.append)
    return config, out, lines


# ---------------------------------------------------------------------------------------------
# The run folder
# ---------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_run_folder_holds_every_result_file(study):
    config, out, _ = study
    assert out.is_dir()
    names = {p.name for p in out.iterdir()}
    assert set(RESULT_FILES) <= names
    assert names == set(RESULT_FILES) | {"policies", "training.parquet"}  # DQN's diagnostics
    assert sorted(p.name for p in (out / "policies").iterdir()) == ["dqn.npz", "random.npz"]
    # no staging folder (or temporary file) left beside or inside the run
    assert [p.name for p in out.parent.iterdir() if p.name.startswith(".")] == []
    assert [p.name for p in out.rglob(".*")] == []


@pytest.mark.slow
def test_config_json_and_map_txt(study):
    config, out, _ = study
    saved = json.loads((out / "config.json").read_text())
    assert saved == config.to_dict()
    assert StudyConfig.from_dict(saved) == config
    assert parse_ascii((out / "map.txt").read_text()) == parse_ascii(TINY)


@pytest.mark.slow
def test_episodes_parquet_has_n_times_m_rows_per_learner(study):
    _, out, _ = study
    table = pq.read_table(out / "episodes.parquet").to_pydict()
    assert tuple(table) == runfolder.EPISODE_COLUMNS
    assert len(table["algorithm"]) == 2 * N * M
    for name in ("dqn", "random"):
        rows = [i for i, a in enumerate(table["algorithm"]) if a == name]
        assert len(rows) == N * M
        pairs = [(table["experiment"][i], table["episode"][i]) for i in rows]
        assert sorted(pairs) == [(e, k) for e in range(N) for k in range(M)]
        assert all(table["length"][i] >= 1 for i in rows)
        assert all(0 <= table["collisions"][i] <= table["length"][i] for i in rows)
    assert "astar" not in table["algorithm"]


@pytest.mark.slow
def test_evaluation_parquet_and_paths_json(study):
    _, out, _ = study
    grid_map = parse_ascii(TINY)
    ev = pq.read_table(out / "evaluation.parquet").to_pydict()
    assert ev["algorithm"] == ["dqn", "dqn", "random", "random", "astar"]
    assert ev["experiment"] == [0, 1, 0, 1, 0]
    assert set(ev["optimal_length"]) == {grid_map.optimal_length}
    paths = json.loads((out / "paths.json").read_text())
    assert set(paths) == {"dqn", "random", "astar"}
    assert [len(paths[m]) for m in ("dqn", "random", "astar")] == [N, N, 1]
    astar = paths["astar"][0]
    assert tuple(astar[0]) == grid_map.start and tuple(astar[-1]) == grid_map.goal
    assert len(astar) - 1 == grid_map.optimal_length
    i = ev["algorithm"].index("astar")
    assert ev["success"][i] is True and ev["path_length"][i] == grid_map.optimal_length
    for m, row in zip(ev["algorithm"], range(len(ev["algorithm"])), strict=True):
        path = paths[m][ev["experiment"][row]]
        assert tuple(path[0]) == grid_map.start
        assert ev["success"][row] == (tuple(path[-1]) == grid_map.goal)


@pytest.mark.slow
def test_each_experiment_s_training_collisions_are_its_episodes_sum(study):
    """evaluation.parquet's ``train_collisions`` (the report's collision total, its headline and
    figure 3) is the sum of the experiment's per-episode collisions in episodes.parquet, and the
    first successful episode is the first training episode that reached the goal (-1: none)."""
    _, out, _ = study
    ep = pq.read_table(out / "episodes.parquet").to_pydict()
    ev = pq.read_table(out / "evaluation.parquet").to_pydict()
    for name in ("dqn", "random"):
        for e in range(N):
            rows = [
                i
                for i, (a, x) in enumerate(zip(ep["algorithm"], ep["experiment"], strict=True))
                if a == name and x == e
            ]
            rows.sort(key=lambda i: ep["episode"][i])
            j = next(
                i
                for i, (a, x) in enumerate(zip(ev["algorithm"], ev["experiment"], strict=True))
                if a == name and x == e
            )
            assert ev["train_collisions"][j] == sum(ep["collisions"][i] for i in rows)
            wins = [k for k, i in enumerate(rows) if ep["success"][i]]
            assert ev["first_success_episode"][j] == (wins[0] if wins else -1)
    assert sum(ev["train_collisions"][:4]) > 0  # some collisions: the sums above are not all 0


@pytest.mark.slow
def test_manifest_json(study):
    config, out, _ = study
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["config_fingerprint"] == config.fingerprint()
    assert set(manifest["seeds"]) == {"dqn", "random"}
    assert manifest["seeds"]["dqn"]["base_seed"] == 0
    assert set(manifest["timings"]) == {"dqn", "random"}
    assert manifest["timings"]["dqn"]["env_steps_max"] >= M
    # the CPU kind: XLA compiles for the host's vector extensions, so bits may differ by it
    assert set(manifest["machine"]["cpu"]) == {"model", "simd"}


def test_the_source_state_names_the_revision_and_any_local_change_to_the_package(tmp_path):
    import subprocess

    from gridnav.experiments.study import source_state

    repo, package = tmp_path / "repo", tmp_path / "repo" / "src" / "pkg"
    package.mkdir(parents=True)
    (package / "core.py").write_text("x = 1\n")
    (repo / "README").write_text("outside the package\n")
    (repo / ".gitignore").write_text("*.pyc\n")

    def git(*args):
        command = ["git", "-c", "user.name=t", "-c", "user.email=t@t", *args]
        return subprocess.run(command, cwd=repo, check=True, capture_output=True, text=True)

    git("init", "-q")
    git("add", ".")
    git("commit", "-qm", "first")
    head = git("rev-parse", "HEAD").stdout.strip()
    clean = {"git_revision": head, "git_dirty": False, "git_diff_sha256": None}
    assert source_state(package) == clean
    (repo / "README").write_text("edited\n")  # outside the package: no change to the code
    (package / "cache.pyc").write_bytes(b"ignored")
    assert source_state(package) == clean
    (package / "core.py").write_text("x = 2\n")
    edited = source_state(package)
    assert edited["git_revision"] == head and edited["git_dirty"] is True
    assert len(edited["git_diff_sha256"]) == 64
    (package / "extra.py").write_text("y = 1\n")  # a new file counts, by its contents
    added = source_state(package)
    assert added["git_dirty"] is True and added["git_diff_sha256"] != edited["git_diff_sha256"]
    (package / "extra.py").write_text("y = 2\n")
    assert source_state(package)["git_diff_sha256"] not in (
        added["git_diff_sha256"],
        edited["git_diff_sha256"],
    )
    (package / "extra.py").unlink()
    assert source_state(package) == edited  # the same edits, the same digest
    outside = tmp_path / "plain"  # not a checkout (an installed wheel)
    outside.mkdir()
    unknown = {"git_revision": "unknown", "git_dirty": None, "git_diff_sha256": None}
    assert source_state(outside) == unknown


@pytest.mark.slow
def test_this_checkout_gives_its_own_head(study):
    import subprocess

    from gridnav.experiments.study import source_state

    root = Path(__file__).resolve().parents[1]
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True)
    if head.returncode != 0:
        pytest.skip("not a git checkout")
    state = source_state()
    assert state["git_revision"] == head.stdout.strip()
    assert isinstance(state["git_dirty"], bool)
    assert (state["git_diff_sha256"] is None) == (not state["git_dirty"])
    manifest = json.loads((study[1] / "manifest.json").read_text())
    assert set(state) <= set(manifest)


def test_a_manifest_names_the_code_a_run_started_with_and_flags_a_change(tmp_path, monkeypatch):
    from gridnav.analysis.report import revision_text
    from gridnav.experiments import provenance

    start = {"git_revision": "a" * 40, "git_dirty": False, "git_diff_sha256": None}
    later = {"git_revision": "b" * 40, "git_dirty": True, "git_diff_sha256": "c" * 64}
    states = iter([start, later])  # taken as the run starts, then as it writes its manifest
    monkeypatch.setattr(provenance, "source_state", lambda: next(states))
    config = tiny_config(write_map(tmp_path), methods=("random",))
    out = run_study(config, tmp_path / "run", progress=False, log=lambda _: None)
    manifest = json.loads((out / "manifest.json").read_text())
    assert {k: manifest[k] for k in start} == start  # not the commit made while it ran
    assert manifest["source_changed_during_run"] is True
    assert manifest["source_at_end"] == later
    text = revision_text(manifest)
    assert text.startswith("a" * 40) and "changed during the run" in text
    assert "b" * 40 + " with local changes to the package (diff sha256 cccccccccccc)" in text
    # unchanged: no flag, and the revision alone
    monkeypatch.setattr(provenance, "source_state", lambda: dict(start))
    same = provenance.manifest(config, {}, 0.0, dict(start))
    assert "source_changed_during_run" not in same and revision_text(same) == "a" * 40


def test_a_resumed_run_names_the_code_it_first_started_with(tmp_path):
    from gridnav.experiments.study import prepare_work, source_state, work_dir

    config = tiny_config(write_map(tmp_path), methods=("random",))
    out = tmp_path / "run"
    work = work_dir(out)
    assert prepare_work(work, config) is False  # a first start, stopped before any chunk ...
    earlier = {"git_revision": "e" * 40, "git_dirty": False, "git_diff_sha256": None}
    (work / "checkpoints" / "source.json").write_text(json.dumps(earlier))  # ... under other code
    lines = []
    run_study(config, out, progress=False, log=lines.append)
    assert any("resuming" in line for line in lines)
    manifest = json.loads((out / "manifest.json").read_text())
    assert {k: manifest[k] for k in earlier} == earlier
    assert manifest["source_changed_during_run"] is True
    assert manifest["source_at_end"] == source_state()
    assert not (out / "checkpoints").exists()  # the stored state went with the checkpoints


def test_the_cpu_record_reads_the_first_processor_and_keeps_only_vector_extensions():
    from gridnav.experiments.study import _cpu

    text = (
        "processor\t: 0\nmodel name\t: Some CPU 9000\n"
        "flags\t\t: fpu sse2 sse4_1 sse4_2 avx avx2 fma avx512f avx512_bf16 pni\n\n"
        "processor\t: 1\nmodel name\t: Another\nflags\t\t: avx\n"
    )
    assert _cpu(text) == {
        "model": "Some CPU 9000",
        "simd": "avx avx2 avx512_bf16 avx512f fma sse4_1 sse4_2",
    }
    assert _cpu("")["simd"] == ""


@pytest.mark.slow
def test_policy_npz_loads_without_pickle(study):
    config, out, _ = study
    with np.load(out / "policies" / "dqn.npz", allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    assert arrays, "the DQN policy holds its network"
    for name, a in arrays.items():
        assert a.dtype == np.float32, name
        assert a.shape[0] == N, name
        assert np.isfinite(a).all(), name
    # one weight matrix and one bias per layer: 12 (local obs) -> hidden... -> 4 actions
    sizes = (12, *config.algos["dqn"].hidden, 4)
    want = [(m, n) for m, n in zip(sizes[:-1], sizes[1:], strict=True)] + [(n,) for n in sizes[1:]]
    assert sorted(a.shape[1:] for a in arrays.values()) == sorted(want)


# ---------------------------------------------------------------------------------------------
# Rerunning into an existing folder
# ---------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_rerun_of_same_config_recomputes_nothing(study, monkeypatch):
    config, out, _ = study
    before = snapshot(out)

    def no_training(*args, **kwargs):
        raise AssertionError("a finished run was trained again")

    monkeypatch.setattr("gridnav.experiments.runner.train", no_training)
    lines = []
    assert run_study(config, out, progress=False, log=lines.append) == out
    assert len(lines) == 1 and "nothing to recompute" in lines[0]
    assert snapshot(out) == before
    # an equal config built afresh (from its JSON) is the same run
    again = StudyConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    run_study(again, out, progress=False, log=lambda _: None)
    assert snapshot(out) == before


@pytest.mark.slow
@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"protocol": ProtocolConfig(N, M + 1, 0)}, "protocol.episodes"),
        ({"protocol": ProtocolConfig(N, M, 7)}, "protocol.seed"),
        ({"algos": {"dqn": DQNConfig(lr=1e-3)}}, "algos.dqn.lr"),
        ({"world": WorldConfig(shaping=0.0)}, "world.shaping"),
    ],
)
def test_rerun_with_different_config_is_refused(study, change, field):
    config, out, _ = study
    before = snapshot(out)
    other = StudyConfig(
        **{"map": config.map, "methods": config.methods, "protocol": config.protocol, **change}
    )
    with pytest.raises(ValueError, match=r"^out: ") as err:
        run_study(other, out, progress=False, log=lambda _: None)
    assert field in str(err.value)
    assert snapshot(out) == before


@pytest.mark.slow
def test_rerun_with_different_methods_is_refused(study):
    config, out, _ = study
    other = tiny_config(config.map, methods=("dqn", "astar"))
    with pytest.raises(ValueError, match="methods"):
        run_study(other, out, progress=False, log=lambda _: None)


def test_foreign_non_empty_folder_is_refused(tmp_path, monkeypatch):
    config = tiny_config(write_map(tmp_path / "maps"))
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes")
    monkeypatch.setattr("gridnav.experiments.runner.train", lambda *a, **k: pytest.fail("trained"))
    with pytest.raises(ValueError, match=r"^out: .*not empty"):
        run_study(config, out, progress=False, log=lambda _: None)
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    assert (out / "notes.txt").read_text() == "my notes"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maps", "mine"]


def test_out_that_is_a_file_is_refused(tmp_path):
    config = tiny_config(write_map(tmp_path))
    out = tmp_path / "run"
    out.write_text("x")
    with pytest.raises(ValueError, match=r"^out: .*not a folder"):
        run_study(config, out, progress=False, log=lambda _: None)
    assert out.read_text() == "x"


def test_run_of_a_planner_only_study(tmp_path):
    config = tiny_config(write_map(tmp_path), methods=("astar", "fewest_turns"))
    out = run_study(config, tmp_path / "run", progress=False, log=lambda _: None)
    assert pq.read_table(out / "episodes.parquet").num_rows == 0
    ev = pq.read_table(out / "evaluation.parquet").to_pydict()
    assert ev["algorithm"] == ["astar", "fewest_turns"]
    assert all(ev["success"])


# ---------------------------------------------------------------------------------------------
# Determinism
# ---------------------------------------------------------------------------------------------

DETERMINISTIC = ("episodes.parquet", "evaluation.parquet", "paths.json")


@pytest.fixture(scope="module")
def seeded_runs(tmp_path_factory):
    """The same random-policy + A* config with seed 0 twice and with seed 1."""
    base = tmp_path_factory.mktemp("seeds")
    map_path = write_map(base)
    methods = ("random", "astar")
    runs = {}
    for label, seed in (("a", 0), ("b", 0), ("c", 1)):
        config = tiny_config(map_path, methods=methods, seed=seed)
        runs[label] = run_study(config, base / label, progress=False, log=lambda _: None)
    return runs


@pytest.mark.slow
@pytest.mark.parametrize("name", DETERMINISTIC)
def test_same_config_and_seed_give_byte_identical_files(seeded_runs, name):
    a, b = seeded_runs["a"], seeded_runs["b"]
    assert (a / name).read_bytes() == (b / name).read_bytes()


@pytest.mark.slow
def test_different_seed_gives_different_episodes(seeded_runs):
    a, c = seeded_runs["a"], seeded_runs["c"]
    assert (a / "episodes.parquet").read_bytes() != (c / "episodes.parquet").read_bytes()
    ta = pq.read_table(a / "episodes.parquet").to_pydict()
    tc = pq.read_table(c / "episodes.parquet").to_pydict()
    assert ta["algorithm"] == tc["algorithm"] and ta["episode"] == tc["episode"]
    assert ta["length"] != tc["length"]


@pytest.mark.slow
def test_seeded_runs_leave_no_staging_folders(seeded_runs):
    base = seeded_runs["a"].parent
    assert sorted(p.name for p in base.iterdir()) == ["a", "b", "c", "tiny.txt"]


# ---------------------------------------------------------------------------------------------
# StudyConfig
# ---------------------------------------------------------------------------------------------


def test_default_config_round_trips():
    config = StudyConfig()
    again = StudyConfig.from_dict(config.to_dict())
    assert again == config
    assert again.fingerprint() == config.fingerprint()
    assert again.diff(config) == []


def test_custom_config_round_trips_through_json():
    config = StudyConfig(
        map="random:3:8x6",
        connectivity=8,
        observation="onehot",
        methods=("ppo", "dqn", "astar"),
        world=WorldConfig(shaping=0.0, max_steps=77, collision_terminal=True),
        protocol=ProtocolConfig(7, 11, 5),
        algos={"dqn": DQNConfig(hidden=(16, 8), double=True), "ppo": PPOConfig(n_steps=64)},
    )
    text = json.dumps(config.to_dict())
    again = StudyConfig.from_dict(json.loads(text))
    assert again == config
    assert again.algos["dqn"].hidden == (16, 8)
    assert again.methods == ("ppo", "dqn", "astar")
    assert again.learners == ("ppo", "dqn") and again.planners == ("astar",)
    assert again.fingerprint() == config.fingerprint()
    assert again.fingerprint() != StudyConfig().fingerprint()


def test_diff_names_dotted_fields():
    a = StudyConfig()
    b = StudyConfig(protocol=ProtocolConfig(episodes=9), algos={"ppo": PPOConfig(lr=1e-4)})
    assert a.diff(b) == ["algos.ppo.lr", "protocol.episodes"]


@pytest.mark.parametrize(
    ("data", "name", "suggestion"),
    [
        ({"protocl": {"experiments": 3}}, "protocl", "protocol"),
        ({"protocol": {"experimnts": 3}}, "protocol.experimnts", "experiments"),
        ({"world": {"shapng": 0.0}}, "world.shapng", "shaping"),
        ({"algos": {"dqn": {"lrr": 0.1}}}, "dqn.lrr", "lr"),
    ],
)
def test_unknown_key_suggests_the_nearest(data, name, suggestion):
    with pytest.raises(ValueError, match=rf"^{name}: unknown setting") as err:
        StudyConfig.from_dict(data)
    assert f"did you mean {suggestion!r}" in str(err.value)


def test_unknown_learner_in_algos_is_refused():
    with pytest.raises(ValueError, match=r"did you mean 'ppo'"):
        StudyConfig.from_dict({"algos": {"ppp": {}}})


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"protocol": {"experiments": 0}}, "experiments"),
        ({"protocol": {"episodes": -1}}, "episodes"),
        ({"connectivity": 6}, "connectivity"),
        ({"observation": "pixels"}, "observation"),
        ({"methods": []}, "methods"),
        ({"methods": ["dqn", "dqn"]}, "methods"),
    ],
)
def test_invalid_study_config_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=rf"^{field}: "):
        StudyConfig.from_dict(kwargs)


def test_results_of_runs_meanwhile_once_as_soon_as_ready():
    """run_study's ``meanwhile`` (the CLI's report imports) runs once, in the waiting thread,
    after the event is set and while the learners still train."""
    import threading
    from concurrent.futures import ThreadPoolExecutor

    from gridnav.experiments.study import results_of

    ready, gate, calls = threading.Event(), threading.Event(), []

    def job(i):
        if i == 1:
            ready.set()  # as a learner's first chunk does
        else:
            assert gate.wait(10), "meanwhile never ran"  # it trains until meanwhile has run
        return i

    def meanwhile():
        calls.append(ready.is_set())
        gate.set()

    with ThreadPoolExecutor(2) as pool:
        futures = [pool.submit(job, i) for i in range(2)]
        assert results_of(futures, meanwhile, ready) == [0, 1]
    assert calls == [True]
