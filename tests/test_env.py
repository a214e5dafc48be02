"""Exact step-by-step tests of the pure JAX world ``gridnav.world.env``.

Layouts are small ASCII maps (top text line = highest y). Rewards are pinned by ``make`` to
step_cost=0.01, collision_penalty=0.1, goal_reward=1.0 and no shaping unless a test says
otherwise, so the hand-computed numbers do not move with the defaults.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import CENTRE_3X3, LAYOUT_4X3

from gridnav.world.actions import Action
from gridnav.world.env import EnvParams, EnvState, GridNavEnv, WorldConfig, auto_reset
from gridnav.world.mapfiles import parse_ascii
from gridnav.world.maps import generate_map, shortest_length

U, R, D, L = Action.UP, Action.RIGHT, Action.DOWN, Action.LEFT
UR, DR, DL, UL = Action.UP_RIGHT, Action.DOWN_RIGHT, Action.DOWN_LEFT, Action.UP_LEFT

KEY = jax.random.key(0)
STEP = -0.01
BUMP = -0.01 - 0.1
GOAL = -0.01 + 1.0

INFO_KEYS = {"collided", "reached_goal", "position"}


def same(a, b):
    """Exact for integers and booleans; floats to a few ulps (jit may fuse differently)."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape
    if np.issubdtype(a.dtype, np.floating):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
    else:
        np.testing.assert_array_equal(a, b)


def potential(moves_to_goal):
    """The shaping potential phi(s) = -(moves from s to the goal); 0 at terminal states."""
    return -float(moves_to_goal)


def make(layout, connectivity=4, observation="local", **world):
    """Env and params of an ASCII layout; shaping off unless a test turns it on."""
    world.setdefault("shaping", 0.0)
    world.setdefault("collision_penalty", 0.1)
    grid_map = parse_ascii(layout, connectivity)
    env = GridNavEnv.for_map(grid_map, observation)
    return env, env.make_params(grid_map, WorldConfig(**world))


@functools.cache
def jitted(env):
    """Compiled ``(reset, step)`` of ``env``, shared by the tests (eager vs jit is tested below)."""
    return jax.jit(env.reset), jax.jit(env.step)


def rollout(env, params, actions):
    """Scripted episode from reset, no auto-reset: one record per step."""
    reset, step = jitted(env)
    obs, state = reset(KEY, params)
    records = []
    for a in actions:
        obs, state, reward, terminated, truncated, info = step(KEY, state, jnp.int32(a), params)
        records.append(
            {
                "pos": tuple(int(v) for v in state.pos),
                "t": int(state.t),
                "reward": float(reward),
                "terminated": bool(terminated),
                "truncated": bool(truncated),
                "collided": bool(info["collided"]),
                "reached_goal": bool(info["reached_goal"]),
                "info_pos": tuple(int(v) for v in info["position"]),
                "info_keys": set(info),
                "obs": np.asarray(obs),
            }
        )
    return records


def check(records, expected):
    """``expected``: (pos, reward, terminated, truncated, collided) per step."""
    assert len(records) == len(expected)
    for i, (rec, exp) in enumerate(zip(records, expected, strict=True)):
        pos, reward, term, trunc, coll = exp
        where = f"step {i + 1}"
        assert rec["pos"] == pos, where
        assert rec["info_pos"] == pos, where
        assert rec["t"] == i + 1, where
        assert rec["reward"] == pytest.approx(reward, abs=1e-6), where
        assert rec["terminated"] is term, where
        assert rec["truncated"] is trunc, where
        assert rec["collided"] is coll, where
        assert rec["reached_goal"] is (term and not coll), where


# ---------------------------------------------------------------------------- moves and walls
def test_reset_starts_at_start_with_zero_steps():
    env, params = make(LAYOUT_4X3)
    obs, state = env.reset(KEY, params)
    assert tuple(int(v) for v in state.pos) == (0, 0)
    assert int(state.t) == 0
    assert obs.shape == (12,) and obs.dtype == jnp.float32


def test_moves_off_south_and_west_edges_are_collisions():
    env, params = make(LAYOUT_4X3)
    records = rollout(env, params, [D, L, R])
    check(
        records,
        [
            ((0, 0), BUMP, False, False, True),
            ((0, 0), BUMP, False, False, True),
            ((1, 0), STEP, False, False, False),
        ],
    )


