"""Classic planners. Every path is a list of cells ``(x, y)`` from start to goal inclusive,
the same form as a learner's greedy path.
"""

from __future__ import annotations

import functools
import heapq
import itertools
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from gridnav.world.actions import MOVES
from gridnav.world.maps import _check_cell, _check_obstacles, neighbours


# One compiled program: called outside jit (the exact check, a map's BFS potential), its dozens of
# operations would each compile a program of their own in every new process.
@functools.partial(jax.jit, static_argnames="connectivity")
def distance_field(obstacles: jax.Array, goal: jax.Array, connectivity: int = 4) -> jax.Array:
    """Moves from every cell to ``goal`` by breadth-first relaxation; -1 where unreachable.

    ``obstacles`` is bool[H, W] (indexed [y, x]), ``goal`` i32[2] (x, y); returns i32[H, W].
    Pure JAX and vmappable over maps: each sweep relaxes d(c) = min(d(c), 1 + min_n d(n)) over the
    legal moves (diagonals never cut a blocked corner) until nothing changes.
    """
    obstacles = jnp.asarray(obstacles, bool)
    h, w = obstacles.shape
    big = jnp.int32(h * w + 1)
    free = ~obstacles
    padded_free = jnp.pad(free, 1, constant_values=False)

    def shifted(a, dx, dy, fill):
        # b[y, x] = a[y + dy, x + dx], `fill` outside the grid.
        p = jnp.pad(a, 1, constant_values=fill)
        return p[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w]

    legal = []
    for dx, dy in MOVES[:connectivity]:
        dx, dy = int(dx), int(dy)
        ok = shifted(free, dx, dy, False)
        if dx and dy:  # no corner cutting: both orthogonal neighbours must be free
            ok = ok & shifted(free, dx, 0, False) & shifted(free, 0, dy, False)
        legal.append((dx, dy, ok))
    del padded_free

    dist0 = jnp.full((h, w), big, jnp.int32).at[goal[1], goal[0]].set(0)
    dist0 = jnp.where(free, dist0, big)

    def sweep(dist):
        best = dist
        for dx, dy, ok in legal:
            cand = jnp.where(ok, shifted(dist, dx, dy, big) + 1, big)
            best = jnp.minimum(best, cand)
        return jnp.where(free, best, big)

    def cond(carry):
        return carry[1]

    def body(carry):
        dist, _ = carry
        new = sweep(dist)
        return new, jnp.any(new != dist)

    dist, _ = jax.lax.while_loop(cond, body, (dist0, jnp.array(True)))
    return jnp.where(dist >= big, -1, dist)


# ---------------------------------------------------------------------------------------------
# Host-side planners (NumPy + the standard library). Each takes ``obstacles`` bool[H, W] indexed
# [y, x], ``start`` and ``goal`` cells (x, y) and ``connectivity`` 4 or 8; every move costs 1
# (diagonals included; ``octile_astar`` alone charges a diagonal sqrt(2)) and legal moves are
# those of ``gridnav.world.maps.neighbours`` (diagonals never cut a blocked corner). A start or
# goal on an obstacle is unreachable.
# ---------------------------------------------------------------------------------------------

PLANNERS = ("astar", "fewest_turns", "potential_field", "sensing")

# Why a potential-field run stopped (``PotentialFieldResult.reason``).
REACHED_GOAL = "reached_goal"
LOCAL_MINIMUM = "local_minimum"
OSCILLATION = "oscillation"
STEP_LIMIT = "step_limit"
BLOCKED = "blocked"
PF_REASONS = (REACHED_GOAL, LOCAL_MINIMUM, OSCILLATION, STEP_LIMIT, BLOCKED)


