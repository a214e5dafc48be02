"""Tests of the defaults that scale with the map (``gridnav.experiments.scaling``): the rule on
hand-computed maps, the paper map giving the 10x10 defaults exactly, an explicit value winning,
the refusal of a map whose scaled defaults would not fit in memory, and a 20x20 cell trained
to the goal with the rule's defaults."""

from __future__ import annotations

import json

import pytest
from conftest import assert_one_error_line, run_cli

from gridnav.agents.configs import DQNConfig, PPOConfig, QLearningConfig
from gridnav.experiments.config import StudyConfig
from gridnav.experiments.scaling import (
    REFERENCE_FREE,
    REFERENCE_PATH,
    MapScale,
    changed_words,
    scaled_config,
)
from gridnav.world.mapfiles import parse_ascii
from gridnav.world.maps import GridMap, paper_map

# 5 x 9, a corridor that snakes up: the five free rows joined by one gap each, alternately at
# the right and the left end. 45 cells, 16 obstacles: 29 free; the path runs 4 moves along
# each of the 5 rows and 2 through each of the 4 gaps: 28 moves.
SNAKE = """\
....G
.####
.....
####.
.....
.####
.....
####.
S....
"""

METHODS = ("dqn", "ppo", "qlearning")


def _open(size: int) -> GridMap:
    import numpy as np

    return GridMap(np.zeros((size, size), bool), (0, 0), (size - 1, size - 1))


def _settings(record) -> dict:
    return {s["name"]: (s["value"], s["source"]) for s in record["settings"]}


def test_the_reference_is_the_paper_map():
    scale = MapScale.of(paper_map())
    assert (scale.free_cells, scale.shortest_path) == (REFERENCE_FREE, REFERENCE_PATH)
    assert (scale.area, scale.reach, scale.width_factor) == (1.0, 1.0, 1)


def test_the_paper_map_gives_the_10x10_defaults_exactly():
    config = StudyConfig()
    resolved, record = scaled_config(config, paper_map())
    assert resolved.to_dict() == config.to_dict()
    assert resolved.fingerprint() == config.fingerprint()
    assert resolved.world.max_steps is None  # recorded as before: the world's 2 x cells
    got = _settings(record)
    assert got["world.max_steps"] == (200, "rule")
    assert got["dqn.gamma"] == (0.95, "rule") and got["ppo.gamma"] == (0.99, "rule")
    assert got["dqn.eps_decay_steps"] == (1000, "rule")
    assert "qlearning.gamma" not in got  # a table learner keeps its defaults
    assert got["dqn.buffer_size"] == (10_000, "rule")
    assert got["dqn.lr_decay_steps"] == (10_000, "rule")
    assert got["dqn.hidden"] == ([32, 32], "rule") and got["ppo.hidden"] == ([64, 64], "rule")
    # PPO's constant step stays (area x reach = 1), DQN's default already ends at a tenth
    assert got["ppo.lr_final_fraction"] == (1.0, "rule")
    assert got["dqn.lr_final_fraction"] == (0.1, "rule")
    assert got["dqn.greedy_average"] == (0.0, "rule")  # off on the paper map
    assert changed_words(record, resolved) == ""


def test_an_empty_30x30_map_by_hand():
    # 900 free cells: area 900 / 87 = 10.34 -> 10.5; path 58 moves: reach 58 / 18 = 3.22 -> 3;
    # widths x 2^round(log2(10.5) / 2) = 2^round(1.70) = 4.
    scale = MapScale.of(_open(30))
    assert (scale.free_cells, scale.shortest_path) == (900, 58)
    assert (scale.area, scale.reach, scale.width_factor) == (10.5, 3.0, 4)
    resolved, record = scaled_config(StudyConfig(methods=METHODS), _open(30))
    dqn, ppo, q = (resolved.algos[n] for n in METHODS)
    assert dqn.hidden == (128, 128) and ppo.hidden == (256, 256)
    assert dqn.gamma == 0.9833 and ppo.gamma == 0.9967
    assert dqn.eps_decay_steps == 1000 * 10.5 * 3 == 31_500
    assert dqn.lr_decay_steps == 315_000
    assert q == QLearningConfig()  # a table learner keeps its defaults
    assert dqn.buffer_size == 105_000
    # a map larger than the paper's: PPO's step ends at a tenth of lr, DQN's default
    assert ppo.lr_final_fraction == 0.1 and dqn.lr_final_fraction == DQNConfig().lr_final_fraction
    assert dqn.greedy_average == 0.999  # the greedy policy averaged over the last updates
    assert resolved.world.max_steps is None  # 2 x 900 = 1800 > 4 x 58
    assert _settings(record)["world.max_steps"] == (1800, "rule")
    # the settings the rule does not scale keep their defaults
    assert dqn.lr == DQNConfig().lr and ppo.n_steps == PPOConfig().n_steps
    assert q.alpha == QLearningConfig().alpha