def test_moves_off_north_and_east_edges_are_collisions():
    env, params = make(LAYOUT_4X3)
    # (0,0) -U-> (0,1) -U-> (0,2) -U-> north wall; then across the bottom to the east wall.
    records = rollout(env, params, [U, U, U, D, D, R, R, R, R])
    check(
        records,
        [
            ((0, 1), STEP, False, False, False),
            ((0, 2), STEP, False, False, False),
            ((0, 2), BUMP, False, False, True),
            ((0, 1), STEP, False, False, False),
            ((0, 0), STEP, False, False, False),
            ((1, 0), STEP, False, False, False),
            ((2, 0), STEP, False, False, False),
            ((3, 0), STEP, False, False, False),
            ((3, 0), BUMP, False, False, True),
        ],
    )


def test_moves_into_obstacles_are_collisions_from_every_side():
    env, params = make(LAYOUT_4X3)
    # obstacle (1, 1): from below (1,0) UP, from the left (0,1) RIGHT, from the right (2,1) LEFT;
    # obstacle (2, 2): from (1,2) RIGHT and from (2,1) UP.
    actions = [R, U, L, U, R, D, R, R, U, L, R]
    records = rollout(env, params, actions)
    check(
        records,
        [
            ((1, 0), STEP, False, False, False),
            ((1, 0), BUMP, False, False, True),  # UP into (1, 1)
            ((0, 0), STEP, False, False, False),
            ((0, 1), STEP, False, False, False),
            ((0, 1), BUMP, False, False, True),  # RIGHT into (1, 1)
            ((0, 0), STEP, False, False, False),
            ((1, 0), STEP, False, False, False),
            ((2, 0), STEP, False, False, False),
            ((2, 1), STEP, False, False, False),
            ((2, 1), BUMP, False, False, True),  # LEFT into (1, 1)
            ((3, 1), STEP, False, False, False),
        ],
    )
    more = rollout(env, params, [U, U, R, R, D, R, R, U])
    check(
        more,
        [
            ((0, 1), STEP, False, False, False),
            ((0, 2), STEP, False, False, False),
            ((1, 2), STEP, False, False, False),
            ((1, 2), BUMP, False, False, True),  # RIGHT into (2, 2)
            ((1, 2), BUMP, False, False, True),  # DOWN into (1, 1)
            ((1, 2), BUMP, False, False, True),
            ((1, 2), BUMP, False, False, True),
            ((1, 2), BUMP, False, False, True),  # north wall
        ],
    )


def test_obstacle_below_blocks_down_move():
    env, params = make(LAYOUT_4X3)
    # from (1, 2) DOWN into the obstacle (1, 1)
    records = rollout(env, params, [U, U, R, D])
    assert [r["collided"] for r in records] == [False, False, False, True]
    assert records[-1]["pos"] == (1, 2)


# ---------------------------------------------------------------------------- goal and time
def test_reaching_the_goal_terminates_and_does_not_truncate():
    env, params = make(LAYOUT_4X3)
    records = rollout(env, params, [R, R, R, U, U])
    check(
        records,
        [
            ((1, 0), STEP, False, False, False),
            ((2, 0), STEP, False, False, False),
            ((3, 0), STEP, False, False, False),
            ((3, 1), STEP, False, False, False),
            ((3, 2), GOAL, True, False, False),
        ],
    )
    assert [r["reached_goal"] for r in records] == [False] * 4 + [True]


def test_time_limit_truncates_and_does_not_terminate():
    env, params = make(LAYOUT_4X3, max_steps=3)
    records = rollout(env, params, [R, L, D])
    check(
        records,
        [
            ((1, 0), STEP, False, False, False),
            ((0, 0), STEP, False, False, False),
            ((0, 0), BUMP, False, True, True),
        ],
    )


def test_goal_on_the_last_allowed_step_terminates_not_truncates():
    env, params = make(LAYOUT_4X3, max_steps=5)
    records = rollout(env, params, [R, R, R, U, U])
    assert [r["truncated"] for r in records] == [False] * 5
    assert [r["terminated"] for r in records] == [False] * 4 + [True]
    assert records[-1]["reward"] == pytest.approx(GOAL, abs=1e-6)


def test_one_step_limit():
    layout = """
    SG
    ..
    """
    env, params = make(layout.replace(" ", ""), max_steps=1)
    assert rollout(env, params, [L])[0]["truncated"] is True
    goal = rollout(env, params, [R])[0]
    assert (goal["terminated"], goal["truncated"]) == (True, False)


def test_default_time_limit_is_twice_the_cell_count():
    env, params = make(LAYOUT_4X3)
    assert int(params.max_steps) == 2 * 4 * 3
    records = rollout(env, params, [L] * 24)
    assert [r["truncated"] for r in records] == [False] * 23 + [True]
    assert not any(r["terminated"] for r in records)


