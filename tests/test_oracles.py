"""The information rule in words: ``oracles_of`` names exactly what the learners were given
beyond a robot's own information (its position, the goal's, its own sensors), for every
observation and every potential, and the study, the figures' label and the report say it."""

from __future__ import annotations

import json

import pytest
from fake_run import write_fake_run

from gridnav.experiments.config import ProtocolConfig, StudyConfig
from gridnav.world.config import OBSERVATION_MODES, POTENTIALS, WorldConfig, oracles_of

WHOLE_MAP_POTENTIAL = "the reward's BFS potential uses the whole map"
WHOLE_MAP_OBSERVATION = "the grid observation shows the whole obstacle map"

# What each potential gives the learners, shaped (w > 0): bfs is computed from the true map;
# manhattan from the two positions; belief from what the robot itself has sensed; none nothing.
POTENTIAL_ORACLE = {"manhattan": (), "bfs": (WHOLE_MAP_POTENTIAL,), "belief": (), "none": ()}
# What each observation shows: local its own position, the goal's and its 8 range sensors;
# onehot its cell; grid the whole obstacle map.
OBSERVATION_ORACLE = {"local": (), "onehot": (), "grid": (WHOLE_MAP_OBSERVATION,)}


def test_every_potential_and_observation_is_classified_here():
    """A new potential or observation fails here until this file says whether it is an oracle."""
    assert set(POTENTIAL_ORACLE) == set(POTENTIALS)
    assert set(OBSERVATION_ORACLE) == set(OBSERVATION_MODES)


@pytest.mark.parametrize("observation", OBSERVATION_MODES)
@pytest.mark.parametrize("potential", POTENTIALS)
@pytest.mark.parametrize("shaping", [0.5, 0.0])
def test_oracles_of_names_each_oracle_in_order(potential, observation, shaping):
    world = WorldConfig(potential=potential, shaping=shaping)
    # an unshaped reward uses no potential, whatever its name
    from_potential = POTENTIAL_ORACLE[potential] if shaping > 0 else ()
    want = from_potential + OBSERVATION_ORACLE[observation]
    assert oracles_of(world, observation) == want
    assert world.oracle == bool(from_potential)
    study = StudyConfig(
        methods=("random",), world=world, observation=observation, protocol=ProtocolConfig(2, 2)
    )
    assert study.oracles == want


@pytest.mark.parametrize(
    ("potential", "observation", "note"),
    [
        ("manhattan", "local", "reward: manhattan potential; map-free learners"),
        ("none", "onehot", "reward: sparse (no shaping); map-free learners"),
        ("belief", "local", "reward: belief potential; map-free learners"),
        ("bfs", "local", f"ORACLE: {WHOLE_MAP_POTENTIAL}"),
        ("manhattan", "grid", f"ORACLE: {WHOLE_MAP_OBSERVATION}"),
        ("bfs", "grid", f"ORACLE: {WHOLE_MAP_POTENTIAL}; {WHOLE_MAP_OBSERVATION}"),
    ],
)
def test_the_figures_label_says_the_information_rule(potential, observation, note):
    from gridnav.analysis.stats import Run

    config = {"world": {"potential": potential}, "observation": observation}
    run = Run(None, config, None, {}, {}, {}, {})
    assert run.reward_note == note


@pytest.mark.slow
def test_the_report_states_the_oracles_under_the_reward(tmp_path):
    """The oracle paragraph, once, under the reward's heading (an honest run's label says
    "map-free learners", above)."""
    from gridnav.analysis import report

    run_dir = write_fake_run(tmp_path / "run", experiments=2, episodes=6)
    config = json.loads((run_dir / "config.json").read_text())
    config["world"] = {**(config.get("world") or {}), "potential": "bfs", "shaping": 0.5}
    config["observation"] = "grid"
    (run_dir / "config.json").write_text(json.dumps(config))
    md = report.build_report(run_dir).with_suffix(".md").read_text()
    rule = f"ORACLE: {WHOLE_MAP_POTENTIAL}; {WHOLE_MAP_OBSERVATION}. A robot does not have this"
    assert md.count(rule) == 1
    assert md.index("## The reward") < md.index(rule)
