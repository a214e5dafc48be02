"""DQN's schedules counted in the experiment's own episodes (``--dqn.eps_decay_fraction``,
``--dqn.lr_decay_fraction``): the values by hand, the optimiser path against optax's adam bit
for bit, and the run ending on its smallest step."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gridnav.agents.dqn import DQN, DQNConfig
from gridnav.agents.episodes import empty_log
from gridnav.experiments.runner import train
from gridnav.world.env import GridNavEnv, WorldConfig
from gridnav.world.maps import GridMap

OPEN = GridMap(np.zeros((5, 5), bool), (0, 0), (4, 4))
SMALL = {"hidden": (8,), "learning_starts": 8, "batch_size": 8, "buffer_size": 256, "eps_end": 0.02}


def _learner(**kw):
    env = GridNavEnv.for_map(OPEN)
    return DQN(env, DQNConfig(**SMALL, **kw)), env.make_params(OPEN, WorldConfig())


def _at(state, finished):
    return state._replace(log=state.log._replace(count=jnp.int32(finished)))


@pytest.mark.slow
def test_epsilon_and_step_size_follow_the_share_of_episodes_finished():
    learner, _ = _learner(
        eps_decay_fraction=0.1, lr_decay_fraction=0.5, lr=0.01, lr_final_fraction=0.2
    )
    state = learner.init(jax.random.key(0), _learner()[1], 200)
    # 200 episodes: epsilon reaches eps_end after 20 of them, the step size 0.002 after 100
    for finished, eps, lr in [
        (0, 1.0, 0.01),
        (10, 0.51, 0.0092),
        (20, 0.02, 0.0084),
        (50, 0.02, 0.006),
        (100, 0.02, 0.002),
        (199, 0.02, 0.002),
    ]:
        s = _at(state, finished)
        assert float(learner.epsilon(s.step, finished / 200)) == pytest.approx(eps, abs=1e-6)
        assert float(learner.step_size(s)) == pytest.approx(lr, rel=1e-6)
    # env steps do not move a schedule counted in episodes
    late = state._replace(step=jnp.int32(10**6))
    assert float(learner.epsilon(late.step, 0.0)) == 1.0
    assert float(learner.step_size(late)) == pytest.approx(0.01)


@pytest.mark.slow
def test_scaled_adam_equals_optax_adam_bit_for_bit():
    """With a constant step (final fraction 1) the episode path's update, Adam's direction
    scaled by the step in ``_update``, is the one optax.adam makes."""
    by_run, params = _learner(lr_decay_fraction=1.0, lr_final_fraction=1.0)
    by_steps, _ = _learner(lr_final_fraction=1.0)
    a = by_run.init(jax.random.key(3), params, 5)
    b = by_steps.init(jax.random.key(3), params, 5)
    step_a, step_b = jax.jit(by_run.iterate), jax.jit(by_steps.iterate)
    for _ in range(40):  # well past learning_starts
        a, b = step_a(a, params), step_b(b, params)
    for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params), strict=True):
        np.testing.assert_array_equal(x, y)
    start = by_run.init(jax.random.key(3), params, 5).params
    pairs = zip(jax.tree.leaves(a.params), jax.tree.leaves(start), strict=True)
    assert not all(np.array_equal(x, y) for x, y in pairs)  # the network did learn


@pytest.mark.slow
def test_a_whole_run_ends_on_its_smallest_step():
    learner, params = _learner(
        lr_decay_fraction=1.0, lr_final_fraction=0.01, eps_decay_fraction=0.5
    )
    # one iteration per chunk, so each diagnostics record is a single update's values
    result = train(learner, params, experiments=2, episodes=20, seed=0, chunk_steps=2)
    names = list(result.extra["diagnostics"]["names"])
    records = result.extra["diagnostics"]["records"]
    for i in range(2):
        mine = records[records[:, 0] == i]
        lr = mine[:, 2 + names.index("learning_rate")]
        eps = mine[:, 2 + names.index("epsilon")]
        assert np.all(np.diff(lr) <= 0) and np.all(np.diff(eps) <= 0)
        # the last update comes with 19 of the 20 episodes finished
        assert lr[-1] == pytest.approx(5e-3 * (1 - 0.99 * 19 / 20), rel=1e-5)
        assert eps[-1] == pytest.approx(0.02, abs=1e-6)
        assert lr[0] == pytest.approx(5e-3, rel=1e-6)


@pytest.mark.parametrize("field", ["eps_decay_fraction", "lr_decay_fraction"])
@pytest.mark.parametrize("value", [-0.1, 1.5, float("nan")])
def test_a_fraction_outside_zero_one_is_refused(field, value):
    with pytest.raises(ValueError, match=rf"{field}: got .*allowed a finite number in \[0, 1\]"):
        DQNConfig(**{field: value})


def test_the_log_gives_the_share_finished():
    from gridnav.agents.dqn import _progress

    log = empty_log(8)._replace(count=jnp.int32(6))
    assert float(_progress(log)) == 0.75
