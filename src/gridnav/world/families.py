"""Procedural map families: seeded layouts of one kind each, solvable by construction.

``make_family(family, size, seed, **params)`` builds one map of a family; the same arguments
always give the same map (NumPy's default ``Generator`` seeded with ``seed``). Every family works
at any size from 6x6 to 64x64, square (``size=10``) or not (``size=(width, height)``).

- ``random``: exactly ``round(density * (W * H - 2))`` obstacles on cells other than start and
  goal, placed by :func:`~gridnav.world.maps.generate_map` (its Generator seeded with a number
  drawn from ours) and redrawn until the goal is 4-connected to the start. Start ``(0, 0)``,
  goal ``(W - 1, H - 1)``.
- ``maze``: a perfect maze (randomized depth-first search, the iterative recursive backtracker).
  Passage cells sit at even ``(x, y)``, walls between them at odd coordinates, so cells with odd
  x and odd y are always walls and no 2x2 block is free. An even width (height) leaves one more
  column (row) at ``x = W - 1`` (``y = H - 1``): its cells at even y (x) are one-cell dead ends
  off the passage beside them, the rest wall. The free cells form a tree. Start ``(0, 0)``, goal
  ``(W - 1, H - 1)`` (on an even side the goal is such a dead end; when both sides are even the
  corner is reached through the extra column only).
- ``rooms``: ``nx x ny`` rooms of nearly equal size (the larger ones lower-left) separated by
  one-cell walls. A wall between two adjacent rooms holds at most one door (a one-cell gap, at a
  seeded position). The doors of a seeded spanning tree of the rooms are always open, so every
  room is reachable; ``extra`` opens that fraction of the other walls' doors as well. Start
  ``(0, 0)``, goal ``(W - 1, H - 1)``.
- ``trap``: a U-shaped wall opening towards the start. **Start and goal differ from the other
  families**: start ``(0, H // 2)``, goal ``(W - 1, H // 2)``, on the same row, which passes
  between the U's arms into its closed side (its "bottom", a vertical wall between start and
  goal). Along that row a move up or down takes the robot away from the goal, so steepest
  descent on any distance that strictly grows with both ``|dx|`` and ``|dy|`` (Manhattan,
  Euclidean), 4- or 8-connected, has one best move at every step (right), walks into the U and
  stops against its bottom; 4-connected on the Manhattan distance, every descent (any lower
  neighbour, whatever the tie-breaking) does. The goal is reached only by backing out and going
  around. The U's position and size are seeded (:func:`trap_box`); it never touches the border,
  so the border ring stays free.

A family's layout never depends on ``connectivity`` (solvability is checked 4-connected, which
implies 8-connected); ``connectivity`` only sets the ``GridMap``'s moves.

Map names encode family, size, every layout parameter and seed, e.g. ``maze-10x10-s3``,
``random-10x10-d0.2-s3``, ``rooms-20x20-r3x3-e0-s3``, ``trap-20x20-s3``.
"""

from __future__ import annotations

import operator

import numpy as np

from gridnav.validation import choice, finite, suggest
from gridnav.world.maps import GridMap, generate_map

FAMILIES = ("random", "maze", "rooms", "trap")

MIN_FAMILY_SIZE = 6
MAX_FAMILY_SIZE = 64

# The densest ``random`` family. Near it a layout is rarely solvable (site percolation on the
# square lattice needs an open fraction above ~0.593): measured, about 1 draw in 40 at 64x64 and
# 1 in 9 at 10x10; at 0.3, 1 in 2.
MAX_DENSITY = 0.4
# How many layouts the ``random`` family draws before giving up: at MAX_DENSITY the chance of
# giving up is below 1e-17 at every size.
RANDOM_TRIES = 2000

# Layout parameters of each family and their defaults (``rooms=None``: derived from the size).
DEFAULTS = {
    "random": {"density": 0.2},
    "maze": {},
    "rooms": {"rooms": None, "extra": 0.0},
    "trap": {},
}

_SIZE_RULE = (
    f"allowed an integer in [{MIN_FAMILY_SIZE}, {MAX_FAMILY_SIZE}] or a pair (width, height) "
    "of such integers"
)


# ---------------------------------------------------------------------------------------------
# Checks
# ---------------------------------------------------------------------------------------------


def _integer(value) -> int | None:
    """``value`` as an int if it is an integer (not a bool, not a float), else None."""
    if isinstance(value, bool | np.bool_):
        return None
    try:
        return operator.index(value)
    except TypeError:
        return None