def test_collision_terminal_ends_the_episode():
    env, params = make(LAYOUT_4X3, collision_terminal=True)
    records = rollout(env, params, [R, U])
    check(
        records,
        [
            ((1, 0), STEP, False, False, False),
            ((1, 0), BUMP, True, False, True),
        ],
    )
    assert records[-1]["reached_goal"] is False


def test_terminal_collision_on_last_step_is_terminated_not_truncated():
    env, params = make(LAYOUT_4X3, collision_terminal=True, max_steps=2)
    records = rollout(env, params, [R, U])
    assert (records[-1]["terminated"], records[-1]["truncated"]) == (True, False)


def test_non_terminal_collisions_by_default():
    env, params = make(LAYOUT_4X3)
    records = rollout(env, params, [L] * 5)
    assert all(r["collided"] and not r["terminated"] for r in records)


def test_custom_reward_values():
    env, params = make(LAYOUT_4X3, goal_reward=5.0, step_cost=0.5, collision_penalty=2.0)
    records = rollout(env, params, [L, R, R, R, U, U])
    expected = [-2.5, -0.5, -0.5, -0.5, -0.5, 4.5]
    assert [r["reward"] for r in records] == pytest.approx(expected, abs=1e-6)


# ---------------------------------------------------------------------------- 8-connected
def test_eight_connected_diagonal_moves():
    layout = """
    ...G
    ....
    ....
    S...
    """
    env, params = make(layout.replace(" ", ""), connectivity=8)
    assert env.num_actions == 8
    records = rollout(env, params, [UR, UR, DR, DL, UL, DL, DL, UL])
    positions = [r["pos"] for r in records]
    assert positions == [(1, 1), (2, 2), (3, 1), (2, 0), (1, 1), (0, 0), (0, 0), (0, 0)]
    assert [r["collided"] for r in records] == [False] * 5 + [False, True, True]
    goal = rollout(env, params, [UR, UR, UR])
    assert goal[-1]["pos"] == (3, 3)
    assert (goal[-1]["terminated"], goal[-1]["truncated"]) == (True, False)


@pytest.mark.parametrize(
    "layout",
    [
        # obstacle beside the start: (1, 0) blocks the x side of the UP_RIGHT move
        "..G\n...\nS#.\n",
        # obstacle above the start: (0, 1) blocks the y side
        "..G\n#..\nS..\n",
    ],
)
def test_eight_connected_no_corner_cutting(layout):
    env, params = make(layout, connectivity=8)
    records = rollout(env, params, [UR])
    assert records[0]["pos"] == (0, 0)
    assert records[0]["collided"] is True
    assert records[0]["reward"] == pytest.approx(BUMP, abs=1e-6)


def test_eight_connected_diagonal_into_an_obstacle_and_off_the_edge():
    env, params = make(CENTRE_3X3, connectivity=8)
    records = rollout(env, params, [UR, U, UL, UR, R, DR])
    assert [r["pos"] for r in records] == [(0, 0), (0, 1), (0, 1), (0, 1), (0, 1), (0, 1)]
    # UR into the obstacle; UL off the west edge; UR from (0,1) to (1,2) cuts (1,1);
    # R into (1,1); DR to (1,0) cuts (1,1).
    assert [r["collided"] for r in records] == [True, False, True, True, True, True]


def test_eight_connected_corner_cut_onto_the_goal_is_blocked():
    layout = ".G\nS#\n"
    env, params = make(layout, connectivity=8)
    records = rollout(env, params, [UR, U, R])
    assert [r["pos"] for r in records] == [(0, 0), (0, 1), (1, 1)]
    assert [r["terminated"] for r in records] == [False, False, True]