def _check_problem(obstacles, start, goal, connectivity):
    """Validated ``(obstacles bool[H, W], start, goal)``; raises ValueError naming the field."""
    obs = _check_obstacles(obstacles, nonempty=True)
    if isinstance(connectivity, bool) or connectivity not in (4, 8):
        raise ValueError(f"connectivity: got {connectivity!r}, allowed 4 or 8")
    h, w = obs.shape
    return obs, _check_cell("start", start, w, h), _check_cell("goal", goal, w, h)


def _heuristic(cell, goal, connectivity) -> int:
    """Admissible, consistent lower bound on the moves left: Manhattan (4) or Chebyshev (8)."""
    dx, dy = abs(cell[0] - goal[0]), abs(cell[1] - goal[1])
    return dx + dy if connectivity == 4 else max(dx, dy)


def _walk_back(parent, node):
    path = []
    while node is not None:
        path.append(node)
        node = parent[node]
    return path[::-1]


def astar(obstacles, start, goal, connectivity: int = 4) -> list | None:
    """A shortest path from ``start`` to ``goal`` by A* search, or None if unreachable.

    Unit cost per move; heuristic Manhattan (4-connected) or Chebyshev (8-connected), both
    admissible and consistent, so the path is shortest. Ties in ``f = g + h`` go to the smaller
    ``h`` (deeper node), then to the earlier push; neighbours are pushed in ``Action`` order, so
    the result is deterministic.
    """
    obs, start, goal = _check_problem(obstacles, start, goal, connectivity)
    if obs[start[1], start[0]] or obs[goal[1], goal[0]]:
        return None
    g = {start: 0}
    parent = {start: None}
    closed = set()
    counter = itertools.count()
    h0 = _heuristic(start, goal, connectivity)
    frontier = [(h0, h0, next(counter), start)]
    while frontier:
        _, _, _, cell = heapq.heappop(frontier)
        if cell in closed:
            continue
        if cell == goal:
            return _walk_back(parent, cell)
        closed.add(cell)
        g_next = g[cell] + 1
        for nxt in neighbours(obs, *cell, connectivity):
            if nxt in closed or g.get(nxt, g_next + 1) <= g_next:
                continue
            g[nxt] = g_next
            parent[nxt] = cell
            h = _heuristic(nxt, goal, connectivity)
            heapq.heappush(frontier, (g_next + h, h, next(counter), nxt))
    return None


SQRT2 = math.sqrt(2.0)
"""The cost of a diagonal move in octile planning (a straight move costs 1)."""


def octile_distance(a, b) -> float:
    """Octile distance between cells ``a`` and ``b``: the length of the shortest 8-connected
    path on an empty grid, ``max(dx, dy) - min(dx, dy) + sqrt(2) * min(dx, dy)`` with
    ``dx = |a_x - b_x|``, ``dy = |a_y - b_y|``."""
    dx, dy = abs(a[0] - b[0]), abs(a[1] - b[1])
    lo, hi = min(dx, dy), max(dx, dy)
    return (hi - lo) + SQRT2 * lo


def octile_length(path) -> float:
    """Length of ``path`` (cells ``(x, y)``, consecutive cells one move apart): 1 per straight
    move, ``sqrt(2)`` per diagonal one, summed as ``straight + sqrt(2) * diagonal`` so that equal
    paths always give the same float. A step that is not a unit move is a ``ValueError``."""
    straight = diagonal = 0
    for i, (a, b) in enumerate(itertools.pairwise(path)):
        dx, dy = abs(b[0] - a[0]), abs(b[1] - a[1])
        if (dx, dy) in ((0, 1), (1, 0)):
            straight += 1
        elif (dx, dy) == (1, 1):
            diagonal += 1
        else:
            raise ValueError(
                f"path: step {i} from {tuple(a)} to {tuple(b)} is not a unit move; allowed "
                "consecutive cells one straight or diagonal move apart"
            )
    return straight + SQRT2 * diagonal


