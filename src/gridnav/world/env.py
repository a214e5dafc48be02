"""The navigation world as a pure JAX environment (gymnax style).

``GridNavEnv`` is static (shapes and modes: hashable, safe to close over in ``jit``);
``EnvParams`` is pure data (the map and the reward settings) and ``EnvState`` the robot's state,
both pytrees, so ``reset``/``step`` are jit-, vmap- and scan-able. The PRNG key is always the
first argument and never stored. ``step`` does not reset; :func:`auto_reset` does, so a learner
keeps the true next observation for bootstrapping at a time-out.

Collision: an attempted move into an obstacle or off the grid (or a diagonal that cuts a blocked
corner). The robot stays, the collision penalty is paid and ``info["collided"]`` is set; the
episode goes on unless ``collision_terminal``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gridnav.world.actions import MOVES, NEIGHBOURS, TURN_UNITS, num_actions
from gridnav.world.config import (  # noqa: F401  (re-exported)
    BELIEF_SWEEPS,
    DEFAULT_DISCOUNT,
    OBSERVATION_MODES,
    ORACLE_POTENTIALS,
    POTENTIALS,
    WorldConfig,
    oracles_of,
)
from gridnav.world.maps import MAX_SIZE, MIN_SIZE, GridMap
from gridnav.world.threefry import unroll_on_cpu

unroll_on_cpu()  # the same random bits, fewer kernels to compile (gridnav.world.threefry)


class EnvParams(NamedTuple):
    """The map and the reward settings of one world (pure data; may carry a batch axis)."""

    obstacles: jax.Array  # bool[H, W], indexed [y, x]
    start: jax.Array  # i32[2], (x, y)
    goal: jax.Array  # i32[2], (x, y)
    shaping_distance: jax.Array  # f32[H, W], h of the potential phi = -h (potential_table)
    goal_reward: jax.Array  # f32[]
    step_cost: jax.Array  # f32[], paid on every step
    collision_penalty: jax.Array  # f32[], paid on top of step_cost when a move is blocked
    shaping: jax.Array  # f32[], weight of potential-based distance shaping (0 = off)
    gamma: jax.Array  # f32[], the discount the shaping is potential-based for
    collision_terminal: jax.Array  # bool[], a collision ends the episode
    max_steps: jax.Array  # i32[], time limit (truncation)
    turn_cost: jax.Array  # f32[], paid per right angle of heading change between moves
    turn_warmup: jax.Array  # f32[], episodes over which the turn cost ramps in (0: none)
    # Per-cell tables (:func:`cell_tables`), so a step is a few gathers; cell index y * W + x.
    moves: jax.Array  # i32[H*W, A], the cell each move leads to (the same cell when blocked)
    cell_obs: jax.Array  # f32[H*W, 12], the `local` observation of each cell, heading apart


class EnvState(NamedTuple):
    """The robot's state within an episode."""

    pos: jax.Array  # i32[2], (x, y)
    t: jax.Array  # i32[], steps taken this episode
    heading: jax.Array  # i32[], the action of the last move made (-1: none yet this episode)
    # With the belief potential (GridNavEnv.belief) the robot's memory of the map, kept across
    # the episodes of one experiment (auto_reset); None otherwise.
    known: jax.Array | None = None  # bool[H, W], the obstacles the robot has sensed so far
    belief: jax.Array | None = None  # f32[H, W], its distance to the goal on that map (below)


