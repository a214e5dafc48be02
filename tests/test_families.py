"""gridnav.world.families: every family seeded, solvable and shaped as it says, at the suite's
sizes (10x10, 20x20) over many seeds, plus the sizes at the edges; bad arguments refused."""

from __future__ import annotations

import subprocess
import sys
from collections import deque

import numpy as np
import pytest

from gridnav.world.families import FAMILIES, MAX_DENSITY, make_family
from gridnav.world.maps import neighbours

SEEDS = range(40)
SUITE_SIZES = (10, 20)
# (family, params) pairs the suite draws from.
CASES = [
    ("random", {"density": 0.1}),
    ("random", {"density": 0.2}),
    ("random", {"density": 0.3}),
    ("maze", {}),
    ("rooms", {}),
    ("rooms", {"extra": 1.0}),
    ("trap", {}),
]
EDGE_SIZES = (6, 7, 11, 64, (6, 64), (64, 6), (10, 11), (11, 10), (13, 8))


def case_id(case):
    family, params = case
    return "-".join([family, *(f"{k}{v}" for k, v in params.items())])


def manhattan(a, b) -> int:
    return abs(a[0] - b[0]) + abs(a[1] - b[1])


def free_component(obstacles, start) -> set:
    """The free cells 4-connected to ``start`` (plain BFS)."""
    seen, queue = {tuple(start)}, deque([tuple(start)])
    while queue:
        for nxt in neighbours(obstacles, *queue.popleft()):
            if nxt not in seen:
                seen.add(nxt)
                queue.append(nxt)
    return seen


def check_map(m, width, height):
    assert m.obstacles.shape == (height, width)
    assert not m.obstacles[m.start[1], m.start[0]]
    assert not m.obstacles[m.goal[1], m.goal[0]]
    assert isinstance(m.optimal_length, int)
    assert m.optimal_length >= manhattan(m.start, m.goal)


# --- every family: solvable, deterministic, named ------------------------------------------------


@pytest.mark.parametrize("size", SUITE_SIZES)
@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_solvable_over_many_seeds(case, size):
    family, params = case
    for seed in SEEDS:
        check_map(make_family(family, size, seed, **params), size, size)


@pytest.mark.parametrize("size", EDGE_SIZES, ids=str)
@pytest.mark.parametrize("family", FAMILIES)
def test_solvable_at_edge_sizes(family, size):
    width, height = (size, size) if isinstance(size, int) else size
    for seed in range(5):
        m = make_family(family, size, seed)
        check_map(m, width, height)
        assert m.name.startswith(f"{family}-{width}x{height}-") and m.name.endswith(f"-s{seed}")


@pytest.mark.parametrize("size", SUITE_SIZES)
@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_seeded_and_deterministic(case, size):
    family, params = case
    maps = [make_family(family, size, seed, **params) for seed in SEEDS]
    again = [make_family(family, size, seed, **params) for seed in SEEDS]
    assert all(np.array_equal(a.obstacles, b.obstacles) for a, b in zip(maps, again, strict=True))
    assert [m.name for m in maps] == [m.name for m in again]
    differ = sum(
        not np.array_equal(a.obstacles, b.obstacles) for a, b in zip(maps, maps[1:], strict=False)
    )
    assert differ >= 0.9 * (len(maps) - 1), f"only {differ} of {len(maps) - 1} neighbours differ"
    # trap at 10x10 has 108 layouts, so 40 seeds repeat a few of them
    assert len({m.obstacles.tobytes() for m in maps}) >= 0.75 * len(maps)


def test_names_encode_family_size_params_and_seed():
    assert make_family("maze", 10, 3).name == "maze-10x10-s3"
    assert make_family("random", 10, 3).name == "random-10x10-d0.2-s3"
    assert make_family("random", 20, 0, density=0.1).name == "random-20x20-d0.1-s0"
    assert make_family("random", 10, 3, density=0).name == "random-10x10-d0-s3"
    assert make_family("rooms", 20, 3).name == "rooms-20x20-r3x3-e0-s3"
    assert make_family("rooms", (20, 10), 1, rooms=(4, 2), extra=1).name == "rooms-20x10-r4x2-e1-s1"
    assert make_family("rooms", 10, 2, extra=0.5).name == "rooms-10x10-r2x2-e0.5-s2"
    assert make_family("trap", 20, 3).name == "trap-20x20-s3"
    assert make_family("maze", (12, 8), 0).name == "maze-12x8-s0"


