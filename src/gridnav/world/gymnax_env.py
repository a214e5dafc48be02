"""gymnax adapter: :class:`GridNavGymnax` is a ``gymnax.environments.environment.Environment``
over the same pure core as every learner here (:class:`gridnav.world.env.GridNavEnv`).

Code written for gymnax (PureJaxRL-style training loops, gymnax's own wrappers) runs on it
unchanged: ``env.step`` auto-resets, returns ``(obs, state, reward, terminated, truncated,
info)`` and puts the finished episode's last observation in ``info["final_observation"]`` for
bootstrapping at a time-out. Use :func:`make` (also ``gridnav.make``) the way ``gymnax.make`` is
used::

    env, env_params = gridnav.make("GridNav-v0")            # the paper's map and world
    env, env_params = gridnav.make("GridNav-v0", map="maze", world=WorldConfig(potential="none"))

Needs the ``gymnax`` extra (gymnax >= 1.1: the release whose ``step`` separates terminated from
truncated).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct
from gymnax.environments import environment, spaces

from gridnav.world.env import EnvParams, EnvState, GridNavEnv, WorldConfig
from gridnav.world.maps import GridMap

ENV_IDS = ("GridNav-v0",)


@struct.dataclass
class GymnaxState(environment.EnvState):
    """The robot's state; ``time`` counts this episode's steps (gymnax's truncation clock)."""

    pos: jax.Array  # i32[2], (x, y)
    heading: jax.Array  # i32[], the action of the last move (-1: none yet)
    time: jax.Array  # i32[]


@struct.dataclass
class GymnaxParams(environment.EnvParams):
    """The core's params (map and reward) plus gymnax's time limit.

    ``max_steps_in_episode`` is the one time limit here (gymnax truncates on it); the core's
    own ``world.max_steps`` is set to the same value by :meth:`GridNavGymnax.make_params`.
    """

    world: EnvParams = None
    max_steps_in_episode: int = 200


class GridNavGymnax(environment.Environment[GymnaxState, GymnaxParams]):
    """gridnav's world as a gymnax environment.

    ``grid_map`` fixes the static shape (width, height, moves); ``observation`` and ``heading``
    pick the encoding as in the core. A different map of the same shape or another reward is
    new params (``make_params``), not a new environment, so one compiled program serves all.
    """

    def __init__(
        self,
        grid_map: GridMap | None = None,
        world: WorldConfig | None = None,
        observation: str = "local",
    ):
        super().__init__()
        from gridnav.world.maps import paper_map

        self.grid_map = grid_map if grid_map is not None else paper_map()
        from gridnav.world.gym_env import adapter_world

        self.world = adapter_world(world or WorldConfig())
        self.core = GridNavEnv.for_map(self.grid_map, observation, self.world.heading)

    # ------------------------------------------------------------------ params
    def make_params(
        self,
        grid_map: GridMap | None = None,
        world: WorldConfig | None = None,
        discount: float | None = None,
    ) -> GymnaxParams:
        """Params for ``grid_map`` (default: this env's) and ``world``; ``discount`` is the
        learner's gamma, used by the shaping when ``world.gamma`` is None."""
        from gridnav.world.gym_env import adapter_world

        world = adapter_world(world or self.world)
        core = self.core.make_params(grid_map or self.grid_map, world, discount)
        return GymnaxParams(world=core, max_steps_in_episode=int(core.max_steps))

    @property
    def default_params(self) -> GymnaxParams:
        return self.make_params()

    # ------------------------------------------------------------------ dynamics
    def _core_state(self, state: GymnaxState) -> EnvState:
        return EnvState(pos=state.pos, t=state.time, heading=state.heading)

    def step_env(
        self,
        key: jax.Array,
        state: GymnaxState,
        action: int | float | jax.Array,
        params: GymnaxParams,
    ) -> tuple[jax.Array, GymnaxState, jax.Array, jax.Array, dict[Any, Any]]:
        obs, core, reward, terminated, _, info = self.core.step(
            key, self._core_state(state), jnp.asarray(action, jnp.int32), params.world
        )
        new = GymnaxState(pos=core.pos, heading=core.heading, time=core.t)
        info = {**info, "discount": 1.0 - terminated.astype(jnp.float32)}
        return obs, new, reward, terminated, info

    def reset_env(self, key: jax.Array, params: GymnaxParams) -> tuple[jax.Array, GymnaxState]:
        obs, core = self.core.reset(key, params.world)
        return obs, GymnaxState(pos=core.pos, heading=core.heading, time=core.t)

    def observe(self, key, state: GymnaxState, action, params: GymnaxParams) -> jax.Array:
        del key, action
        return self.core.observe(self._core_state(state), params.world)

    def get_obs(self, state: GymnaxState, params=None, key=None) -> jax.Array:
        return self.core.observe(self._core_state(state), (params or self.default_params).world)

    def is_terminated(self, state: GymnaxState, params: GymnaxParams) -> jax.Array:
        return jnp.all(state.pos == params.world.goal)

    # ------------------------------------------------------------------ spaces
    @property
    def name(self) -> str:
        return "GridNav-v0"

    @property
    def num_actions(self) -> int:
        return self.core.num_actions

    def action_space(self, params: GymnaxParams | None = None) -> spaces.Discrete:
        return spaces.Discrete(self.core.num_actions)

    def observation_space(self, params: GymnaxParams | None = None) -> spaces.Box:
        low, high = observation_bounds(self.core)
        return spaces.Box(low, high, self.core.observation_shape, jnp.float32)

    def state_space(self, params: GymnaxParams | None = None) -> spaces.Dict:
        params = params or self.default_params
        size = max(self.core.width, self.core.height)
        return spaces.Dict(
            {
                "pos": spaces.Box(0, size - 1, (2,), jnp.int32),
                "heading": spaces.Discrete(self.core.num_actions + 1),
                "time": spaces.Discrete(params.max_steps_in_episode + 1),
            }
        )


def observation_bounds(core: GridNavEnv):
    """Per-entry (low, high) of the core's observation, as f32 arrays of its shape."""
    import numpy as np

    shape = core.observation_shape
    low, high = np.zeros(shape, np.float32), np.ones(shape, np.float32)
    if core.observation == "local":
        low[2:4] = -1.0  # the goal offset, scaled by the grid size
    return jnp.asarray(low), jnp.asarray(high)


def make(env_id: str = "GridNav-v0", *, map=None, world=None, observation="local", **kwargs):
    """``(env, env_params)`` for ``env_id``, like ``gymnax.make``.

    ``map`` is a :class:`GridMap` or a map spec (``"paper"`` by default, ``"maze"``, a file,
    ``family:...``); ``world`` a :class:`WorldConfig` (or a dict of its fields); ``observation``
    the encoding; any other keyword is a ``WorldConfig`` field (``potential="none"``).
    """
    if env_id not in ENV_IDS:
        raise ValueError(f"env_id: got {env_id!r}, allowed one of " + ", ".join(ENV_IDS))
    import dataclasses

    from gridnav.world.gym_env import build_world

    if isinstance(world, dict):
        world = WorldConfig(**world)
    allowed = {f.name for f in dataclasses.fields(WorldConfig)}
    unknown = sorted(set(kwargs) - allowed)
    if unknown:
        raise ValueError(
            f"{unknown[0]}: not an option of gridnav.make; allowed map, world, observation "
            "or a WorldConfig field (" + ", ".join(sorted(allowed)) + ")"
        )
    grid_map, world = build_world("paper" if map is None else map, None, world, **kwargs)
    env = GridNavGymnax(grid_map, world, observation)
    return env, env.default_params
