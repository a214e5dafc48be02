"""Gymnasium adapter: :class:`GridNavGymEnv` drives the pure JAX world of :mod:`gridnav.world.env`.

The dynamics are the core's own ``reset``/``step``, compiled once per env shape (the static
:class:`~gridnav.world.env.GridNavEnv` is a jit static argument, so every instance with the same
shape,
moves and observation encoding shares one compilation; new maps or rewards are new params, not
new compilations). The adapter only converts: NumPy ``float32`` observations, a Python ``float``
reward, ``bool`` flags and an ``info`` dict with ``collided``, ``reached_goal`` and ``position``.

Registered ids (see :func:`gridnav.register_envs`): ``gridnav/GridNav-v0`` (every constructor
argument settable through ``gymnasium.make`` keywords) and ``gridnav/GridNavPaper-v0`` (the
paper's world).
"""

from __future__ import annotations

import functools
import os
from dataclasses import fields

import gymnasium as gym
import jax
import numpy as np
from gymnasium import spaces

from gridnav.world.actions import NEIGHBOURS
from gridnav.world.env import OBSERVATION_MODES, GridNavEnv, WorldConfig
from gridnav.world.maps import GridMap, paper_map

RENDER_MODES = ("rgb_array", "ansi")
CELL_PIXELS = 16

# RGB colours of the rgb_array picture.
FREE_RGB = (255, 255, 255)
OBSTACLE_RGB = (45, 45, 45)
START_RGB = (200, 215, 255)
GOAL_RGB = (70, 185, 90)
ROBOT_RGB = (215, 50, 45)
LINE_RGB = (200, 200, 200)
TRAIL_RGB = (255, 222, 160)
FLASH_RGB = (255, 170, 0)
SENSED_RGB = (90, 150, 235)


@functools.partial(jax.jit, static_argnums=0)
def _reset(env: GridNavEnv, key, params):
    key, sub = jax.random.split(key)
    obs, state = env.reset(sub, params)
    return key, obs, state


@functools.partial(jax.jit, static_argnums=0)
def _step(env: GridNavEnv, key, state, action, params):
    key, sub = jax.random.split(key)
    obs, state, reward, terminated, truncated, info = env.step(sub, state, action, params)
    return key, state, (obs, reward, terminated, truncated, info)


def resolve_map(map_spec, connectivity: int | None = None) -> GridMap:
    """The :class:`GridMap` named by ``map_spec`` with ``connectivity`` moves.

    ``map_spec`` is a ``GridMap`` or a spec string (``"paper"``, or anything
    ``gridnav.world.mapfiles.load_map`` understands). ``connectivity`` None keeps the map's own
    (4 for specs); a ``GridMap`` of another connectivity is rebuilt (and re-checked for a path).
    """
    if connectivity is not None and (isinstance(connectivity, bool) or connectivity not in (4, 8)):
        raise ValueError(f"connectivity: got {connectivity!r}, allowed 4, 8 or None")
    if isinstance(map_spec, GridMap):
        grid_map = map_spec
        if connectivity is not None and connectivity != grid_map.connectivity:
            grid_map = GridMap(
                grid_map.obstacles, grid_map.start, grid_map.goal, connectivity, grid_map.name
            )
        return grid_map
    if isinstance(map_spec, str | os.PathLike):
        from gridnav.world import mapfiles

        load_map = getattr(mapfiles, "load_map", None)
        if load_map is not None:
            return load_map(map_spec, connectivity=connectivity or 4)
        if map_spec == "paper":
            return paper_map(connectivity or 4)
        raise ValueError(f"map: got {map_spec!r}, allowed a GridMap or 'paper'")
    raise ValueError(f"map: got {map_spec!r}, allowed a GridMap or a map spec string")


def observation_space(env: GridNavEnv) -> spaces.Box:
    """The ``Box`` of ``env``'s observations (float32, tight bounds)."""
    shape = env.observation_shape
    if env.observation == "local":
        # normalised position in [0, 1], goal offset in [-1, 1], 8 occupancy flags in {0, 1},
        # then (with a heading) the one-hot last move
        low = np.array([0, 0, -1, -1] + [0] * (shape[0] - 4), np.float32)
        high = np.ones(shape[0], np.float32)
        return spaces.Box(low, high, dtype=np.float32)
    return spaces.Box(0.0, 1.0, shape, dtype=np.float32)


