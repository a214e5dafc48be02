"""A batched run equals the same experiments run alone (the README's stated tolerance)."""

from __future__ import annotations

import numpy as np
import pytest

from gridnav.experiments import runner
from gridnav.world.env import GridNavEnv
from gridnav.world.maps import paper_map


@pytest.mark.parametrize("name", ["dqn", "ppo"])
def test_experiment_in_a_batch_equals_it_alone(name):
    from gridnav.agents.registry import learner_classes

    grid_map = paper_map()
    env = GridNavEnv.for_map(grid_map)
    params = env.make_params(grid_map)
    cls, cfg = learner_classes(name)
    learner = cls(env, cfg())
    batch = runner.train(learner, params, 3, 20, seed=5, chunk_steps=500)
    alone = runner.train(learner, params, 1, 20, seed=5, chunk_steps=500)
    np.testing.assert_array_equal(batch.lengths[0], alone.lengths[0])
    np.testing.assert_array_equal(batch.collisions[0], alone.collisions[0])
    np.testing.assert_allclose(batch.returns[0], alone.returns[0], atol=1e-5)
    assert not np.array_equal(batch.lengths[0], batch.lengths[1])  # and experiments differ
