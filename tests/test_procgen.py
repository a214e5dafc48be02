"""gridnav.world.procgen: maps drawn on device.

Every family at every size is solvable (checked on the host, independently of the on-device
BFS), its start and goal free and inside the map, the canvas beyond the map blocked; a seed
always gives the same map and different seeds different maps; the on-device generators draw
from the same distribution as the NumPy reference (``gridnav.world.families``): obstacle
density and shortest-path length, with two-sample tests that a wrong generator fails (negative
controls); training seeds never reach the held-out range, the trainer's map stream included.

Compiling a draw is the expensive part (seconds per family and placement). Every draw here
has one shape (:data:`N` maps on a :data:`CANVAS` canvas), so each (family, placement) of the
jitted ``procgen.draw`` compiles once, shared with ``test_navworld.py`` and the trainer's map
stream when they run in one process.
"""

from __future__ import annotations

import functools
from collections import deque

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from gridnav.agents import navigator
from gridnav.world import families, procgen
from gridnav.world.maps import neighbours, shortest_length
from gridnav.world.planners import astar

N = 200
"""Maps per draw (every draw in this file has this many)."""
CANVAS = 32
"""The canvas of every draw: the largest size."""
SIZES = (8, 10, 13, 20, 32)
ALPHA = 1e-3
"""Significance level of each two-sample test."""
DENSITY_TOL = 0.01
"""Largest allowed difference of the mean obstacle fraction."""
STAT_DENSITY = {"random": 0.3}
"""Layout parameter of the statistics draws (random at 0.3: its path lengths vary)."""

_draw = procgen.draw  # jitted itself: family, canvas and placement static
if not hasattr(_draw, "lower"):  # one program per (family, placement), never op by op
    _draw = jax.jit(_draw, static_argnames=("family", "canvas", "placement"))


def draw(family, seeds, sizes, placement="family", density=0.2, extra=0.0) -> procgen.MapBatch:
    """``N`` maps as host arrays; ``sizes`` i32[N] (square) or i32[N, 2]."""
    seeds = np.asarray(seeds, np.uint32)
    sizes = np.asarray(sizes, np.int32)
    if sizes.ndim == 1:
        sizes = np.stack([sizes, sizes], -1)
    assert seeds.shape == (N,) and sizes.shape == (N, 2)
    batch = _draw(
        jnp.asarray(seeds),
        family,
        jnp.asarray(sizes),
        CANVAS,
        placement,
        jnp.full(N, density, jnp.float32),
        jnp.full(N, extra, jnp.float32),
    )
    return jax.tree.map(np.asarray, batch)


GRID_SEEDS = 10_000 + np.arange(N)
GRID_SIZES = np.array([SIZES[i % len(SIZES)] for i in range(N)])


@functools.cache
def grid(family: str, placement: str) -> procgen.MapBatch:
    """N maps of ``family``, the sizes of :data:`SIZES` in turn (N / 5 of each)."""
    return draw(family, GRID_SEEDS, GRID_SIZES, placement)


def bfs(obstacles, start) -> dict:
    """Moves from ``start`` to every free cell 4-connected to it (plain BFS)."""
    dist, queue = {tuple(start): 0}, deque([tuple(start)])
    while queue:
        cell = queue.popleft()
        for nxt in neighbours(obstacles, *cell):
            if nxt not in dist:
                dist[nxt] = dist[cell] + 1
                queue.append(nxt)
    return dist


