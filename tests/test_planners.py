"""Planners: A* and fewest-turns against breadth-first search and the JAX distance field on
random maps, path validity, the potential field's honest failures, and ``plan``."""

import itertools
import math

import numpy as np
import pytest

from gridnav.analysis.metrics import heading_change, path_length, turns
from gridnav.world.maps import GridMap, generate_map, neighbours, paper_map, shortest_length
from gridnav.world.planners import (
    LOCAL_MINIMUM,
    OSCILLATION,
    PF_REASONS,
    REACHED_GOAL,
    STEP_LIMIT,
    PotentialFieldResult,
    astar,
    distance_field,
    fewest_turns_path,
    plan,
    potential_field_path,
)

NUM_MAPS = 1000
MAX_SIDE = 12


def random_problems(seed: int, n: int):
    """``n`` random problems (obstacles, start, goal) on 2..12-wide maps, some unreachable.

    Start and goal are distinct free cells; obstacle density is drawn from [0, 0.5].
    """
    rng = np.random.default_rng(seed)
    problems = []
    for _ in range(n):
        w, h = (int(v) for v in rng.integers(2, MAX_SIDE + 1, size=2))
        obstacles = rng.random((h, w)) < rng.uniform(0.0, 0.5)
        a, b = rng.choice(w * h, size=2, replace=False)
        start, goal = (int(a % w), int(a // w)), (int(b % w), int(b // w))
        obstacles[start[1], start[0]] = obstacles[goal[1], goal[0]] = False
        problems.append((obstacles, start, goal))
    return problems


PROBLEMS = random_problems(0, NUM_MAPS)


def assert_valid_path(path, obstacles, start, goal, connectivity):
    assert path[0] == tuple(start)
    assert path[-1] == tuple(goal)
    for cell in path:
        assert isinstance(cell, tuple) and len(cell) == 2
        assert not obstacles[cell[1], cell[0]], f"path enters obstacle {cell}"
    for a, b in itertools.pairwise(path):
        assert b in set(neighbours(obstacles, *a, connectivity)), f"illegal move {a} -> {b}"


@pytest.mark.slow
@pytest.mark.parametrize("connectivity", [4, 8])
def test_astar_and_fewest_turns_are_shortest_on_random_maps(connectivity):
    unreachable = 0
    for obstacles, start, goal in PROBLEMS:
        expected = shortest_length(obstacles, start, goal, connectivity)
        path = astar(obstacles, start, goal, connectivity)
        smooth = fewest_turns_path(obstacles, start, goal, connectivity)
        if expected is None:
            unreachable += 1
            assert path is None and smooth is None
            continue
        assert len(path) - 1 == expected
        assert len(smooth) - 1 == expected
        assert_valid_path(path, obstacles, start, goal, connectivity)
        assert_valid_path(smooth, obstacles, start, goal, connectivity)
        assert turns(smooth) <= turns(path)
        if turns(smooth) == turns(path):
            assert heading_change(smooth) <= heading_change(path) + 1e-9
    # The sample covers both outcomes.
    assert 50 <= unreachable <= NUM_MAPS - 50


def _padded(problems, connectivity):
    """Maps embedded in a MAX_SIDE square of obstacles (which no path can use), as arrays."""
    obs = np.ones((len(problems), MAX_SIDE, MAX_SIDE), bool)
    for i, (o, _, _) in enumerate(problems):
        obs[i, : o.shape[0], : o.shape[1]] = o
    starts = np.array([s for _, s, _ in problems], np.int32)
    goals = np.array([g for _, _, g in problems], np.int32)
    return obs, starts, goals


@pytest.mark.slow
@pytest.mark.parametrize("connectivity", [4, 8])
def test_distance_field_at_start_equals_astar_length(connectivity):
    import jax

    obs, starts, goals = _padded(PROBLEMS, connectivity)
    field = jax.jit(jax.vmap(lambda o, g: distance_field(o, g, connectivity)))(obs, goals)
    field = np.asarray(field)
    at_start = field[np.arange(len(PROBLEMS)), starts[:, 1], starts[:, 0]]
    for (o, s, g), d in zip(PROBLEMS, at_start, strict=True):
        path = astar(o, s, g, connectivity)
        assert d == (-1 if path is None else len(path) - 1)


@pytest.mark.slow
@pytest.mark.parametrize("connectivity", [4, 8])
def test_distance_field_vmapped_equals_per_map_calls(connectivity):
    import jax

    batch = [
        generate_map(seed, 7, 5, density=(0.2, 0.4), connectivity=connectivity) for seed in range(6)
    ]
    obs = np.stack([m.obstacles for m in batch])
    goals = np.array([m.goal for m in batch], np.int32)
    one_map = jax.jit(lambda o, g: distance_field(o, g, connectivity))
    batched = np.asarray(jax.jit(jax.vmap(one_map))(obs, goals))
    for i, m in enumerate(batch):
        single = np.asarray(one_map(m.obstacles, np.array(m.goal, np.int32)))
        np.testing.assert_array_equal(batched[i], single)
        # And each cell's value is its breadth-first distance to the goal.
        for y, x in np.ndindex(single.shape):
            bfs = shortest_length(m.obstacles, (x, y), m.goal, connectivity)
            assert single[y, x] == (-1 if bfs is None or m.obstacles[y, x] else bfs)


def _best_shortest_path_score(obstacles, start, goal, connectivity):
    """Brute force: the least (turns, heading change) over every shortest path."""
    total = shortest_length(obstacles, start, goal, connectivity)
    best = None

    def extend(path):
        nonlocal best
        if len(path) - 1 == total:
            if path[-1] == goal:
                score = (turns(path), round(heading_change(path) / (math.pi / 4)))
                best = score if best is None else min(best, score)
            return
        for nxt in neighbours(obstacles, *path[-1], connectivity):
            left = shortest_length(obstacles, nxt, goal, connectivity)
            if left is not None and len(path) + left == total:
                extend(path + [nxt])

    extend([start])
    return best


@pytest.mark.parametrize("connectivity", [4, 8])
def test_fewest_turns_matches_brute_force_on_small_maps(connectivity):
    checked = 0
    for obstacles, start, goal in random_problems(1, 300):
        if max(obstacles.shape) > 5:
            continue
        if shortest_length(obstacles, start, goal, connectivity) is None:
            continue
        smooth = fewest_turns_path(obstacles, start, goal, connectivity)
        score = (turns(smooth), round(heading_change(smooth) / (math.pi / 4)))
        assert score == _best_shortest_path_score(obstacles, start, goal, connectivity)
        checked += 1
    assert checked >= 20


def test_fewest_turns_prefers_the_straight_detour_to_the_staircase():
    open_map = np.zeros((4, 4), bool)
    smooth = fewest_turns_path(open_map, (0, 0), (3, 3))
    assert len(smooth) - 1 == 6 and turns(smooth) == 1
    assert heading_change(smooth) == pytest.approx(math.pi / 2)


def test_planners_are_deterministic():
    m = paper_map()
    assert astar(m.obstacles, m.start, m.goal) == astar(m.obstacles.copy(), m.start, m.goal)
    a = fewest_turns_path(m.obstacles, m.start, m.goal)
    assert a == fewest_turns_path(m.obstacles.copy(), m.start, m.goal)


def test_start_equals_goal_and_blocked_cells():
    obs = np.zeros((3, 3), bool)
    obs[1, 1] = True
    assert astar(obs, (0, 0), (0, 0)) == [(0, 0)]
    assert fewest_turns_path(obs, (0, 0), (0, 0)) == [(0, 0)]
    assert astar(obs, (0, 0), (1, 1)) is None
    assert fewest_turns_path(obs, (1, 1), (0, 0)) is None
    result = potential_field_path(obs, (0, 0), (1, 1))
    assert not result.reached_goal and result.reason == "blocked" and result.path == []


def test_diagonals_never_cut_a_blocked_corner():
    # A wall with a single blocked cell at (1, 0): (0, 0) -> (1, 1) would cut its corner.
    obs = np.zeros((2, 2), bool)
    obs[0, 1] = True
    assert astar(obs, (0, 0), (1, 1), 8) == [(0, 0), (0, 1), (1, 1)]
    both = np.array([[False, True], [True, False]])
    assert astar(both, (0, 0), (1, 1), 8) is None
    assert fewest_turns_path(both, (0, 0), (1, 1), 8) is None


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"connectivity": 6}, "connectivity"),
        ({"start": (5, 0)}, "start"),
        ({"goal": (0, -1)}, "goal"),
        ({"obstacles": np.zeros(4, bool)}, "obstacles"),
    ],
)
def test_bad_inputs_name_the_field(kwargs, field):
    args = {"obstacles": np.zeros((3, 3), bool), "start": (0, 0), "goal": (2, 2)}
    args.update(kwargs)
    for planner in (astar, fewest_turns_path, potential_field_path):
        with pytest.raises(ValueError, match=field):
            planner(**args)


