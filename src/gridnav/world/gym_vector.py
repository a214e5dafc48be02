"""A Gymnasium vector env whose N worlds step in one jitted call of the JAX core.

``gym.make_vec("gridnav/GridNav-v0", num_envs=N)`` builds :class:`GridNavVectorEnv` (the ids'
``vector_entry_point``), instead of N Python envs each making its own jitted call. The
autoreset mode is ``SAME_STEP`` (declared in ``metadata["autoreset_mode"]``): an env whose
episode ended returns its new episode's first observation at once, the finished episode's last
observation and info sit in ``info["final_obs"]`` / ``info["final_info"]`` (with their ``_``
masks), exactly as ``SyncVectorEnv(autoreset_mode=SAME_STEP)`` reports them. That is what a
learner needs to bootstrap a time-out from the true last state, and what Stable-Baselines3's
``VecEnv`` expects (see :func:`sb3_vec_env`).
"""

from __future__ import annotations

import functools

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from gridnav.world.env import GridNavEnv
from gridnav.world.gym_env import (
    CELL_PIXELS,
    RENDER_MODES,
    build_world,
    check_render,
    observation_space,
    render_ansi,
    render_rgb,
)

MAX_ENVS = 1 << 20


@functools.partial(jax.jit, static_argnums=(0, 2))
def _vreset(core: GridNavEnv, params, num_envs: int):
    keys = jax.random.split(jax.random.key(0), num_envs)  # the core's reset is deterministic
    return jax.vmap(core.reset, in_axes=(0, None))(keys, params)  # (fixed start)


@functools.partial(jax.jit, static_argnums=0)
def _vstep(core: GridNavEnv, state, actions, params):
    keys = jax.random.split(jax.random.key(0), actions.shape[0])
    obs, nxt, reward, terminated, truncated, info = jax.vmap(core.step, in_axes=(0, 0, 0, None))(
        keys, state, actions, params
    )
    done = terminated | truncated
    obs0, state0 = jax.vmap(core.reset, in_axes=(0, None))(keys, params)
    pick = functools.partial(jax.tree.map, lambda a, b: jnp.where(_expand(done, a), a, b))
    return pick(obs0, obs), pick(state0, nxt), obs, reward, terminated, truncated, info


def _expand(mask, like):
    return mask.reshape(mask.shape + (1,) * (like.ndim - 1))


class GridNavVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` copies of the gridnav world, stepped together.

    Takes the keyword arguments of :class:`gridnav.world.gym_env.GridNavGymEnv` (map,
    observation, connectivity, the ``WorldConfig`` fields, ``world``, ``render_mode``,
    ``cell_pixels``) plus ``num_envs``. Every env has the same map and reward (one params);
    ``info`` holds ``collided``, ``reached_goal`` (bool[N]) and ``position`` (int[N, 2]).
    """

    metadata = {
        "autoreset_mode": AutoresetMode.SAME_STEP,
        "render_modes": list(RENDER_MODES),
        "render_fps": 4,
    }

    def __init__(
        self,
        num_envs: int = 1,
        map="paper",
        observation: str = "local",
        connectivity: int | None = None,
        *,
        world=None,
        render_mode: str | None = None,
        cell_pixels: int = CELL_PIXELS,
        max_episode_steps: int | None = None,
        **world_fields,
    ):
        if (
            isinstance(num_envs, bool)
            or not isinstance(num_envs, int | np.integer)
            or not 1 <= num_envs <= MAX_ENVS
        ):
            raise ValueError(f"num_envs: got {num_envs!r}, allowed an integer in [1, {MAX_ENVS}]")
        check_render(render_mode, cell_pixels, observation)
        if max_episode_steps is not None:  # gym.make_vec's name for the time limit
            world_fields.setdefault("max_steps", max_episode_steps)
        self.grid_map, self.world = build_world(map, connectivity, world, **world_fields)
        self.core = GridNavEnv.for_map(self.grid_map, observation, self.world.heading)
        self.params = self.core.make_params(self.grid_map, self.world)
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.cell_pixels = cell_pixels
        self.single_observation_space = observation_space(self.core)
        self.single_action_space = gym.spaces.Discrete(self.core.num_actions)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._state = None

    def reset(self, *, seed=None, options=None):
        """Start every env's episode (the start cell is fixed, so ``seed`` seeds only
        ``np_random`` and the action space)."""
        super().reset(seed=seed)
        if seed is not None:
            self.action_space.seed(seed)
        if options:
            raise ValueError(f"options: got {options!r}, allowed None or an empty dict")
        obs, self._state = _vreset(self.core, self.params, self.num_envs)
        n = self.num_envs
        start = np.broadcast_to(np.asarray(self.grid_map.start, np.int32), (n, 2)).copy()
        info = {
            "collided": np.zeros(n, bool),
            "_collided": np.ones(n, bool),
            "reached_goal": np.zeros(n, bool),
            "_reached_goal": np.ones(n, bool),
            "position": start,
            "_position": np.ones(n, bool),
        }
        return np.array(obs, np.float32), info

    def step(self, actions):
        if self._state is None:
            raise gym.error.ResetNeeded("step: called before reset; allowed after reset()")
        actions = self._check_actions(actions)
        out = _vstep(self.core, self._state, actions, self.params)
        obs, self._state, final_obs, reward, terminated, truncated, info = out
        obs, final_obs, reward, terminated, truncated, info = jax.device_get(
            (obs, final_obs, reward, terminated, truncated, info)
        )
        done = terminated | truncated
        position = np.asarray(info["position"], np.int32)
        collided, reached = np.asarray(info["collided"]), np.asarray(info["reached_goal"])
        infos = {
            # an env that was reset reports its new episode's info, like SyncVectorEnv
            "collided": collided & ~done,
            "_collided": np.ones(self.num_envs, bool),
            "reached_goal": reached & ~done,
            "_reached_goal": np.ones(self.num_envs, bool),
            "position": np.where(
                done[:, None], np.asarray(self.grid_map.start, np.int32), position
            ),
            "_position": np.ones(self.num_envs, bool),
        }
        if done.any():
            ended = np.flatnonzero(done)
            final = np.full(self.num_envs, None, dtype=object)
            for i in ended:
                final[i] = np.asarray(final_obs[i], np.float32)
            infos["final_obs"], infos["_final_obs"] = final, done.copy()
            infos["final_info"] = {
                "collided": np.where(done, collided, False),
                "_collided": done.copy(),
                "reached_goal": np.where(done, reached, False),
                "_reached_goal": done.copy(),
                "position": np.where(done[:, None], position, 0).astype(np.int32),
                "_position": done.copy(),
            }
            infos["_final_info"] = done.copy()
        # fresh writable arrays (a view of a JAX buffer is read-only; SB3 writes into rewards)
        return (
            np.array(obs, np.float32),
            np.array(reward, np.float32),
            np.array(terminated, bool),
            np.array(truncated, bool),
            infos,
        )

    def render(self):
        """One frame per env (``rgb_array``: uint8 pictures; ``ansi``: text), or None."""
        if self.render_mode is None:
            return None
        positions = self.positions
        if self.render_mode == "rgb_array":
            return tuple(render_rgb(self.grid_map, p, self.cell_pixels) for p in positions)
        return tuple(render_ansi(self.grid_map, p) for p in positions)

    @property
    def positions(self) -> list[tuple[int, int]]:
        """Every env's robot cell (x, y)."""
        if self._state is None:
            return [self.grid_map.start] * self.num_envs
        return [(int(x), int(y)) for x, y in np.asarray(self._state.pos)]

    def _check_actions(self, actions) -> jax.Array:
        a = np.asarray(actions)
        n = self.single_action_space.n
        if a.shape != (self.num_envs,) or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(
                f"actions: got {a.dtype} of shape {a.shape}, allowed integers of shape "
                f"({self.num_envs},) in [0, {n - 1}]"
            )
        if a.size and (a.min() < 0 or a.max() >= n):
            bad = a[(a < 0) | (a >= n)][0]
            raise ValueError(f"actions: got {int(bad)}, allowed integers in [0, {n - 1}]")
        return jnp.asarray(a, jnp.int32)


def sb3_vec_env(num_envs: int = 1, **kwargs):
    """A Stable-Baselines3 ``VecEnv`` over :class:`GridNavVectorEnv` (needs the ``sb3`` extra).

    SB3 auto-resets in the same step too; each ended env's info carries the true last
    observation as ``terminal_observation`` and ``TimeLimit.truncated`` on a time-out, which SB3
    uses to bootstrap truncated episodes.
    """
    from stable_baselines3.common.vec_env import VecEnv

    class GridNavSB3VecEnv(VecEnv):
        def __init__(self):
            self.venv = GridNavVectorEnv(num_envs, **kwargs)
            super().__init__(
                self.venv.num_envs,
                self.venv.single_observation_space,
                self.venv.single_action_space,
            )
            self._actions = None
            self._seed = None

        def reset(self):
            obs, _ = self.venv.reset(seed=self._seed)
            self._seed = None
            return obs

        def step_async(self, actions):
            self._actions = np.asarray(actions).reshape(self.num_envs).astype(np.int64)

        def step_wait(self):
            obs, reward, terminated, truncated, info = self.venv.step(self._actions)
            done = terminated | truncated
            infos = [
                {"collided": bool(info["collided"][i]), "reached_goal": False}
                for i in range(self.num_envs)
            ]
            for i in np.flatnonzero(done):
                infos[i] = {
                    "collided": bool(info["final_info"]["collided"][i]),
                    "reached_goal": bool(info["final_info"]["reached_goal"][i]),
                    "terminal_observation": info["final_obs"][i],
                    "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                }
            return obs, reward, done, infos

        def seed(self, seed=None):
            self._seed = seed
            return [seed] * self.num_envs

        def close(self):
            self.venv.close()

        def get_attr(self, attr_name, indices=None):
            return [getattr(self.venv, attr_name)] * len(self._indices(indices))

        def set_attr(self, attr_name, value, indices=None):
            setattr(self.venv, attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [getattr(self.venv, method_name)(*args, **kwargs)] * len(self._indices(indices))

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(self._indices(indices))

        def _indices(self, indices):
            if indices is None:
                return range(self.num_envs)
            return [indices] if isinstance(indices, int) else list(indices)

    return GridNavSB3VecEnv()