class GridNavGymEnv(gym.Env):
    """The grid navigation world as a ``gymnasium.Env``.

    Args:
        map: a ``GridMap`` or a map spec string (default ``"paper"``; see :func:`resolve_map`).
        observation: ``"local"``, ``"onehot"`` or ``"grid"`` (see ``GridNavEnv``).
        connectivity: 4 or 8 moves; None keeps the map's.
        goal_reward, step_cost, collision_penalty, potential, shaping, gamma,
        collision_terminal, max_steps, heading, turn_cost, turn_warmup: the
        :class:`~gridnav.world.env.WorldConfig` fields (``turn_warmup`` only 0: the warm-up
        counts an experiment's episodes, which is the learner's business); None
        keeps its default (``potential="bfs"`` is the oracle; ``gamma=None`` shapes for gamma
        0.99: set it to your learner's discount).
        world: a whole ``WorldConfig``; the single fields above override it.
        render_mode: None, ``"rgb_array"`` or ``"ansi"``.
        cell_pixels: side of one cell in the ``rgb_array`` picture.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 4}

    def __init__(
        self,
        map="paper",
        observation: str = "local",
        connectivity: int | None = None,
        *,
        goal_reward: float | None = None,
        step_cost: float | None = None,
        collision_penalty: float | None = None,
        potential: str | None = None,
        shaping: float | None = None,
        gamma: float | None = None,
        collision_terminal: bool | None = None,
        max_steps: int | None = None,
        heading: bool | None = None,
        turn_cost: float | None = None,
        turn_warmup: int | None = None,
        world: WorldConfig | None = None,
        render_mode: str | None = None,
        cell_pixels: int = CELL_PIXELS,
    ):
        check_render(render_mode, cell_pixels, observation)
        self.grid_map, self.world = build_world(
            map,
            connectivity,
            world,
            goal_reward=goal_reward,
            step_cost=step_cost,
            collision_penalty=collision_penalty,
            potential=potential,
            shaping=shaping,
            gamma=gamma,
            collision_terminal=collision_terminal,
            max_steps=max_steps,
            heading=heading,
            turn_cost=turn_cost,
            turn_warmup=turn_warmup,
        )
        self.core = GridNavEnv.for_map(self.grid_map, observation, self.world.heading)
        self.params = self.core.make_params(self.grid_map, self.world)
        self.render_mode = render_mode
        self.cell_pixels = cell_pixels
        self.action_space = spaces.Discrete(self.core.num_actions)
        self.observation_space = observation_space(self.core)
        self._key = None
        self._state = None
        self._trail, self._bumped = [], False

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``seed`` seeds ``np_random`` and the JAX key drawn from it."""
        super().reset(seed=seed)
        if options:
            raise ValueError(f"options: got {options!r}, allowed None or an empty dict")
        key = jax.random.key(int(self.np_random.integers(0, 2**32)))
        self._key, obs, self._state = _reset(self.core, key, self.params)
        self._trail, self._bumped = [self.grid_map.start], False
        info = {
            "collided": False,
            "reached_goal": False,
            "position": self.grid_map.start,
        }
        return np.array(obs, dtype=np.float32), info

    def step(self, action):
        """One move; ``action`` an integer in ``[0, action_space.n)``."""
        if self._state is None:
            raise gym.error.ResetNeeded("step: called before reset; allowed after reset()")
        action = self._check_action(action)
        self._key, self._state, out = _step(
            self.core, self._key, self._state, np.int32(action), self.params
        )
        obs, reward, terminated, truncated, info = jax.device_get(out)
        info = {
            "collided": bool(info["collided"]),
            "reached_goal": bool(info["reached_goal"]),
            "position": (int(info["position"][0]), int(info["position"][1])),
        }
        obs = np.array(obs, dtype=np.float32)
        self._trail.append(info["position"])
        self._bumped = info["collided"]
        return obs, float(reward), bool(terminated), bool(truncated), info

    def render(self):
        """An RGB picture (``rgb_array``), text (``ansi``) or None without a render mode."""
        if self.render_mode == "rgb_array":
            return self._render_rgb()
        if self.render_mode == "ansi":
            return self._render_ansi()
        return None

    # ------------------------------------------------------------------ helpers
    @property
    def position(self) -> tuple[int, int]:
        """The robot's cell (x, y); the start before the first reset."""
        if self._state is None:
            return self.grid_map.start
        x, y = np.asarray(self._state.pos)
        return int(x), int(y)

    def _check_action(self, action) -> int:
        n = self.action_space.n
        value = action
        if isinstance(value, np.ndarray) and value.shape == ():
            value = value[()]
        if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
            raise ValueError(
                f"action: got {action!r}, allowed an integer in [0, {n - 1}] (0 <= action < {n})"
            )
        if not 0 <= value < n:
            raise ValueError(
                f"action: got {action!r}, allowed an integer in [0, {n - 1}] (0 <= action < {n})"
            )
        return int(value)

    def _render_rgb(self) -> np.ndarray:
        sensed = ()
        if self.core.observation == "local":  # what the 8 range sensors just reported
            x, y = self.position
            m = self.grid_map
            sensed = [
                (x + dx, y + dy)
                for dx, dy in NEIGHBOURS
                if 0 <= x + dx < m.width and 0 <= y + dy < m.height
            ]
        return render_rgb(
            self.grid_map, self.position, self.cell_pixels, self._trail, self._bumped, sensed
        )

    def _render_ansi(self) -> str:
        return render_ansi(self.grid_map, self.position)


