"""DQN's ``greedy_average``: the greedy policy is a moving average of the online network.

Training must not change (the average only watches), the saved and evaluated policy must be the
average, and the average must be the decayed sum the docstring gives, updated only when the
online network is."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from gridnav.agents.dqn import DQN, DQNConfig
from gridnav.experiments.runner import train
from gridnav.world.env import GridNavEnv
from gridnav.world.maps import paper_map


def _paper(config: DQNConfig, experiments=3, episodes=6):
    grid_map = paper_map()
    env = GridNavEnv.for_map(grid_map)
    learner = DQN(env, config)
    return learner, train(learner, env.make_params(grid_map), experiments, episodes, seed=2)


def test_the_average_watches_training_and_is_the_policy_it_saves():
    _, plain = _paper(DQNConfig())
    learner, avg = _paper(DQNConfig(greedy_average=0.9))
    # Training acts and learns with the online network: every episode is the same.
    np.testing.assert_array_equal(plain.lengths, avg.lengths)
    np.testing.assert_array_equal(plain.collisions, avg.collisions)
    online = jax.tree.leaves(avg.state.params)
    np.testing.assert_array_equal(jax.tree.leaves(plain.state.params)[0], online[0])
    # The saved policy is the average, and the average is not the online network.
    saved = jax.tree.leaves(avg.policy)
    average = jax.tree.leaves(avg.state.average)
    for s, a in zip(saved, average, strict=True):
        np.testing.assert_array_equal(s, np.asarray(a))
    assert any(
        not np.array_equal(np.asarray(a), np.asarray(o))
        for a, o in zip(average, online, strict=True)
    )
    assert learner.policy_params(avg.state) is avg.state.average


def test_one_update_moves_the_average_by_the_decay():
    grid_map = paper_map()
    env = GridNavEnv.for_map(grid_map)
    params = env.make_params(grid_map)
    config = DQNConfig(greedy_average=0.75, learning_starts=1, batch_size=4, train_freq=1)
    learner = DQN(env, config)
    state = learner.init(jax.random.key(0), params, 10)
    for _ in range(3):
        state = learner.iterate(state, params)
    before = state
    after = learner.iterate(before, params)
    for a0, a1, p1 in zip(
        jax.tree.leaves(before.average),
        jax.tree.leaves(after.average),
        jax.tree.leaves(after.params),
        strict=True,
    ):
        np.testing.assert_allclose(
            np.asarray(a1), 0.75 * np.asarray(a0) + 0.25 * np.asarray(p1), rtol=1e-6, atol=1e-7
        )
    assert any(
        not np.array_equal(np.asarray(a), np.asarray(b))
        for a, b in zip(jax.tree.leaves(before.params), jax.tree.leaves(after.params), strict=True)
    )


def test_off_keeps_no_average_and_a_decay_of_one_is_refused():
    assert DQN(GridNavEnv(), DQNConfig()).config.greedy_average == 0.0
    learner, result = _paper(DQNConfig(), experiments=1, episodes=1)
    assert result.state.average is None
    with pytest.raises(
        ValueError, match=r"^greedy_average: got 1, allowed a finite number in \[0, 1\)"
    ):
        DQNConfig(greedy_average=1)


def test_the_state_estimate_counts_the_averaged_network():
    # one more copy of the Q-network's parameters per experiment: 12 inputs, (32, 32), 4 moves
    from gridnav.experiments.preflight import _learner_state_bytes

    params = (12 * 32 + 32) + (32 * 32 + 32) + (32 * 4 + 4)
    plain = _learner_state_bytes(DQNConfig(), 12, 4)
    assert _learner_state_bytes(DQNConfig(greedy_average=0.999), 12, 4) - plain == 4 * params
