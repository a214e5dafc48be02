"""Tests of the command line ``gridnav.cli.main``: bad input, ``reproduce``, ``map``.

Every bad input must exit with status 2, print exactly one line on stderr naming what was wrong,
and write nothing. Tests run inside their temporary folder, so a default ``runs/`` would show.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from conftest import TINY_5X5, CliResult, assert_one_error_line, run_cli

from gridnav.world.mapfiles import format_ascii
from gridnav.world.maps import paper_map


@pytest.fixture
def here(tmp_path, monkeypatch):
    """The test's temporary folder as working directory, with ``tiny.txt`` in it."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny.txt").write_text(TINY_5X5)
    return tmp_path


TRAIN = ["train", "--map", "tiny.txt", "--out", "out", "--no-progress"]

BAD_INPUTS = [
    pytest.param([*TRAIN, "--algo", "dpn"], ["algo: ", "'dpn'", "did you mean 'dqn'"], id="algo"),
    pytest.param(
        ["reproduce", "--map", "tiny.txt", "--out", "out", "--algos", "dqn,dpn"],
        ["algos: ", "did you mean 'dqn'"],
        id="algos",
    ),
    pytest.param([*TRAIN, "--algo", "dqn", "--experiments", "0"], ["experiments: "], id="n0"),
    pytest.param([*TRAIN, "--algo", "dqn", "--episodes", "-1"], ["episodes: "], id="m-1"),
    pytest.param(
        [*TRAIN, "--algo", "dqn", "--experiments", "100000", "--dqn.buffer_size", "1000000"],
        ["experiments: ", "GiB"],
        id="memory",
    ),
    pytest.param([*TRAIN, "--algo", "dqn", "--dqn.lr", "nan"], ["lr: ", "nan"], id="lr-nan"),
    pytest.param([*TRAIN, "--algo", "ppo", "--ppo.gamma", "1.5"], ["gamma: ", "1.5"], id="gamma"),
    pytest.param([*TRAIN, "--algo", "ppo", "--ppo.clip_eps", "0"], ["clip_eps: "], id="clip"),
    pytest.param(
        [*TRAIN, "--algo", "dqn", "--dqn.batch_size", "64", "--dqn.buffer_size", "32"],
        ["batch_size: ", "64", "buffer_size"],
        id="batch",
    ),
    pytest.param([*TRAIN, "--algo", "dqn", "--dqn.lrr", "0.1"], [], id="unknown-option"),
    pytest.param(
        ["train", "--algo", "dqn", "--map", "missing.txt", "--out", "out"],
        ["missing.txt", "no such file"],
        id="map-missing",
    ),
    pytest.param(
        ["train", "--algo", "dqn", "--map", "paprr", "--out", "out"],
        ["map: ", "did you mean 'paper'"],
        id="map-name",
    ),
]


@pytest.mark.parametrize(("argv", "needles"), BAD_INPUTS)
def test_bad_input_exits_2_with_one_line(here, argv, needles):
    result = run_cli(*argv)
    if needles:
        assert_one_error_line(result, *needles)
    else:  # an option argparse does not know: its own usage message, no traceback
        assert result.code == 2
        assert "unrecognized arguments: --dqn.lrr" in result.err
        assert "Traceback" not in result.err
    assert result.out == ""
    assert sorted(p.name for p in here.iterdir()) == ["tiny.txt"], "nothing may be written"


def test_foreign_non_empty_out_folder_is_refused(here):
    (here / "out").mkdir()
    (here / "out" / "notes.txt").write_text("keep me")
    assert_one_error_line(run_cli(*TRAIN, "--algo", "random"), "out: ", "not empty")
    assert [p.name for p in (here / "out").iterdir()] == ["notes.txt"]
    assert (here / "out" / "notes.txt").read_text() == "keep me"
    assert sorted(p.name for p in here.iterdir()) == ["out", "tiny.txt"]


def test_report_of_missing_folder(here):
    assert_one_error_line(run_cli("report", "nowhere"), "nowhere")
    assert not (here / "nowhere").exists()


def test_report_of_empty_folder(here):
    (here / "empty").mkdir()
    assert_one_error_line(run_cli("report", "empty"), "empty", "no results")
    assert list((here / "empty").iterdir()) == []


def test_debug_flag_shows_the_exception(here):
    with pytest.raises(ValueError, match="^algo: "):
        run_cli("--debug", *TRAIN, "--algo", "dpn")


