"""The exact check of a world (``gridnav.world.exact``): value iteration over the tabular MDP.

The property: for every world the config allows, with the shaping's gamma left to follow the
learner (the default), on seeded maps, the optimal moves are exactly the shortest-path moves --
and an independent greedy rollout of the solved Q through the real env reaches the goal in the
optimal number of moves without a collision. Worlds outside that class (a fixed shaping gamma,
a terminal collision) may be refused, and when they are, the reason names a cell whose best move
really is a collision or a detour.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gridnav.experiments.config import ProtocolConfig, StudyConfig
from gridnav.world.env import POTENTIALS, EnvState, GridNavEnv, WorldConfig
from gridnav.world.exact import Tables, check_world, judge, tables, value_iteration
from gridnav.world.mapfiles import load_map, parse_ascii
from gridnav.world.maps import generate_map
from gridnav.world.planners import distance_field

SIZES = ((6, 6), (8, 5), (10, 10))  # few shapes: one compile of the env's step each


def _greedy_walk(grid_map, world, gamma, start=None):
    """Follow argmax Q of the solved MDP through the real (jitted) env: (moves, collisions)."""
    t = tables(grid_map, world, gamma)
    q, _, _ = value_iteration(t, gamma)
    env = GridNavEnv.for_map(grid_map)
    params = env.make_params(grid_map, world, discount=gamma)
    step = jax.jit(env.step)
    pos = jnp.asarray(start or grid_map.start, jnp.int32)
    state = EnvState(pos=pos, t=jnp.zeros((), jnp.int32), heading=jnp.int32(-1))
    collisions = 0
    for moves in range(1, 4 * grid_map.width * grid_map.height):
        cell = int(state.pos[1]) * grid_map.width + int(state.pos[0])
        _, state, _, terminated, _, info = step(
            jax.random.key(0), state, jnp.int32(np.argmax(q[cell])), params
        )
        collisions += int(info["collided"])
        if bool(terminated):
            return moves, collisions, bool(info["reached_goal"])
    return None, collisions, False


maps = st.builds(
    lambda seed, size, conn: generate_map(seed, *size, density=(0.1, 0.3), connectivity=conn),
    st.integers(0, 10_000),
    st.sampled_from(SIZES),
    st.sampled_from((4, 8)),
)


def _allowed(settings):
    try:
        WorldConfig(**settings)
    except ValueError:
        return False
    return True


# Every setting the config allows, with the shaping's gamma left to follow the learner.
worlds = (
    st.fixed_dictionaries(
        {
            "goal_reward": st.sampled_from((0.0, 0.1, 1.0, 10.0)),
            "step_cost": st.sampled_from((0.0, 0.001, 0.01, 0.1)),
            "collision_penalty": st.sampled_from((0.0, 0.1, 0.5, 2.0)),
            "shaping": st.sampled_from((0.0, 0.05, 0.2, 1.0, 5.0)),
            # belief: not one MDP (the map is in the state); checked by its ends (below)
            "potential": st.sampled_from(tuple(p for p in POTENTIALS if p != "belief")),
            "max_steps": st.sampled_from((None, 60, 1000)),
        }
    )
    .filter(_allowed)
    .map(lambda settings: WorldConfig(**settings))
)
gammas = st.sampled_from((0.8, 0.9, 0.95, 0.99))


# derandomize: the same examples in every run, so CI never meets a new one by chance
@pytest.mark.slow
@settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.filter_too_much],
)
@given(grid_map=maps, world=worlds, gamma=gammas)
def test_every_allowed_world_makes_the_shortest_path_optimal(grid_map, world, gamma):
    result = check_world(grid_map, world, gamma)
    if (world.max_steps or 2 * grid_map.width * grid_map.height) < grid_map.optimal_length:
        assert not result.ok and "max_steps" in result.problem
        return
    assert result.ok, result.problem
    assert result.margin > 0
    moves, collisions, reached = _greedy_walk(grid_map, world, gamma)
    assert reached and moves == grid_map.optimal_length and collisions == 0


@pytest.mark.slow
@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    grid_map=maps,
    world=st.builds(
        WorldConfig,
        shaping=st.sampled_from((0.2, 1.0, 5.0)),
        potential=st.sampled_from(("manhattan", "bfs")),
        gamma=st.sampled_from((0.5, 0.9, 1.0)),
        collision_terminal=st.booleans(),
        step_cost=st.sampled_from((0.01, 0.1, 0.3)),
    ),
    gamma=gammas,
)
def test_a_refusal_names_a_cell_whose_best_move_is_wrong(grid_map, world, gamma):
    result = check_world(grid_map, world, gamma)
    if result.ok:
        moves, collisions, reached = _greedy_walk(grid_map, world, gamma)
        assert reached and moves == grid_map.optimal_length and collisions == 0
        return
    # "at cell (x, y) the move NAME (...)": walking the optimum from there goes wrong at once
    x, y = (int(v) for v in result.problem.split("(")[1].split(")")[0].split(","))
    t = tables(grid_map, world, gamma)
    q, _, _ = value_iteration(t, gamma)
    cell = y * grid_map.width + x
    dist = np.asarray(distance_field(grid_map.obstacles, grid_map.goal, grid_map.connectivity))
    best = int(np.argmax(q[cell]))
    nxt = t.next_cell[cell, best]
    wrong = t.collided[cell, best] or dist.reshape(-1)[nxt] != dist[y, x] - 1
    tie = "ties with" in result.problem
    assert wrong or tie, result.problem


def test_the_old_terminal_collision_reward_is_caught():
    # Before the fix a terminal collision got phi(s') = 0: w * h(s) paid for crashing, +3.09 at
    # the start of the paper map against about 2.7 for the whole path at gamma 0.95.
    grid_map = load_map("paper")
    world = WorldConfig(potential="bfs", shaping=0.2, gamma=1.0, collision_terminal=True)
    t = tables(grid_map, world, 0.95)
    env = GridNavEnv.for_map(grid_map)
    h = np.asarray(env.make_params(grid_map, world).shaping_distance).reshape(-1)
    crash = t.terminal & t.collided
    old = Tables(
        t.next_cell,
        t.reward + np.where(crash, world.shaping * h[:, None], 0.0),
        t.terminal,
        t.collided,
    )
    result = judge(grid_map, old, 0.95)
    assert not result.ok and "a collision" in result.problem
    start = grid_map.start[1] * grid_map.width + grid_map.start[0]
    q, _, _ = value_iteration(old, 0.95)
    assert q[start][crash[start]].max() == pytest.approx(-0.51 + 0.2 * 18)
    # and today's world passes
    assert check_world(grid_map, world, 0.95).ok


def test_a_fixed_shaping_gamma_of_one_makes_detours_optimal_on_the_maze():
    maze = load_map("maze")
    fixed = check_world(maze, WorldConfig(gamma=1.0), 0.95)
    assert not fixed.ok and "off every shortest path" in fixed.problem
    assert check_world(maze, WorldConfig(), 0.95).ok  # gamma_s = the learner's: exact


def test_a_study_refuses_a_world_whose_optimum_detours(tmp_path):
    from gridnav.experiments.study import run_study

    config = StudyConfig(
        map="maze",
        methods=("qlearning",),
        world=WorldConfig(gamma=1.0),
        protocol=ProtocolConfig(experiments=2, episodes=2),
    )
    with pytest.raises(ValueError, match=r"world: refused for qlearning \(gamma 0.95\)"):
        run_study(config, tmp_path / "run", progress=False, log=lambda *_: None)
    assert not (tmp_path / "run").exists()


def test_learners_that_share_a_discount_are_checked_once(monkeypatch):
    from gridnav.world import exact

    solved = []
    check = exact.check_world

    def counting(grid_map, world=None, gamma=0.95):
        solved.append(gamma)
        return check(grid_map, world, gamma)

    monkeypatch.setattr(exact, "check_world", counting)
    exact.require_safe_world(load_map("paper"), WorldConfig(), {"a": 0.95, "b": 0.99, "c": 0.95})
    assert solved == [0.95, 0.99]
    solved.clear()  # a refusal still names the first learner with the failing discount
    with pytest.raises(ValueError, match=r"refused for a \(gamma 0.95\)"):
        exact.require_safe_world(load_map("maze"), WorldConfig(gamma=1.0), {"a": 0.95, "b": 0.95})
    assert solved == [0.95]


def test_values_by_hand_on_a_corridor():
    # S . G in a row, no shaping: V(next to goal) = 0.99, V(start) = -0.01 + 0.95 * 0.99
    grid_map = parse_ascii("###\nS.G\n")
    result = check_world(grid_map, WorldConfig(shaping=0.0), 0.95)
    assert result.ok
    assert result.values[0, 1] == pytest.approx(0.99)
    assert result.values[0, 0] == pytest.approx(-0.01 + 0.95 * 0.99)


# Hand-solved worlds. The default rewards (goal_reward 1, step_cost 0.01, collision_penalty 0.5),
# no shaping, gamma 0.9. Moves are deterministic and the goal ends the episode, so the best a
# cell d moves from the goal can do is walk a shortest path: d - 1 steps at -0.01, then the
# goal step, which pays 1 - 0.01 = 0.99:
#   V(d) = -0.01 (1 + 0.9 + ... + 0.9^(d-2)) + 0.99 * 0.9^(d-1)
#        = -0.01 * 10 (1 - 0.9^(d-1)) + 0.99 * 0.9^(d-1) = 1.09 * 0.9^(d-1) - 0.1
#   d:    1     2      3       4        5         6          7           8            9
#   V: 0.99  0.881  0.7829  0.69461  0.615149  0.5436341  0.47927069  0.421343621  0.3692092589
# A blocked move pays -0.01 - 0.5 and stays: Q = -0.51 + 0.9 V(here).
# With shaping F = w (0.9 phi(s') - phi(s)), phi = -h and phi = 0 once the goal is reached, the
# discounted sum of F along any walk from s telescopes to -w phi(s) = w h(s) (Ng et al. 1999), so
# every value and every Q rises by exactly w h(s) and the best moves stay the same.
V_BY_HAND = {
    1: 0.99,
    2: 0.881,
    3: 0.7829,
    4: 0.69461,
    5: 0.615149,
    6: 0.5436341,
    7: 0.47927069,
    8: 0.421343621,
    9: 0.3692092589,
}


def _solved(layout: str, world: WorldConfig, gamma: float = 0.9):
    grid_map = parse_ascii(layout)
    result = check_world(grid_map, world, gamma)
    q, _, converged = value_iteration(tables(grid_map, world, gamma), gamma)
    assert converged and result.ok, result.problem
    return grid_map, result.values, q


def test_value_iteration_on_a_hand_solved_3x3_world():
    from conftest import CENTRE_3X3

    # ..G   y = 2     moves to the goal:  2 1 G
    # .#.   y = 1                         3 # 1
    # S..   y = 0                         4 3 2
    grid_map, values, q = _solved(CENTRE_3X3, WorldConfig(shaping=0.0))
    by_hand = {
        (0, 2): 0.881,  # d 2
        (1, 2): 0.99,  # d 1
        (2, 1): 0.99,  # d 1
        (0, 1): 0.7829,  # d 3
        (2, 0): 0.881,  # d 2
        (1, 0): 0.7829,  # d 3
        (0, 0): 0.69461,  # d 4, the start
    }
    for (x, y), v in by_hand.items():
        assert values[y, x] == pytest.approx(v, abs=1e-6), (x, y)
    assert np.isnan(values[1, 1])  # the obstacle
    start = 0  # cell (0, 0): y * 3 + x
    # up and right both start a shortest path: -0.01 + 0.9 V(3) = V(4); down and left are
    # blocked at the corner: -0.51 + 0.9 * 0.69461 = 0.115149
    assert q[start] == pytest.approx([0.69461, 0.69461, 0.115149, 0.115149], abs=1e-6)


# ...G   y = 3     moves to the goal:  3 2 1 G
# .###   y = 2                         4 # # #
# ....   y = 1                         5 6 7 8
# S...   y = 0                         6 7 8 9
# The wall leaves one gap, at x = 0: the cells right of it are far longer than their Manhattan
# distance (3, 1) is 8 moves away, Manhattan 2.
WALL_GAP_4X4 = "...G\n.###\n....\nS...\n"
MOVES_4X4 = {
    (0, 3): 3, (1, 3): 2, (2, 3): 1,
    (0, 2): 4,
    (0, 1): 5, (1, 1): 6, (2, 1): 7, (3, 1): 8,
    (0, 0): 6, (1, 0): 7, (2, 0): 8, (3, 0): 9,
}  # fmt: skip


@pytest.mark.parametrize(
    ("potential", "h"),
    [
        ("none", lambda x, y, d: 0.0),
        ("manhattan", lambda x, y, d: (3 - x) + (3 - y)),  # h(3, 1) = 2 though 8 moves away
        ("bfs", lambda x, y, d: d),
    ],
)
def test_value_iteration_on_a_hand_solved_4x4_world(potential, h):
    w = 0.5
    world = WorldConfig(potential=potential, shaping=w)
    grid_map, values, q = _solved(WALL_GAP_4X4, world)
    assert grid_map.optimal_length == 6
    for (x, y), d in MOVES_4X4.items():
        # e.g. (3, 1), Manhattan: 0.421343621 + 0.5 * 2 = 1.421343621
        assert values[y, x] == pytest.approx(V_BY_HAND[d] + w * h(x, y, d), abs=1e-5), (x, y)
    assert np.isnan(values[2, 1:]).all()  # the wall
    # At the start (0, 0), d 6: UP to (0, 1) is on the shortest path (-0.01 + 0.9 V(5) = V(6));
    # RIGHT to (1, 0) is a detour (d 7: -0.01 + 0.9 * 0.47927069 = 0.421343621); DOWN and LEFT
    # are blocked: -0.51 + 0.9 * 0.5436341 = -0.02072931. Shaped, each rises by w h(0, 0).
    lift = w * h(0, 0, 6)
    unshaped = [0.5436341, 0.421343621, -0.02072931, -0.02072931]
    assert q[0] == pytest.approx([v + lift for v in unshaped], abs=1e-5)


def test_a_time_limit_shorter_than_the_path_is_refused():
    grid_map = load_map("paper")
    result = check_world(grid_map, WorldConfig(max_steps=10), 0.95)
    assert not result.ok and "max_steps 10 is shorter than the shortest path (18" in result.problem


@settings(max_examples=30, deadline=None, derandomize=True)
@given(
    grid_map=maps,
    shaping=st.sampled_from((0.0, 0.5, 2.0, 5.0)),
    fixed=st.sampled_from((None, 1.0)),
    gamma=gammas,
)
def test_the_belief_potential_is_checked_at_both_of_its_ends(grid_map, shaping, fixed, gamma):
    """The belief distance starts as the Manhattan distance (nothing sensed) and ends as the
    shortest-path one (everything reachable sensed): the check passes exactly when both do."""
    import dataclasses

    world = WorldConfig(potential="belief", shaping=shaping, gamma=fixed)
    ends = [
        check_world(grid_map, dataclasses.replace(world, potential=p), gamma).ok
        for p in ("manhattan", "bfs")
    ]
    assert check_world(grid_map, world, gamma).ok == all(ends)
