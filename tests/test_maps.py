"""gridnav.world.maps: the seeded generator, the paper's map, GridMap validation, search."""

from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gridnav.world.maps import (
    MAX_SIZE,
    PAPER_SEED,
    GridMap,
    generate_map,
    neighbours,
    paper_map,
    shortest_length,
)

# The paper map as generated today (top line = highest y). If this changes, every stored result
# that says "paper map" changes meaning: bump it only on purpose.
PAPER_ROWS = [
    "....#...#G",
    "...#.##...",
    "....#.....",
    "..........",
    ".........#",
    "..........",
    "..........",
    "........##",
    "....#....#",
    "S.......##",
]


def reference_length(obstacles, start, goal, connectivity=4):
    """Plain BFS over `neighbours`, to check the optimised `shortest_length` against."""
    seen = {tuple(start): 0}
    queue = deque([tuple(start)])
    while queue:
        cell = queue.popleft()
        if cell == tuple(goal):
            return seen[cell]
        for nxt in neighbours(obstacles, *cell, connectivity):
            if nxt not in seen:
                seen[nxt] = seen[cell] + 1
                queue.append(nxt)
    return None


def rows_of(grid_map):
    chars = np.where(grid_map.obstacles, "#", ".").astype("<U1")
    chars[grid_map.start[1], grid_map.start[0]] = "S"
    chars[grid_map.goal[1], grid_map.goal[0]] = "G"
    return ["".join(row) for row in chars[::-1]]


# --- the paper's map ---------------------------------------------------------------------------


def test_an_ascii_map_s_top_line_is_its_highest_row():
    """The text reads as drawn: the top line is the highest y, x runs to the right, and the
    obstacle array is indexed [y, x] with row 0 at the bottom (gridnav.world.actions)."""
    from conftest import LAYOUT_4X3

    from gridnav.world.mapfiles import format_ascii, parse_ascii

    # ..#G   y = 2
    # .#..   y = 1
    # S...   y = 0
    m = parse_ascii(LAYOUT_4X3)
    assert (m.width, m.height) == (4, 3)
    assert m.start == (0, 0) and m.goal == (3, 2)
    want = np.zeros((3, 4), bool)
    want[1, 1] = want[2, 2] = True  # obstacles (1, 1) and (2, 2)
    np.testing.assert_array_equal(m.obstacles, want)
    assert m.optimal_length == 5  # (0,0) (1,0) (2,0) (3,0) (3,1) (3,2)
    assert format_ascii(m) == LAYOUT_4X3


def test_paper_map_shape_start_goal_seed():
    m = paper_map()
    assert (m.width, m.height) == (10, 10)
    assert m.start == (0, 0) and m.goal == (9, 9)
    assert m.name == "paper"
    assert m == generate_map(PAPER_SEED, 10, 10)
    assert m.optimal_length == 18


def test_paper_map_snapshot():
    assert rows_of(paper_map()) == PAPER_ROWS


def test_paper_map_obstacle_count_in_default_density_range():
    free = 10 * 10 - 2
    assert round(0.10 * free) <= paper_map().num_obstacles <= round(0.25 * free)


def test_paper_map_same_layout_for_both_connectivities():
    # Without corner cutting, 8-connected reachability equals 4-connected reachability, so the
    # generator accepts the same first draw.
    m4, m8 = paper_map(4), paper_map(8)
    assert np.array_equal(m4.obstacles, m8.obstacles)
    assert m8.connectivity == 8
    assert m8.optimal_length <= m4.optimal_length


# --- the generator -----------------------------------------------------------------------------


def test_same_seed_same_map():
    a = generate_map(7, 15, 12)
    b = generate_map(7, 15, 12)
    assert a == b and a is not b


def test_different_seeds_different_maps():
    maps = [generate_map(seed, 10, 10) for seed in range(20)]
    layouts = {m.obstacles.tobytes() for m in maps}
    assert len(layouts) == 20


@pytest.mark.parametrize("seed", range(40))
def test_generated_maps_solvable_and_keep_start_goal_free(seed):
    m = generate_map(seed, 8, 9, density=(0.3, 0.45), start=(3, 4), goal=(7, 0))
    assert m.start == (3, 4) and m.goal == (7, 0)
    assert not m.obstacles[4, 3] and not m.obstacles[0, 7]
    assert reference_length(m.obstacles, m.start, m.goal) == m.optimal_length


def test_fixed_count():
    for seed in range(10):
        assert generate_map(seed, 10, 10, count=17).num_obstacles == 17
    assert generate_map(0, 10, 10, count=0).num_obstacles == 0


def test_density_range_bounds_the_count():
    free = 12 * 12 - 2
    counts = {generate_map(s, 12, 12, density=(0.1, 0.2)).num_obstacles for s in range(40)}
    assert min(counts) >= round(0.1 * free) and max(counts) <= round(0.2 * free)
    assert len(counts) > 1  # the count itself is random


def test_scalar_density_is_a_fixed_fraction():
    free = 10 * 10 - 2
    assert generate_map(3, density=0.2).num_obstacles == round(0.2 * free)
    assert generate_map(3, density=0.2) == generate_map(3, density=(0.2, 0.2))