def octile_astar(obstacles, start, goal, connectivity: int = 8) -> tuple[list, float] | None:
    """A path of least octile length from ``start`` to ``goal`` and that length, or None if
    unreachable (or the start or goal is an obstacle).

    Costs are those of the MovingAI benchmark (Sturtevant 2012): a straight move costs 1, a
    diagonal ``sqrt(2)``, and the moves are those of :func:`gridnav.world.maps.neighbours`: a
    diagonal needs both cells beside it free (no corner cutting). The heuristic is
    :func:`octile_distance` (Manhattan, i.e. unit cost, with ``connectivity`` 4), admissible and
    consistent, so the first time the goal leaves the frontier its path is optimal. Unlike
    :func:`astar`, which counts moves, this minimises length: a path with more moves but fewer
    diagonals can win. Ties in ``f`` go to the smaller ``h``, then to the earlier push
    (neighbours in ``Action`` order), so the result is deterministic. The length returned is
    :func:`octile_length` of the path.
    """
    obs, start, goal = _check_problem(obstacles, start, goal, connectivity)
    if obs[start[1], start[0]] or obs[goal[1], goal[0]]:
        return None

    def h(cell) -> float:
        if connectivity == 4:
            return float(abs(cell[0] - goal[0]) + abs(cell[1] - goal[1]))
        return octile_distance(cell, goal)

    g = {start: 0.0}
    parent = {start: None}
    closed = set()
    counter = itertools.count()
    frontier = [(h(start), h(start), next(counter), start)]
    while frontier:
        _, _, _, cell = heapq.heappop(frontier)
        if cell in closed:
            continue
        if cell == goal:
            path = _walk_back(parent, cell)
            return path, octile_length(path)
        closed.add(cell)
        for nxt in neighbours(obs, *cell, connectivity):
            step = SQRT2 if nxt[0] != cell[0] and nxt[1] != cell[1] else 1.0
            g_next = g[cell] + step
            if nxt in closed or g.get(nxt, math.inf) <= g_next:
                continue
            g[nxt] = g_next
            parent[nxt] = cell
            h_next = h(nxt)
            heapq.heappush(frontier, (g_next + h_next, h_next, next(counter), nxt))
    return None


def _octant(dx: int, dy: int) -> int:
    """Heading of a unit move in multiples of 45 degrees, 0..7 counter-clockwise from RIGHT."""
    return int(round(math.atan2(dy, dx) / (math.pi / 4))) % 8


def fewest_turns_path(obstacles, start, goal, connectivity: int = 4) -> list | None:
    """Among the shortest paths, one with the fewest heading changes, then the least total
    absolute heading change; None if unreachable.

    Dijkstra over states ``(cell, heading)`` with the lexicographic cost
    ``(length, turns, heading change)``: each move adds ``(1, [heading changed], |delta|)``, with
    ``|delta|`` the absolute angle between consecutive headings in units of 45 degrees (a
    90-degree turn adds 2, a reversal 4), kept as integers so the comparison is exact. Ties go to
    the earlier push (neighbours in ``Action`` order), so the result is deterministic. This is the
    reference for path smoothness.
    """
    obs, start, goal = _check_problem(obstacles, start, goal, connectivity)
    if obs[start[1], start[0]] or obs[goal[1], goal[0]]:
        return None
    first = (start, None)  # heading None: no move made yet
    best = {first: (0, 0, 0)}
    parent = {first: None}
    done = set()
    counter = itertools.count()
    frontier = [((0, 0, 0), next(counter), first)]
    while frontier:
        cost, _, state = heapq.heappop(frontier)
        if state in done:
            continue
        cell, heading = state
        if cell == goal:
            return [s[0] for s in _walk_back(parent, state)]
        done.add(state)
        length, n_turns, change = cost
        for nxt in neighbours(obs, *cell, connectivity):
            new_heading = _octant(nxt[0] - cell[0], nxt[1] - cell[1])
            if heading is None:
                turn, delta = 0, 0
            else:
                delta = abs(new_heading - heading) % 8
                delta = min(delta, 8 - delta)
                turn = int(delta != 0)
            new_state = (nxt, new_heading)
            new_cost = (length + 1, n_turns + turn, change + delta)
            if new_state in done or (new_state in best and best[new_state] <= new_cost):
                continue  # at equal cost the first path found is kept
            best[new_state] = new_cost
            parent[new_state] = state
            heapq.heappush(frontier, (new_cost, next(counter), new_state))
    return None