def test_a_snake_corridor_by_hand():
    # 29 free cells: area 0.33 -> 1 (never below the paper's); 28 moves: reach 1.56 -> 1.5;
    # the step limit is the path's: 4 x 28 = 112 > 2 x 45 = 90.
    grid = parse_ascii(SNAKE)
    scale = MapScale.of(grid)
    assert (scale.free_cells, scale.shortest_path, scale.area, scale.reach) == (29, 28, 1.0, 1.5)
    resolved, _ = scaled_config(StudyConfig(methods=METHODS), grid)
    assert resolved.world.max_steps == 112
    assert resolved.algos["dqn"].gamma == 0.9667 and resolved.algos["ppo"].gamma == 0.9933
    assert resolved.algos["dqn"].eps_decay_steps == 1500
    assert resolved.algos["dqn"].buffer_size == 10_000 and resolved.algos["dqn"].hidden == (32, 32)
    assert resolved.algos["ppo"].lr_final_fraction == 0.1  # area 1 x reach 1.5 > 1


def test_the_share_of_misleading_cells_by_hand():
    from gridnav.world.misleading import misleading_fraction

    # The snake's rows 2 and 6 (from the bottom) run left to their gaps: on their cells x = 1,
    # 2, 3 the only move that lowers the empty-grid distance (right) lengthens the true way.
    # 6 of the 28 cells other than the goal; every other cell has a move that is right both
    # ways, or no move that lowers the empty-grid distance at all (the rows' right ends).
    assert misleading_fraction(parse_ascii(SNAKE)) == 6 / 28
    assert misleading_fraction(_open(5)) == 0.0
    # 8-connected (Chebyshev, no cut corners), by hand. The goal at the top left behind a wall
    # open at the right end; true distances (moves to the goal) below each row:
    #   G . . . .     0 1 2 3 4
    #   # # # # .             5
    #   . . . . .     10 9 8 7 6
    #   S . . . .     10 9 8 7 7
    # Misled: (2, 0), (3, 0), (4, 0), (3, 1), (4, 1), whose moves that lower the Chebyshev
    # distance all lead left, away from the way round. The rest of the two bottom rows have a
    # move that lowers both, or none that lowers the Chebyshev distance; (4, 2)'s diagonal to
    # (3, 3) would cut the wall's corner. 5 of the 15 cells other than the goal.
    pocket = parse_ascii("G....\n####.\n.....\nS....\n", connectivity=8)
    assert misleading_fraction(pocket) == 5 / 15
    assert MapScale.of(parse_ascii(SNAKE)).misleading == round(6 / 28, 3)
    assert not MapScale.of(parse_ascii(SNAKE)).sparse  # 0.214 < MISLEADING


def test_a_misleading_map_trains_under_the_sparse_reward_with_the_count_bonus():
    from gridnav.experiments.scaling import MISLEADING, SPARSE_BONUS
    from gridnav.world.mapfiles import load_map

    maze = load_map("maze")
    scale = MapScale.of(maze)
    assert scale.misleading >= MISLEADING and MapScale.of(paper_map()).misleading < MISLEADING
    resolved, record = scaled_config(StudyConfig(map="maze", methods=METHODS), maze)
    got = _settings(record)
    assert resolved.world.potential == "none" and got["world.potential"] == ("none", "rule")
    assert resolved.protocol.episodes == 1000 and got["protocol.episodes"] == (1000, "rule")
    for name in ("dqn", "ppo"):
        assert resolved.algos[name].count_bonus == SPARSE_BONUS
        assert resolved.algos[name].lr_final_fraction == 0.1  # DQN's default, PPO annealed
    assert got["ppo.lr_final_fraction"] == (0.1, "rule")
    assert "qlearning.count_bonus" not in got  # a table has none: its optimism explores
    words = changed_words(record, StudyConfig(map="maze", methods=METHODS))
    assert "misleading 0.426" in words and "world.potential none" in words
    assert "protocol.episodes 1000" in words and "ppo.lr_final_fraction 0.1" in words
    # an episode count given wins, the rest of the sparse reward's settings stay
    config = StudyConfig.from_dict(
        {"map": "maze", "methods": list(METHODS), "protocol": {"episodes": 500}}
    )
    resolved, record = scaled_config(config, maze)
    assert _settings(record)["protocol.episodes"] == (500, "user")
    assert resolved.world.potential == "none" and resolved.algos["ppo"].count_bonus == 0.1
    # a reward given (any of its settings) keeps the user's reward and none of the rule's
    # sparse settings: they were measured together
    for world in ({"potential": "manhattan"}, {"shaping": 0.2}, {"gamma": 1.0}):
        config = StudyConfig.from_dict({"map": "maze", "methods": list(METHODS), "world": world})
        resolved, record = scaled_config(config, maze)
        got = _settings(record)
        assert resolved.world.potential == "manhattan" and "world.potential" not in got
        assert resolved.protocol.episodes == 500 and "protocol.episodes" not in got
        assert resolved.algos["dqn"].count_bonus == 0.0 and resolved.algos["ppo"].count_bonus == 0
        assert resolved.algos["ppo"].lr_final_fraction == 1.0