def check_render(render_mode, cell_pixels, observation) -> None:
    """Refuse a render mode, cell size or observation encoding that does not exist."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(
            f"render_mode: got {render_mode!r}, allowed None or one of " + ", ".join(RENDER_MODES)
        )
    if isinstance(cell_pixels, bool) or not isinstance(cell_pixels, int) or cell_pixels < 1:
        raise ValueError(f"cell_pixels: got {cell_pixels!r}, allowed an integer >= 1")
    if observation not in OBSERVATION_MODES:
        raise ValueError(
            f"observation: got {observation!r}, allowed one of " + ", ".join(OBSERVATION_MODES)
        )


def build_world(map_spec, connectivity, world, **fields_given) -> tuple[GridMap, WorldConfig]:
    """The map and world of the Gymnasium constructors: ``world`` (or the defaults) with every
    field given (not None) in ``fields_given`` overriding it."""
    if world is not None and not isinstance(world, WorldConfig):
        raise ValueError(f"world: got {world!r}, allowed a WorldConfig or None")
    settings = {f.name: getattr(world, f.name) for f in fields(WorldConfig)} if world else {}
    settings.update({k: v for k, v in fields_given.items() if v is not None})
    world = adapter_world(WorldConfig(**settings))
    return resolve_map(map_spec, connectivity), world


def adapter_world(world: WorldConfig) -> WorldConfig:
    """``world``, unless it needs what the Gymnasium and gymnax adapters lack (then one
    ``ValueError`` naming the field)."""
    if world.potential == "belief":
        raise ValueError(
            "potential: got 'belief', allowed in gridnav's own studies and suites only for now "
            "(the adapters' state does not carry the robot's map); use manhattan or none"
        )
    if world.turn_warmup:
        raise ValueError(
            f"turn_warmup: got {world.turn_warmup!r}, allowed 0 in the adapters (the warm-up "
            "is a curriculum over an experiment's episodes, which gridnav's learners count)"
        )
    return world


def render_rgb(
    grid_map: GridMap, position, px: int = CELL_PIXELS, trail=(), flash=False, sensed=()
):
    """uint8[H * px, W * px, 3]: the map with the robot at ``position``; y up (map row 0 at the
    bottom of the picture). ``trail``: cells visited this episode (filled); ``sensed``: cells
    the robot's sensors just reported (framed); ``flash``: the robot's cell ringed, its last
    move was blocked (a collision)."""
    m = grid_map
    cells = np.empty((m.height, m.width, 3), np.uint8)
    cells[:] = FREE_RGB
    for tx, ty in trail:
        cells[ty, tx] = TRAIL_RGB
    cells[m.obstacles] = OBSTACLE_RGB
    cells[m.start[1], m.start[0]] = START_RGB
    cells[m.goal[1], m.goal[0]] = GOAL_RGB
    image = np.repeat(np.repeat(cells[::-1], px, axis=0), px, axis=1)
    if px >= 4:  # thin lines between cells
        image[::px, :] = LINE_RGB
        image[:, ::px] = LINE_RGB
    if px >= 6:
        for sx, sy in sensed:
            top, left, w = (m.height - 1 - sy) * px, sx * px, max(1, px // 8)
            box = image[top + 1 : top + px, left + 1 : left + px]
            box[:w], box[-w:], box[:, :w], box[:, -w:] = (
                SENSED_RGB,
                SENSED_RGB,
                SENSED_RGB,
                SENSED_RGB,
            )
    x, y = position
    row, margin = m.height - 1 - y, px // 4
    if flash:  # a ring around the robot's cell
        image[row * px : (row + 1) * px, x * px : (x + 1) * px] = FLASH_RGB
    image[row * px + margin : (row + 1) * px - margin, x * px + margin : (x + 1) * px - margin] = (
        ROBOT_RGB
    )
    return image


def render_ansi(grid_map: GridMap, position) -> str:
    """The ASCII map format (top line = highest y) with the robot drawn as ``R``."""
    m = grid_map
    rows = np.where(m.obstacles, "#", ".").astype("<U1")
    rows[m.start[1], m.start[0]] = "S"
    rows[m.goal[1], m.goal[0]] = "G"
    x, y = position
    rows[y, x] = "R"
    return "\n".join("".join(row) for row in rows[::-1]) + "\n"
