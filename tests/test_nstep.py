"""DQN's n-step targets (``--dqn.n_step``): the replay's n-step rows against a plain loop, the
target by hand, the episode-end flags the learner stores, and n = 3 still learns."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gridnav.agents.dqn import DQN, Buffer, DQNConfig
from gridnav.experiments.runner import train
from gridnav.world.env import GridNavEnv, WorldConfig
from gridnav.world.maps import GridMap

OPEN = GridMap(np.zeros((5, 5), bool), (0, 0), (4, 4))


def _buffer(capacity, filled, ptr, seed, obs_size=3, actions=4):
    """A buffer of ``capacity`` slots, ``filled`` of them written, with random contents."""
    rng = np.random.default_rng(seed)
    return Buffer(
        obs=jnp.asarray(rng.normal(size=(capacity, obs_size)), jnp.float32),
        action=jnp.asarray(rng.integers(0, actions, capacity), jnp.int32),
        reward=jnp.asarray(rng.normal(size=capacity), jnp.float32),
        next_obs=jnp.asarray(rng.normal(size=(capacity, obs_size)), jnp.float32),
        terminated=jnp.asarray(rng.random(capacity) < 0.2),
        ptr=jnp.int32(ptr),
        size=jnp.int32(filled),
        next_allowed=jnp.asarray(rng.random((capacity, actions)) < 0.5),
        done=jnp.asarray(rng.random(capacity) < 0.3),
    )


def _loop(b: Buffer, rows, n, gamma):
    """The n-step rows one at a time, as the docstring says: sum gamma^k r over the row's
    transitions until its episode ends, n are summed or the newest stored one is reached."""
    capacity = len(b.action)
    newest = (int(b.ptr) - 1) % capacity
    out = []
    for i in rows:
        total, m, j = 0.0, 0, i
        while True:
            total += gamma**m * float(b.reward[j])
            m += 1
            if m == n or bool(b.done[j]) or j == newest:
                break
            j = (j + 1) % capacity
        out.append((total, j, gamma**m))
    return out


@pytest.mark.slow
@pytest.mark.parametrize(
    ("capacity", "filled", "ptr"),
    [(16, 16, 5), (16, 16, 0), (16, 9, 9), (16, 1, 1), (7, 7, 3)],  # full and wrapped, filling
)
@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_n_step_rows_equal_a_plain_loop(capacity, filled, ptr, n):
    gamma = 0.9
    b = _buffer(capacity, filled, ptr, seed=capacity + filled + ptr + n)
    bits = jnp.arange(64, dtype=jnp.uint32) * jnp.uint32(7919)  # every stored row, in some order
    obs, action, ret, next_obs, term, allowed, discount = jax.jit(
        lambda b, bits: b.sample_n_step(bits, n, gamma)
    )(b, bits)
    rows = [int(x) % filled for x in np.asarray(bits)]
    want = _loop(b, rows, n, gamma)
    np.testing.assert_allclose(ret, [w[0] for w in want], rtol=1e-5, atol=1e-6)
    last = [w[1] for w in want]
    np.testing.assert_array_equal(next_obs, np.asarray(b.next_obs)[last])
    np.testing.assert_array_equal(term, np.asarray(b.terminated)[last].astype(np.float32))
    np.testing.assert_array_equal(allowed, np.asarray(b.next_allowed)[last])
    np.testing.assert_allclose(discount, [w[2] for w in want], rtol=1e-6)
    np.testing.assert_array_equal(obs, np.asarray(b.obs)[rows])
    np.testing.assert_array_equal(action, np.asarray(b.action)[rows])


@pytest.mark.slow
def test_one_step_rows_equal_the_plain_sample():
    b = _buffer(16, 16, 5, seed=1)
    bits = jnp.arange(40, dtype=jnp.uint32) * jnp.uint32(104729)
    plain = b.sample(bits)
    ones = b.sample_n_step(bits, 1, 0.95)
    for got, want in zip(ones[:6], plain, strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_allclose(ones[6], np.full(40, 0.95), rtol=1e-7)


@pytest.mark.slow
def test_a_limit_of_one_gives_the_one_step_rows():
    b = _buffer(16, 16, 5, seed=3)
    bits = jnp.arange(40, dtype=jnp.uint32) * jnp.uint32(104729)
    limited = b.sample_n_step(bits, 4, 0.95, limit=jnp.int32(1))
    for got, want in zip(limited, b.sample_n_step(bits, 1, 0.95), strict=True):
        np.testing.assert_array_equal(got, want)
    full = b.sample_n_step(bits, 4, 0.95, limit=jnp.int32(4))
    for got, want in zip(full, b.sample_n_step(bits, 4, 0.95), strict=True):
        np.testing.assert_array_equal(got, want)


@pytest.mark.slow
def test_n_step_after_goal_starts_with_one_step_targets():
    """Before the experiment's first goal the learner's update equals the one-step learner's,
    bit for bit; after it, the plain n-step learner's."""
    env = GridNavEnv.for_map(OPEN)
    params = env.make_params(OPEN, WorldConfig())
    after, one, three = (
        DQN(env, DQNConfig(learning_starts=8, **kw))
        for kw in ({"n_step": 3, "n_step_after_goal": True}, {"n_step": 1}, {"n_step": 3})
    )
    state = after.init(jax.random.key(0), params, 5)
    iterate = jax.jit(after.iterate)
    for _ in range(20):  # well past learning_starts
        state = iterate(state, params)
    bits = jnp.arange(32, dtype=jnp.uint32)

    def update(learner, reached):
        s = state._replace(log=state.log._replace(success=jnp.zeros(5, bool).at[0].set(reached)))
        step = jax.jit(lambda s: learner._update(s, s, bits, params).params)
        return jax.tree.leaves(step(s))

    for got, want in zip(update(after, False), update(one, False), strict=True):
        np.testing.assert_array_equal(got, want)
    for got, want in zip(update(after, True), update(three, True), strict=True):
        np.testing.assert_array_equal(got, want)
    pairs = zip(update(one, False), update(three, False), strict=True)
    assert not all(np.array_equal(a, b) for a, b in pairs)  # the targets differ on this buffer