def test_an_explicit_value_wins_even_when_it_equals_the_default():
    data = {
        "map": "family:maze:20x20:0",
        "methods": ["dqn", "ppo"],
        "world": {"max_steps": 300},
        "algos": {"dqn": {"gamma": 0.95, "eps_decay_steps": 1000}},
    }
    config = StudyConfig.from_dict(data)
    assert {"dqn.gamma", "dqn.eps_decay_steps", "world.max_steps"} <= config.given
    resolved, record = scaled_config(config, config_map(config))
    got = _settings(record)
    assert resolved.algos["dqn"].gamma == 0.95 and got["dqn.gamma"] == (0.95, "user")
    assert got["dqn.eps_decay_steps"] == (1000, "user")
    assert resolved.world.max_steps == 300 and got["world.max_steps"] == (300, "user")
    # what was not given follows the rule (area 2.5, reach 5 on this maze)
    assert got["dqn.buffer_size"] == (25_000, "rule") and got["ppo.gamma"] == (0.998, "rule")
    assert resolved.algos["dqn"].hidden == (64, 64)


def test_a_config_built_in_python_keeps_the_fields_it_changed():
    config = StudyConfig(map="family:maze:20x20:0", algos={"dqn": DQNConfig(buffer_size=500)})
    resolved, record = scaled_config(config, config_map(config))
    assert resolved.algos["dqn"].buffer_size == 500
    assert _settings(record)["dqn.buffer_size"] == (500, "user")
    assert resolved.algos["dqn"].gamma == 0.99


def test_a_run_s_config_json_read_back_pins_every_setting():
    config = StudyConfig(map="family:maze:20x20:0")
    resolved, _ = scaled_config(config, config_map(config))
    again = StudyConfig.from_dict(json.loads(json.dumps(resolved.to_dict())))
    assert scaled_config(again, config_map(again))[0].to_dict() == resolved.to_dict()


def test_given_is_not_a_setting_of_a_config_file():
    with pytest.raises(ValueError, match="given: not a setting"):
        StudyConfig.from_dict({"given": ["dqn.gamma"]})
    assert "given" not in StudyConfig().to_dict()


def config_map(config):
    from gridnav.experiments.study import study_map

    return study_map(config)


def test_a_map_too_large_for_the_scaled_replay_is_refused_in_one_line(tmp_path):
    # 256 x 256 and empty: 65 536 free cells, area 753.5, so DQN's replay holds 7.5 million
    # transitions per experiment: about 78 GiB at 100 experiments.
    big = tmp_path / "big.txt"
    rows = ["." * 255 + "G"] + ["." * 256] * 254 + ["S" + "." * 255]
    big.write_text("\n".join(rows) + "\n")
    out = tmp_path / "o"
    result = run_cli("train", "--algo", "dqn", "--map", str(big), "--out", str(out))
    line = assert_one_error_line(result)
    assert line.startswith("gridnav: error: experiments: 100 experiments x 500 episodes need")
    assert "GiB of training state; allowed at most" in line
    assert line.endswith("lower it with --experiments or --dqn.buffer_size (now 7535000)")
    assert not out.exists()


@pytest.mark.slow
def test_a_20x20_cell_trains_to_the_goal_with_the_rule_s_defaults(tmp_path):
    """DQN on the 20x20 random map (density 0.1), 8 experiments of the protocol's 500 episodes
    (about 30 s on 2 cores): with the rule's defaults at least 6 greedy paths reach the goal
    (7 here; with the 10x10 defaults 6 of 20 did, docs/studies/scaling.md), and the run says
    where its settings came from."""
    import pyarrow.parquet as pq

    out = tmp_path / "run"
    argv = ["train", "--algo", "dqn", "--map", "family:random:20x20:0:density=0.1"]
    argv += ["--experiments", "8", "--out", str(out), "--no-progress"]
    result = run_cli(*argv)
    assert result.code == 0, result.err
    assert "defaults from the map (20x20, 360 free cells, shortest path 38" in result.err
    config = json.loads((out / "config.json").read_text())["algos"]["dqn"]
    assert (config["gamma"], config["eps_decay_steps"], config["hidden"]) == (0.975, 8000, [64, 64])
    evaluation = pq.read_table(out / "evaluation.parquet").to_pydict()
    pairs = zip(evaluation["algorithm"], evaluation["success"], strict=True)
    success = [s for a, s in pairs if a == "dqn"]
    assert len(success) == 8 and sum(success) >= 6, success
    scaling = json.loads((out / "manifest.json").read_text())["scaling"]
    assert {s["name"]: s["source"] for s in scaling["settings"]}["dqn.gamma"] == "rule"


def test_the_bundled_scale_suite():
    from gridnav.experiments.suite import load_suite

    suite = load_suite("scale")
    assert suite.name == "scale" and suite.protocol.experiments == 20
    assert suite.protocol.episodes == 500
    assert "maze" in suite.maps and "paper" in suite.maps
    assert {"family:maze:20x20:0", "family:rooms:20x20:0"} <= set(suite.maps)
    assert {f"family:random:20x20:0:density={d}" for d in (0.1, 0.3)} <= set(suite.maps)
    assert sum(m.startswith("family:") and ":10x10:" in m for m in suite.maps) == 6
