"""Grid maps: the obstacle layout, start and goal, generated from a seed or built from data.

A map is host-side data (NumPy); the JAX world takes it through ``EnvParams``. Obstacles are
``bool[H, W]`` indexed ``[y, x]`` (see :mod:`gridnav.world.actions`).
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from gridnav.world.actions import MOVES

MIN_SIZE = 2
MAX_SIZE = 256

# The paper's map: 10x10, start lower-left, goal upper-right, obstacles drawn from this seed.
PAPER_SEED = 2024
PAPER_SIZE = 10
DEFAULT_DENSITY = (0.10, 0.25)


def _check_size(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{name}: got {value!r}, allowed an integer in [{MIN_SIZE}, {MAX_SIZE}]")
    if not MIN_SIZE <= value <= MAX_SIZE:
        raise ValueError(f"{name}: got {value}, allowed an integer in [{MIN_SIZE}, {MAX_SIZE}]")
    return int(value)


def _as_int(value) -> int:
    """``value`` as an int if it is an integer (not a bool, not a float); else TypeError."""
    if isinstance(value, bool | np.bool_):
        raise TypeError("bool")
    return operator.index(value)


def _check_cell(name: str, cell, width: int, height: int) -> tuple[int, int]:
    try:
        x, y = (_as_int(c) for c in cell)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: got {cell!r}, allowed a cell (x, y) of integers") from None
    if not (0 <= x < width and 0 <= y < height):
        raise ValueError(
            f"{name}: got ({x}, {y}), allowed a cell inside the {width}x{height} grid "
            f"(0 <= x < {width}, 0 <= y < {height})"
        )
    return x, y


def _check_obstacles(obstacles, nonempty: bool = False) -> np.ndarray:
    """``obstacles`` as a 2-D boolean array (0/1 values accepted); ``nonempty`` also refuses an
    array with no cells. Shared by :class:`GridMap` and the planners' problem check."""
    obs = np.asarray(obstacles)
    if obs.ndim != 2 or (nonempty and 0 in obs.shape):
        raise ValueError(f"obstacles: got an array of shape {obs.shape}, allowed a 2-D [H, W]")
    if obs.dtype != bool:
        if not np.isin(obs, (0, 1)).all():
            raise ValueError("obstacles: got values other than 0/1, allowed a boolean array")
        obs = obs.astype(bool)
    return obs


@dataclass(frozen=True, eq=False)
class GridMap:
    """A navigation map: obstacles, start and goal. Validated at construction; always solvable."""

    obstacles: np.ndarray
    """bool[H, W], indexed [y, x]; True where a cell is blocked."""
    start: tuple[int, int]
    """The robot's start cell (x, y)."""
    goal: tuple[int, int]
    """The target cell (x, y)."""
    connectivity: int = 4
    """Moves the solvability check allows: 4 (up/right/down/left) or 8 (adds diagonals)."""
    name: str = field(default="custom")
    """A label for reports and figures."""

    def __post_init__(self):
        obs = _check_obstacles(self.obstacles)
        _check_size("height", obs.shape[0])
        _check_size("width", obs.shape[1])
        _check_connectivity(self.connectivity)
        if not isinstance(self.name, str):
            raise ValueError(f"name: got {self.name!r}, allowed a string")
        h, w = obs.shape
        start = _check_cell("start", self.start, w, h)
        goal = _check_cell("goal", self.goal, w, h)
        if start == goal:
            raise ValueError(f"goal: got {goal}, equal to start; allowed any other free cell")
        if obs[start[1], start[0]]:
            raise ValueError(f"start: got {start}, which is an obstacle; allowed a free cell")
        if obs[goal[1], goal[0]]:
            raise ValueError(f"goal: got {goal}, which is an obstacle; allowed a free cell")
        obs = obs.copy()
        obs.setflags(write=False)
        object.__setattr__(self, "obstacles", obs)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "goal", goal)
        length = shortest_length(obs, start, goal, self.connectivity)
        if length is None:
            raise ValueError(
                f"obstacles: no {self.connectivity}-connected path from start {start} to goal "
                f"{goal}; allowed only solvable maps"
            )
        self.__dict__["optimal_length"] = length  # seeds the cached_property below

    @property
    def width(self) -> int:
        """Number of columns (x extent)."""
        return self.obstacles.shape[1]

    @property
    def height(self) -> int:
        """Number of rows (y extent)."""
        return self.obstacles.shape[0]

    @property
    def num_obstacles(self) -> int:
        """Number of blocked cells."""
        return int(self.obstacles.sum())

    @cached_property
    def optimal_length(self) -> int:
        """Moves on a shortest path from start to goal (breadth-first search)."""
        return shortest_length(self.obstacles, self.start, self.goal, self.connectivity)

    def is_free(self, x: int, y: int) -> bool:
        """True if (x, y) is inside the grid and not an obstacle."""
        return 0 <= x < self.width and 0 <= y < self.height and not self.obstacles[y, x]

    def __eq__(self, other):
        if not isinstance(other, GridMap):
            return NotImplemented
        return (
            np.array_equal(self.obstacles, other.obstacles)
            and self.start == other.start
            and self.goal == other.goal
            and self.connectivity == other.connectivity
        )

    def __hash__(self):
        return hash((self.obstacles.tobytes(), self.obstacles.shape, self.start, self.goal))


