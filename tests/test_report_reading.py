"""The report's generated reading says what the data say: a tie names no winner, overlapping
intervals with no test difference name no leader, a clear win names the winner; each planner
is described by what it knows of the map."""

from __future__ import annotations

from types import SimpleNamespace

from gridnav.analysis.report import PLANNER_KNOWLEDGE
from gridnav.analysis.report.document import _reading_blocks
from gridnav.analysis.report.findings import _Facts


def _row(method, metric, mean, lo, hi, n=20):
    return {"method": method, "metric": metric, "n": n, "mean": mean, "mean_lo": lo, "mean_hi": hi}


def _cmp(metric, a, b, p, prob):
    return {"metric": metric, "a": a, "b": b, "p_value": p, "prob_improvement": prob}


RUN = SimpleNamespace(learners=("dqn", "ppo"), methods=("dqn", "ppo"))


def test_a_tie_names_no_winner():
    facts = _Facts(
        RUN,
        [_row("dqn", "success", 1.0, 1.0, 1.0), _row("ppo", "success", 1.0, 1.0, 1.0)],
        [_cmp("success", "dqn", "ppo", 1.0, 0.5)],
    )
    text = facts.verdict("success")
    assert text.startswith("DQN and PPO tie on greedy success rate: DQN 100% [100, 100], PPO 100%")
    assert "neither is better" in text and "most often" not in text


def test_overlapping_intervals_without_a_test_difference_name_no_leader():
    facts = _Facts(
        RUN,
        [
            _row("dqn", "train_collisions", 180.0, 170.0, 195.0),
            _row("ppo", "train_collisions", 186.0, 175.0, 199.0),
        ],
        [_cmp("train_collisions", "dqn", "ppo", 0.41, 0.55)],
    )
    text = facts.verdict("train_collisions")
    assert text.startswith(
        "No clear difference in training collisions per experiment between DQN and PPO"
    )
    assert "collided least" not in text


def test_a_clear_win_names_the_winner_with_its_test():
    facts = _Facts(
        RUN,
        [
            _row("dqn", "train_collisions", 186.0, 176.0, 197.0),
            _row("ppo", "train_collisions", 398.0, 372.0, 425.0),
        ],
        [_cmp("train_collisions", "dqn", "ppo", 1e-6, 0.97)],
    )
    text = facts.verdict("train_collisions")
    assert text.startswith("DQN collided least in training: 186 [176, 197]")
    assert "against PPO 398 [372, 425]" in text and "p < 0.001" in text
    assert "overlap" not in text and "no difference" not in text


def test_overlap_with_a_test_difference_and_separation_without_one_are_both_qualified():
    rows = [
        _row("dqn", "train_collisions", 180.0, 170.0, 195.0),
        _row("ppo", "train_collisions", 190.0, 185.0, 199.0),
    ]
    overlap = _Facts(RUN, rows, [_cmp("train_collisions", "dqn", "ppo", 0.01, 0.7)]).verdict(
        "train_collisions"
    )
    assert overlap.startswith("DQN collided least") and "overlap, though the rank test" in overlap
    apart = [
        _row("dqn", "train_collisions", 100.0, 90.0, 110.0, n=3),
        _row("ppo", "train_collisions", 130.0, 120.0, 140.0, n=3),
    ]
    separated = _Facts(RUN, apart, [_cmp("train_collisions", "dqn", "ppo", 0.1, 0.9)]).verdict(
        "train_collisions"
    )
    assert "do not overlap but the rank test finds no difference" in separated


def test_each_planner_is_described_by_what_it_knows():
    run = SimpleNamespace(learners=("dqn",), methods=("dqn", "astar", "sensing"))
    facts = _Facts(run, [_row("dqn", "success", 1.0, 1.0, 1.0)], [])
    items = _reading_blocks(run, facts, [])[1].items
    planners = next(i for i in items if i.startswith("The planners"))
    assert PLANNER_KNOWLEDGE["sensing"] in planners and PLANNER_KNOWLEDGE["astar"] in planners
    assert "Sensing A* knows only the cells its range sensors have reported" in planners
    assert "see the whole map" not in planners