def test_four_connected_never_moves_diagonally_and_ids_4_to_7_act_as_left():
    """A 4-connected env has the actions 0..3. ``step`` indexes ``MOVES[:4]`` with the action,
    and a JAX gather clamps an index past the end, so the diagonals' ids 4..7 all move LEFT (the
    last 4-connected move), jitted or not. Nothing documents this: it is JAX's indexing, pinned
    here so that a change (rejecting them, or a no-op) is made on purpose."""
    env, params = make(LAYOUT_4X3)
    assert env.num_actions == 4
    # From (1, 0) LEFT reaches the free (0, 0); UP_RIGHT and UP_LEFT would reach the free (2, 1)
    # and (0, 1); DOWN_RIGHT and DOWN_LEFT would leave the grid.
    _, left = rollout(env, params, [R, L])
    assert (left["pos"], left["collided"]) == ((0, 0), False)
    for a in (UR, DR, DL, UL):
        _, record = rollout(env, params, [R, a])
        assert (record["pos"], record["collided"]) == ((0, 0), False), a.name
        assert record["reward"] == pytest.approx(STEP, abs=1e-6)
        np.testing.assert_array_equal(record["obs"], left["obs"])
    _, state = env.reset(KEY, params)
    _, eager, *_ = env.step(KEY, state._replace(pos=jnp.array([1, 0], jnp.int32)), UL, params)
    assert tuple(int(v) for v in eager.pos) == (0, 0)  # not jitted, a plain int: the same
    # and from the start every one of them is LEFT's collision with the west wall
    records = rollout(env, params, [UR, DR, DL, UL])
    assert [(r["pos"], r["collided"]) for r in records] == [((0, 0), True)] * 4


# ---------------------------------------------------------------------------- shaping
def test_bfs_potential_by_hand():
    env, params = make(LAYOUT_4X3, potential="bfs")
    # moves to the goal (3, 2); obstacles get W*H = 12
    expected = np.array(
        [
            [5, 4, 3, 2],  # y = 0
            [6, 12, 2, 1],  # y = 1
            [7, 8, 12, 0],  # y = 2
        ],
        dtype=np.float32,
    )
    np.testing.assert_array_equal(np.asarray(params.shaping_distance), expected)


def test_manhattan_potential_by_hand():
    env, params = make(LAYOUT_4X3)  # the default potential
    # |x - 3| + |y - 2| for every cell, obstacles included: the map is never read
    expected = np.array([[5, 4, 3, 2], [4, 3, 2, 1], [3, 2, 1, 0]], dtype=np.float32)
    np.testing.assert_array_equal(np.asarray(params.shaping_distance), expected)


def test_manhattan_potential_is_chebyshev_when_8_connected():
    env, params = make(LAYOUT_4X3, connectivity=8)
    # max(|x - 3|, |y - 2|): one diagonal move covers one step on both axes
    expected = np.array([[3, 2, 2, 2], [3, 2, 1, 1], [3, 2, 1, 0]], dtype=np.float32)
    np.testing.assert_array_equal(np.asarray(params.shaping_distance), expected)


def test_no_potential_is_zero_and_adds_no_shaping():
    env, params = make(LAYOUT_4X3, potential="none", shaping=1.0)
    assert not np.asarray(params.shaping_distance).any()
    records = rollout(env, params, [L, R, R, R, U, U])
    assert [r["reward"] for r in records] == pytest.approx([BUMP] + [STEP] * 4 + [GOAL])


@pytest.mark.parametrize("connectivity", [4, 8])
@pytest.mark.parametrize("seed", range(5))
def test_map_free_potential_ignores_the_obstacles(seed, connectivity):
    a = generate_map(seed, 9, 7, connectivity=connectivity)
    b = generate_map(seed + 100, 9, 7, connectivity=connectivity)
    assert (a.obstacles != b.obstacles).any() and a.goal == b.goal
    env = GridNavEnv.for_map(a)
    table_a = np.asarray(env.make_params(a).shaping_distance)
    table_b = np.asarray(env.make_params(b).shaping_distance)
    np.testing.assert_array_equal(table_a, table_b)
    # while the oracle's table follows the obstacles
    bfs = WorldConfig(potential="bfs")
    oracle_a = np.asarray(env.make_params(a, bfs).shaping_distance)
    oracle_b = np.asarray(env.make_params(b, bfs).shaping_distance)
    assert (oracle_a != oracle_b).any()


def test_unknown_potential_lists_the_allowed_ones():
    with pytest.raises(ValueError, match="potential: got 'octile'.*manhattan, bfs, none"):
        WorldConfig(potential="octile")


def test_shaping_gamma_follows_the_learner_unless_fixed():
    grid_map = parse_ascii(LAYOUT_4X3)
    env = GridNavEnv.for_map(grid_map)
    assert float(env.make_params(grid_map, WorldConfig(), discount=0.9).gamma) == pytest.approx(0.9)
    assert float(env.make_params(grid_map, WorldConfig()).gamma) == pytest.approx(0.99)
    fixed = WorldConfig(gamma=1.0)
    assert float(env.make_params(grid_map, fixed, discount=0.9).gamma) == 1.0