def neighbours(obstacles: np.ndarray, x: int, y: int, connectivity: int = 4):
    """Yield the free cells one legal move from (x, y); diagonals never cut a blocked corner."""
    h, w = obstacles.shape
    for dx, dy in MOVES[:connectivity]:
        nx, ny = x + int(dx), y + int(dy)
        if not (0 <= nx < w and 0 <= ny < h) or obstacles[ny, nx]:
            continue
        if dx and dy and (obstacles[y, nx] or obstacles[ny, x]):
            continue
        yield nx, ny


def shortest_length(obstacles, start, goal, connectivity: int = 4) -> int | None:
    """Moves on a shortest path (breadth-first search), or None if the goal is unreachable.

    The moves are those of :func:`neighbours` (diagonals never cut a blocked corner). None also
    when start or goal lies outside the grid or the goal is an obstacle.
    """
    obstacles = np.asarray(obstacles, dtype=bool)
    connectivity = _check_connectivity(connectivity)
    h, w = obstacles.shape
    (sx, sy), (gx, gy) = ((int(c) for c in cell) for cell in (start, goal))
    if not (0 <= sx < w and 0 <= sy < h and 0 <= gx < w and 0 <= gy < h):
        return None
    if (sx, sy) == (gx, gy):
        return 0
    # Flat indices into the grid padded with a blocked border: no bounds checks in the loop.
    stride = w + 2
    blocked = np.pad(obstacles, 1, constant_values=True).ravel()
    seen = bytearray(blocked.tobytes())  # blocked cells count as already seen
    blocked = seen[:]
    src, dst = (sy + 1) * stride + sx + 1, (gy + 1) * stride + gx + 1
    straight = [int(dy) * stride + int(dx) for dx, dy in MOVES[:4]]
    diagonal = [(int(dy) * stride + int(dx), int(dx), int(dy) * stride) for dx, dy in MOVES[4:8]]
    seen[src] = 1
    frontier, depth = [src], 0
    while frontier:
        depth += 1
        nxt = []
        for c in frontier:
            for off in straight:
                n = c + off
                if not seen[n]:
                    if n == dst:
                        return depth
                    seen[n] = 1
                    nxt.append(n)
            if connectivity == 8:
                for off, side_x, side_y in diagonal:
                    n = c + off
                    if not seen[n] and not blocked[c + side_x] and not blocked[c + side_y]:
                        if n == dst:
                            return depth
                        seen[n] = 1
                        nxt.append(n)
        frontier = nxt
    return None


def _check_connectivity(connectivity) -> int:
    try:
        value = _as_int(connectivity)
    except TypeError:
        value = None
    if value not in (4, 8):
        raise ValueError(f"connectivity: got {connectivity!r}, allowed 4 or 8")
    return value