@dataclass(frozen=True)
class PotentialFieldResult:
    """What a potential-field run did: the cells it walked and whether and why it stopped."""

    path: list
    """Cells (x, y) walked, from start to where it stopped (the goal only if ``reached_goal``)."""
    reached_goal: bool
    """True only if the walk ended on the goal."""
    reason: str
    """Why it stopped: one of ``PF_REASONS`` ("reached_goal", "local_minimum", "oscillation",
    "step_limit", "blocked" for a start or goal on an obstacle)."""

    @property
    def steps(self) -> int:
        """Moves made: ``len(path) - 1`` (0 if blocked)."""
        return max(len(self.path) - 1, 0)


def _check_positive(name: str, value, allow_zero: bool = False) -> float:
    bad = isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating)
    if not bad:
        value = float(value)
        bad = not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero)
    if bad:
        allowed = "a finite number >= 0" if allow_zero else "a finite number > 0"
        raise ValueError(f"{name}: got {value!r}, allowed {allowed}")
    return value


def _field(obs, goal, attraction: float, repulsion: float, rho: float):
    """The potential ``U(cell)`` of :func:`potential_field_path`, memoised per cell."""
    h, w = obs.shape
    reach = int(math.floor(rho))
    cache: dict = {}

    def potential(cell) -> float:
        if cell not in cache:
            x, y = cell
            u = attraction * math.hypot(x - goal[0], y - goal[1])
            y0, y1 = max(y - reach, 0), min(y + reach, h - 1)
            x0, x1 = max(x - reach, 0), min(x + reach, w - 1)
            for oy, ox in np.argwhere(obs[y0 : y1 + 1, x0 : x1 + 1]):
                d = math.hypot(int(ox) + x0 - x, int(oy) + y0 - y)
                if d <= rho:
                    u += repulsion * 0.5 * (1.0 / d - 1.0 / rho) ** 2
            cache[cell] = u
        return cache[cell]

    return potential