@pytest.mark.slow
def test_n_step_rows_stop_at_an_episode_end_by_hand():
    # Slots 0..5 hold: episode A = 0, 1 (time-out at 1); episode B = 2, 3, 4 (goal at 4); 5 is
    # the newest, of an episode still running. Rewards 1, 2, 3, 4, 5, 6.
    b = _buffer(6, 6, 0, seed=2)._replace(
        reward=jnp.arange(1.0, 7.0, dtype=jnp.float32),
        done=jnp.array([False, True, False, False, True, False]),
        terminated=jnp.array([False, False, False, False, True, False]),
    )
    g = 0.5
    _, _, ret, _, term, _, discount = b.sample_n_step(jnp.arange(6, dtype=jnp.uint32), 3, g)
    np.testing.assert_allclose(
        ret,
        [1 + g * 2, 2, 3 + g * 4 + g * g * 5, 4 + g * 5, 5, 6],
        rtol=1e-6,
    )
    # 0 bootstraps from the time-out's next obs (not terminal), 2 and 3 end at the goal.
    np.testing.assert_array_equal(term, [0, 0, 1, 1, 1, 0])
    np.testing.assert_allclose(discount, [g**2, g, g**3, g**2, g, g], rtol=1e-6)


@pytest.mark.slow
def test_n_step_target_uses_the_rows_discount():
    env = GridNavEnv.for_map(OPEN)
    dqn = DQN(env, DQNConfig(hidden=(4,), n_step=3))
    params = dqn.init_params(jax.random.key(0))
    next_obs = jax.random.normal(jax.random.key(1), (3, env.observation_size))
    reward = jnp.array([0.5, -1.0, 2.0])
    terminated = jnp.array([0.0, 1.0, 0.0])
    discount = jnp.array([0.95**3, 0.95, 0.95**2])
    best = dqn.q_values(params, next_obs).max(axis=-1)
    y = dqn.td_target(params, params, reward, next_obs, terminated, None, discount)
    np.testing.assert_allclose(y, reward + discount * (1 - terminated) * best, rtol=1e-6)


def _dqn_run(n_step, episodes=40, experiments=4, **config):
    env = GridNavEnv.for_map(OPEN)
    learner = DQN(env, DQNConfig(n_step=n_step, **config))
    return learner, train(learner, env.make_params(OPEN, WorldConfig()), experiments, episodes)


@pytest.mark.slow
def test_the_stored_episode_ends_are_the_episodes_finished():
    learner, result = _dqn_run(3, episodes=20, buffer_size=10_000)
    buf = result.state.buffer
    # The buffer never wrapped, so the first env_steps slots are the protocol's steps (an
    # experiment that has finished idles to the chunk's end, and learns nothing from it).
    steps, count = result.env_steps, np.asarray(result.state.log.count)
    done = np.asarray(buf.done)
    assert (np.asarray(buf.size) >= steps).all()
    for e in range(len(steps)):
        assert done[e, : steps[e]].sum() == count[e] == 20
    # The episode lengths the log recorded are the gaps between stored ends.
    ends = np.flatnonzero(done[0, : steps[0]])
    lengths = np.diff(np.concatenate([[-1], ends]))
    np.testing.assert_array_equal(lengths, np.asarray(result.lengths[0, : count[0]]))


@pytest.mark.slow
def test_n_step_dqn_learns_the_open_grid():
    _, result = _dqn_run(3, episodes=150, experiments=8)
    lengths = result.lengths[:, -20:]
    # Manhattan distance corner to corner on 5x5 is 8; random walks take far longer.
    assert np.median(lengths) <= 10, np.median(lengths)


def test_n_step_after_goal_needs_n_step():
    with pytest.raises(ValueError, match="n_step_after_goal: got true with n_step 1"):
        DQNConfig(n_step_after_goal=True)


@pytest.mark.parametrize("bad", [0, 101, True, 2.0])
def test_a_bad_n_step_is_refused_naming_the_field(bad):
    with pytest.raises(ValueError, match=r"n_step: got .*allowed an integer >= 1 and <= 100"):
        DQNConfig(n_step=bad)