def test_unreachable_free_cell_gets_cell_count():
    grid_map = parse_ascii(".#G\n##.\nS..\n")
    env = GridNavEnv.for_map(grid_map)
    params = env.make_params(grid_map, WorldConfig(potential="bfs"))
    # (0, 2) is free and enclosed by (1, 2), (0, 1) and (1, 1)
    assert not grid_map.obstacles[2, 0]
    assert float(params.shaping_distance[2, 0]) == 9.0


@pytest.mark.parametrize("name", ["bfs", "manhattan"])  # equal along this path
def test_potential_based_shaping_by_hand(name):
    shaping, gamma = 0.5, 0.9
    env, params = make(LAYOUT_4X3, shaping=shaping, gamma=gamma, potential=name)

    def f(d_old, d_new, terminal=False):
        phi_new = 0.0 if terminal else potential(d_new)
        return shaping * (gamma * phi_new - potential(d_old))

    records = rollout(env, params, [L, R, R, R, U, U])
    expected = [
        BUMP + f(5, 5),  # west wall: stays, phi unchanged but discounted
        STEP + f(5, 4),
        STEP + f(4, 3),
        STEP + f(3, 2),
        STEP + f(2, 1),
        GOAL + f(1, 0, terminal=True),
    ]
    assert [r["reward"] for r in records] == pytest.approx(expected, abs=1e-5)
    # the hand numbers themselves, so a wrong helper above cannot hide
    assert expected[0] == pytest.approx(-0.11 + 0.5 * (0.9 * -5 + 5))
    assert expected[1] == pytest.approx(-0.01 + 0.5 * (0.9 * -4 + 5))
    assert expected[-1] == pytest.approx(0.99 + 0.5 * (0 + 1))


def test_shaping_off_adds_nothing():
    env, params = make(LAYOUT_4X3, shaping=0.0, gamma=0.5)
    records = rollout(env, params, [L, R, R, R, U, U])
    assert [r["reward"] for r in records] == pytest.approx([BUMP] + [STEP] * 4 + [GOAL])


def test_shaping_sum_telescopes_with_gamma_one():
    env, params = make(LAYOUT_4X3, shaping=1.0, gamma=1.0, step_cost=0.0, collision_penalty=0.0)
    records = rollout(env, params, [L, U, D, R, R, R, U, U])
    # sum of F = phi(terminal) - phi(start) = 0 - phi(5 moves), plus the goal reward
    assert sum(r["reward"] for r in records) == pytest.approx(1.0 - potential(5), abs=1e-5)


def test_terminal_collision_keeps_the_potential_of_its_cell():
    # phi = 0 would pay 1.0 * 5 for crashing at the start; the robot stays, so phi(s') = phi(s)
    env, params = make(LAYOUT_4X3, shaping=1.0, gamma=0.5, collision_terminal=True)
    records = rollout(env, params, [L])
    assert records[0]["terminated"] is True
    assert records[0]["reward"] == pytest.approx(BUMP + (0.5 * potential(5) - potential(5)))
    env, params = make(LAYOUT_4X3, shaping=1.0, gamma=1.0, collision_terminal=True)
    assert rollout(env, params, [L])[0]["reward"] == pytest.approx(BUMP)


@pytest.mark.parametrize("connectivity", [4, 8])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_distance_field_matches_breadth_first_search(seed, connectivity):
    grid_map = generate_map(seed, 7, 6, density=(0.2, 0.3), connectivity=connectivity)
    env = GridNavEnv.for_map(grid_map)
    dist = np.asarray(env.make_params(grid_map, WorldConfig(potential="bfs")).shaping_distance)
    for y in range(grid_map.height):
        for x in range(grid_map.width):
            if grid_map.obstacles[y, x]:
                assert dist[y, x] == 42
                continue
            n = shortest_length(grid_map.obstacles, (x, y), grid_map.goal, connectivity)
            assert dist[y, x] == (42 if n is None else n), (x, y)


# ---------------------------------------------------------------------------- observations
def test_local_observation_at_start():
    env, params = make(LAYOUT_4X3)
    obs, _ = env.reset(KEY, params)
    # position (0/3, 0/2); goal offset (3/3, 2/2); N NE E SE S SW W NW
    expected = [0, 0, 1, 1] + [0, 1, 0, 1, 1, 1, 1, 1]
    np.testing.assert_allclose(np.asarray(obs), expected, atol=1e-7)


