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

import math
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gridnav.actions import MOVES, NEIGHBOURS, num_actions
from gridnav.maps import MAX_SIZE, MIN_SIZE, GridMap

OBSERVATION_MODES = ("local", "onehot", "grid")


class EnvParams(NamedTuple):
    """The map and the reward settings of one world (pure data; may carry a batch axis)."""

    obstacles: jax.Array  # bool[H, W], indexed [y, x]
    start: jax.Array  # i32[2], (x, y)
    goal: jax.Array  # i32[2], (x, y)
    distance: jax.Array  # f32[H, W], moves to the goal (BFS); H*W where unreachable
    goal_reward: jax.Array  # f32[]
    step_cost: jax.Array  # f32[], paid on every step
    collision_penalty: jax.Array  # f32[], paid on top of step_cost when a move is blocked
    shaping: jax.Array  # f32[], weight of potential-based distance shaping (0 = off)
    gamma: jax.Array  # f32[], the discount the shaping is potential-based for
    collision_terminal: jax.Array  # bool[], a collision ends the episode
    max_steps: jax.Array  # i32[], time limit (truncation)


class EnvState(NamedTuple):
    """The robot's state within an episode."""

    pos: jax.Array  # i32[2], (x, y)
    t: jax.Array  # i32[], steps taken this episode


