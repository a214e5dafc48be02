"""The env's per-cell tables (``EnvParams.moves``, ``EnvParams.cell_obs``) change nothing.

The step reads the cell a move leads to and the cell's `local` observation from tables built in
``make_params``. ``reference_step`` below is the step as it was before the tables, computing the
neighbour rule and the observation from ``obstacles`` on every call; every cell, every action
and every heading of many maps must give the same observation, state, reward and flags, bit for
bit.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gridnav.world.actions import MOVES, NEIGHBOURS, TURN_UNITS
from gridnav.world.env import EnvState, GridNavEnv, WorldConfig, cell_tables
from gridnav.world.mapfiles import load_map
from gridnav.world.maps import generate_map


def _free(env, obstacles, cell):
    x, y = cell[0], cell[1]
    inside = (x >= 0) & (x < env.width) & (y >= 0) & (y < env.height)
    return inside & ~obstacles[jnp.clip(y, 0, env.height - 1), jnp.clip(x, 0, env.width - 1)]


def _blocked(env, obstacles, pos, delta):
    target = pos + delta
    blocked = ~_free(env, obstacles, target)
    if env.connectivity == 8:
        diagonal = (delta[0] != 0) & (delta[1] != 0)
        side_x = _free(env, obstacles, jnp.stack([target[0], pos[1]]))
        side_y = _free(env, obstacles, jnp.stack([pos[0], target[1]]))
        blocked = blocked | (diagonal & ~(side_x & side_y))
    return blocked


def reference_observe(env, state, params):
    scale = jnp.array([env.width - 1, env.height - 1], jnp.float32)
    cells = state.pos + jnp.asarray(NEIGHBOURS)
    occupied = ~jax.vmap(lambda c: _free(env, params.obstacles, c))(cells)
    parts = [state.pos / scale, (params.goal - state.pos) / scale, occupied.astype(jnp.float32)]
    if env.heading:
        parts.append(jax.nn.one_hot(state.heading, env.num_actions))
    return jnp.concatenate(parts)


def reference_step(env, state, action, params):
    """The step before the tables (gridnav 0.1.0), kept here as the oracle of this test."""
    delta = jnp.asarray(MOVES[: env.connectivity])[action]
    blocked = _blocked(env, params.obstacles, state.pos, delta)
    pos = jnp.where(blocked, state.pos, state.pos + delta)
    t = state.t + 1
    reached = jnp.all(pos == params.goal)
    terminated = reached | (blocked & params.collision_terminal)
    truncated = (t >= params.max_steps) & ~terminated
    phi_old = -params.shaping_distance[state.pos[1], state.pos[0]]
    phi_new = jnp.where(reached, 0.0, -params.shaping_distance[pos[1], pos[0]])
    units = jnp.asarray(TURN_UNITS[: env.connectivity, : env.connectivity])
    turned = jnp.where(blocked | (state.heading < 0), 0.0, units[state.heading, action])
    reward = (
        -params.step_cost
        - blocked * params.collision_penalty
        + reached * params.goal_reward
        + params.shaping * (params.gamma * phi_new - phi_old)
        - params.turn_cost * turned
    ).astype(jnp.float32)
    heading = jnp.where(blocked, state.heading, action).astype(jnp.int32)
    new = EnvState(pos=pos, t=t, heading=heading)
    info = {"collided": blocked, "reached_goal": reached, "position": pos}
    return reference_observe(env, new, params), new, reward, terminated, truncated, info


@functools.cache
def _compare(env):
    """Jitted: (table step, reference step) for every (cell, heading, action) of one map."""
    key = jax.random.key(0)
    cells = jnp.arange(env.width * env.height)
    headings = jnp.arange(-1, env.num_actions)
    actions = jnp.arange(env.num_actions)

    def both(params, cell, heading, action):
        pos = jnp.stack([cell % env.width, cell // env.width]).astype(jnp.int32)
        state = EnvState(pos=pos, t=params.max_steps - 2, heading=heading.astype(jnp.int32))
        new = env.step(key, state, action, params)
        old = reference_step(env, state, action, params)
        return (new, env.observe(state, params)), (old, reference_observe(env, state, params))

    over = jax.vmap(both, in_axes=(None, None, None, 0))
    over = jax.vmap(over, in_axes=(None, None, 0, None))
    over = jax.vmap(over, in_axes=(None, 0, None, None))
    return jax.jit(lambda params: over(params, cells, headings, actions))


def _maps():
    """16 maps: named, random (non-square, dense) and every family, 4- and 8-connected."""
    out = [load_map(name, connectivity=c) for name in ("paper", "maze") for c in (4, 8)]
    for seed in range(2):
        for c in (4, 8):
            out.append(generate_map(seed, 7 + 3 * seed, 5 + 4 * seed, density=0.3, connectivity=c))
    for family in ("random", "maze", "rooms", "trap"):
        for c in (4, 8):
            out.append(load_map(f"family:{family}:10x10:3", connectivity=c))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("grid_map", _maps(), ids=lambda m: f"{m.name}-c{m.connectivity}")
def test_table_step_equals_the_reference_step_everywhere(grid_map):
    world = WorldConfig(heading=True, turn_cost=0.05, potential="bfs", shaping=0.5)
    for heading in (False, True):
        env = GridNavEnv.for_map(grid_map, heading=heading)
        params = env.make_params(grid_map, world if heading else WorldConfig(), discount=0.95)
        new, old = jax.tree.map(np.asarray, _compare(env)(params))
        for a, b in zip(jax.tree.leaves(new), jax.tree.leaves(old), strict=True):
            assert a.dtype == b.dtype and a.shape == b.shape
            np.testing.assert_array_equal(a, b)


def test_tables_by_hand_on_a_3x2_map():
    """A 3x2 map with one obstacle at (1, 0); cell index y * 3 + x."""
    obstacles = np.array([[False, True, False], [False, False, False]])
    moves, cell_obs = cell_tables(obstacles, (2, 1), 4)
    # from (0, 0): up to (0, 1) = 3; right into the obstacle: stays; down, left: off the grid
    assert moves[0].tolist() == [3, 0, 0, 0]
    # from (1, 1) = 4: up off the grid, right to 5, down into the obstacle, left to 3
    assert moves[4].tolist() == [4, 5, 4, 3]
    moves8, _ = cell_tables(obstacles, (2, 1), 8)
    # from (0, 1) = 3: the diagonal down-right to (1, 0) is the obstacle; from (1, 1) = 4
    # down-right to (2, 0) cuts the obstacle's corner: both blocked
    assert moves8[3, 5] == 3 and moves8[4, 5] == 4
    assert moves8[0, 4] == 0  # up-right from (0, 0) to (1, 1) cuts the obstacle's corner too
    # the observation of (0, 0): position 0, goal offset (2/2, 1/1), then the 8 neighbours
    # N, NE, E, SE, S, SW, W, NW: free, free, obstacle, then 5 off the grid
    assert cell_obs[0].tolist() == [0, 0, 1, 1, 0, 0, 1, 1, 1, 1, 1, 1]


def test_stacked_maps_get_their_own_tables():
    """A stack of maps (the suite's map axis) builds each map's tables, equal to one at a time."""
    maps = [load_map(f"family:random:10x10:{s}") for s in range(4)]
    obstacles = np.stack([m.obstacles for m in maps])
    goals = np.array([m.goal for m in maps])
    moves, cell_obs = cell_tables(obstacles, goals, 4)
    for i, m in enumerate(maps):
        one = cell_tables(m.obstacles, m.goal, 4)
        np.testing.assert_array_equal(moves[i], one[0])
        np.testing.assert_array_equal(cell_obs[i], one[1])


def test_with_obstacles_rebuilds_the_tables_inside_jit():
    grid_map = load_map("paper")
    env = GridNavEnv.for_map(grid_map)
    params = env.make_params(grid_map)
    other = load_map("family:random:10x10:1")
    rebuilt = jax.jit(env.with_obstacles)(params, jnp.asarray(other.obstacles))
    expected = cell_tables(other.obstacles, grid_map.goal, 4)
    np.testing.assert_array_equal(np.asarray(rebuilt.moves), expected[0])
    np.testing.assert_array_equal(np.asarray(rebuilt.cell_obs), expected[1])


@pytest.mark.slow
@pytest.mark.parametrize("connectivity", [4, 8])
@pytest.mark.parametrize("observation", ["onehot", "grid"])
def test_cell_index_observations_equal_the_reference(observation, connectivity):
    """The step observes the cell index it already has; ``onehot`` and ``grid`` must equal
    their encodings built from (x, y) as before, after every move from every cell."""
    grid_map = load_map("family:rooms:10x10:3", connectivity=connectivity)
    env = GridNavEnv.for_map(grid_map, observation)
    params = env.make_params(grid_map)

    def reference(pos):
        x, y = pos[0], pos[1]
        if observation == "onehot":
            return jax.nn.one_hot(y * env.width + x, env.width * env.height)
        here = jnp.zeros((env.height, env.width), jnp.float32).at[y, x].set(1.0)
        goal = jnp.zeros((env.height, env.width), jnp.float32)
        goal = goal.at[params.goal[1], params.goal[0]].set(1.0)
        return jnp.stack([params.obstacles.astype(jnp.float32), here, goal])

    def both(cell, action):
        pos = jnp.stack([cell % env.width, cell // env.width]).astype(jnp.int32)
        state = EnvState(pos=pos, t=jnp.int32(0), heading=jnp.int32(-1))
        obs, new = env.step(jax.random.key(0), state, action, params)[:2]
        return obs, reference(new.pos), env.observe(state, params), reference(pos)

    over = jax.vmap(jax.vmap(both, in_axes=(None, 0)), in_axes=(0, None))
    cells, actions = jnp.arange(env.width * env.height), jnp.arange(env.num_actions)
    stepped, stepped_ref, observed, observed_ref = jax.jit(over)(cells, actions)
    np.testing.assert_array_equal(stepped, stepped_ref)
    np.testing.assert_array_equal(observed, observed_ref)
    assert float(stepped.sum()) > 0  # the encodings are not empty


@pytest.mark.slow
@pytest.mark.parametrize("connectivity", [4, 8])
def test_belief_shaping_equals_the_two_dimensional_reference(connectivity):
    """With the belief potential the step reads the robot's belief at the two cells by index;
    the reward must equal the one from (x, y) lookups (``shaping_reward``, which DQN's
    relabelling uses), bit for bit, from every cell and every move, on a belief that has
    sensed part of the map."""
    from gridnav.world.env import shaping_reward

    grid_map = load_map("family:trap:10x10:2", connectivity=connectivity)
    world = WorldConfig(potential="belief", shaping=0.5)
    env = GridNavEnv.for_world(grid_map, world)
    params = env.make_params(grid_map, world, discount=0.95)
    _, start = env.reset(jax.random.key(0), params)
    walked = start
    for action in (0, 1, 0, 1, 0):  # up, right, ...: the robot senses more of the map
        walked = env.step(jax.random.key(0), walked, jnp.int32(action), params)[1]

    def both(cell, action):
        pos = jnp.stack([cell % env.width, cell // env.width]).astype(jnp.int32)
        state = walked._replace(pos=pos, heading=jnp.int32(-1))
        _, new, reward, _, _, info = env.step(jax.random.key(0), state, action, params)
        blocked, reached = info["collided"], info["reached_goal"]
        expected = (
            -params.step_cost
            - blocked * params.collision_penalty
            + reached * params.goal_reward
            + shaping_reward(params, walked.belief, pos, new.pos, reached)
        ).astype(jnp.float32)
        return reward, expected

    over = jax.vmap(jax.vmap(both, in_axes=(None, 0)), in_axes=(0, None))
    cells, actions = jnp.arange(env.width * env.height), jnp.arange(env.num_actions)
    rewards, expected = jax.jit(over)(cells, actions)
    np.testing.assert_array_equal(rewards, expected)
    assert not np.array_equal(np.asarray(walked.belief), np.asarray(start.belief))  # it sensed
