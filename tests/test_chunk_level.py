"""The training chunks compiled at LLVM's level 1 (``level1_chunk``) give XLA's default bits."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import bits

from gridnav.agents.registry import learner_classes
from gridnav.experiments import runner
from gridnav.world.env import GridNavEnv, WorldConfig
from gridnav.world.mapfiles import load_map
from gridnav.world.maps import paper_map

CASES = {
    "dqn": ("dqn", {}, {}, False),
    # the variants' networks and worlds, most with one world per row as a suite stacks them
    "dqn_safe-heading-rows": ("dqn_safe", {}, {"heading": True, "turn_cost": 0.05}, True),
    "dqn-double-relabel-lr-decay-belief-rows": (
        "dqn",
        {"double": True, "relabel": True, "lr_decay_fraction": 0.5},
        {"potential": "belief"},
        True,
    ),
    "dqn-huber-nstep-escape-wide": (
        "dqn",
        {"loss": "huber", "n_step": 3, "bump_escape": True, "count_bonus": 0.1, "hidden": (64, 64)},
        {},
        False,
    ),
    "qlearning-heading": ("qlearning", {}, {"heading": True}, False),
    "random-rows": ("random", {}, {}, True),
}


def _learner(name, overrides, world):
    env = GridNavEnv.for_world(paper_map(), world)
    cls, cfg = learner_classes(name)
    return cls(env, dataclasses.replace(cfg(), **overrides))


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=str)
def test_level1_chunk_gives_the_default_levels_bits(case):
    """Three chunks from the same fresh states (past the warm-up, the epsilon decay and
    several target copies) at the runner's level 1 and at XLA's default: every leaf of the
    final states equal, bit for bit, or every saved result would move."""
    name, overrides, world, per_row = CASES[case]
    world = WorldConfig(**world)
    learner = _learner(name, overrides, world)
    assert learner.level1_chunk  # else the comparison below compares the default with itself
    grid_map = paper_map()
    params, axis = learner.env.make_params(grid_map, world), None
    if per_row:  # rows 0-2 on the paper map, 3-5 on another 10x10 map
        other = learner.env.make_params(load_map("family:rooms:10x10:1"), world)
        params = jax.tree.map(lambda a, b: jnp.stack([a] * 3 + [b] * 3), params, other)
        axis = 0
    iterations = max(1, 600 // learner.steps_per_iteration)
    finals = []
    for level1 in (None, False):  # the runner's choice, then XLA's default
        chunk = runner.make_chunk(learner, iterations, axis, level1=level1)
        state = runner.init_states(learner, params, 6, 30, seed=3, params_axis=axis)
        for _ in range(3):
            _, state = chunk(state, params)
        finals.append(bits(state))
    assert int(np.asarray(finals[1][0]).size) > 0
    for a, b in zip(*finals, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    ("name", "overrides"),
    [("ppo", {}), ("ppo_safe", {}), ("dqn", {"dueling": True})],
    ids=["ppo", "ppo_safe", "dqn-dueling"],
)
def test_the_chunks_whose_bits_level1_moves_keep_the_default(name, overrides):
    """PPO's chunk and DQN's dueling head give other bits at level 1 (measured by
    ``benchmarks/chunk_level.py`` and when the rule was set), so they compile at XLA's
    default."""
    learner = _learner(name, overrides, WorldConfig())
    assert not getattr(learner, "level1_chunk", False)