def test_local_observation_along_a_path():
    env, params = make(LAYOUT_4X3)
    records = rollout(env, params, [R, R, U, R])
    expected = [
        # (1, 0): N=(1,1)# NE=(2,1). E=(2,0). SE,S,SW wall W=(0,0). NW=(0,1).
        [1 / 3, 0, 2 / 3, 1] + [1, 0, 0, 1, 1, 1, 0, 0],
        # (2, 0): N=(2,1). NE=(3,1). E=(3,0). SE,S,SW wall W=(1,0). NW=(1,1)#
        [2 / 3, 0, 1 / 3, 1] + [0, 0, 0, 1, 1, 1, 0, 1],
        # (2, 1): N=(2,2)# NE=(3,2)G E=(3,1). SE=(3,0). S=(2,0). SW=(1,0). W=(1,1)# NW=(1,2).
        [2 / 3, 1 / 2, 1 / 3, 1 / 2] + [1, 0, 0, 0, 0, 0, 1, 0],
        # (3, 1): N=(3,2). NE wall E wall SE wall S=(3,0). SW=(2,0). W=(2,1). NW=(2,2)#
        [1, 1 / 2, 0, 1 / 2] + [0, 1, 1, 1, 0, 0, 0, 1],
    ]
    for rec, exp in zip(records, expected, strict=True):
        np.testing.assert_allclose(rec["obs"], exp, atol=1e-6)


def test_local_observation_offsets_can_be_negative():
    layout = "S..\n...\n..G\n"  # start (0, 2), goal (2, 0)
    env, params = make(layout)
    obs, _ = env.reset(KEY, params)
    np.testing.assert_allclose(np.asarray(obs)[:4], [0, 1, 1, -1], atol=1e-7)


def test_onehot_observation():
    env, params = make(LAYOUT_4X3, observation="onehot")
    assert env.observation_shape == (12,)
    obs, _ = env.reset(KEY, params)
    np.testing.assert_array_equal(np.asarray(obs), np.eye(12, dtype=np.float32)[0])
    records = rollout(env, params, [U, R, U, U, R])  # (0,1) (0,1) (0,2) (0,2) (1,2)
    for rec in records:
        x, y = rec["pos"]
        assert rec["obs"].dtype == np.float32
        np.testing.assert_array_equal(rec["obs"], np.eye(12, dtype=np.float32)[y * 4 + x])


def test_grid_observation():
    env, params = make(LAYOUT_4X3, observation="grid")
    assert env.observation_shape == (3, 3, 4)
    assert env.observation_size == 36
    records = rollout(env, params, [R, R, U])
    obs = records[-1]["obs"]  # robot at (2, 1)
    assert obs.shape == (3, 3, 4) and obs.dtype == np.float32
    walls = np.zeros((3, 4), np.float32)
    walls[1, 1] = walls[2, 2] = 1  # [y, x]
    robot = np.zeros((3, 4), np.float32)
    robot[1, 2] = 1
    goal = np.zeros((3, 4), np.float32)
    goal[2, 3] = 1
    np.testing.assert_array_equal(obs, np.stack([walls, robot, goal]))


@pytest.mark.parametrize("observation", ["local", "onehot", "grid"])
def test_observation_shape_matches_env_property(observation):
    env, params = make(LAYOUT_4X3, observation=observation)
    obs, _ = env.reset(KEY, params)
    assert obs.shape == env.observation_shape
    assert obs.size == env.observation_size


# ---------------------------------------------------------------------------- info, jit, vmap
def test_info_has_the_same_keys_and_types_every_step():
    env, params = make(LAYOUT_4X3, max_steps=6)
    records = rollout(env, params, [L, R, R, R, U, U])  # collision, moves, goal
    assert all(r["info_keys"] == INFO_KEYS for r in records)
    obs, state = env.reset(KEY, params)
    structures = []
    for a in [L, R, U]:
        obs, state, *_, info = env.step(KEY, state, jnp.int32(a), params)
        structures.append(jax.tree.map(lambda v: (v.shape, v.dtype), info))
    assert structures[0] == structures[1] == structures[2]


def test_step_result_types():
    env, params = make(LAYOUT_4X3)
    _, state = env.reset(KEY, params)
    obs, state, reward, terminated, truncated, info = env.step(KEY, state, jnp.int32(1), params)
    assert isinstance(state, EnvState)
    assert reward.dtype == jnp.float32 and reward.shape == ()
    assert terminated.dtype == jnp.bool_ and truncated.dtype == jnp.bool_
    assert info["collided"].dtype == jnp.bool_
    assert info["position"].shape == (2,)