def test_custom_start_goal_and_name():
    m = generate_map(1, 6, 4, start=(5, 0), goal=(0, 3), name="mine")
    assert (m.width, m.height, m.start, m.goal, m.name) == (6, 4, (5, 0), (0, 3), "mine")
    assert m.obstacles.shape == (4, 6)  # [H, W]


def test_bounded_retries_then_clear_error():
    # Every cell but start and goal blocked: never solvable (start and goal are not adjacent).
    with pytest.raises(ValueError, match=r"max_tries: no solvable 5x5 map .* in 3 tries"):
        generate_map(0, 5, 5, count=23, max_tries=3)


def test_largest_map():
    m = generate_map(0, MAX_SIZE, MAX_SIZE)
    assert (m.width, m.height) == (MAX_SIZE, MAX_SIZE)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"width": 1}, r"width: got 1, allowed an integer in \[2, 256\]"),
        ({"width": 257}, r"width: got 257, allowed an integer in \[2, 256\]"),
        ({"height": 0}, r"height: got 0, allowed an integer in \[2, 256\]"),
        ({"height": -3}, r"height: got -3, allowed"),
        ({"width": 2.5}, r"width: got 2.5, allowed an integer"),
        ({"width": True}, r"width: got True, allowed an integer"),
        ({"start": (0, 0), "goal": (0, 0)}, r"goal: got \(0, 0\), equal to start"),
        ({"start": (10, 0)}, r"start: got \(10, 0\), allowed a cell inside the 10x10 grid"),
        ({"goal": (0, -1)}, r"goal: got \(0, -1\), allowed a cell inside the 10x10 grid"),
        ({"start": (0.5, 0)}, r"start: got \(0.5, 0\), allowed a cell \(x, y\) of integers"),
        ({"start": "ab"}, r"start: got 'ab', allowed a cell"),
        ({"count": -1}, r"count: got -1, allowed an integer in \[0, 98\]"),
        ({"count": 99}, r"count: got 99, allowed an integer in \[0, 98\]"),
        ({"count": float("nan")}, r"count: got nan, allowed an integer in \[0, 98\]"),
        ({"count": 2.0}, r"count: got 2.0, allowed an integer"),
        ({"density": (-0.1, 0.2)}, r"density: got \(-0.1, 0.2\), allowed .*0 <= low <= high < 1"),
        ({"density": (0.1, 1.0)}, r"density: got \(0.1, 1.0\), allowed"),
        ({"density": (0.3, 0.1)}, r"density: got \(0.3, 0.1\), allowed .*low <= high"),
        ({"density": (float("nan"), 0.2)}, r"density: got \(nan, 0.2\), allowed"),
        ({"density": float("nan")}, r"density: got \(nan, nan\), allowed"),
        ({"density": -0.5}, r"density: got \(-0.5, -0.5\), allowed"),
        ({"density": "0.2"}, r"density: got '0.2', allowed a fraction"),
        ({"density": (0.1, 0.2, 0.3)}, r"density: got \(0.1, 0.2, 0.3\), allowed"),
        ({"seed": -1}, r"seed: got -1, allowed an integer >= 0"),
        ({"seed": 1.5}, r"seed: got 1.5, allowed an integer >= 0"),
        ({"max_tries": 0}, r"max_tries: got 0, allowed an integer >= 1"),
        ({"connectivity": 6}, r"connectivity: got 6, allowed 4 or 8"),
        ({"connectivity": 4.0}, r"connectivity: got 4.0, allowed 4 or 8"),
        ({"name": 3}, r"name: got 3, allowed a string"),
    ],
)
def test_generator_bad_input(kwargs, match):
    kwargs = {"seed": 0, **kwargs}
    with pytest.raises(ValueError, match=match):
        generate_map(**kwargs)


# --- GridMap -----------------------------------------------------------------------------------


def corridor():
    obstacles = np.zeros((3, 4), dtype=bool)
    obstacles[1, :3] = True  # a wall along y = 1 with a gap at x = 3
    return obstacles


def test_explicit_map_fields_and_properties():
    m = GridMap(corridor(), (0, 0), (0, 2), name="wall")
    assert (m.width, m.height, m.num_obstacles) == (4, 3, 3)
    assert m.optimal_length == 3 + 2 + 3  # right 3, up 2, left 3
    assert m.is_free(3, 1) and not m.is_free(0, 1) and not m.is_free(4, 0) and not m.is_free(0, -1)


def test_obstacles_are_a_read_only_copy():
    obstacles = corridor()
    m = GridMap(obstacles, (0, 0), (0, 2))
    obstacles[0, 1] = True
    assert not m.obstacles[0, 1]
    with pytest.raises(ValueError):
        m.obstacles[0, 1] = True


def test_equality_and_hash():
    a = GridMap(corridor(), (0, 0), (0, 2), name="a")
    b = GridMap(corridor().astype(int), (0, 0), (0, 2), name="b")
    assert a == b and hash(a) == hash(b)
    assert a != GridMap(corridor(), (0, 0), (0, 2), connectivity=8)
    assert a != GridMap(corridor(), (0, 0), (1, 2))