@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_connectivity_never_changes_the_layout(case):
    family, params = case
    for seed in range(5):
        four = make_family(family, 10, seed, **params)
        eight = make_family(family, 10, seed, connectivity=8, **params)
        assert (four.connectivity, eight.connectivity) == (4, 8)
        assert np.array_equal(four.obstacles, eight.obstacles)
        assert (four.start, four.goal, four.name) == (eight.start, eight.goal, eight.name)


def test_start_lower_left_goal_upper_right_except_trap():
    for family in ("random", "maze", "rooms"):
        m = make_family(family, (12, 9), 4)
        assert (m.start, m.goal) == ((0, 0), (11, 8))
    m = make_family("trap", (12, 9), 4)
    assert (m.start, m.goal) == ((0, 4), (11, 4))


# --- random --------------------------------------------------------------------------------------


@pytest.mark.parametrize("size", [*SUITE_SIZES, 6, (7, 13)], ids=str)
@pytest.mark.parametrize("density", [0.0, 0.1, 0.2, 0.3, MAX_DENSITY])
def test_random_density_is_exact(density, size):
    width, height = (size, size) if isinstance(size, int) else size
    expected = round(density * (width * height - 2))
    for seed in range(10):
        m = make_family("random", size, seed, density=density)
        assert m.num_obstacles == expected
        check_map(m, width, height)


# --- maze ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("size", [*SUITE_SIZES, *EDGE_SIZES], ids=str)
def test_maze_is_a_tree_of_corridors(size):
    for seed in range(10 if size in SUITE_SIZES else 3):
        m = make_family("maze", size, seed)
        obs = m.obstacles
        free = int((~obs).sum())
        # connected: every free cell reachable from the start
        assert len(free_component(obs, m.start)) == free
        # a tree: free cells minus one 4-adjacencies between free cells (no loop anywhere)
        edges = int((~obs[:, 1:] & ~obs[:, :-1]).sum() + (~obs[1:, :] & ~obs[:-1, :]).sum())
        assert edges == free - 1
        # corridors one cell wide: no 2x2 block is all free
        blocks = ~obs[1:, 1:] & ~obs[1:, :-1] & ~obs[:-1, 1:] & ~obs[:-1, :-1]
        assert not blocks.any()
        # walls at odd (x, y) (but the goal corner when both sides are even), passages at even
        h, w = obs.shape
        odd = obs[1::2, 1::2].copy()
        if w % 2 == 0 and h % 2 == 0:
            assert not odd[-1, -1] and m.goal == (w - 1, h - 1)
            odd[-1, -1] = True
        assert odd.all()
        assert not obs[0 : h - (h % 2 == 0) : 2, 0 : w - (w % 2 == 0) : 2].any()


def test_maze_is_long():
    """A perfect maze's start-goal path is far longer than the open grid's."""
    lengths = [make_family("maze", 20, seed).optimal_length for seed in SEEDS]
    assert min(lengths) > 38 and np.mean(lengths) > 60


# --- rooms ---------------------------------------------------------------------------------------


