"""The exact check of a world: value iteration over the whole tabular MDP of a map.

A reward setting must never make a collision or a detour the optimal behaviour. Shaping,
penalties, a terminal collision and the learner's discount interact in ways that are easy to get
wrong (a terminal collision that pays ``w * h(s)`` beats the whole path when the shaping's gamma
differs from the learner's), and the only cheap way to be sure is to solve the MDP exactly.

The MDP is the one a learner optimises: a state is a free cell (with the robot's heading when the
world shows it, so a turn cost is part of the MDP), the reward and the next cell come
from :meth:`GridNavEnv.step` itself (so the check reads the env's real reward, not a copy of its
formula), reaching the goal or a terminal collision ends the episode, and a time-out does not
(learners bootstrap through truncation, so their objective is the infinite-horizon discounted
return). :func:`check_world` then asks, for every cell from which the goal can be reached, that
the optimal moves are exactly moves along a shortest path: every other move, a collision or a
detour, must be worth strictly less.

JAX is imported inside functions, so ``import gridnav`` stays light.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from gridnav.world.maps import GridMap

TOLERANCE = 1e-9
"""A shortest-path move must beat every other move by more than this (in return units)."""
MAX_ITERATIONS = 100_000
"""Value-iteration sweeps before the check gives up (only gamma = 1 worlds get near it)."""


@dataclass(frozen=True)
class Tables:
    """The tabular MDP of one map, from the env's own ``step``. A state is a cell (C = H * W,
    row-major ``y * W + x``; rows of obstacle cells are present but never used) or, in a world
    with a heading, a cell and the robot's heading: state ``cell * K + heading + 1`` with
    ``K = A + 1`` (heading -1, none, first). ``S = C * K`` (K = 1 without a heading)."""

    next_cell: np.ndarray  # i64[S, A], the next state's index (named for the headless case)
    reward: np.ndarray  # f64[S, A]
    terminal: np.ndarray  # bool[S, A], the move ends the episode
    collided: np.ndarray  # bool[S, A], the move is blocked
    headings: int = 1  # K: states per cell

    def cell_of(self, state):
        """The cell index of a state index (or array of them)."""
        return state // self.headings


@dataclass(frozen=True)
class WorldCheck:
    """The verdict of :func:`check_world` for one map, world and learner discount."""

    ok: bool
    """True if from every cell that reaches the goal, only shortest-path moves are optimal."""
    problem: str
    """Empty when ``ok``; else one sentence naming the cell, the move and why."""
    margin: float
    """The smallest gap between the best shortest-path move and the best other move, over all
    cells (> 0 when ``ok``)."""
    values: np.ndarray
    """f64[H, W]: the optimal value of each cell (NaN on obstacles and unreachable cells)."""


@functools.lru_cache(maxsize=32)
def _step_all(env, with_heading: bool):
    """A compiled function ``params -> (next pos, next heading, reward, terminated, collided)``
    of every state and action: ``[S, A]`` each (states as in :class:`Tables`)."""
    import jax
    import jax.numpy as jnp

    from gridnav.world.env import EnvState

    ys, xs = np.mgrid[0 : env.height, 0 : env.width]
    cells = np.stack([xs.ravel(), ys.ravel()], axis=1)
    headings = np.arange(-1, env.num_actions) if with_heading else np.array([-1])
    pos = jnp.asarray(np.repeat(cells, len(headings), axis=0), jnp.int32)
    heading = jnp.asarray(np.tile(headings, len(cells)), jnp.int32)
    actions = jnp.arange(env.num_actions)
    key = jax.random.key(0)

    def one(pos, heading, action, params):
        state = EnvState(pos=pos, t=jnp.zeros((), jnp.int32), heading=heading)
        _, nxt, reward, terminated, _, info = env.step(key, state, action, params)
        return nxt.pos, nxt.heading, reward, terminated, info["collided"]

    per_action = jax.vmap(one, in_axes=(None, None, 0, None))
    return jax.jit(
        lambda params: jax.vmap(per_action, in_axes=(0, 0, None, None))(
            pos, heading, actions, params
        )
    )


def tables(grid_map: GridMap, world=None, discount: float | None = None) -> Tables:
    """The tabular MDP of ``grid_map`` under ``world`` (a ``WorldConfig``; default world), with
    the shaping's gamma resolved against the learner's ``discount`` as a study does. A world
    with a heading gets (cell, heading) states."""
    from gridnav.world.env import GridNavEnv, WorldConfig

    world = world or WorldConfig()
    env = GridNavEnv.for_map(grid_map, heading=world.heading)
    params = env.make_params(grid_map, world, discount=discount)
    k = env.num_actions + 1 if world.heading else 1
    pos, heading, reward, terminal, collided = (
        np.asarray(a) for a in _step_all(env, world.heading)(params)
    )
    cell = pos[..., 1].astype(np.int64) * grid_map.width + pos[..., 0]
    nxt = cell * k + (heading.astype(np.int64) + 1 if world.heading else 0)
    return Tables(nxt, reward.astype(np.float64), terminal.astype(bool), collided.astype(bool), k)


def value_iteration(t: Tables, gamma: float) -> tuple[np.ndarray, np.ndarray, bool]:
    """Optimal ``(Q f64[C, A], V f64[C], converged)`` of ``Q = r + gamma (1 - terminal) V(s')``.

    Sweeps until the largest change is below 1e-12 (or ``MAX_ITERATIONS``).
    """
    cont = gamma * (~t.terminal)
    v = np.zeros(t.reward.shape[0])
    for _ in range(MAX_ITERATIONS):
        q = t.reward + cont * v[t.next_cell]
        v_new = q.max(axis=1)
        if np.max(np.abs(v_new - v)) < 1e-12:
            return q, v_new, True
        v = v_new
    return q, v, False


def check_world(grid_map: GridMap, world=None, gamma: float = 0.95) -> WorldCheck:
    """Solve the MDP of ``grid_map`` under ``world`` at the learner's ``gamma`` exactly and check
    that, from every cell that reaches the goal, the optimal moves are the shortest-path moves
    (never a collision, never a detour), and that the time limit leaves room for the path.

    The shaping uses ``world.gamma``, or ``gamma`` itself when that is None (as in a study)."""
    from gridnav.world.env import WorldConfig

    world = world or WorldConfig()
    if world.potential == "belief":
        for end in belief_ends(world):
            result = check_world(grid_map, end, gamma)
            if not result.ok:
                return result
        return result
    max_steps = world.max_steps or 2 * grid_map.width * grid_map.height
    if max_steps < grid_map.optimal_length:
        return WorldCheck(
            False,
            f"max_steps {max_steps} is shorter than the shortest path ({grid_map.optimal_length} "
            "moves), so no episode can reach the goal",
            float("nan"),
            np.full(grid_map.obstacles.shape, np.nan),
        )
    return judge(grid_map, tables(grid_map, world, gamma), gamma)


def judge(grid_map: GridMap, t: Tables, gamma: float) -> WorldCheck:
    """The verdict on the MDP ``t`` of ``grid_map`` at discount ``gamma`` (see check_world)."""
    from gridnav.world.actions import Action
    from gridnav.world.planners import distance_field

    h, w = grid_map.height, grid_map.width
    cell_dist = np.asarray(
        distance_field(grid_map.obstacles, grid_map.goal, grid_map.connectivity)
    ).reshape(-1)
    dist = np.repeat(cell_dist, t.headings)  # per state
    q, v, converged = value_iteration(t, gamma)
    first = np.arange(0, len(v), t.headings)  # each cell's state before its first move
    values = np.where(cell_dist >= 0, v[first], np.nan).reshape(h, w)
    if not converged:
        return WorldCheck(False, f"the values do not converge at gamma {gamma}", np.nan, values)
    states = np.flatnonzero((dist > 0) & _on_path(grid_map, t, cell_dist))
    good = ~t.collided[states] & (dist[t.next_cell[states]] == dist[states, None] - 1)
    best_good = np.where(good, q[states], -np.inf).max(axis=1)
    best_bad = np.where(good, -np.inf, q[states]).max(axis=1)
    gap = best_good - best_bad
    worst = int(np.argmin(gap))
    margin = float(gap[worst])
    if margin > TOLERANCE:
        return WorldCheck(True, "", margin, values)
    state = int(states[worst])
    action = int(np.argmax(np.where(good[worst], -np.inf, q[state])))
    kind = "a collision" if t.collided[state, action] else "a move off every shortest path"
    tie = "ties with" if abs(margin) <= TOLERANCE else "beats"
    cell = int(t.cell_of(state))
    x, y = cell % w, cell // w
    heading = state % t.headings - 1
    facing = f" heading {Action(heading).name}" if t.headings > 1 and heading >= 0 else ""
    problem = (
        f"at cell ({x}, {y}){facing} the move {Action(action).name} ({kind}, worth "
        f"{q[state, action]:.4g}) {tie} the best shortest-path move ({best_good[worst]:.4g})"
    )
    return WorldCheck(False, problem, margin, values)


def _on_path(grid_map: GridMap, t: Tables, cell_dist: np.ndarray) -> np.ndarray:
    """bool[S]: the states the check asks about. Without a heading, every cell. With one, a
    cell before its first move, or entered along a shortest path (the previous cell, one move
    back along the heading, is one step farther from the goal): the states a shortest path
    passes through. A cell the robot entered by a detour is left out, since from there going on
    a little farther can rightly beat turning all the way back."""
    if t.headings == 1:
        return np.ones(len(cell_dist), bool)
    from gridnav.world.actions import MOVES

    h, w = grid_map.height, grid_map.width
    ys, xs = np.divmod(np.arange(h * w), w)
    keep = np.zeros((h * w, t.headings), bool)
    keep[:, 0] = True
    for heading in range(t.headings - 1):
        px, py = xs - MOVES[heading][0], ys - MOVES[heading][1]
        inside = (px >= 0) & (px < w) & (py >= 0) & (py < h)
        prev = np.where(inside, py * w + px, 0)
        keep[:, heading + 1] = inside & (cell_dist[prev] == cell_dist + 1) & (cell_dist >= 0)
    return keep.reshape(-1)


def belief_ends(world) -> tuple:
    """The two worlds a belief-potential ``world`` is checked as. The belief starts as the
    Manhattan potential and ends, once the robot has sensed every obstacle it can reach, as the
    shortest-path one; in between it is a lower bound that tightens, and the MDP with the
    sensed map in its states is too large to solve here."""
    import dataclasses

    return tuple(dataclasses.replace(world, potential=p) for p in ("manhattan", "bfs"))


def require_safe_world(grid_map: GridMap, world, gammas: dict) -> None:
    """Raise ``ValueError`` (one line) unless :func:`check_world` passes for every learner.

    ``gammas`` maps a learner's name to its discount. A turn cost that fails is refused with the
    largest one that passes on this map (:func:`turn_bound`).
    """
    if world is not None and world.potential == "belief":
        for end in belief_ends(world):
            require_safe_world(grid_map, end, gammas)
        return
    turn_free = None  # the world without its turn cost (and so without a warm-up)
    if world is not None and world.turn_cost > 0:
        import dataclasses

        turn_free = dataclasses.replace(world, turn_cost=0.0, turn_warmup=0)
    if turn_free is not None and world.turn_warmup:  # the first episodes train turn-free
        require_safe_world(grid_map, turn_free, gammas)
    verdicts = {}  # learners that share a discount share the verdict: one solve per gamma
    for name, gamma in gammas.items():
        if gamma not in verdicts:
            verdicts[gamma] = check_world(grid_map, world, gamma)
        result = verdicts[gamma]
        if result.ok:
            continue
        if turn_free is not None and check_world(grid_map, turn_free, gamma).ok:
            bound = turn_bound(grid_map, turn_free, gamma)
            raise ValueError(
                f"turn_cost: got {world.turn_cost:g}, allowed at most {bound:.3g} on this map "
                f"for {name} (gamma {gamma}): above it {result.problem} (the exact check, "
                "gridnav.world.exact)"
            )
        raise ValueError(
            f"world: refused for {name} (gamma {gamma}) on this map: {result.problem}; "
            "the exact check (gridnav.world.exact) requires that only shortest-path moves are "
            "optimal: lower the shaping or its gamma mismatch, or raise the collision penalty"
        )


def optimal_path(grid_map: GridMap, world=None, gamma: float = 0.95) -> list:
    """The cells of the optimal policy's path from the start (first best move at ties), up to
    the goal or ``2 * H * W`` moves: what a learner that solved the world would walk."""
    t = tables(grid_map, world, gamma)
    q, _, _ = value_iteration(t, gamma)
    w = grid_map.width
    state = (grid_map.start[1] * w + grid_map.start[0]) * t.headings
    path = [tuple(grid_map.start)]
    for _ in range(2 * grid_map.width * grid_map.height):
        action = int(np.argmax(q[state]))
        done = bool(t.terminal[state, action])
        state = int(t.next_cell[state, action])
        cell = int(t.cell_of(state))
        path.append((cell % w, cell // w))
        if done:
            break
    return path


def turn_bound(
    grid_map: GridMap, world, gamma: float, high: float = 2.0, tolerance: float = 1e-3
) -> float:
    """The largest turn cost (to ``tolerance``, at most ``high``) at which :func:`check_world`
    still passes for ``world`` with a heading: above it, from some state a shortest path goes
    through, saving a turn is worth a detour or a collision. 0 when even the smallest cost
    fails. (Passing is assumed to hold on an interval from 0: the bisection looks for its end.)"""
    import dataclasses

    def ok(cost: float) -> bool:
        trial = dataclasses.replace(world, heading=True, turn_cost=cost)
        return check_world(grid_map, trial, gamma).ok

    if ok(high):
        return high
    low = 0.0
    while high - low > tolerance:
        mid = (low + high) / 2
        low, high = (mid, high) if ok(mid) else (low, mid)
    return low