def family_ends(family, w, h):
    """The family's own start and goal."""
    if family == "trap":
        return (0, h // 2), (w - 1, h // 2)
    return (0, 0), (w - 1, h - 1)


# --- every family at every size: solvable, inside its bounds ------------------------------------


# The random placement's draws are programs of their own (about 10 s of compiling each): slow.
PLACEMENTS = ["family", pytest.param("random", marks=pytest.mark.slow)]


@pytest.mark.parametrize("placement", PLACEMENTS)
@pytest.mark.parametrize("family", procgen.FAMILIES)
def test_every_map_is_solvable_with_start_and_goal_free_inside_and_the_rest_blocked(
    family, placement
):
    b = grid(family, placement)
    assert b.obstacles.shape == (N, CANVAS, CANVAS)
    assert (b.family == procgen.FAMILIES.index(family)).all()
    np.testing.assert_array_equal(b.seed, GRID_SEEDS)
    for i in range(N):
        w, h = (int(v) for v in b.size[i])
        assert w == h == GRID_SIZES[i]
        obstacles = b.obstacles[i]
        assert obstacles[h:, :].all() and obstacles[:, w:].all(), f"map {i}: open cell off the map"
        own = obstacles[:h, :w]
        start, goal = tuple(int(v) for v in b.start[i]), tuple(int(v) for v in b.goal[i])
        for cell in (start, goal):
            assert 0 <= cell[0] < w and 0 <= cell[1] < h, f"map {i}: {cell} outside {w}x{h}"
            assert not own[cell[1], cell[0]], f"map {i}: {cell} is an obstacle"
        assert start != goal
        optimal = int(b.optimal[i])
        assert optimal >= abs(start[0] - goal[0]) + abs(start[1] - goal[1]) > 0
        assert shortest_length(own, start, goal) == optimal, f"map {i}"
        m = procgen.to_grid_map(b, i)  # a GridMap checks solvability itself
        assert (m.width, m.height, m.start, m.goal) == (w, h, start, goal)
        np.testing.assert_array_equal(m.obstacles, own)
        assert m.optimal_length == optimal
        if i % 5 == 0:  # A* as a second, independent planner (every size, some seeds)
            path = astar(own, start, goal)
            assert len(path) - 1 == optimal
            assert all(not own[y, x] for x, y in path)
            hops = np.abs(np.diff(np.asarray(path), axis=0)).sum(1)
            assert (hops == 1).all()


@pytest.mark.parametrize("family", procgen.FAMILIES)
def test_the_family_placement_is_the_references_start_and_goal(family):
    b = grid(family, "family")
    for i in range(N):
        w, h = (int(v) for v in b.size[i])
        start, goal = family_ends(family, w, h)
        assert tuple(b.start[i]) == start and tuple(b.goal[i]) == goal


@pytest.mark.slow
@pytest.mark.parametrize("family", procgen.FAMILIES)
def test_random_placement_keeps_the_layout_and_draws_far_apart_connected_ends(family):
    fixed, moved = grid(family, "family"), grid(family, "random")
    np.testing.assert_array_equal(moved.obstacles, fixed.obstacles)  # same layout, same seed
    moved_start = 0
    for i in range(N):
        w, h = (int(v) for v in moved.size[i])
        own = moved.obstacles[i][:h, :w]
        start, goal = tuple(int(v) for v in moved.start[i]), tuple(int(v) for v in moved.goal[i])
        reach = bfs(own, family_ends(family, w, h)[0])
        assert start in reach and goal in reach, f"map {i}: an end off the start's component"
        from_start = bfs(own, start)
        far = (w + h) // 4
        assert max(from_start.values()) >= far  # such a goal exists on every map here...
        assert from_start[goal] == int(moved.optimal[i]) >= far  # ...so the goal is that far
        moved_start += start != family_ends(family, w, h)[0]
    assert moved_start >= 0.8 * N, "random placement hardly moves the start"


def test_a_random_map_has_exactly_its_share_of_obstacles():
    b = grid("random", "family")
    for i in range(N):
        w, h = (int(v) for v in b.size[i])
        assert b.obstacles[i][:h, :w].sum() == round(0.2 * (w * h - 2)), f"map {i}"


def test_a_maze_is_a_tree_of_free_cells():
    """A DFS maze's free cells form a spanning tree: connected, with one edge fewer than
    cells (an even side's one-cell dead ends add a cell and an edge each)."""
    b = grid("maze", "family")
    for i in range(N):
        w, h = (int(v) for v in b.size[i])
        own = b.obstacles[i][:h, :w]
        free = ~own
        edges = (free[:, 1:] & free[:, :-1]).sum() + (free[1:, :] & free[:-1, :]).sum()
        assert edges == free.sum() - 1, f"map {i}: {edges} edges for {free.sum()} free cells"
        assert len(bfs(own, (0, 0))) == free.sum(), f"map {i}: not connected"


def test_a_trap_is_one_u_off_the_border():
    """The U (two arms along rows, the bottom along a column) never touches the map's border,
    and the start and goal rows run between its arms, so the goal is reachable around it."""
    b = grid("trap", "family")
    for i in range(N):
        w, h = (int(v) for v in b.size[i])
        own = b.obstacles[i][:h, :w]
        assert not (own[0].any() or own[-1].any() or own[:, 0].any() or own[:, -1].any()), i
        ys, xs = np.nonzero(own)
        rows, cols = sorted(set(ys.tolist())), sorted(set(xs.tolist()))
        y_low, y_high, x_open, x_bottom = rows[0], rows[-1], cols[0], cols[-1]
        u = np.zeros_like(own)
        u[[y_low, y_high], x_open : x_bottom + 1] = True
        u[y_low : y_high + 1, x_bottom] = True
        np.testing.assert_array_equal(own, u, err_msg=f"map {i}")
        assert y_low < h // 2 < y_high


# --- seeds: the same map from the same seed, different maps from different seeds ----------------


@pytest.mark.parametrize("family", procgen.FAMILIES)
def test_the_same_seed_gives_the_same_map_wherever_it_sits_in_the_batch(family):
    first = grid(family, "family")
    again = draw(family, GRID_SEEDS, GRID_SIZES)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    flipped = draw(family, GRID_SEEDS[::-1], GRID_SIZES[::-1])
    for a, b in zip(first, flipped, strict=True):
        np.testing.assert_array_equal(a, b[::-1])


@pytest.mark.parametrize("family", procgen.FAMILIES)
def test_different_seeds_give_different_maps(family):
    b = grid(family, "family")
    # maze and random have far more layouts than draws: every map differs (13x13 and up);
    # rooms and trap have fewer (a trap is four numbers), so most differ
    least = 1.0 if family in ("maze", "random") else 0.75
    for size in (13, 20, 32):
        rows = np.flatnonzero(np.equal(GRID_SIZES, size))
        distinct = {b.obstacles[i].tobytes() for i in rows}
        assert len(distinct) >= least * len(rows), f"{size}: {len(distinct)} of {len(rows)}"
    # the seed's top bit counts: seed s and the held-out seed s + 2**31 are different maps
    high = draw(family, GRID_SEEDS + procgen.HELD_OUT_BASE, GRID_SIZES)
    rows = np.flatnonzero(GRID_SIZES >= 20)
    same = sum(np.array_equal(b.obstacles[i], high.obstacles[i]) for i in rows)
    assert same <= (1 - least) * len(rows) + 1


# --- statistics against the NumPy reference ------------------------------------------------------


def sample_stats(obstacles_list, lengths) -> tuple[np.ndarray, np.ndarray]:
    """(obstacle fraction f64[n], shortest-path length i64[n]) of maps of their own size."""
    return np.array([o.mean() for o in obstacles_list]), np.asarray(lengths, np.int64)


@functools.cache
def jax_sample(family: str, size: int, density: float = 0.2, extra: float = 0.0):
    seeds = 50_000 + 1_000 * size + np.arange(N)
    b = draw(family, seeds, np.full(N, size), "family", density, extra)
    return sample_stats([o[:size, :size] for o in b.obstacles], b.optimal)


def numpy_sample(family: str, size: int, make=None, **params):
    make = make or families.make_family
    maps = [make(family, size, 7_000 + seed, **params) for seed in range(N)]
    return sample_stats([m.obstacles for m in maps], [m.optimal_length for m in maps])


def differences(a, b) -> list[str]:
    """What tells sample ``a`` from sample ``b`` (each ``(density, length)``); [] if nothing.

    Density: the means within :data:`DENSITY_TOL`, and (unless both are one constant) the same
    distribution by Kolmogorov-Smirnov. Length: equal if both are constant, else the same
    distribution by Kolmogorov-Smirnov and by Mann-Whitney U, each at :data:`ALPHA`."""
    out = []
    (da, la), (db, lb) = a, b
    if abs(da.mean() - db.mean()) > DENSITY_TOL:
        out.append(f"density mean {da.mean():.4f} vs {db.mean():.4f}")
    if np.ptp(da) == np.ptp(db) == 0:
        if not np.isclose(da[0], db[0], rtol=0, atol=1e-12):
            out.append(f"density constant {da[0]:.4f} vs {db[0]:.4f}")
    elif (p := stats.ks_2samp(da, db).pvalue) < ALPHA:
        out.append(f"density KS p={p:.2g}")
    if np.ptp(la) == np.ptp(lb) == 0:
        if la[0] != lb[0]:
            out.append(f"length constant {la[0]} vs {lb[0]}")
    else:
        if (p := stats.ks_2samp(la, lb).pvalue) < ALPHA:
            out.append(f"length KS p={p:.2g} (means {la.mean():.2f} vs {lb.mean():.2f})")
        if (p := stats.mannwhitneyu(la, lb).pvalue) < ALPHA:
            out.append(f"length MWU p={p:.2g} (means {la.mean():.2f} vs {lb.mean():.2f})")
    return out


@pytest.mark.parametrize("size", (10, 20))
@pytest.mark.parametrize("family", procgen.FAMILIES)
def test_the_device_maps_match_the_numpy_reference_in_density_and_path_length(family, size):
    params = {"density": STAT_DENSITY[family]} if family in STAT_DENSITY else {}
    ours = jax_sample(family, size, **params)
    reference = numpy_sample(family, size, **params)
    assert differences(ours, reference) == []
    if family == "random":  # exact by construction, as in the reference
        assert np.ptp(ours[0]) == 0 and ours[0][0] == reference[0][0]


# Negative controls: generators that are wrong in one way each, which the same check must tell
# from the device maps (at 20x20, where every family's path length varies).


def _kruskal_carve(cols, rows, rng):
    """A maze of the same lattice by randomized Kruskal (not DFS): the same density, shorter
    and less winding solutions."""
    walls = np.ones((2 * rows - 1, 2 * cols - 1), dtype=bool)
    walls[::2, ::2] = False
    edges = [((i, j), (i + 1, j)) for j in range(rows) for i in range(cols - 1)]
    edges += [((i, j), (i, j + 1)) for j in range(rows - 1) for i in range(cols)]
    parent = {(i, j): (i, j) for j in range(rows) for i in range(cols)}

    def root(c):
        while parent[c] != c:
            c = parent[c]
        return c

    for e in rng.permutation(len(edges)):
        a, b = edges[e]
        ra, rb = root(a), root(b)
        if ra != rb:
            parent[ra] = rb
            walls[a[1] + b[1], a[0] + b[0]] = False
    return walls


def _narrow_trap_box(width, height, rng):
    """``families.trap_box`` with the arms' spread fixed at 1 (the U hugs the start row)."""
    row, depth = height // 2, max(2, width // 5)
    x_bottom = int(rng.integers(max(3, width // 2), width - 1))
    x_open = int(rng.integers(1, x_bottom - depth + 1))
    return x_open, x_bottom, int(rng.integers(1, row)), int(rng.integers(row + 1, height - 1))


def _iid_random(family, size, seed, density):
    """Obstacles independently with probability ``density`` (the mean right, the count not)."""
    rng = np.random.default_rng(seed)
    while True:
        obstacles = rng.random((size, size)) < density
        obstacles[0, 0] = obstacles[-1, -1] = False
        length = shortest_length(obstacles, (0, 0), (size - 1, size - 1))
        if length is not None:
            return type("M", (), {"obstacles": obstacles, "optimal_length": length})


CONTROLS = {
    # (family, density/extra of the device maps, how to draw the wrong reference, expected)
    "random-denser": ("random", {"density": 0.3}, {"density": 0.35}, "density"),
    "random-iid": ("random", {"density": 0.3}, {"density": 0.3, "make": _iid_random}, "density"),
    "random-sparser-length": ("random", {"density": 0.3}, {"density": 0.15}, "length"),
    "maze-kruskal": ("maze", {}, {"patch": ("_carve_maze", _kruskal_carve)}, "length"),
    "rooms-extra-doors": ("rooms", {}, {"extra": 0.5}, "length"),
    "trap-narrow": ("trap", {}, {"patch": ("trap_box", _narrow_trap_box)}, "length"),
}


@pytest.mark.parametrize("control", list(CONTROLS))
def test_the_statistics_check_tells_a_wrong_generator_apart(control, monkeypatch):
    family, ours_params, wrong, expected = CONTROLS[control]
    wrong = dict(wrong)
    if "patch" in wrong:
        monkeypatch.setattr(families, *wrong.pop("patch"))
    found = differences(jax_sample(family, 20, **ours_params), numpy_sample(family, 20, **wrong))
    assert found, f"{control}: the check did not tell the wrong generator apart"
    assert any(f.startswith(expected) for f in found), found
    if control == "maze-kruskal":  # the density alone cannot tell: only the path lengths do
        assert all(f.startswith("length") for f in found), found


# --- held-out seeds ------------------------------------------------------------------------------


@pytest.mark.slow
def test_training_seeds_stay_below_the_held_out_base_for_every_key():
    keys = jax.random.split(jax.random.key(3), 500)
    seeds = np.asarray(jax.jit(jax.vmap(lambda k: procgen.training_seeds(k, 400)))(keys))
    assert seeds.dtype == np.uint32 and seeds.shape == (500, 400)
    assert seeds.max() < procgen.HELD_OUT_BASE
    # not a degenerate mask: the seeds fill the training range
    assert seeds.max() > 0.99 * procgen.HELD_OUT_BASE and seeds.min() < 0.01 * procgen.HELD_OUT_BASE
    assert len(np.unique(seeds)) > 0.99 * seeds.size
    assert not np.array_equal(seeds[0], seeds[1])  # each key its own seeds
    for k in range(20):  # keys made from small integers too
        assert np.asarray(procgen.training_seeds(jax.random.key(k), 1000)).max() < 2**31


@pytest.mark.slow
@pytest.mark.parametrize("offset", (0, 1, 123_456, procgen.HELD_OUT_BASE - 1000))
def test_held_out_seeds_are_at_and_above_the_base_and_never_training_seeds(offset):
    held = np.asarray(procgen.held_out_seeds(1000, offset))
    assert held.dtype == np.uint32
    np.testing.assert_array_equal(
        held.astype(np.int64), procgen.HELD_OUT_BASE + offset + np.arange(1000)
    )
    assert held.min() >= procgen.HELD_OUT_BASE
    keys = jax.random.split(jax.random.key(offset % 1000), 50)
    training = np.asarray(jax.vmap(lambda k: procgen.training_seeds(k, 1000))(keys))
    assert set(held.tolist()).isdisjoint(training.ravel().tolist())


@pytest.mark.parametrize("offset", (-1, procgen.HELD_OUT_BASE - 999, 2**32))
def test_a_held_out_offset_past_the_range_is_refused(offset):
    with pytest.raises(ValueError, match="offset"):
        procgen.held_out_seeds(1000, offset)


@pytest.mark.slow
def test_the_trainers_map_stream_draws_only_training_seeds(monkeypatch):
    """``draw_stream`` with every family and both placements: each map's seed is a training
    seed (below HELD_OUT_BASE), the map solvable; the seeds it hands ``procgen.draw`` are
    recorded too. Slow: it needs the random placement's programs as well."""
    config = navigator.NavigatorConfig(envs=8, sizes=(10, 32), updates=1)
    assert config.canvas == CANVAS
    blocks = len(config.families) * len(procgen.PLACEMENTS)
    calls = []

    def recorded(seeds, family, sizes, canvas, placement, density, extra):
        calls.append((family, placement, np.asarray(seeds)))
        return _draw(seeds, family, sizes, canvas, placement, density, extra)

    monkeypatch.setattr(procgen, "draw", recorded)
    maps = navigator.draw_stream(jax.random.key(0), config, blocks * N)
    assert len(calls) == blocks
    assert {(f, p) for f, p, _ in calls} == {
        (f, p) for f in procgen.FAMILIES for p in procgen.PLACEMENTS
    }
    for family, placement, seeds in calls:
        assert seeds.max() < procgen.HELD_OUT_BASE, (family, placement)
    seeds = np.asarray(maps.seed)
    assert seeds.shape == (blocks * N,)
    assert seeds.max() < procgen.HELD_OUT_BASE
    assert len(np.unique(seeds)) > 0.99 * seeds.size  # a key per block, not one for all
    assert (np.asarray(maps.optimal) > 0).all()
    assert set(np.asarray(maps.size[:, 0]).tolist()) == {10, 32}
    np.testing.assert_array_equal(
        np.bincount(np.asarray(maps.family), minlength=4), [blocks * N // 4] * 4
    )