# A U-shaped cup open towards the start: attraction pulls the robot in, the back wall stops it.
CUP = """
...........
...####....
......#....
S.....#...G
......#....
...####....
...........
"""


def _cup_map(connectivity=4):
    from gridnav.world.mapfiles import parse_ascii

    return parse_ascii(CUP, connectivity)


@pytest.mark.parametrize("connectivity", [4, 8])
def test_potential_field_reports_the_cup_trap_honestly(connectivity):
    m = _cup_map(connectivity)
    result = potential_field_path(m.obstacles, m.start, m.goal, connectivity)
    assert isinstance(result, PotentialFieldResult)
    assert result.reached_goal is False
    assert result.reason == LOCAL_MINIMUM
    assert result.path[0] == m.start and result.path[-1] != m.goal
    assert result.path[-1] == (5, 3)  # at the back wall, inside the cup
    assert_valid_path(result.path, m.obstacles, m.start, result.path[-1], connectivity)
    assert plan("potential_field", m) is None
    # The goal is reachable: the failure is the planner's, not the map's.
    assert astar(m.obstacles, m.start, m.goal, connectivity) is not None


def test_potential_field_without_strict_descent_oscillates_in_the_cup():
    m = _cup_map()
    result = potential_field_path(m.obstacles, m.start, m.goal, strict=False)
    assert result.reason == OSCILLATION and not result.reached_goal
    assert result.path[-1] in result.path[:-1]  # the repeated cell ends the walk