@pytest.mark.parametrize("observation", ["local", "onehot", "grid"])
def test_jit_matches_eager(observation):
    env, params = make(LAYOUT_4X3, connectivity=8, observation=observation)
    step = jax.jit(env.step)
    _, state_e = env.reset(KEY, params)
    _, state_j = jax.jit(env.reset)(KEY, params)
    for a in [0, 4, 1, 5, 7, 2, 3, 6, 4, 4]:
        out_e = env.step(KEY, state_e, jnp.int32(a), params)
        out_j = step(KEY, state_j, jnp.int32(a), params)
        jax.tree.map(same, out_e, out_j)
        state_e, state_j = out_e[1], out_j[1]


@pytest.mark.slow
def test_vmap_over_actions_matches_single_calls():
    env, params = make(LAYOUT_4X3, connectivity=8)
    _, state = env.reset(KEY, params)
    _, state = env.step(KEY, state, jnp.int32(R), params)[:2]  # at (1, 0)
    actions = jnp.arange(8, dtype=jnp.int32)
    keys = jax.random.split(KEY, 8)
    states = jax.tree.map(lambda v: jnp.broadcast_to(v, (8, *v.shape)), state)
    batched = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))(keys, states, actions, params)
    step = jitted(env)[1]
    for i in range(8):
        single = step(keys[i], state, actions[i], params)
        jax.tree.map(lambda b, s, i=i: same(b[i], s), batched, single)


@pytest.mark.slow
def test_vmap_over_maps_matches_single_calls():
    maps = [generate_map(seed, 6, 5, connectivity=8) for seed in range(4)]
    env = GridNavEnv.for_map(maps[0])
    worlds = [WorldConfig(shaping=0.3, max_steps=5 + i) for i in range(4)]
    each = [env.make_params(m, w) for m, w in zip(maps, worlds, strict=True)]
    params = jax.tree.map(lambda *xs: jnp.stack(xs), *each)
    keys = jax.random.split(KEY, 4)
    obs_b, state_b = jax.vmap(env.reset)(keys, params)
    rng = np.random.default_rng(0)
    step_b = jax.jit(jax.vmap(env.step))
    states = [env.reset(keys[i], each[i])[1] for i in range(4)]
    step = jitted(env)[1]
    for _ in range(8):
        actions = jnp.asarray(rng.integers(0, 8, size=4), jnp.int32)
        out_b = step_b(keys, state_b, actions, params)
        for i in range(4):
            out = step(keys[i], states[i], actions[i], each[i])
            jax.tree.map(lambda b, s, i=i: same(b[i], s), out_b, out)
            states[i] = out[1]
        state_b = out_b[1]


def test_jitted_step_does_not_retrace():
    env, params = make(LAYOUT_4X3)
    traces = []

    def step(state, action, params):
        traces.append(None)  # runs only while tracing
        return env.step(KEY, state, action, params)

    jstep = jax.jit(step)
    _, state = jax.jit(env.reset)(KEY, params)
    for a in [R, R, U, L, D, U, U, R, R, R]:
        _, state, *_ = jstep(state, jnp.int32(a), params)
    _, params_b = make(LAYOUT_4X3.replace("..#G", "...G"), shaping=0.5, max_steps=7)
    jstep(state, jnp.int32(0), params_b)  # new values, same shapes and dtypes
    assert len(traces) == 1


def test_jitted_scan_chunk_does_not_retrace():
    env, params = make(LAYOUT_4X3, max_steps=4)
    traces = []

    @jax.jit
    def chunk(key, obs, state):
        traces.append(None)

        def body(carry, key):
            obs, state = carry
            k_act, k_step, k_reset = jax.random.split(key, 3)
            action = jax.random.randint(k_act, (), 0, env.num_actions)
            obs, state, reward, term, trunc, _ = env.step(k_step, state, action, params)
            obs, state = auto_reset(env, k_reset, params, obs, state, term | trunc)
            return (obs, state), reward

        (obs, state), rewards = jax.lax.scan(body, (obs, state), jax.random.split(key, 16))
        return obs, state, rewards

    obs, state = env.reset(KEY, params)
    totals = []
    for i in range(3):
        obs, state, rewards = chunk(jax.random.key(i), obs, state)
        totals.append(float(rewards.sum()))
    assert len(traces) == 1
    assert int(state.t) <= 4


# ---------------------------------------------------------------------------- auto_reset
def test_auto_reset_restarts_only_when_done():
    env, params = make(LAYOUT_4X3)
    obs0, state0 = env.reset(KEY, params)
    obs, state, *_ = env.step(KEY, state0, jnp.int32(R), params)
    kept_obs, kept = auto_reset(env, KEY, params, obs, state, jnp.bool_(False))
    np.testing.assert_array_equal(kept_obs, obs)
    assert tuple(int(v) for v in kept.pos) == (1, 0) and int(kept.t) == 1
    new_obs, new = auto_reset(env, KEY, params, obs, state, jnp.bool_(True))
    np.testing.assert_array_equal(new_obs, obs0)
    assert tuple(int(v) for v in new.pos) == (0, 0) and int(new.t) == 0