@pytest.mark.parametrize(
    "obstacles, start, goal, kwargs, match",
    [
        (corridor(), (0, 0), (0, 0), {}, r"goal: got \(0, 0\), equal to start"),
        (corridor(), (0, 1), (0, 2), {}, r"start: got \(0, 1\), which is an obstacle"),
        (corridor(), (0, 0), (1, 1), {}, r"goal: got \(1, 1\), which is an obstacle"),
        (corridor(), (4, 0), (0, 2), {}, r"start: got \(4, 0\), allowed a cell inside the 4x3"),
        (corridor(), (0, 0), (0, 3), {}, r"goal: got \(0, 3\), allowed a cell inside the 4x3"),
        (corridor(), (True, 0), (0, 2), {}, r"start: got \(True, 0\), allowed a cell"),
        (np.ones((3, 4), bool), (0, 0), (0, 2), {}, r"start: got \(0, 0\), which is an obstacle"),
        (np.zeros(5, bool), (0, 0), (1, 0), {}, r"obstacles: got an array of shape \(5,\)"),
        (np.full((3, 3), 2), (0, 0), (1, 0), {}, r"obstacles: got values other than 0/1"),
        (np.zeros((1, 5), bool), (0, 0), (1, 0), {}, r"height: got 1, allowed an integer in"),
        (np.zeros((3, 257), bool), (0, 0), (1, 0), {}, r"width: got 257, allowed an integer in"),
        (corridor(), (0, 0), (0, 2), {"connectivity": 5}, r"connectivity: got 5, allowed 4 or 8"),
        (corridor(), (0, 0), (0, 2), {"name": None}, r"name: got None, allowed a string"),
    ],
)
def test_gridmap_bad_input(obstacles, start, goal, kwargs, match):
    with pytest.raises(ValueError, match=match):
        GridMap(obstacles, start, goal, **kwargs)


def test_explicit_map_with_no_path():
    obstacles = corridor()
    obstacles[1, 3] = True  # close the gap
    with pytest.raises(ValueError, match=r"obstacles: no 4-connected path from start \(0, 0\)"):
        GridMap(obstacles, (0, 0), (0, 2))


def test_numpy_integer_cells_accepted():
    m = GridMap(corridor(), np.array([0, 0]), (np.int64(0), np.int32(2)))
    assert m.start == (0, 0) and m.goal == (0, 2)
    assert all(type(c) is int for c in m.start + m.goal)


# --- search ------------------------------------------------------------------------------------


def test_shortest_length_open_grid():
    empty = np.zeros((10, 10), dtype=bool)
    assert shortest_length(empty, (0, 0), (9, 9)) == 18
    assert shortest_length(empty, (0, 0), (9, 9), 8) == 9
    assert shortest_length(empty, (4, 4), (4, 4)) == 0


def test_shortest_length_unreachable_and_outside():
    walled = np.zeros((3, 3), dtype=bool)
    walled[:, 1] = True
    assert shortest_length(walled, (0, 0), (2, 2)) is None
    assert shortest_length(walled, (0, 0), (2, 2), 8) is None
    assert shortest_length(walled, (0, 0), (3, 0)) is None
    assert shortest_length(walled, (0, 0), (1, 1)) is None  # goal on an obstacle


def test_diagonal_never_cuts_a_corner():
    obstacles = np.array([[False, True], [False, False]])  # (1, 0) blocked
    assert set(neighbours(obstacles, 0, 0, 8)) == {(0, 1)}
    assert shortest_length(obstacles, (0, 0), (1, 1), 8) == 2
    obstacles = np.zeros((2, 2), dtype=bool)
    assert set(neighbours(obstacles, 0, 0, 8)) == {(0, 1), (1, 0), (1, 1)}
    assert shortest_length(obstacles, (0, 0), (1, 1), 8) == 1


def test_shortest_length_bad_connectivity():
    with pytest.raises(ValueError, match="connectivity: got 3, allowed 4 or 8"):
        shortest_length(np.zeros((2, 2), bool), (0, 0), (1, 1), 3)


@settings(derandomize=True, deadline=None, max_examples=150)
@given(
    grid=st.integers(2, 9).flatmap(
        lambda w: st.integers(2, 9).flatmap(
            lambda h: st.lists(st.booleans(), min_size=w * h, max_size=w * h).map(
                lambda cells: np.array(cells, dtype=bool).reshape(h, w)
            )
        )
    ),
    connectivity=st.sampled_from([4, 8]),
    data=st.data(),
)
def test_shortest_length_matches_reference_bfs(grid, connectivity, data):
    h, w = grid.shape
    start = (data.draw(st.integers(0, w - 1)), data.draw(st.integers(0, h - 1)))
    goal = (data.draw(st.integers(0, w - 1)), data.draw(st.integers(0, h - 1)))
    grid[start[1], start[0]] = False
    expected = reference_length(grid, start, goal, connectivity)
    assert shortest_length(grid, start, goal, connectivity) == expected