def test_potential_field_step_limit():
    obs = np.zeros((6, 6), bool)
    result = potential_field_path(obs, (0, 0), (5, 5), max_steps=3)
    assert result.reason == STEP_LIMIT and not result.reached_goal
    assert result.steps == 3 and len(result.path) == 4


@pytest.mark.parametrize("connectivity", [4, 8])
def test_potential_field_succeeds_on_an_open_map(connectivity):
    obs = np.zeros((8, 10), bool)
    result = potential_field_path(obs, (0, 0), (9, 7), connectivity)
    assert result.reached_goal and result.reason == REACHED_GOAL
    assert_valid_path(result.path, obs, (0, 0), (9, 7), connectivity)
    assert path_length(result.path) == shortest_length(obs, (0, 0), (9, 7), connectivity)


def test_potential_field_never_claims_a_false_success():
    for obstacles, start, goal in PROBLEMS[:300]:
        for strict in (True, False):
            result = potential_field_path(obstacles, start, goal, strict=strict)
            assert result.reason in PF_REASONS
            assert result.reached_goal == (result.reason == REACHED_GOAL)
            assert result.reached_goal == (bool(result.path) and result.path[-1] == goal)
            if result.path:
                end = result.path[-1]
                assert_valid_path(result.path, obstacles, start, end, 4)


@pytest.mark.parametrize(
    "bad",
    [
        {"attraction": 0},
        {"repulsion": -1.0},
        {"influence_radius": math.nan},
        {"max_steps": -1},
        {"strict": 1},
    ],
)
def test_potential_field_rejects_bad_settings(bad):
    name = next(iter(bad))
    with pytest.raises(ValueError, match=name):
        potential_field_path(np.zeros((3, 3), bool), (0, 0), (2, 2), **bad)


def test_plan_dispatches_on_a_grid_map():
    m = paper_map()
    assert plan("astar", m) == astar(m.obstacles, m.start, m.goal, m.connectivity)
    assert plan("fewest_turns", m) == fewest_turns_path(m.obstacles, m.start, m.goal)
    open_map = GridMap(np.zeros((5, 5), bool), (0, 0), (4, 4), 8)
    assert plan("potential_field", open_map) == [(i, i) for i in range(5)]
    with pytest.raises(ValueError, match="name"):
        plan("dwa", m)