def potential_field_path(
    obstacles,
    start,
    goal,
    connectivity: int = 4,
    max_steps: int | None = None,
    *,
    attraction: float = 1.0,
    repulsion: float = 1.0,
    influence_radius: float = 2.0,
    strict: bool = True,
) -> PotentialFieldResult:
    """Greedy descent on an artificial potential field (Khatib 1986) over the grid's legal moves.

    The potential of a cell ``c`` (Euclidean distances between cell centres):

        U(c) = attraction * |c - goal|
               + repulsion * sum_{obstacle o, |c - o| <= rho} 0.5 * (1 / |c - o| - 1 / rho)^2

    with ``rho = influence_radius``. At each step the robot moves to the legal neighbour of
    lowest potential (ties: the first in ``Action`` order). It stops and says why, in
    ``PotentialFieldResult.reason``; it never reports success unless it stands on the goal:

    - ``"reached_goal"``: it reached the goal (``reached_goal`` True, the only success);
    - ``"local_minimum"``: with ``strict`` (the default), no legal neighbour has a lower
      potential than the current cell, or there is no legal move at all;
    - ``"oscillation"``: with ``strict=False`` the robot takes the best neighbour even uphill, so
      it can leave a local minimum; since its choice depends only on its cell, returning to a
      cell it has visited means it would cycle for ever, and the walk stops there (the repeated
      cell is the last of ``path``). With ``strict`` the potential falls at every step, so no
      cycle is possible;
    - ``"step_limit"``: it made ``max_steps`` moves (default ``4 * H * W``) without stopping;
    - ``"blocked"``: the start or the goal is an obstacle (``path`` is empty).
    """
    obs, start, goal = _check_problem(obstacles, start, goal, connectivity)
    h, w = obs.shape
    if max_steps is None:
        max_steps = 4 * h * w
    elif isinstance(max_steps, bool) or not isinstance(max_steps, int | np.integer):
        raise ValueError(f"max_steps: got {max_steps!r}, allowed an integer >= 0 or None")
    elif max_steps < 0:
        raise ValueError(f"max_steps: got {max_steps}, allowed an integer >= 0 or None")
    attraction = _check_positive("attraction", attraction)
    repulsion = _check_positive("repulsion", repulsion, allow_zero=True)
    rho = _check_positive("influence_radius", influence_radius)
    if not isinstance(strict, bool):
        raise ValueError(f"strict: got {strict!r}, allowed True or False")
    if obs[start[1], start[0]] or obs[goal[1], goal[0]]:
        return PotentialFieldResult([], False, BLOCKED)
    potential = _field(obs, goal, attraction, repulsion, rho)
    path = [start]
    visited = {start}
    cell = start
    while cell != goal:
        if len(path) - 1 >= max_steps:
            return PotentialFieldResult(path, False, STEP_LIMIT)
        best, best_u = None, math.inf
        for nxt in neighbours(obs, *cell, connectivity):
            u = potential(nxt)
            if u < best_u:
                best, best_u = nxt, u
        if best is None or (strict and best_u >= potential(cell)):
            return PotentialFieldResult(path, False, LOCAL_MINIMUM)
        path.append(best)
        if best in visited:
            return PotentialFieldResult(path, False, OSCILLATION)
        visited.add(best)
        cell = best
    return PotentialFieldResult(path, True, REACHED_GOAL)


def plan(name: str, grid_map, **kwargs) -> list | None:
    """The path planner ``name`` (one of ``PLANNERS``) finds on ``grid_map``, or None.

    ``grid_map`` is a ``gridnav.world.maps.GridMap``; its start, goal and connectivity are used and
    ``kwargs`` go to the planner. ``"potential_field"`` gives its path only if it reached the goal,
    else None; call ``potential_field_path`` for the cells walked and the reason it stopped.
    """
    args = (grid_map.obstacles, grid_map.start, grid_map.goal, grid_map.connectivity)
    if name == "astar":
        return astar(*args, **kwargs)
    if name == "fewest_turns":
        return fewest_turns_path(*args, **kwargs)
    if name == "potential_field":
        result = potential_field_path(*args, **kwargs)
        return result.path if result.reached_goal else None
    if name == "sensing":
        result = sensing_replanner(*args, **kwargs)
        return result.path if result.reached_goal else None
    raise ValueError(f"name: got {name!r}, allowed one of {', '.join(PLANNERS)}")


@dataclass(frozen=True)
class SensingResult:
    """What a sensing replanner's walk did: the cells it walked and what it learned on the way."""

    path: list
    """Cells (x, y) walked, from start to the goal (or to where it gave up); empty if blocked."""
    reached_goal: bool
    """True only if the walk ended on the goal."""
    replans: int
    """Plans made after the first, each because a newly sensed obstacle blocked the plan."""
    collisions: int
    """Moves of ``path`` into a true obstacle, off the grid or across a blocked corner (counted
    from the true map; 0 whenever the robot plans only through cells it has sensed free)."""
    sensed: int
    """Distinct cells inside the grid the robot sensed (its start cell included)."""

    @property
    def steps(self) -> int:
        """Moves made: ``len(path) - 1`` (0 if blocked)."""
        return max(len(self.path) - 1, 0)


def _legal_move(obstacles: np.ndarray, a, b) -> bool:
    """True if the unit move a -> b is legal on ``obstacles`` (inside, free, no cut corner)."""
    h, w = obstacles.shape
    (ax, ay), (bx, by) = a, b
    if not (0 <= bx < w and 0 <= by < h) or obstacles[by, bx]:
        return False
    return not (ax != bx and ay != by and (obstacles[ay, bx] or obstacles[by, ax]))