@dataclass(frozen=True)
class GridNavEnv:
    """Static description of a grid world: its size, moves and observation encoding."""

    width: int = 10
    """Number of columns, 2..256."""
    height: int = 10
    """Number of rows, 2..256."""
    connectivity: int = 4
    """4 (up, right, down, left) or 8 (adds diagonals; no corner cutting)."""
    observation: str = "local"
    """`local` (position, goal offset, 8 neighbours), `onehot` (cell index) or `grid` (image)."""
    heading: bool = False
    """Append the robot's heading (one-hot over the moves) to the `local` observation."""
    belief: bool = False
    """The state keeps the robot's sensed map and its belief distance (``potential =
    "belief"``); build it with :meth:`for_world`."""

    def __post_init__(self):
        for name in ("width", "height"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, int)
                or not (MIN_SIZE <= value <= MAX_SIZE)
            ):
                raise ValueError(
                    f"{name}: got {value!r}, allowed an integer in [{MIN_SIZE}, {MAX_SIZE}]"
                )
        num_actions(self.connectivity)
        if self.observation not in OBSERVATION_MODES:
            raise ValueError(
                f"observation: got {self.observation!r}, allowed one of "
                + ", ".join(OBSERVATION_MODES)
            )
        if self.heading and self.observation != "local":
            raise ValueError(
                f"heading: got true with observation {self.observation!r}, allowed with the "
                "local observation only"
            )

    @classmethod
    def for_map(
        cls, grid_map: GridMap, observation: str = "local", heading: bool = False
    ) -> GridNavEnv:
        """The env whose shape and moves fit ``grid_map`` (``heading``: the world's)."""
        return cls(grid_map.width, grid_map.height, grid_map.connectivity, observation, heading)

    @classmethod
    def for_world(cls, grid_map: GridMap, world: WorldConfig, observation: str = "local"):
        """The env for ``grid_map`` and everything of ``world`` that shapes the state (the
        heading, the belief potential's memory)."""
        return cls(
            grid_map.width,
            grid_map.height,
            grid_map.connectivity,
            observation,
            world.heading,
            world.potential == "belief",
        )

    # ------------------------------------------------------------------ shapes
    @property
    def num_actions(self) -> int:
        """Size of the discrete action space."""
        return self.connectivity

    @property
    def observation_shape(self) -> tuple[int, ...]:
        """Shape of one observation."""
        if self.observation == "local":
            return (12 + self.num_actions * self.heading,)
        if self.observation == "onehot":
            return (self.width * self.height,)
        return (3, self.height, self.width)

    @property
    def observation_size(self) -> int:
        """Number of floats in one observation (its flattened size)."""
        return int(np.prod(self.observation_shape))

    # ------------------------------------------------------------------ params
    def make_params(
        self, grid_map: GridMap, world: WorldConfig | None = None, discount: float | None = None
    ) -> EnvParams:
        """Pure-data params for ``grid_map`` with the reward settings of ``world``.

        ``discount`` is the learner's gamma: the shaping uses it when ``world.gamma`` is None
        (and ``DEFAULT_DISCOUNT`` when both are None).
        """
        world = world or WorldConfig()
        gamma = world.shaping_gamma(discount)
        if (world.potential == "belief") != self.belief:
            raise ValueError(
                f"potential: got {world.potential!r} for an env with belief={self.belief}; "
                "allowed only together (build the env with GridNavEnv.for_world)"
            )
        if (grid_map.width, grid_map.height) != (self.width, self.height):
            raise ValueError(
                f"map: got a {grid_map.width}x{grid_map.height} map, allowed the env's "
                f"{self.width}x{self.height}"
            )
        obstacles = jnp.asarray(grid_map.obstacles)
        goal = jnp.asarray(grid_map.goal, dtype=jnp.int32)
        max_steps = world.max_steps or 2 * self.width * self.height
        f32 = jnp.float32
        moves, cell_obs = cell_tables(grid_map.obstacles, grid_map.goal, self.connectivity)
        return EnvParams(
            obstacles=obstacles,
            start=jnp.asarray(grid_map.start, dtype=jnp.int32),
            goal=goal,
            shaping_distance=potential_table(world.potential, obstacles, goal, self.connectivity),
            goal_reward=jnp.asarray(world.goal_reward, f32),
            step_cost=jnp.asarray(world.step_cost, f32),
            collision_penalty=jnp.asarray(world.collision_penalty, f32),
            shaping=jnp.asarray(world.shaping, f32),
            gamma=jnp.asarray(gamma, f32),
            collision_terminal=jnp.asarray(world.collision_terminal),
            max_steps=jnp.asarray(max_steps, jnp.int32),
            turn_cost=jnp.asarray(world.turn_cost, f32),
            turn_warmup=jnp.asarray(world.turn_warmup, f32),
            moves=jnp.asarray(moves),
            cell_obs=jnp.asarray(cell_obs),
        )

    def with_obstacles(self, params: EnvParams, obstacles) -> EnvParams:
        """``params`` on another obstacle layout ``obstacles`` bool[H, W] (jit-able): the
        per-cell tables are rebuilt with it; replacing ``obstacles`` alone would leave them
        describing the old layout."""
        moves, cell_obs = cell_tables(obstacles, params.goal, self.connectivity, xp=jnp)
        return params._replace(obstacles=obstacles, moves=moves, cell_obs=cell_obs)

    # ------------------------------------------------------------------ dynamics
    def reset(self, key: jax.Array, params: EnvParams) -> tuple[jax.Array, EnvState]:
        """Start an episode at ``params.start``. ``key`` is unused today (fixed start)."""
        del key
        state = EnvState(pos=params.start, t=jnp.zeros((), jnp.int32), heading=jnp.int32(-1))
        if self.belief:  # nothing known yet: the free-space distance (params.shaping_distance)
            known = self._sense(jnp.zeros_like(params.obstacles), params, params.start)
            belief = self._sweeps(params.shaping_distance, known, params.goal)
            state = state._replace(known=known, belief=belief)
        return self.observe(state, params), state

    def _sense(self, known, params: EnvParams, pos):
        """``known`` with the obstacles among the 8 neighbours of ``pos`` added (what the
        `local` observation reports)."""
        ys, xs = jnp.mgrid[0 : self.height, 0 : self.width]
        near = (jnp.abs(xs - pos[0]) <= 1) & (jnp.abs(ys - pos[1]) <= 1)
        return known | (near & params.obstacles)

    def _sweeps(self, belief, known, goal):
        """``BELIEF_SWEEPS`` Bellman relaxations ``h(c) = 1 + min h(neighbour)`` on the sensed
        map (unknown cells free, no corner cutting), h = 0 at the goal and H*W at known
        obstacles and unreachable cells. From a lower bound of the true belief distance (the
        last one: sensing more obstacles only lengthens paths) they rise towards it and never
        pass it, so h stays a lower bound and reaches the exact value as steps go on."""
        height, width = belief.shape
        big = float(height * width)
        blocked = jnp.pad(known, 1, constant_values=True)

        def sweep(h, _):
            padded = jnp.pad(h, 1, constant_values=big)
            best = jnp.full_like(h, big)
            for dx, dy in MOVES[: self.connectivity].tolist():
                rows, cols = slice(1 + dy, 1 + dy + height), slice(1 + dx, 1 + dx + width)
                ok = ~blocked[rows, cols]
                if dx and dy:
                    ok &= ~blocked[1 : 1 + height, cols] & ~blocked[rows, 1 : 1 + width]
                best = jnp.minimum(best, jnp.where(ok, padded[rows, cols], big))
            h = jnp.where(known, big, jnp.minimum(best + 1.0, big))
            return h.at[goal[1], goal[0]].set(0.0), None

        return jax.lax.scan(sweep, belief, None, length=BELIEF_SWEEPS)[0]

    def step(self, key: jax.Array, state: EnvState, action: jax.Array, params: EnvParams):
        """One move. Returns ``(obs, state, reward, terminated, truncated, info)``.

        ``terminated``: the goal was reached (or a terminal collision); ``truncated``: the time
        limit, and never together with ``terminated``. ``info`` always has the same keys.
        """
        del key
        # Cells are indices y * W + x into the per-cell tables: a step is a few 1-D gathers
        # (2-D gathers and comparing (x, y) pairs were measured 1.2x slower at 10,000 envs).
        here = state.pos[1] * self.width + state.pos[0]
        there = params.moves[here, action]
        blocked = there == here  # every move changes the cell unless it is blocked
        pos = jnp.stack([there % self.width, there // self.width]).astype(jnp.int32)
        t = state.t + 1
        reached = there == params.goal[1] * self.width + params.goal[0]
        terminated = reached | (blocked & params.collision_terminal)
        truncated = (t >= params.max_steps) & ~terminated

        # The belief potential is the robot's map as it stood before this move, for both cells.
        dist = (state.belief if self.belief else params.shaping_distance).reshape(-1)
        # A move made from a heading pays for the angle turned; a blocked move turns nothing.
        units = jnp.asarray(TURN_UNITS[: self.connectivity, : self.connectivity])
        turned = jnp.where(blocked | (state.heading < 0), 0.0, units[state.heading, action])
        reward = (
            -params.step_cost
            - blocked * params.collision_penalty
            + reached * params.goal_reward
            + shaping_term(params, dist[here], dist[there], reached)
            - params.turn_cost * turned
        ).astype(jnp.float32)

        heading = jnp.where(blocked, state.heading, action).astype(jnp.int32)
        new_state = EnvState(pos=pos, t=t, heading=heading)
        if self.belief:
            known = self._sense(state.known, params, pos)
            belief = self._sweeps(state.belief, known, params.goal)
            new_state = new_state._replace(known=known, belief=belief)
        info = {"collided": blocked, "reached_goal": reached, "position": pos}
        obs = self._observe_cell(there, new_state, params)
        return obs, new_state, reward, terminated, truncated, info

    # ------------------------------------------------------------------ observations
    def observe(self, state: EnvState, params: EnvParams) -> jax.Array:
        """The observation of ``state`` in this env's encoding (f32, ``observation_shape``).

        :meth:`step` observes through :meth:`_observe_cell` (it has the new cell's index
        already), so a subclass that changes what the robot observes overrides that one."""
        return self._observe_cell(state.pos[1] * self.width + state.pos[0], state, params)

    def _observe_cell(self, cell: jax.Array, state: EnvState, params: EnvParams) -> jax.Array:
        """:meth:`observe` with the robot's cell index ``cell`` (y * W + x) already known."""
        if self.observation == "local":
            local = params.cell_obs[cell]
            if not self.heading:
                return local
            # one-hot of the last move; all zeros before the first
            return jnp.concatenate([local, jax.nn.one_hot(state.heading, self.num_actions)])
        if self.observation == "onehot":
            return jax.nn.one_hot(cell, self.width * self.height)
        here = jnp.zeros(self.width * self.height, jnp.float32).at[cell].set(1.0)
        here = here.reshape(self.height, self.width)
        goal = jnp.zeros((self.height, self.width), jnp.float32)
        goal = goal.at[params.goal[1], params.goal[0]].set(1.0)
        return jnp.stack([params.obstacles.astype(jnp.float32), here, goal])


def cell_tables(obstacles, goal, connectivity: int, xp=np):
    """``(moves, cell_obs)`` of :class:`EnvParams` for ``obstacles`` bool[..., H, W] and
    ``goal`` i32[..., 2] (leading axes: a stack of maps).

    ``moves[c, a]`` is the cell (index y * W + x) that move ``a`` leads to from cell ``c``: the
    same cell when the move is blocked (off the grid, into an obstacle, or a diagonal cutting a
    blocked corner). ``cell_obs[c]`` is the `local` observation there without the heading:
    position / (W - 1, H - 1), goal offset / (W - 1, H - 1), then the occupancy of the 8
    neighbours in ``NEIGHBOURS`` order (off the grid counts as occupied). Both depend only on
    the map, so the step reads them instead of computing them. ``xp`` is ``numpy`` (host side,
    nothing to compile) or ``jax.numpy`` (inside a traced function); the values are the same.
    """
    height, width = obstacles.shape[-2:]
    cells = xp.arange(height * width, dtype=np.int32)
    xs, ys = cells % width, cells // width

    def free(x, y):
        inside = (x >= 0) & (x < width) & (y >= 0) & (y < height)
        return inside & ~obstacles[..., xp.clip(y, 0, height - 1), xp.clip(x, 0, width - 1)]

    moves = []
    for dx, dy in MOVES[:connectivity].tolist():
        ok = free(xs + dx, ys + dy)
        if dx and dy:  # no corner cutting: both side cells must be free too
            ok = ok & free(xs + dx, ys) & free(xs, ys + dy)
        moves.append(xp.where(ok, (ys + dy) * width + xs + dx, cells))
    moves = xp.stack(moves, axis=-1).astype(np.int32)

    goal = xp.asarray(goal, dtype=np.int32)
    # Times the f32 reciprocal, not divided: the step computed these inside jit, where XLA
    # turns a division by a constant into that product, and every saved result used its values.
    inverse = xp.asarray([1 / np.float32(width - 1), 1 / np.float32(height - 1)], np.float32)
    pos = xp.stack([xs, ys], axis=-1)
    offset = (goal[..., None, :] - pos).astype(np.float32) * inverse
    position = xp.broadcast_to(pos.astype(np.float32) * inverse, offset.shape)
    occupied = xp.stack([~free(xs + dx, ys + dy) for dx, dy in NEIGHBOURS.tolist()], axis=-1)
    occupied = xp.broadcast_to(occupied, (*offset.shape[:-1], len(NEIGHBOURS)))
    cell_obs = xp.concatenate([position, offset, occupied.astype(np.float32)], axis=-1)
    return moves, cell_obs


@functools.partial(jax.jit, static_argnames=("potential", "connectivity"))  # as distance_field
def potential_table(potential: str, obstacles, goal, connectivity: int) -> jax.Array:
    """f32[H, W]: the distance h of the shaping potential phi = -h for every cell.

    ``manhattan`` depends on the goal's position only (never on ``obstacles``); ``bfs`` is the
    oracle (shortest-path moves on the whole map, H*W where unreachable); ``none`` is zero.
    """
    height, width = obstacles.shape
    if potential == "none":
        return jnp.zeros((height, width), jnp.float32)
    if potential in ("manhattan", "belief"):  # belief: where it starts, nothing sensed
        ys, xs = jnp.mgrid[0:height, 0:width]
        dx, dy = jnp.abs(xs - goal[0]), jnp.abs(ys - goal[1])
        h = dx + dy if connectivity == 4 else jnp.maximum(dx, dy)
        return h.astype(jnp.float32)
    if potential == "bfs":
        from gridnav.world.planners import distance_field

        dist = distance_field(obstacles, goal, connectivity)
        return jnp.where(dist < 0, float(height * width), dist).astype(jnp.float32)
    raise ValueError(f"potential: got {potential!r}, allowed one of " + ", ".join(POTENTIALS))


def shaping_reward(params: EnvParams, dist, pos, next_pos, reached):
    """The shaping term w * (gamma * phi(s') - phi(s)) of a move from cell ``pos`` to
    ``next_pos`` (i32[..., 2], (x, y)), with phi = -``dist`` (f32[H, W]): the potential's table,
    or the robot's belief. Broadcasts over leading axes (DQN relabels a minibatch with it)."""
    h_old = dist[pos[..., 1], pos[..., 0]]
    return shaping_term(params, h_old, dist[next_pos[..., 1], next_pos[..., 0]], reached)


def shaping_term(params: EnvParams, h_old, h_new, reached):
    """w * (gamma * phi(s') - phi(s)) from the distances ``h_old`` of the cell left and
    ``h_new`` of the cell reached (phi = -h)."""
    # phi = 0 at the goal keeps the shaping potential-based. A terminal collision keeps the
    # potential of the cell the robot stays in: giving it phi = 0 too would pay w * h(s) for
    # crashing far from the goal, which beats the whole path when gamma < 1 (found by the
    # exact check in gridnav.world.exact).
    phi_old, phi_new = -h_old, jnp.where(reached, 0.0, -h_new)
    return params.shaping * (params.gamma * phi_new - phi_old)


def for_episode(params: EnvParams, episodes) -> EnvParams:
    """``params`` as episode ``episodes`` (i32[], the experiment's episodes finished) sees them:
    the turn cost scaled by min(1, episodes / turn_warmup), the warm-up's curriculum. Without
    a warm-up the scale is exactly 1, so the params and every result stay bit for bit the same.
    """
    warmup = params.turn_warmup
    ramp = jnp.minimum(1.0, episodes.astype(jnp.float32) / jnp.maximum(warmup, 1.0))
    return params._replace(turn_cost=params.turn_cost * jnp.where(warmup > 0, ramp, 1.0))


def auto_reset(env: GridNavEnv, key, params, obs, state, done):
    """Begin a new episode where ``done``; else keep ``(obs, state)``. Works unbatched. The
    robot keeps its memory of the map (``known``, ``belief``) into the next episode: the map
    is the same, and the robot is."""
    obs_reset, state_reset = env.reset(key, params)
    kept = state
    state = jax.tree.map(lambda r, s: jnp.where(done, r, s), state_reset, state)
    if getattr(kept, "known", None) is not None:  # a robot with a memory of the map
        state = state._replace(known=kept.known, belief=kept.belief)
    obs = jnp.where(done, obs_reset, obs)
    return obs, state