def _check_size(size) -> tuple[int, int]:
    """``size`` as ``(width, height)``, each in [MIN_FAMILY_SIZE, MAX_FAMILY_SIZE]."""
    pair = (size, size) if _integer(size) is not None else size
    if isinstance(pair, str | bytes) or not isinstance(pair, tuple | list) or len(pair) != 2:
        raise ValueError(f"size: got {size!r}, {_SIZE_RULE}")
    w, h = (_integer(v) for v in pair)
    if w is None or h is None:
        raise ValueError(f"size: got {size!r}, {_SIZE_RULE}")
    if not (MIN_FAMILY_SIZE <= w <= MAX_FAMILY_SIZE and MIN_FAMILY_SIZE <= h <= MAX_FAMILY_SIZE):
        raise ValueError(f"size: got {size!r}, {_SIZE_RULE}")
    return w, h


def _check_seed(seed) -> int:
    value = _integer(seed)
    if value is None or value < 0:
        raise ValueError(f"seed: got {seed!r}, allowed an integer >= 0")
    return value


def _check_params(family: str, params: dict) -> dict:
    """The family's parameters: its defaults updated with ``params``; unknown names refused."""
    defaults = DEFAULTS[family]
    for key in params:
        if key not in defaults:
            hint = suggest(key, list(defaults))
            allowed = ", ".join(defaults) or "none (it takes no parameters)"
            raise ValueError(
                f"{key}: unknown parameter of family {family!r}{hint}; allowed {allowed}"
            )
    return {**defaults, **params}


def _check_connectivity(connectivity) -> int:
    value = _integer(connectivity)
    if value not in (4, 8):
        raise ValueError(f"connectivity: got {connectivity!r}, allowed 4 or 8")
    return value


def _number(value: float) -> str:
    """A short exact text for a parameter in a map name: 0.2 -> '0.2', 1.0 -> '1'."""
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


# ---------------------------------------------------------------------------------------------
# The entry point
# ---------------------------------------------------------------------------------------------


def make_family(
    family: str, size: int | tuple[int, int], seed: int, *, connectivity: int = 4, **params
) -> GridMap:
    """One map of ``family`` (one of :data:`FAMILIES`), ``size`` cells (an int for a square, or
    ``(width, height)``, each in [6, 64]), drawn from ``seed`` (an integer >= 0).

    ``params`` are the family's layout parameters (see the module docstring):

    - ``random``: ``density`` in [0, MAX_DENSITY] (default 0.2), the obstacle fraction of the
      cells other than start and goal;
    - ``maze``, ``trap``: none;
    - ``rooms``: ``rooms``, the number of rooms across and up (an int for both, or a pair
      ``(nx, ny)``; each from 1 to ``(side + 1) // 3`` so every room is at least 2 cells wide,
      and at least 2 rooms in all; default ``max(2, (side + 1) // 7)`` per side, rooms about 6
      cells wide), and ``extra`` in [0, 1] (default 0), the fraction of the walls outside the
      spanning tree that get a door too (1: every wall between adjacent rooms has one).

    ``connectivity`` (4 or 8) is the ``GridMap``'s; it never changes the layout. The map's name
    encodes family, size, layout parameters and seed. Every bad argument is a ``ValueError``
    naming it, its value and what is allowed.
    """
    family = choice("family", family, FAMILIES)
    width, height = _check_size(size)
    seed = _check_seed(seed)
    connectivity = _check_connectivity(connectivity)
    params = _check_params(family, params)
    build = {"random": _random, "maze": _maze, "rooms": _rooms, "trap": _trap}[family]
    obstacles, start, goal, tokens = build(width, height, np.random.default_rng(seed), **params)
    name = "-".join([family, f"{width}x{height}", *tokens, f"s{seed}"])
    return GridMap(obstacles, start, goal, connectivity, name)


# ---------------------------------------------------------------------------------------------
# Families. Each takes (width, height, rng, **params) and returns
# (obstacles bool[H, W] indexed [y, x], start (x, y), goal (x, y), name tokens of its params).
# ---------------------------------------------------------------------------------------------