def test_auto_reset_batched():
    env, params = make(LAYOUT_4X3)
    _, state = env.reset(KEY, params)
    _, state, *_ = env.step(KEY, state, jnp.int32(R), params)
    obs = env.observe(state, params)
    states = jax.tree.map(lambda v: jnp.stack([v, v]), state)
    obss = jnp.stack([obs, obs])
    done = jnp.array([True, False])
    keys = jax.random.split(KEY, 2)
    new_obs, new = jax.vmap(auto_reset, in_axes=(None, 0, None, 0, 0, 0))(
        env, keys, params, obss, states, done
    )
    assert [tuple(int(v) for v in p) for p in new.pos] == [(0, 0), (1, 0)]
    assert [int(t) for t in new.t] == [0, 1]
    np.testing.assert_array_equal(new_obs[1], obs)


# ---------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("goal_reward", math.nan),
        ("goal_reward", math.inf),
        ("step_cost", -math.inf),
        ("step_cost", math.nan),
        ("collision_penalty", math.inf),
        ("shaping", math.nan),
        ("goal_reward", "1.0"),
        ("step_cost", True),
        ("max_steps", 0),
        ("max_steps", -3),
        ("max_steps", 2.5),
        ("max_steps", True),
        ("gamma", 0.0),
        ("gamma", -0.5),
        ("gamma", 1.01),
        ("gamma", math.nan),
        ("collision_terminal", 1),
    ],
)
def test_world_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        WorldConfig(**{field: value})


def test_world_config_edge_values_give_the_rewards_they_name():
    # gamma 1, a one-step limit, free steps and collisions (integer 0 too) and an integer weight
    env, params = make(
        LAYOUT_4X3, gamma=1.0, max_steps=1, step_cost=0, collision_penalty=0.0, shaping=2
    )
    (bump,) = rollout(env, params, [L])  # west wall: phi stays -5, so 2 * (1 * -5 + 5) = 0
    assert (bump["collided"], bump["terminated"], bump["truncated"]) == (True, False, True)
    assert bump["reward"] == pytest.approx(0.0, abs=1e-6)  # gamma 0.95 would give 0.5
    (move,) = rollout(env, params, [R])  # phi -5 -> -4: 2 * (1 * -4 + 5) = 2
    assert (move["collided"], move["truncated"]) == (False, True)
    assert move["reward"] == pytest.approx(2.0, abs=1e-6)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"observation": "pixels"}, "observation"),
        ({"observation": "LOCAL"}, "observation"),
        ({"width": 1}, "width"),
        ({"height": 257}, "height"),
        ({"width": 0}, "width"),
        ({"width": 10.0}, "width"),
        ({"height": True}, "height"),
        ({"connectivity": 6}, "connectivity"),
    ],
)
def test_grid_nav_env_rejects_bad_values(kwargs, field):
    with pytest.raises(ValueError, match=field):
        GridNavEnv(**kwargs)


def test_make_params_rejects_a_map_of_another_size():
    env = GridNavEnv(5, 5)
    with pytest.raises(ValueError, match="map"):
        env.make_params(parse_ascii(LAYOUT_4X3))


def test_params_are_a_pytree_of_arrays():
    # What each value does is tested above (shaping and gamma by hand, collision_terminal,
    # max_steps); here: every field is one array leaf, so params can be jitted, vmapped, stacked.
    env, params = make(LAYOUT_4X3, shaping=0.25, gamma=0.8, collision_terminal=True, max_steps=9)
    assert isinstance(params, EnvParams)
    leaves = jax.tree.leaves(params)
    assert len(leaves) == len(EnvParams._fields)
    assert all(isinstance(leaf, jax.Array) for leaf in leaves)
    assert params.obstacles.dtype == jnp.bool_
    scalar = {field: () for field in EnvParams._fields[4:-2]}
    want = {"obstacles": (3, 4), "start": (2,), "goal": (2,), "shaping_distance": (3, 4), **scalar}
    want |= {"moves": (12, 4), "cell_obs": (12, 12)}  # per-cell tables (test_env_tables.py)
    assert {field: getattr(params, field).shape for field in EnvParams._fields} == want