def _check_density(density) -> tuple[float, float]:
    allowed = "allowed a fraction in [0, 1) or a pair (low, high) with 0 <= low <= high < 1"
    if isinstance(density, int | float | np.integer | np.floating) and not isinstance(
        density, bool
    ):
        density = (density, density)
    try:
        if isinstance(density, str | bytes) or any(isinstance(d, bool) for d in density):
            raise TypeError
        lo, hi = (float(d) for d in density)
    except (TypeError, ValueError):
        raise ValueError(f"density: got {density!r}, {allowed}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi < 1):
        raise ValueError(f"density: got ({lo}, {hi}), {allowed}")
    return lo, hi


def generate_map(
    seed: int,
    width: int = PAPER_SIZE,
    height: int = PAPER_SIZE,
    *,
    density=DEFAULT_DENSITY,
    count: int | None = None,
    start=None,
    goal=None,
    connectivity: int = 4,
    max_tries: int = 100,
    name: str | None = None,
) -> GridMap:
    """A random solvable map from ``seed``; the same arguments always give the same map.

    Start defaults to the lower-left cell ``(0, 0)``, goal to the upper-right
    ``(width - 1, height - 1)``. The obstacle count is ``count`` if given, else drawn uniformly
    from ``[round(low * free), round(high * free)]`` with ``(low, high) = density`` (a single
    number means ``low == high``) and ``free`` the cells other than start and goal. Obstacles
    never cover start or goal. A layout without a ``connectivity``-connected path is redrawn (with
    a new count), at most ``max_tries`` times, then a ``ValueError`` says so.
    """
    width, height = _check_size("width", width), _check_size("height", height)
    start = _check_cell("start", (0, 0) if start is None else start, width, height)
    goal = _check_cell("goal", (width - 1, height - 1) if goal is None else goal, width, height)
    if start == goal:
        raise ValueError(f"goal: got {goal}, equal to start; allowed any other cell")
    connectivity = _check_connectivity(connectivity)
    if isinstance(max_tries, bool) or not isinstance(max_tries, int | np.integer) or max_tries < 1:
        raise ValueError(f"max_tries: got {max_tries!r}, allowed an integer >= 1")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed: got {seed!r}, allowed an integer >= 0")
    if name is not None and not isinstance(name, str):
        raise ValueError(f"name: got {name!r}, allowed a string or None")
    free = width * height - 2
    if count is None:
        lo, hi = _check_density(density)
        low, high = round(lo * free), round(hi * free)
    else:
        if isinstance(count, bool) or not isinstance(count, int | np.integer):
            raise ValueError(f"count: got {count!r}, allowed an integer in [0, {free}]")
        if not 0 <= count <= free:
            raise ValueError(f"count: got {count}, allowed an integer in [0, {free}]")
        low = high = int(count)
    rng = np.random.default_rng(int(seed))
    # Flat cell ids y * width + x, in increasing order, less start and goal.
    candidates = np.delete(
        np.arange(width * height), sorted({start[1] * width + start[0], goal[1] * width + goal[0]})
    )
    for _ in range(int(max_tries)):
        n = int(rng.integers(low, high + 1))
        obstacles = np.zeros(width * height, dtype=bool)
        obstacles[rng.choice(candidates, size=n, replace=False)] = True
        obstacles = obstacles.reshape(height, width)
        if shortest_length(obstacles, start, goal, connectivity) is not None:
            return GridMap(obstacles, start, goal, connectivity, name or f"random-{seed}")
    raise ValueError(
        f"max_tries: no solvable {width}x{height} map with {low}..{high} obstacles from seed "
        f"{seed} in {max_tries} tries; allowed: lower the density or raise max_tries"
    )


def paper_map(connectivity: int = 4) -> GridMap:
    """The paper's world: 10x10, start (0, 0), goal (9, 9), obstacles from seed ``PAPER_SEED``."""
    return generate_map(PAPER_SEED, PAPER_SIZE, PAPER_SIZE, connectivity=connectivity, name="paper")
