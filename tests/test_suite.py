"""gridnav suite: maps of one shape batched, equal to per-map runs, resumable, refused clearly."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_one_error_line, run_cli

from gridnav.experiments.config import ProtocolConfig, StudyConfig
from gridnav.experiments.suite import (
    DEFAULT_MAPS,
    SuiteConfig,
    load_suite,
    map_entry_spec,
    resolve_maps,
    run_suite,
    shape_groups,
)
from gridnav.world.mapfiles import parse_ascii

# Two 6x6 maps (one compiled program per learner) and one 7x7 (a second shape).
SMALL_MAPS = ("family:random:6x6:1:density=0.1", "family:trap:6x6:0", "family:maze:7x7:0")


def _small_suite(methods=("dqn", "qlearning", "astar", "sensing"), n=3, m=12) -> SuiteConfig:
    study = StudyConfig(methods=methods, protocol=ProtocolConfig(n, m, 2))
    return SuiteConfig(maps=SMALL_MAPS, study=study, name="small")


@pytest.fixture(scope="module")
def small_suite(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("suite") / "run"
    run_suite(_small_suite(), out, progress=False, log=lambda _: None)
    return out


ROOT = Path(__file__).resolve().parents[1]
# examples/suite.toml and the studies' suites (docs/studies/configs/)
SUITE_FILES = {
    p.stem: p
    for folder in ("examples", "docs/studies/configs")
    for p in (ROOT / folder).glob("suite*.toml")
}
SUITE_EXAMPLES = sorted(SUITE_FILES)


@pytest.mark.parametrize("name", SUITE_EXAMPLES)
def test_example_suite_files_are_valid(name):
    config = load_suite(str(SUITE_FILES[name]))
    assert resolve_maps(config)  # every map resolved, the study config validated


def test_the_example_suites_are_found():
    assert {"suite", "suite-small-maps", "suite-small-maps-nstep"} <= set(SUITE_EXAMPLES)


def test_the_default_suite_has_the_families_at_both_sizes_and_the_bundled_maps():
    config = load_suite("default")
    assert config.maps == DEFAULT_MAPS and len(config.maps) >= 12
    families = {(m.family, m.size) for m in resolve_maps(config)}
    for family in ("random", "maze", "rooms", "trap"):
        assert {(family, "10x10"), (family, "20x20")} <= families
    assert {"paper", "maze", "rooms", "trap"} <= set(config.maps)
    densities = [s for s in config.maps if s.startswith("family:random:10x10")]
    assert [s.rsplit("=", 1)[1] for s in densities] == ["0.1", "0.2", "0.3"]
    assert config.study.methods == ("dqn", "ppo", "qlearning", "sensing", "astar")


def test_maps_of_one_shape_form_one_batch():
    groups = shape_groups(resolve_maps(_small_suite()))
    assert [[m.spec for m in g] for g in groups] == [list(SMALL_MAPS[:2]), [SMALL_MAPS[2]]]


def test_the_suite_config_round_trips_and_names_what_differs():
    a = _small_suite()
    assert SuiteConfig.from_dict(json.loads(json.dumps(a.to_dict()))) == a
    b = SuiteConfig.from_dict({**a.to_dict(), "maps": list(SMALL_MAPS[:2])})
    assert a.diff(b) == ["maps"] and a.fingerprint() != b.fingerprint()
    assert a.map_config(SMALL_MAPS[0]).map == SMALL_MAPS[0]


@pytest.mark.slow
def test_a_batched_map_equals_the_same_map_trained_alone(small_suite, tmp_path):
    """The suite's run folder of a map equals ``run_study`` on it: same keys, same program per
    experiment (episode lengths, collisions and greedy paths exactly; the README's tolerance)."""
    import pyarrow.parquet as pq

    from gridnav.experiments.study import run_study

    config = _small_suite()
    maps = {m.spec: m for m in resolve_maps(config)}
    for spec in SMALL_MAPS[:2]:  # both maps of the batch: row offsets must be right
        alone = run_study(config.map_config(spec), tmp_path / maps[spec].folder, progress=False)
        batched = small_suite / "maps" / maps[spec].folder
        a = pq.read_table(alone / "episodes.parquet").to_pydict()
        b = pq.read_table(batched / "episodes.parquet").to_pydict()
        for column in ("algorithm", "experiment", "episode", "length", "collisions", "success"):
            assert a[column] == b[column], (spec, column)
        np.testing.assert_allclose(a["return"], b["return"], atol=1e-5)
        assert (alone / "paths.json").read_bytes() == (batched / "paths.json").read_bytes()
        assert json.loads((batched / "config.json").read_text())["map"] == spec
    lengths = {
        m: pq.read_table(small_suite / "maps" / maps[m].folder / "episodes.parquet")
        .column("length")
        .to_pylist()
        for m in SMALL_MAPS[:2]
    }
    assert lengths[SMALL_MAPS[0]] != lengths[SMALL_MAPS[1]]  # the maps really differ


@pytest.mark.slow
def test_the_tidy_table_has_every_map_method_and_experiment(small_suite):
    import pyarrow.parquet as pq

    from gridnav import runfolder

    table = pq.read_table(small_suite / "evaluation.parquet")
    assert tuple(table.schema.names) == runfolder.SUITE_EVALUATION_COLUMNS
    rows = table.to_pylist()
    folders = {m["folder"] for m in json.loads((small_suite / "maps.json").read_text())}
    assert {r["map"] for r in rows} == folders
    for method, count in (("dqn", 3), ("qlearning", 3), ("astar", 1), ("sensing", 1)):
        per_map = [r for r in rows if r["method"] == method and r["map"] == sorted(folders)[0]]
        assert len(per_map) == count, method
    assert {r["size"] for r in rows} == {"6x6", "7x7"}
    assert {r["family"] for r in rows} == {"random", "trap", "maze"}
    assert all(r["success"] for r in rows if r["method"] == "astar")
    manifest = json.loads((small_suite / "manifest.json").read_text())
    assert manifest["compiled_batches"] == 4 and manifest["maps"] == 3  # 2 learners x 2 shapes
    assert set(manifest["timings"]["batches"]) == {
        "dqn-6x6-c4",
        "qlearning-6x6-c4",
        "dqn-7x7-c4",
        "qlearning-7x7-c4",
    }


@pytest.mark.slow
def test_maps_json_names_the_trap_s_potential_minimum(small_suite):
    facts = {m["family"]: m for m in json.loads((small_suite / "maps.json").read_text())}
    assert facts["trap"]["potential_minima"] >= 1
    assert facts["trap"]["start"] == [0, 3] and facts["trap"]["goal"] == [5, 3]


def test_potential_minima_on_a_hand_made_u():
    from gridnav.world.planners import potential_minima

    # The U's closed side at x = 3 faces the start; (2, 2) is inside it: every move from there
    # is blocked or raises |dx| + |dy| to the goal (4, 2).
    grid_map = parse_ascii(".....\n..##.\nS..#G\n..##.\n.....\n")
    assert potential_minima(grid_map) == [(2, 2)]
    assert potential_minima(parse_ascii("....G\nS....\n")) == []


@pytest.mark.slow
def test_a_finished_suite_is_not_recomputed(small_suite):
    said = []
    run_suite(_small_suite(), small_suite, progress=False, log=said.append)
    assert "nothing to recompute" in said[0]
    other = _small_suite(n=4)
    with pytest.raises(ValueError, match="differs in protocol.experiments"):
        run_suite(other, small_suite, progress=False, log=lambda _: None)


@pytest.mark.slow
def test_the_suite_report_is_self_contained_and_reads_the_numbers(small_suite):
    from gridnav.analysis.suite_report import build_suite_report, format_suite_table

    html = build_suite_report(small_suite)
    text = html.read_text()
    assert "http://" not in text and "https://" not in text and "<script" not in text
    assert text.count("data:image/png;base64,") == 2
    md = (small_suite / "report.md").read_text()
    for needle in ("## Reading", "## The reward", "Greedy success per map", "Wilson", "trap"):
        assert needle in md, needle
    lines = (small_suite / "suite_summary.csv").read_text().splitlines()
    assert len(lines) == 1 + 3 * 4 * 3  # maps x methods x metrics
    table = format_suite_table(small_suite)
    assert table.splitlines()[0].split() == ["map", "DQN", "Q-learning", "A*", "Sensing", "A*"]


def test_wilson_intervals():
    from gridnav.analysis.suite_report import wilson

    lo, hi = wilson(100, 100)
    assert hi == 1.0 and lo == pytest.approx(0.963, abs=1e-3)
    lo, hi = wilson(0, 4)
    assert lo == 0.0 and hi == pytest.approx(0.490, abs=1e-3)
    lo, hi = wilson(50, 100)
    assert lo == pytest.approx(0.404, abs=1e-3) and hi == pytest.approx(0.596, abs=1e-3)


# --- bad input --------------------------------------------------------------------------------


def _suite_file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "suite.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("body", "needles"),
    [
        ('maps = ["paper",\n  {family = "mase", size = "10x10"}]\n', ["line 2", "family", "mase"]),
        ('maps = [\n"paper",\n{family = "maze", size = "10x"}]\n', ["line 3", "size", "10x"]),
        ('maps = ["paper",\n"family:blob:10x10:0"]\n', ["line 2", "blob"]),
        ('maps = ["paper", "paper"]\n', ["maps", "twice"]),
        ('map = "paper"\nmaps = ["paper"]\n', ["map", "maps"]),
        ('name = "x"\n', ["line 1", "maps", "missing"]),
        ('maps = ["paper"]\n[protocol]\nexperiments = 0\n', ["line 3", "experiments"]),
        ('maps = ["paper",\n"movingai:nowhere.map"]\n', ["line 2", "nowhere.map"]),
    ],
)
def test_a_bad_suite_file_gets_one_line_naming_the_file_and_line(tmp_path, body, needles):
    path = _suite_file(tmp_path, body)
    result = run_cli("suite", "--suite", path, "--out", tmp_path / "out", "--no-progress")
    assert_one_error_line(result, *needles)
    assert not (tmp_path / "out").exists()