def _random(width: int, height: int, rng: np.random.Generator, density):
    """Exactly ``round(density * free)`` obstacles (``free = W * H - 2``), redrawn until the goal
    is 4-connected to the start."""
    density = finite("density", density, 0, MAX_DENSITY)
    count = round(density * (width * height - 2))
    # generate_map seeds its own Generator from the seed; hand it one drawn from ours.
    seed = int(rng.integers(2**63))
    try:
        m = generate_map(seed, width, height, count=count, max_tries=RANDOM_TRIES)
    except ValueError:
        raise ValueError(
            f"density: got {density!r}, no reachable {width}x{height} layout with {count} "
            f"obstacles in {RANDOM_TRIES} draws; allowed a lower density"
        ) from None
    return m.obstacles, m.start, m.goal, [f"d{_number(density)}"]


# (dx, dy) of the 4 lattice moves, in Action order (up, right, down, left).
_STEPS = ((0, 1), (1, 0), (0, -1), (-1, 0))


def _carve_maze(cols: int, rows: int, rng: np.random.Generator) -> np.ndarray:
    """bool[2 * rows - 1, 2 * cols - 1], True = wall: a randomized depth-first-search (recursive
    backtracker, with an explicit stack) spanning tree of the ``cols x rows`` lattice, lattice
    cell ``(i, j)`` at ``(2 i, 2 j)``, starting from ``(0, 0)``."""
    walls = np.ones((2 * rows - 1, 2 * cols - 1), dtype=bool)
    visited = np.zeros((rows, cols), dtype=bool)
    visited[0, 0] = True
    walls[0, 0] = False
    stack = [(0, 0)]
    while stack:
        i, j = stack[-1]
        options = [
            (i + di, j + dj)
            for di, dj in _STEPS
            if 0 <= i + di < cols and 0 <= j + dj < rows and not visited[j + dj, i + di]
        ]
        if not options:
            stack.pop()
            continue
        ni, nj = options[int(rng.integers(len(options)))]
        visited[nj, ni] = True
        walls[j + nj, i + ni] = False  # the wall cell between the two lattice cells
        walls[2 * nj, 2 * ni] = False
        stack.append((ni, nj))
    return walls


def _maze(width: int, height: int, rng: np.random.Generator):
    """A depth-first-search maze; an even side's extra line holds one-cell dead ends."""
    cols, rows = (width + 1) // 2, (height + 1) // 2
    obstacles = np.ones((height, width), dtype=bool)
    obstacles[: 2 * rows - 1, : 2 * cols - 1] = _carve_maze(cols, rows, rng)
    if width % 2 == 0:  # column W - 1: dead ends beside the passages at even y
        obstacles[0 : 2 * rows - 1 : 2, width - 1] = False
    if height % 2 == 0:  # row H - 1: dead ends above the passages at even x
        obstacles[height - 1, 0 : 2 * cols - 1 : 2] = False
    if width % 2 == 0 and height % 2 == 0:
        # The corner (W - 1, H - 1) joins the column's top dead end; the row's last dead end
        # (W - 2, H - 1) would close a 2x2 loop with it, so it stays wall.
        obstacles[height - 1, width - 1] = False
        obstacles[height - 1, width - 2] = True
    return obstacles, (0, 0), (width - 1, height - 1), []