def wall_lines(obstacles) -> tuple[list[int], list[int]]:
    """Wall columns and wall rows: lines at least half blocked (a room's inside has obstacles
    only where a wall line crosses it)."""
    h, w = obstacles.shape
    cols = [x for x in range(w) if obstacles[:, x].sum() > h // 2]
    rows = [y for y in range(h) if obstacles[y, :].sum() > w // 2]
    return cols, rows


def segments(extent: int, cuts: list[int]) -> list[range]:
    """The runs of cells along one axis between the cuts (wall crossings) and the border."""
    bounds = [-1, *cuts, extent]
    return [range(a + 1, b) for a, b in zip(bounds, bounds[1:], strict=False)]


def doors_of(m) -> dict:
    """Door cells per wall segment between two adjacent rooms: {(kind, line, k): [cells]}."""
    obs = m.obstacles
    h, w = obs.shape
    cols, rows = wall_lines(obs)
    found = {}
    for x in cols:
        for k, run in enumerate(segments(h, rows)):
            found[("col", x, k)] = [(x, y) for y in run if not obs[y, x]]
    for y in rows:
        for k, run in enumerate(segments(w, cols)):
            found[("row", y, k)] = [(x, y) for x in run if not obs[y, x]]
    return found


@pytest.mark.parametrize("size,rooms", [(10, (2, 2)), (20, (3, 3)), ((20, 10), (4, 2))], ids=str)
def test_rooms_have_walls_with_doors(size, rooms):
    width, height = (size, size) if isinstance(size, int) else size
    nx, ny = rooms
    for seed in range(20):
        tree = make_family("rooms", size, seed, rooms=rooms)
        full = make_family("rooms", size, seed, rooms=rooms, extra=1)
        for m in (tree, full):
            obs = m.obstacles
            cols, rows = wall_lines(obs)
            assert (len(cols), len(rows)) == (nx - 1, ny - 1)
            # rooms at least 2 cells wide; their insides free; wall crossings blocked
            for extent, cuts in ((width, cols), (height, rows)):
                assert all(len(run) >= 2 for run in segments(extent, cuts))
            inside = np.ones_like(obs)
            inside[:, cols] = False
            inside[rows, :] = False
            assert not obs[inside].any()
            assert obs[np.ix_(rows, cols)].all()
            assert len(free_component(obs, m.start)) == int((~obs).sum())  # all rooms connected
        doors, all_doors = doors_of(tree), doors_of(full)
        assert len(doors) == nx * (ny - 1) + ny * (nx - 1)  # one segment per adjacent pair
        assert all(len(cells) <= 1 for cells in doors.values())
        assert sum(len(cells) for cells in doors.values()) == nx * ny - 1  # a spanning tree
        assert all(len(cells) == 1 for cells in all_doors.values())  # extra=1: every wall
        assert all(set(doors[k]) <= set(all_doors[k]) for k in doors)  # extra only adds doors


def test_rooms_extra_opens_that_fraction_of_the_other_walls():
    # 20x20 in 3x3 rooms: 12 walls, 8 in the tree, 4 others; extra=0.5 opens 2 of them.
    for seed in range(10):
        m = make_family("rooms", 20, seed, extra=0.5)
        assert sum(len(c) for c in doors_of(m).values()) == 8 + 2
    assert make_family("rooms", 10, 0).name == "rooms-10x10-r2x2-e0-s0"
    assert make_family("rooms", 64, 0).name == "rooms-64x64-r9x9-e0-s0"


# --- trap ----------------------------------------------------------------------------------------


def greedy_descent_ends(obstacles, start, goal) -> set:
    """Where greedy descent on the Manhattan distance to the goal can stop, over every
    tie-breaking rule: the cells reachable from ``start`` by moves that each lower the distance
    and from which no such move is left."""
    ends, seen, stack = set(), {start}, [start]
    while stack:
        cell = stack.pop()
        d = manhattan(cell, goal)
        better = [n for n in neighbours(obstacles, *cell) if manhattan(n, goal) < d]
        if not better:
            ends.add(cell)
        for n in better:
            if n not in seen:
                seen.add(n)
                stack.append(n)
    return ends


@pytest.mark.parametrize("size", [*SUITE_SIZES, 6, (64, 9), (9, 64)], ids=str)
def test_trap_catches_greedy_descent_and_astar_goes_around(size):
    from gridnav.world.planners import astar, potential_field_path

    for seed in SEEDS if size in SUITE_SIZES else range(10):
        m = make_family("trap", size, seed)
        obs = m.obstacles
        h, w = obs.shape
        assert m.start == (0, h // 2) and m.goal == (w - 1, h // 2)
        (x, y), *more = greedy_descent_ends(obs, m.start, m.goal)
        assert not more and (x, y) != m.goal
        # stuck inside the U: its bottom to the right, an arm above and one below
        assert obs[y, x + 1] and obs[y + 1 :, x].any() and obs[:y, x].any()
        assert obs[y + 1 :, x + 1].any() and obs[:y, x + 1].any()
        # the border ring is free, so the goal is reachable around the U
        assert not (obs[0, :].any() or obs[-1, :].any() or obs[:, 0].any() or obs[:, -1].any())
        path = astar(obs, m.start, m.goal)
        assert path is not None and path[-1] == m.goal and len(path) - 1 == m.optimal_length
        assert m.optimal_length > manhattan(m.start, m.goal)  # a real detour
        for connectivity in (4, 8):
            stuck = potential_field_path(obs, m.start, m.goal, connectivity, repulsion=0.0)
            assert not stuck.reached_goal and stuck.reason == "local_minimum"
            assert stuck.path[-1] == (x, y)


# --- bad arguments -------------------------------------------------------------------------------

SIZE_RULE = "allowed an integer in [6, 64] or a pair (width, height) of such integers"
ROOMS_10 = (
    "allowed a count or a pair (nx, ny) with 1 <= nx <= 3, 1 <= ny <= 3 (rooms at least 2 "
    "cells wide) and at least 2 rooms"
)
BAD = [
    (
        ("maz", 10, 0),
        {},
        "family: got 'maz', allowed one of random, maze, rooms, trap (did you mean 'maze'?)",
    ),
    (
        ("Rooms", 10, 0),
        {},
        "family: got 'Rooms', allowed one of random, maze, rooms, trap (did you mean 'rooms'?)",
    ),
    (("grid", 10, 0), {}, "family: got 'grid', allowed one of random, maze, rooms, trap"),
    ((None, 10, 0), {}, "family: got None, allowed one of random, maze, rooms, trap"),
    (("maze", 5, 0), {}, f"size: got 5, {SIZE_RULE}"),
    (("maze", 65, 0), {}, f"size: got 65, {SIZE_RULE}"),
    (("maze", (10, 5), 0), {}, f"size: got (10, 5), {SIZE_RULE}"),
    (("maze", (10,), 0), {}, f"size: got (10,), {SIZE_RULE}"),
    (("maze", 10.0, 0), {}, f"size: got 10.0, {SIZE_RULE}"),
    (("maze", True, 0), {}, f"size: got True, {SIZE_RULE}"),
    (("maze", "10x10", 0), {}, f"size: got '10x10', {SIZE_RULE}"),
    (("maze", 10, -1), {}, "seed: got -1, allowed an integer >= 0"),
    (("maze", 10, 1.5), {}, "seed: got 1.5, allowed an integer >= 0"),
    (("maze", 10, 0), {"connectivity": 6}, "connectivity: got 6, allowed 4 or 8"),
    (
        ("random", 10, 0),
        {"density": 0.5},
        f"density: got 0.5, allowed a finite number in [0, {MAX_DENSITY}]",
    ),
    (
        ("random", 10, 0),
        {"density": "0.2"},
        f"density: got '0.2', allowed a finite number in [0, {MAX_DENSITY}]",
    ),
    (
        ("random", 10, 0),
        {"densty": 0.2},
        "densty: unknown parameter of family 'random' (did you mean 'density'?); allowed density",
    ),
    (
        ("maze", 10, 0),
        {"density": 0.2},
        "density: unknown parameter of family 'maze'; allowed none (it takes no parameters)",
    ),
    (
        ("rooms", 10, 0),
        {"room": 2},
        "room: unknown parameter of family 'rooms' (did you mean 'rooms'?); allowed rooms, extra",
    ),
    (("rooms", 10, 0), {"rooms": (1, 1)}, f"rooms: got (1, 1), {ROOMS_10}"),
    (("rooms", 10, 0), {"rooms": 4}, f"rooms: got 4, {ROOMS_10}"),
    (("rooms", 10, 0), {"rooms": "2x2"}, f"rooms: got '2x2', {ROOMS_10}"),
    (("rooms", 10, 0), {"rooms": (2, 0)}, f"rooms: got (2, 0), {ROOMS_10}"),
    (("rooms", 10, 0), {"extra": 1.5}, "extra: got 1.5, allowed a finite number in [0, 1]"),
]


@pytest.mark.parametrize("args,params,message", BAD, ids=[m.split(":")[0] for _, _, m in BAD])
def test_bad_arguments_get_one_exact_line(args, params, message):
    with pytest.raises(ValueError) as err:
        make_family(*args, **params)
    assert str(err.value) == message
    assert "\n" not in str(err.value)


def test_import_stays_light():
    code = "import sys, gridnav.world.families; print('jax' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