def test_an_unreachable_goal_in_a_suite_is_refused_with_its_line(tmp_path):
    walled = tmp_path / "walled.txt"
    walled.write_text("..#G\n..##\nS...\n")
    path = _suite_file(tmp_path, f'maps = [\n"paper",\n"{walled}",\n]\n')
    result = run_cli("suite", "--suite", path, "--out", tmp_path / "out")
    assert_one_error_line(result, "line 3", "walled.txt")


def test_suite_cli_options_reach_the_config(tmp_path):
    from gridnav.cli import _suite_config, build_parser

    args = build_parser().parse_args(
        [
            "suite",
            "--experiments",
            "7",
            "--methods",
            "dqn,astar",
            "--world.shaping",
            "0.25",
            "--dqn.count_bonus",
            "0.1",
            "--seed",
            "4",
        ]
    )
    config = _suite_config(args)
    assert config.protocol.experiments == 7 and config.protocol.seed == 4
    assert config.study.methods == ("dqn", "astar")
    assert config.study.world.shaping == 0.25
    assert config.study.algos["dqn"].count_bonus == 0.1
    assert config.maps == DEFAULT_MAPS


def test_map_entry_tables_become_family_specs():
    assert map_entry_spec({"family": "maze", "size": "20x20", "seed": 3}) == "family:maze:20x20:3"
    spec = map_entry_spec({"family": "random", "size": "10x10", "density": 0.2})
    assert spec == "family:random:10x10:0:density=0.2"
    assert map_entry_spec({"family": "rooms", "rooms": [3, 2]}) == "family:rooms:10x10:0:rooms=3x2"