def test_module_entry_point_prints_no_traceback(here):
    proc = subprocess.run(
        [sys.executable, "-m", "gridnav.cli", *TRAIN, "--algo", "dpn"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=here,
    )
    result = CliResult(proc.returncode, proc.stdout, proc.stderr)
    assert_one_error_line(result, "algo: ", "did you mean 'dqn'")
    assert proc.stdout == ""
    assert not (here / "out").exists()


def test_map_paper_prints_the_map_and_its_shortest_path():
    code, out, err = run_cli("map", "paper")
    assert code == 0 and err == ""
    text = format_ascii(paper_map())
    assert out.startswith(text)
    rest = out[len(text) :].strip().splitlines()
    assert len(rest) == 2
    assert "shortest path 18 moves" in rest[0]
    assert "10x10" in rest[0] and "start (0, 0)" in rest[0] and "goal (9, 9)" in rest[0]
    assert "area x1, reach x1" in rest[1] and rest[1].endswith(": the default reward")


def test_map_says_when_the_rule_picks_the_sparse_reward():
    code, out, _ = run_cli("map", "maze")
    assert code == 0
    assert (
        out.strip()
        .splitlines()[-1]
        .endswith(
            "the sparse reward with the count bonus, an annealed step size, twice the episodes"
        )
    )


def test_map_of_an_ascii_file(here):
    code, out, err = run_cli("map", "tiny.txt")
    assert code == 0
    assert out.startswith(TINY_5X5)
    assert "5x5, 3 obstacles" in out and "shortest path 8 moves" in out


@pytest.mark.slow
def test_reproduce_end_to_end(here):
    argv = ["reproduce", "--experiments", "2", "--episodes", "4", "--map", "tiny.txt"]
    code, out, err = run_cli(*argv, "--out", "run", "--no-progress")
    assert code == 0, err
    assert "Traceback" not in err
    run = here / "run"
    assert (run / "report.html").is_file() and (run / "report.md").is_file()
    import json

    import pyarrow.parquet as pq

    learners = ["dqn", "ppo", "qlearning", "random"]
    episodes = pq.read_table(run / "episodes.parquet").to_pydict()
    assert sorted(set(episodes["algorithm"])) == sorted(learners)
    assert len(episodes["algorithm"]) == len(learners) * 2 * 4  # 2 experiments x 4 episodes
    manifest = json.loads((run / "manifest.json").read_text())
    assert sorted(manifest["seeds"]) == sorted(learners)
    assert manifest["seeds"]["dqn"]["experiment_keys"] == "fold_in(key(0), i) for i in 0..1"
    lines = out.splitlines()
    assert lines[0].split()[0] == "method" and set(lines[1]) <= {"-", " "}
    labels = [line.split("  ")[0].strip() for line in lines[2:8]]
    assert labels == ["DQN", "PPO", "Q-learning", "Random", "A*", "Fewest turns"]
    assert f"report: {Path('run') / 'report.html'}" in out
    assert str(Path("run") / "report.md") in out
    html = (run / "report.html").read_text()
    assert "<html" in html.lower() and "DQN" in html


def test_debug_works_after_the_subcommand_too():
    from gridnav.cli import main

    for argv in (["--debug", "map", "nope"], ["map", "nope", "--debug"]):
        with pytest.raises(ValueError, match="unknown map 'nope'"):
            main(argv)


def test_scenario_refuses_zero_experiments(tmp_path):
    from conftest import assert_one_error_line, run_cli

    result = run_cli("scenario", "dynamic", "--experiments", "0", "--out", str(tmp_path / "o"))
    assert "experiments: got 0" in assert_one_error_line(result)
    assert not (tmp_path / "o").exists()


def test_the_parser_and_its_errors_import_no_jax():
    """``gridnav --help`` and a refused command line or study config answer at once: building
    the parser lists every config field, and those dataclasses, like the study config that
    validates them, live in JAX-free modules."""
    src = str(Path(__file__).resolve().parents[1] / "src")
    code = (
        "import sys\n"
        "from gridnav.cli import build_parser, main\n"
        "build_parser()\n"
        "assert main(['train', '--experiments', 'x']) == 2\n"
        "print(sorted(m for m in ('jax', 'numpy', 'matplotlib') if m in sys.modules))\n"
        "assert main(['train', '--algo', 'dqn', '--world.step_cost', 'nan']) == 2\n"
        "assert main(['reproduce', '--experiments', '0']) == 2\n"
        "print(sorted(m for m in ('jax', 'matplotlib') if m in sys.modules))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env={"PYTHONPATH": src}
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["[]", "[]"]  # the config's checks may use NumPy