def sensing_replanner(
    obstacles, start, goal, connectivity: int = 4, sense_radius: int = 1
) -> SensingResult:
    """Walk to ``goal`` knowing only what the robot has sensed, replanning when that blocks it.

    The robot starts knowing nothing: its belief is a map whose unknown cells are assumed free.
    On every cell it senses the true occupancy of the cells within Chebyshev distance
    ``sense_radius`` (radius 1: its 8 neighbours) and plans :func:`astar` on its belief. It
    follows the plan one move at a time, sensing after each; when a newly sensed obstacle lies on
    the rest of the plan or makes one of its diagonals cut a corner, it replans from where it
    stands. The next move's cells are always within radius 1, so they are sensed before the
    move: the robot never collides. Believed obstacles are true ones, so a plan exists whenever
    the goal is reachable, and every replan follows new knowledge of a finite map, so the walk
    ends; it gives up (``reached_goal`` False) only when its belief has no path to the goal.
    """
    obs, start, goal = _check_problem(obstacles, start, goal, connectivity)
    if (
        isinstance(sense_radius, bool)
        or not isinstance(sense_radius, int | np.integer)
        or sense_radius < 1
    ):
        raise ValueError(f"sense_radius: got {sense_radius!r}, allowed an integer >= 1")
    r = int(sense_radius)
    h, w = obs.shape
    if obs[start[1], start[0]] or obs[goal[1], goal[0]]:
        return SensingResult([], False, 0, 0, 0)

    belief = np.zeros_like(obs)  # obstacles sensed so far; unknown cells count as free
    known = np.zeros_like(obs)

    def sense(cell) -> bool:
        """Sense around ``cell``; True if an obstacle not known before was found."""
        x, y = cell
        y0, y1, x0, x1 = max(y - r, 0), min(y + r, h - 1) + 1, max(x - r, 0), min(x + r, w - 1) + 1
        new = obs[y0:y1, x0:x1] & ~known[y0:y1, x0:x1]
        known[y0:y1, x0:x1] = True
        belief[y0:y1, x0:x1] |= new
        return bool(new.any())

    sense(start)
    route = astar(belief, start, goal, connectivity)
    path, replans, collisions, i = [start], 0, 0, 0
    while route is not None and path[-1] != goal:
        here, nxt = route[i], route[i + 1]
        collisions += not _legal_move(obs, here, nxt)
        path.append(nxt)
        i += 1
        if sense(nxt) and not all(
            _legal_move(belief, a, b) for a, b in itertools.pairwise(route[i:])
        ):
            route, i = astar(belief, nxt, goal, connectivity), 0
            replans += 1
    return SensingResult(path, path[-1] == goal, replans, collisions, int(known.sum()))


def potential_minima(grid_map) -> list:
    """Free cells reachable from the start, other than the goal, from which no legal move
    lowers the map-free distance to the goal (Manhattan when 4-connected, Chebyshev when
    8-connected; the world's ``manhattan`` potential): the local minima where steepest descent
    on that potential stops. An analysis of a map (it reads the whole map), never given to a
    learner. Sorted (x, y) cells."""
    obs = np.asarray(grid_map.obstacles, dtype=bool)
    goal, conn = tuple(grid_map.goal), grid_map.connectivity
    seen, frontier = {tuple(grid_map.start)}, [tuple(grid_map.start)]
    while frontier:
        cell = frontier.pop()
        for nxt in neighbours(obs, *cell, conn):
            if nxt not in seen:
                seen.add(nxt)
                frontier.append(nxt)
    minima = []
    for cell in seen - {goal}:
        here = _heuristic(cell, goal, conn)
        if all(_heuristic(n, goal, conn) >= here for n in neighbours(obs, *cell, conn)):
            minima.append(cell)
    return sorted(minima)
