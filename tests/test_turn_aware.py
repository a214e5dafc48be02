"""``gridnav reproduce --turn-aware C``: a companion study of DQN and PPO with the heading
observed and a turn cost, inside the run folder, set beside the plain learners in Figure 4 and
in the report's "Smooth paths, learned" section."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import assert_one_error_line, run_cli

from gridnav.analysis.plots import method_color
from gridnav.analysis.stats import (
    TURN_AWARE,
    load_run,
    method_label,
    order_methods,
    summarise,
    turn_aware_run,
    with_turn_aware,
)

ARGS = ["--experiments", "3", "--episodes", "12", "--no-progress", "--algos", "dqn,ppo,astar"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("turns") / "run"
    result = run_cli("reproduce", *ARGS, "--turn-aware", "0.05", "--out", out)
    assert result.code == 0, result.err
    return out


@pytest.mark.slow
def test_the_companion_is_a_study_of_its_own_with_heading_and_the_turn_cost(run_dir):
    main = json.loads((run_dir / "config.json").read_text())
    companion = json.loads((run_dir / TURN_AWARE / "config.json").read_text())
    assert main["world"]["heading"] is False and main["world"]["turn_cost"] == 0
    assert companion["world"]["heading"] is True and companion["world"]["turn_cost"] == 0.05
    assert companion["methods"] == ["dqn", "ppo"]  # the planners stay in the main study
    assert companion["protocol"] == main["protocol"] and companion["algos"] == main["algos"]
    # the main tables hold the main study only
    summary = (run_dir / "summary.csv").read_text()
    assert "+turns" not in summary and "dqn," in summary


@pytest.mark.slow
def test_figure_4_and_the_report_show_both_learners(run_dir):
    md = (run_dir / "report.md").read_text()
    assert "## Smooth paths, learned" in md
    assert "turn cost of 0.05 per right angle" in md
    assert "Beside each learner: the same learner in the turn-aware world" in md
    table = md.split("## Smooth paths, learned", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in table.splitlines() if line.startswith("| DQN") or "| PPO" in line]
    assert len(rows) == 2
    # the numbers in the section are the companion's own
    run = load_run(run_dir)
    merged = with_turn_aware(run, turn_aware_run(run))
    stats = {(r["method"], r["metric"]): r for r in summarise(merged)}
    aware = stats[("dqn+turns", "train_collisions")]
    companion = load_run(run_dir / TURN_AWARE)
    np.testing.assert_allclose(
        aware["mean"], companion.eval_column("dqn", "train_collisions").mean()
    )
    assert f"{aware['mean']:.3g}".rstrip("0").rstrip(".") in rows[0].replace(",", "")
    assert (run_dir / "figures" / "fig4_smoothness.png").stat().st_size > 10_000


@pytest.mark.slow
def test_merged_run_names_orders_labels_and_colours_the_companions(run_dir):
    run = load_run(run_dir)
    merged = with_turn_aware(run, turn_aware_run(run))
    assert merged.methods[:4] == ["dqn", "dqn+turns", "ppo", "ppo+turns"]
    assert set(merged.methods) - set(run.methods) == {"dqn+turns", "ppo+turns"}
    assert merged.learners[:4] == ["dqn", "dqn+turns", "ppo", "ppo+turns"]
    assert method_label("ppo+turns") == "PPO turn-aware"
    assert method_color("dqn+turns") != method_color("dqn")
    assert order_methods({"astar", "ppo+turns", "ppo"}) == ["ppo", "ppo+turns", "astar"]
    n = len(run.evaluation["algorithm"])
    assert len(merged.evaluation["algorithm"]) == n + 2 * 3  # 3 experiments of each companion
    assert merged.paths["dqn+turns"] == load_run(run_dir / TURN_AWARE).paths["dqn"]


@pytest.mark.slow
def test_rerunning_resumes_nothing_and_rebuilds_the_same_report(run_dir):
    before = (run_dir / TURN_AWARE / "evaluation.parquet").read_bytes()
    result = run_cli("reproduce", *ARGS, "--turn-aware", "0.05", "--out", run_dir)
    assert result.code == 0, result.err
    assert "already holds this finished run" in result.err + result.out
    assert (run_dir / TURN_AWARE / "evaluation.parquet").read_bytes() == before


@pytest.mark.slow
def test_a_companion_of_another_protocol_is_refused(run_dir, tmp_path):
    import shutil

    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    config = json.loads((copy / TURN_AWARE / "config.json").read_text())
    config["protocol"]["episodes"] = 99
    (copy / TURN_AWARE / "config.json").write_text(json.dumps(config))
    line = assert_one_error_line(run_cli("report", copy))
    assert "differs from the run's" in line and TURN_AWARE in line


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--turn-aware", "-1"], "turn_aware: got -1.0, allowed a finite turn cost > 0"),
        (["--turn-aware", "inf"], "turn_aware: got inf, allowed a finite turn cost > 0"),
        (["--turn-aware", "0"], "turn_aware: got 0.0, allowed a finite turn cost > 0"),
        (
            ["--turn-aware", "0.05", "--algos", "qlearning,astar"],
            "turn_aware: the methods qlearning, astar have no dqn or ppo, allowed only with "
            "one of them",
        ),
        (
            ["--turn-aware", "0.05", "--world.heading", "true"],
            "turn_aware: the study's world already has heading true; allowed with a world "
            "without heading (the companion adds it, and the study is the plain reference)",
        ),
        (["--turn-aware", "5"], "turn_aware: got 5, allowed at most 0.408 on this map for dqn"),
        (["--turn-warmup", "10"], "turn_warmup: got 10, allowed only with --turn-aware"),
        (
            ["--turn-aware", "0.05", "--turn-warmup", "-1"],
            "turn_warmup: got -1, allowed an integer >= 0 (episodes)",
        ),
    ],
    ids=[
        "negative",
        "infinite",
        "zero",
        "no network learner",
        "heading already",
        "above bound",
        "warm-up alone",
        "negative warm-up",
    ],
)
def test_bad_turn_aware_values_are_refused_before_anything_trains(tmp_path, extra, message):
    out = tmp_path / "o"
    line = assert_one_error_line(
        run_cli("reproduce", "--experiments", "2", "--episodes", "2", "--out", out, *extra)
    )
    assert line.startswith("gridnav: error: " + message)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_the_warm_up_goes_into_the_companions_world_and_its_words():
    from gridnav.analysis.report.document import _warmup_words
    from gridnav.experiments.study import StudyConfig, turn_aware_config

    plain = turn_aware_config(StudyConfig(methods=("dqn",)), 0.05)
    ramped = turn_aware_config(StudyConfig(methods=("dqn",)), 0.05, 40)
    assert plain.world.turn_warmup == 0 and _warmup_words(plain.world) == ""
    assert ramped.world.turn_warmup == 40 and ramped.world.turn_cost == 0.05
    assert _warmup_words(ramped.world) == ", ramped in linearly over the first 40 episodes"