# --- resume -----------------------------------------------------------------------------------


def _command(suite_file: Path, out: Path) -> list[str]:
    return [
        sys.executable,
        "-m",
        "gridnav.cli",
        "suite",
        "--suite",
        str(suite_file),
        "--out",
        str(out),
        "--no-progress",
        "--checkpoint-every",
        "0",
        "--chunk-steps",
        "50",
    ]


SLOW_SUITE = """\
name = "resume"
maps = ["family:random:6x6:1:density=0.1", "family:trap:6x6:0"]
methods = ["qlearning", "astar"]
[protocol]
experiments = 4
episodes = 300
seed = 1
"""


@pytest.mark.slow
def test_sigkill_during_a_suite_then_resume_gives_byte_identical_results(tmp_path):
    suite_file = _suite_file(tmp_path, SLOW_SUITE)
    # The reference run fills an empty XLA cache and the killed runs load from it, as a
    # rerun would; each kill still waits for work done after the process started.
    env = {**os.environ, "GRIDNAV_CACHE_DIR": str(tmp_path / "xla")}
    reference = tmp_path / "reference"
    done = subprocess.run(
        _command(suite_file, reference), env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    out = tmp_path / "out"
    checkpoint = out.parent / f".{out.name}.partial" / "checkpoints" / "qlearning-6x6-c4.npz"
    kills = 0
    for _ in range(3):
        before = time.time()
        proc = subprocess.Popen(
            _command(suite_file, out), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            if checkpoint.exists() and checkpoint.stat().st_mtime > before:
                break
            time.sleep(0.01)
        if proc.poll() is not None:
            break  # it finished before the kill: nothing left to interrupt
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        kills += 1
        assert not (out / "manifest.json").exists()
    assert kills >= 1
    done = subprocess.run(
        _command(suite_file, out), env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    files = ["evaluation.parquet", "maps.json", "suite.json"]
    for folder in (reference / "maps").iterdir():
        for name in ("episodes.parquet", "evaluation.parquet", "paths.json"):
            files.append(f"maps/{folder.name}/{name}")
    for name in files:
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name


def test_the_reading_names_the_potential_only_where_the_reward_uses_it():
    from gridnav.analysis.suite_report import _why

    trap = {"family": "trap", "potential_minima": 3, "detour": 1.6}
    shaped = _why(trap, 2, 10)
    assert shaped.startswith("2 of 10 experiments never reached the goal while training")
    assert "the potential leads into the U" in shaped and "3 potential dead ends" in shaped
    sparse = _why(trap, 0, 10, shaped=False)
    assert "potential" not in sparse and "the greedy policy failed" in sparse
    assert "shortest path 1.6x the free distance" in sparse