def _check_rooms(rooms, width: int, height: int) -> tuple[int, int]:
    most_x, most_y = (width + 1) // 3, (height + 1) // 3
    rule = (
        f"allowed a count or a pair (nx, ny) with 1 <= nx <= {most_x}, 1 <= ny <= {most_y} "
        "(rooms at least 2 cells wide) and at least 2 rooms"
    )
    if rooms is None:
        return max(2, (width + 1) // 7), max(2, (height + 1) // 7)
    pair = (rooms, rooms) if _integer(rooms) is not None else rooms
    if isinstance(pair, str | bytes) or not isinstance(pair, tuple | list) or len(pair) != 2:
        raise ValueError(f"rooms: got {rooms!r}, {rule}")
    nx, ny = (_integer(v) for v in pair)
    if nx is None or ny is None or not (1 <= nx <= most_x and 1 <= ny <= most_y):
        raise ValueError(f"rooms: got {rooms!r}, {rule}")
    if nx * ny < 2:
        raise ValueError(f"rooms: got {rooms!r}, {rule}")
    return nx, ny


def room_spans(extent: int, count: int) -> list[tuple[int, int]]:
    """The ``count`` rooms' interiors ``(first, last)`` along one axis of ``extent`` cells: one
    wall cell between neighbours, widths differing by at most one, the wider ones first."""
    base, wider = divmod(extent - (count - 1), count)
    spans, first = [], 0
    for k in range(count):
        last = first + base + (k < wider) - 1
        spans.append((first, last))
        first = last + 2  # skip the wall
    return spans


def _spanning_tree(nx: int, ny: int, edges, rng: np.random.Generator) -> set[int]:
    """Indices into ``edges`` (pairs of room numbers ``j * nx + i``) of a random spanning tree:
    Kruskal's algorithm over the edges in a seeded random order."""
    parent = list(range(nx * ny))

    def root(r: int) -> int:
        while parent[r] != r:
            parent[r] = parent[parent[r]]
            r = parent[r]
        return r

    tree = set()
    for e in rng.permutation(len(edges)):
        a, b = (root(r) for r in edges[e])
        if a != b:
            parent[a] = b
            tree.add(int(e))
    return tree


def _rooms(width: int, height: int, rng: np.random.Generator, rooms, extra):
    """Rooms behind one-cell walls; a door in each wall of a spanning tree, plus ``extra``."""
    nx, ny = _check_rooms(rooms, width, height)
    extra = finite("extra", extra, 0, 1)
    xs, ys = room_spans(width, nx), room_spans(height, ny)
    obstacles = np.zeros((height, width), dtype=bool)
    for _, last in xs[:-1]:
        obstacles[:, last + 1] = True
    for _, last in ys[:-1]:
        obstacles[last + 1, :] = True
    # Every wall between adjacent rooms, its door cell drawn now (so `extra` only adds doors).
    edges, doors = [], []
    for j in range(ny):
        for i in range(nx):
            if i + 1 < nx:  # wall column right of room (i, j)
                edges.append((j * nx + i, j * nx + i + 1))
                doors.append((xs[i][1] + 1, int(rng.integers(ys[j][0], ys[j][1] + 1))))
            if j + 1 < ny:  # wall row above room (i, j)
                edges.append((j * nx + i, (j + 1) * nx + i))
                doors.append((int(rng.integers(xs[i][0], xs[i][1] + 1)), ys[j][1] + 1))
    tree = _spanning_tree(nx, ny, edges, rng)
    others = [e for e in range(len(edges)) if e not in tree]
    more = rng.permutation(others)[: round(extra * len(others))] if others else []
    for e in [*tree, *more]:
        x, y = doors[e]
        obstacles[y, x] = False
    return obstacles, (0, 0), (width - 1, height - 1), [f"r{nx}x{ny}", f"e{_number(extra)}"]


def trap_box(width: int, height: int, rng: np.random.Generator) -> tuple[int, int, int, int]:
    """The U's bounding box ``(x_open, x_bottom, y_low, y_high)``, seeded: arms along rows
    ``y_low`` and ``y_high`` from ``x_open`` to ``x_bottom``, the bottom along column
    ``x_bottom``. With ``row = H // 2`` (the start's) and ``depth = max(2, W // 5)``, ``spread =
    max(1, H // 5)``, each is drawn uniformly from:

    - ``max(3, W // 2) <= x_bottom <= W - 2`` (the goal's column ``W - 1`` stays free);
    - ``1 <= x_open <= x_bottom - depth`` (at least ``depth`` free cells inside);
    - ``1 <= y_low <= row - spread`` and ``row + spread <= y_high <= H - 2`` (the start row
      runs between the arms, at least ``spread`` from each).

    The U never touches the border, so the border ring is free and the goal reachable around.
    """
    row = height // 2
    depth, spread = max(2, width // 5), max(1, height // 5)
    x_bottom = int(rng.integers(max(3, width // 2), width - 1))
    x_open = int(rng.integers(1, x_bottom - depth + 1))
    y_low = int(rng.integers(1, row - spread + 1))
    y_high = int(rng.integers(row + spread, height - 1))
    return x_open, x_bottom, y_low, y_high


def _trap(width: int, height: int, rng: np.random.Generator):
    """A U opening towards the start, start and goal on the row between its arms."""
    x_open, x_bottom, y_low, y_high = trap_box(width, height, rng)
    obstacles = np.zeros((height, width), dtype=bool)
    obstacles[y_low, x_open : x_bottom + 1] = True
    obstacles[y_high, x_open : x_bottom + 1] = True
    obstacles[y_low : y_high + 1, x_bottom] = True
    row = height // 2
    return obstacles, (0, row), (width - 1, row), []
