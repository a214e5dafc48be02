"""The belief potential (``--world.potential belief``): the distance to the goal on the map the
robot has sensed so far, unknown cells taken as free. Map-free by construction, a lower bound of
the true distance that tightens as the robot explores, remembered across episodes."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gridnav.world.env import (
    GridNavEnv,
    WorldConfig,
    auto_reset,
    potential_table,
)
from gridnav.world.mapfiles import load_map
from gridnav.world.maps import GridMap

BELIEF = WorldConfig(potential="belief")
MAPS = [("maze", 4), ("paper", 8), ("family:rooms:10x10:0", 4), ("family:trap:12x12:1", 8)]


@functools.cache
def _walker(env):
    def walk(params, actions):
        obs, state = env.reset(jax.random.key(0), params)

        def body(carry, a):
            obs, state = carry
            obs, new, reward, term, trunc, info = env.step(jax.random.key(0), state, a, params)
            obs, new = auto_reset(env, jax.random.key(0), params, obs, new, term | trunc)
            return (obs, new), (reward, new.pos, new.belief, new.known, term | trunc)

        return jax.lax.scan(body, (obs, state), actions)[1]

    return jax.jit(walk)


def _setup(spec, connectivity):
    grid_map = load_map(spec, connectivity=connectivity)
    env = GridNavEnv.for_world(grid_map, BELIEF)
    return grid_map, env, env.make_params(grid_map, BELIEF, discount=0.95)


@pytest.mark.slow
@pytest.mark.parametrize(("spec", "connectivity"), MAPS)
def test_with_every_obstacle_known_the_sweeps_reach_the_shortest_path_distance(spec, connectivity):
    grid_map, env, params = _setup(spec, connectivity)
    _, state = env.reset(jax.random.key(0), params)
    known = jnp.asarray(grid_map.obstacles)
    h = state.belief
    for _ in range(grid_map.width * grid_map.height // 2):
        h = env._sweeps(h, known, params.goal)
    bfs = potential_table("bfs", known, params.goal, connectivity)
    free = ~grid_map.obstacles
    np.testing.assert_array_equal(np.asarray(h)[free], np.asarray(bfs)[free])


@pytest.mark.slow
@pytest.mark.parametrize(("spec", "connectivity"), MAPS)
def test_on_a_walk_the_belief_is_a_lower_bound_and_remembers_across_episodes(spec, connectivity):
    grid_map, env, params = _setup(spec, connectivity)
    actions = jax.random.randint(jax.random.key(3), (3000,), 0, env.num_actions)
    _, pos, belief, known, done = (np.asarray(a) for a in _walker(env)(params, actions))
    bfs = np.asarray(potential_table("bfs", params.obstacles, params.goal, connectivity))
    free = ~grid_map.obstacles
    assert (belief[:, free] <= bfs[free]).all()
    assert (known <= grid_map.obstacles).all()  # only real obstacles are ever believed
    assert (np.diff(known.astype(int), axis=0) >= 0).all()  # never forgotten, resets included
    assert done.sum() >= 1  # the walk crossed an episode boundary, so remembering was tested
    # it tightens: later beliefs are closer to the truth than the first
    gap = [(bfs[free] - b[free]).sum() for b in belief[[0, -1]]]
    assert gap[1] < gap[0]


def test_a_fresh_reset_knows_only_what_the_start_cell_shows():
    grid_map, env, params = _setup("paper", 4)
    _, state = env.reset(jax.random.key(0), params)
    x, y = grid_map.start
    near = np.zeros_like(grid_map.obstacles)
    near[max(0, y - 1) : y + 2, max(0, x - 1) : x + 2] = True
    np.testing.assert_array_equal(np.asarray(state.known), near & grid_map.obstacles)


def test_an_obstacle_the_robot_never_senses_changes_no_reward():
    """Map-free: moving the robot along the same moves on a map with one more obstacle, placed
    where the robot never comes within sensing range, gives the same rewards step by step."""
    grid_map, env, params = _setup("paper", 4)
    actions = jnp.asarray([0, 1] * 8 + [1, 0] * 8, jnp.int32)  # up/right staircase, twice
    rewards, pos, belief, *_ = (np.asarray(a) for a in _walker(env)(params, actions))
    visited = {tuple(p) for p in pos} | {tuple(grid_map.start)}
    far = [
        (x, y)
        for y in range(grid_map.height)
        for x in range(grid_map.width)
        if not grid_map.obstacles[y, x]
        and tuple(grid_map.goal) != (x, y)
        and all(max(abs(x - vx), abs(y - vy)) > 1 for vx, vy in visited)
    ]
    assert far, "the walk sensed every cell; pick a shorter one"
    x, y = far[0]
    more = grid_map.obstacles.copy()
    more[y, x] = True
    other = GridMap(more, grid_map.start, grid_map.goal, grid_map.connectivity, "paper+1")
    other_params = env.make_params(other, BELIEF, discount=0.95)
    other_rewards, other_pos, other_belief, *_ = (
        np.asarray(a) for a in _walker(env)(other_params, actions)
    )
    np.testing.assert_array_equal(other_pos, pos)
    np.testing.assert_array_equal(other_rewards, rewards)
    np.testing.assert_array_equal(other_belief, belief)  # the robot never learnt of it


def test_the_belief_potential_needs_an_env_that_keeps_the_map():
    grid_map = load_map("paper")
    with pytest.raises(ValueError, match="potential: got 'belief' for an env with belief=False"):
        GridNavEnv.for_map(grid_map).make_params(grid_map, BELIEF)
    assert not BELIEF.oracle and BELIEF.shaped
    assert "sensed so far" in BELIEF.describe()["potential"]


def test_the_adapters_refuse_the_belief_potential_by_name():
    import gridnav
    from gridnav.world.gym_env import GridNavGymEnv

    with pytest.raises(ValueError, match="potential: got 'belief', allowed in gridnav's own"):
        GridNavGymEnv(potential="belief")
    with pytest.raises(ValueError, match="potential: got 'belief', allowed in gridnav's own"):
        gridnav.make("GridNav-v0", potential="belief")


# --- DQN's relabelled shaping (--dqn.relabel true) ---------------------------------------------


def _relabelling_dqn(spec="maze", iterations=300):
    from gridnav.agents.dqn import DQN, DQNConfig
    from gridnav.experiments.runner import experiment_keys

    grid_map = load_map(spec)
    env = GridNavEnv.for_world(grid_map, BELIEF)
    learner = DQN(env, DQNConfig(relabel=True, buffer_size=1024, learning_starts=32))
    params = env.make_params(grid_map, BELIEF, discount=learner.config.gamma)
    state = learner.init(experiment_keys(0, 1)[0], params, 50)
    run = jax.jit(
        lambda s: jax.lax.fori_loop(0, iterations, lambda i, s: learner.iterate(s, params), s)
    )
    return learner, params, run(state)


@pytest.mark.slow
def test_relabelling_stores_each_reward_without_its_shaping_term():
    """What is left in the buffer is the unshaped reward: the step cost, the collision penalty
    and the goal reward, computed here from the stored move alone."""
    learner, params, state = _relabelling_dqn()
    b = state.buffer
    n = int(b.size)
    assert n == 600  # 300 iterations of 2 env steps each
    pos, nxt, reached = (np.asarray(x)[:n] for x in (b.pos, b.next_pos, b.reached))
    blocked = (pos == nxt).all(axis=1)
    expected = -0.01 - 0.5 * blocked + 1.0 * reached
    np.testing.assert_allclose(np.asarray(b.reward)[:n], expected, atol=1e-5)
    assert blocked.any() and (~blocked).any()


@pytest.mark.slow
def test_a_sampled_transition_is_shaped_by_the_belief_as_it_stands_now():
    from gridnav.world.env import shaping_reward

    learner, params, state = _relabelling_dqn()
    b = state.buffer
    n = int(b.size)
    bits = jnp.arange(n, dtype=jnp.uint32)  # every stored row, in order
    now = state.env_state.belief
    batch = b.sample(bits, lambda p, n, r: shaping_reward(params, now, p, n, r))
    h = np.asarray(now)
    pos, nxt, reached = (np.asarray(x)[:n] for x in (b.pos, b.next_pos, b.reached))
    phi_old = -h[pos[:, 1], pos[:, 0]]
    phi_new = np.where(reached, 0.0, -h[nxt[:, 1], nxt[:, 0]])
    gamma = learner.config.gamma
    expected = np.asarray(b.reward)[:n] + 0.5 * (gamma * phi_new - phi_old)
    np.testing.assert_allclose(np.asarray(batch[2]), expected, rtol=1e-5, atol=1e-5)
    # the robot has sensed obstacles, so today's field differs from the Manhattan start
    assert (h != np.asarray(potential_table("manhattan", params.obstacles, params.goal, 4))).any()


def test_relabelling_needs_the_belief_potential():
    from gridnav.agents.dqn import DQN, DQNConfig

    env = GridNavEnv.for_map(load_map("maze"))
    with pytest.raises(ValueError, match="relabel: got true in a world without the belief"):
        DQN(env, DQNConfig(relabel=True))
    with pytest.raises(ValueError, match="relabel: got 'yes', allowed true or false"):
        DQNConfig(relabel="yes")


@pytest.mark.slow
def test_dqns_update_shapes_its_minibatch_with_the_belief_it_has_now(monkeypatch):
    """The shaping ``DQN._update`` hands to ``Buffer.sample`` is the env's term on the
    experiment's current belief and the world's weight and gamma."""
    from gridnav.agents.dqn import Buffer
    from gridnav.world.env import shaping_reward

    learner, params, state = _relabelling_dqn(iterations=100)
    seen = {}
    sample = Buffer.sample

    def spy(self, bits, shaping=None):
        seen["shaping"] = shaping
        return sample(self, bits, shaping)

    monkeypatch.setattr(Buffer, "sample", spy)
    bits = jnp.arange(32, dtype=jnp.uint32)
    learner._update(state, state, bits, params)  # eagerly: the closure sees concrete arrays
    b = state.buffer
    got = seen["shaping"](b.pos[:32], b.next_pos[:32], b.reached[:32])
    want = shaping_reward(
        params, state.env_state.belief, b.pos[:32], b.next_pos[:32], b.reached[:32]
    )
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


def test_relabelling_without_the_belief_is_refused_before_anything_trains(tmp_path):
    from conftest import assert_one_error_line, run_cli

    out = tmp_path / "run"
    args = ["--algos", "dqn", "--dqn.relabel", "true", "--experiments", "2", "--episodes", "2"]
    line = assert_one_error_line(run_cli("reproduce", *args, "--out", out))
    assert "dqn.relabel: got true with potential 'manhattan'" in line
    assert not out.exists() and list(tmp_path.iterdir()) == []