@dataclass(frozen=True)
class WorldConfig:
    """Reward and episode settings of the world (validated)."""

    goal_reward: float = 1.0
    """Reward for reaching the goal (the episode then terminates)."""
    step_cost: float = 0.01
    """Cost paid on every step."""
    collision_penalty: float = 0.5
    """Extra cost of a blocked move (into an obstacle or off the grid)."""
    shaping: float = 0.2
    """Weight w of potential-based shaping F = w * (gamma * phi(s') - phi(s)), phi = -(moves to
    the goal), phi(terminal) = 0; 0 turns it off (Ng et al. 1999; see the README's ablation)."""
    gamma: float = 1.0
    """The shaping's gamma. With 1 (default) a move towards the goal earns +w, away -w and a
    blocked move 0. With gamma < 1 a blocked move far from the goal earns w (1 - gamma) d(s) > 0,
    a reward for colliding that we measured to triple collisions; the shortest path is optimal
    either way, and with gamma equal to the learner's the shaping is exactly policy-invariant."""
    collision_terminal: bool = False
    """If true a collision ends the episode (terminated)."""
    max_steps: int | None = None
    """Time limit in steps; None means 2 * width * height."""

    def __post_init__(self):
        for name in ("goal_reward", "step_cost", "collision_penalty", "shaping", "gamma"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name}: got {value!r}, allowed a finite number")
            if not math.isfinite(value):
                raise ValueError(f"{name}: got {value!r}, allowed a finite number")
        if not 0 < self.gamma <= 1:
            raise ValueError(f"gamma: got {self.gamma!r}, allowed a number in (0, 1]")
        if not isinstance(self.collision_terminal, bool):
            raise ValueError(
                f"collision_terminal: got {self.collision_terminal!r}, allowed true or false"
            )
        if self.max_steps is not None and (
            isinstance(self.max_steps, bool)
            or not isinstance(self.max_steps, int)
            or self.max_steps <= 0
        ):
            raise ValueError(f"max_steps: got {self.max_steps!r}, allowed an integer >= 1")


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

    @classmethod
    def for_map(cls, grid_map: GridMap, observation: str = "local") -> GridNavEnv:
        """The env whose shape and moves fit ``grid_map``."""
        return cls(grid_map.width, grid_map.height, grid_map.connectivity, observation)

    # ------------------------------------------------------------------ shapes
    @property
    def num_actions(self) -> int:
        """Size of the discrete action space."""
        return self.connectivity

    @property
    def observation_shape(self) -> tuple[int, ...]:
        """Shape of one observation."""
        if self.observation == "local":
            return (12,)
        if self.observation == "onehot":
            return (self.width * self.height,)
        return (3, self.height, self.width)

    @property
    def observation_size(self) -> int:
        """Number of floats in one observation (its flattened size)."""
        return int(np.prod(self.observation_shape))

    # ------------------------------------------------------------------ params
    def make_params(self, grid_map: GridMap, world: WorldConfig | None = None) -> EnvParams:
        """Pure-data params for ``grid_map`` with the reward settings of ``world``."""
        world = world or WorldConfig()
        if (grid_map.width, grid_map.height) != (self.width, self.height):
            raise ValueError(
                f"map: got a {grid_map.width}x{grid_map.height} map, allowed the env's "
                f"{self.width}x{self.height}"
            )
        from gridnav.planners import distance_field

        obstacles = jnp.asarray(grid_map.obstacles)
        goal = jnp.asarray(grid_map.goal, dtype=jnp.int32)
        dist = distance_field(obstacles, goal, self.connectivity)
        unreachable = float(self.width * self.height)
        dist = jnp.where(dist < 0, unreachable, dist).astype(jnp.float32)
        max_steps = world.max_steps or 2 * self.width * self.height
        f32 = jnp.float32
        return EnvParams(
            obstacles=obstacles,
            start=jnp.asarray(grid_map.start, dtype=jnp.int32),
            goal=goal,
            distance=dist,
            goal_reward=jnp.asarray(world.goal_reward, f32),
            step_cost=jnp.asarray(world.step_cost, f32),
            collision_penalty=jnp.asarray(world.collision_penalty, f32),
            shaping=jnp.asarray(world.shaping, f32),
            gamma=jnp.asarray(world.gamma, f32),
            collision_terminal=jnp.asarray(world.collision_terminal),
            max_steps=jnp.asarray(max_steps, jnp.int32),
        )

    # ------------------------------------------------------------------ dynamics
    def reset(self, key: jax.Array, params: EnvParams) -> tuple[jax.Array, EnvState]:
        """Start an episode at ``params.start``. ``key`` is unused today (fixed start)."""
        del key
        state = EnvState(pos=params.start, t=jnp.zeros((), jnp.int32))
        return self.observe(state, params), state

    def step(self, key: jax.Array, state: EnvState, action: jax.Array, params: EnvParams):
        """One move. Returns ``(obs, state, reward, terminated, truncated, info)``.

        ``terminated``: the goal was reached (or a terminal collision); ``truncated``: the time
        limit, and never together with ``terminated``. ``info`` always has the same keys.
        """
        del key
        moves = jnp.asarray(MOVES[: self.connectivity])
        delta = moves[action]
        target = state.pos + delta
        blocked = self._blocked(params.obstacles, state.pos, delta)
        pos = jnp.where(blocked, state.pos, target)
        t = state.t + 1
        reached = jnp.all(pos == params.goal)
        terminated = reached | (blocked & params.collision_terminal)
        truncated = (t >= params.max_steps) & ~terminated

        phi_old = -params.distance[state.pos[1], state.pos[0]]
        phi_new = -params.distance[pos[1], pos[0]]
        # phi(terminal) = 0 keeps the shaping potential-based (policy-invariant).
        phi_new = jnp.where(terminated, 0.0, phi_new)
        reward = (
            -params.step_cost
            - blocked * params.collision_penalty
            + reached * params.goal_reward
            + params.shaping * (params.gamma * phi_new - phi_old)
        ).astype(jnp.float32)

        new_state = EnvState(pos=pos, t=t)
        info = {"collided": blocked, "reached_goal": reached, "position": pos}
        return self.observe(new_state, params), new_state, reward, terminated, truncated, info

    def _blocked(self, obstacles, pos, delta):
        """True if moving from ``pos`` by ``delta`` hits a wall, an obstacle or a cut corner."""
        target = pos + delta
        blocked = ~self._free(obstacles, target)
        if self.connectivity == 8:
            diagonal = (delta[0] != 0) & (delta[1] != 0)
            side_x = self._free(obstacles, jnp.stack([target[0], pos[1]]))
            side_y = self._free(obstacles, jnp.stack([pos[0], target[1]]))
            blocked = blocked | (diagonal & ~(side_x & side_y))
        return blocked

    def _free(self, obstacles, cell):
        x, y = cell[0], cell[1]
        inside = (x >= 0) & (x < self.width) & (y >= 0) & (y < self.height)
        xs = jnp.clip(x, 0, self.width - 1)
        ys = jnp.clip(y, 0, self.height - 1)
        return inside & ~obstacles[ys, xs]

    # ------------------------------------------------------------------ observations
    def observe(self, state: EnvState, params: EnvParams) -> jax.Array:
        """The observation of ``state`` in this env's encoding (f32, ``observation_shape``)."""
        x, y = state.pos[0], state.pos[1]
        if self.observation == "local":
            scale = jnp.array([self.width - 1, self.height - 1], jnp.float32)
            position = state.pos / scale
            offset = (params.goal - state.pos) / scale
            cells = state.pos + jnp.asarray(NEIGHBOURS)
            occupied = ~jax.vmap(self._free, in_axes=(None, 0))(params.obstacles, cells)
            return jnp.concatenate([position, offset, occupied.astype(jnp.float32)])
        if self.observation == "onehot":
            return jax.nn.one_hot(y * self.width + x, self.width * self.height)
        here = jnp.zeros((self.height, self.width), jnp.float32).at[y, x].set(1.0)
        goal = jnp.zeros((self.height, self.width), jnp.float32)
        goal = goal.at[params.goal[1], params.goal[0]].set(1.0)
        return jnp.stack([params.obstacles.astype(jnp.float32), here, goal])


def auto_reset(env: GridNavEnv, key, params, obs, state, done):
    """Begin a new episode where ``done``; else keep ``(obs, state)``. Works unbatched."""
    obs_reset, state_reset = env.reset(key, params)
    state = jax.tree.map(lambda r, s: jnp.where(done, r, s), state_reset, state)
    obs = jnp.where(done, obs_reset, obs)
    return obs, state
