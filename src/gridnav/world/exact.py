"""The exact check of a world: value iteration over the whole tabular MDP of a map.

A reward setting must never make a collision or a detour the optimal behaviour. Shaping,
penalties, a terminal collision and the learner's discount interact in ways that are easy to get
wrong (a terminal collision that pays ``w * h(s)`` beats the whole path when the shaping's gamma
differs from the learner's), and the only cheap way to be sure is to solve the MDP exactly.

The MDP is the one a learner optimises: a state is a free cell, the reward and the next cell come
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
    """The tabular MDP of one map, from the env's own ``step`` (C = H * W cells, row-major
    ``y * W + x``; rows of obstacle cells are present but never used)."""

    next_cell: np.ndarray  # i64[C, A], the cell index after the move
    reward: np.ndarray  # f64[C, A]
    terminal: np.ndarray  # bool[C, A], the move ends the episode
    collided: np.ndarray  # bool[C, A], the move is blocked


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
def _step_all(env):
    """A compiled function ``params -> (next pos, reward, terminated, collided)`` of every cell
    and action: ``[H*W, A]`` each."""
    import jax
    import jax.numpy as jnp

    from gridnav.world.env import EnvState

    ys, xs = np.mgrid[0 : env.height, 0 : env.width]
    cells = jnp.asarray(np.stack([xs.ravel(), ys.ravel()], axis=1), jnp.int32)
    actions = jnp.arange(env.num_actions)
    key = jax.random.key(0)

    def one(pos, action, params):
        state = EnvState(pos=pos, t=jnp.zeros((), jnp.int32))
        _, nxt, reward, terminated, _, info = env.step(key, state, action, params)
        return nxt.pos, reward, terminated, info["collided"]

    per_action = jax.vmap(one, in_axes=(None, 0, None))
    return jax.jit(
        lambda params: jax.vmap(per_action, in_axes=(0, None, None))(cells, actions, params)
    )


def tables(grid_map: GridMap, world=None, discount: float | None = None) -> Tables:
    """The tabular MDP of ``grid_map`` under ``world`` (a ``WorldConfig``; default world), with
    the shaping's gamma resolved against the learner's ``discount`` as a study does."""
    from gridnav.world.env import GridNavEnv

    env = GridNavEnv.for_map(grid_map)
    params = env.make_params(grid_map, world, discount=discount)
    pos, reward, terminal, collided = (np.asarray(a) for a in _step_all(env)(params))
    next_cell = pos[..., 1].astype(np.int64) * grid_map.width + pos[..., 0]
    return Tables(
        next_cell, reward.astype(np.float64), terminal.astype(bool), collided.astype(bool)
    )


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
    dist = np.asarray(distance_field(grid_map.obstacles, grid_map.goal, grid_map.connectivity))
    dist = dist.reshape(-1)
    q, v, converged = value_iteration(t, gamma)
    values = np.where(dist >= 0, v, np.nan).reshape(h, w)
    if not converged:
        return WorldCheck(False, f"the values do not converge at gamma {gamma}", np.nan, values)
    cells = np.flatnonzero(dist > 0)  # reach the goal, and are not the goal
    good = ~t.collided[cells] & (dist[t.next_cell[cells]] == dist[cells, None] - 1)
    best_good = np.where(good, q[cells], -np.inf).max(axis=1)
    best_bad = np.where(good, -np.inf, q[cells]).max(axis=1)
    gap = best_good - best_bad
    worst = int(np.argmin(gap))
    margin = float(gap[worst])
    if margin > TOLERANCE:
        return WorldCheck(True, "", margin, values)
    cell = int(cells[worst])
    action = int(np.argmax(np.where(good[worst], -np.inf, q[cell])))
    kind = "a collision" if t.collided[cell, action] else "a move off every shortest path"
    tie = "ties with" if abs(margin) <= TOLERANCE else "beats"
    x, y = cell % w, cell // w
    problem = (
        f"at cell ({x}, {y}) the move {Action(action).name} ({kind}, worth "
        f"{q[cell, action]:.4g}) {tie} the best shortest-path move ({best_good[worst]:.4g})"
    )
    return WorldCheck(False, problem, margin, values)


def require_safe_world(grid_map: GridMap, world, gammas: dict) -> None:
    """Raise ``ValueError`` (one line) unless :func:`check_world` passes for every learner.

    ``gammas`` maps a learner's name to its discount.
    """
    for name, gamma in gammas.items():
        result = check_world(grid_map, world, gamma)
        if not result.ok:
            raise ValueError(
                f"world: refused for {name} (gamma {gamma}) on this map: {result.problem}; "
                "the exact check (gridnav.world.exact) requires that only shortest-path moves are "
                "optimal: lower the shaping or its gamma mismatch, or raise the collision penalty"
            )
