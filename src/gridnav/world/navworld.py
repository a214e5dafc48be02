"""The navigator's world: one robot on maps that change every episode, seen through its belief.

Per-map learners (:mod:`gridnav.world.env`) observe a fixed map; a navigator is trained on a
stream of maps (:mod:`gridnav.world.procgen`) and must act on maps it never saw. This world is
the same grid world (4-connected moves in :class:`~gridnav.world.actions.Action` order; a move
into an obstacle or off the map is a collision: the robot stays and pays the penalty, the
episode goes on) with everything that depends on the map carried in the state, so that one
compiled program serves maps of every size on a ``canvas x canvas`` array.

**What the robot knows** (the information rule): its position, the goal's, the map's extent (a
robot knows its arena's bounds) and what its sensor reported since the episode began. The
sensor reports the true occupancy of every cell within Chebyshev distance ``sense_radius`` of
the robot (1: its 8 neighbours, the `local` observation's sensor). The state keeps that memory
as ``known`` (cells sensed) and ``visited`` (cells stood on). The observation is

- an egocentric window ``2 * radius + 1`` cells wide over the belief, four channels: known
  obstacle (cells off the map count as known obstacles: the bounds), known free, visited, and
  the goal's cell when it falls inside the window; the window slides over maps of any size;
- the goal's offset ``(dx, dy)``, each clipped to ``[-OFFSET_CLIP, OFFSET_CLIP]`` and scaled by
  it, so the observation never depends on the canvas;
- the heading (the last move made, one-hot; zeros before the first) when ``heading``;
- **planner-assisted** only (``subgoal``): the first move of a shortest path to the goal on the
  belief map (unknown cells counted free), one-hot; with ``subgoal_ties``, every move that
  starts such a path (multi-hot). It uses only what the robot sensed.

The belief distance ``dist`` (moves to the goal on the belief map, unknown cells free) is kept
in the state and tightened by ``sweeps`` Bellman relaxations per step, as the world's belief
potential does: from the Manhattan distance (exact on an empty map) it rises towards the true
belief distance and never passes it. It drives the subgoal and the shaping reward
``shaping * (gamma * phi(s') - phi(s))`` with ``phi = -dist`` (map-free and potential-based).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gridnav.world.actions import MOVES

OFFSET_CLIP = 16
"""Goal offsets are clipped to this many cells (then scaled to [-1, 1])."""
CHANNELS = ("obstacle", "free", "visited", "goal")
"""The window's channels, in order."""
NUM_ACTIONS = 4


class NavParams(NamedTuple):
    """Reward settings (pure data)."""

    goal_reward: jax.Array  # f32[]
    step_cost: jax.Array  # f32[]
    collision_penalty: jax.Array  # f32[], on top of step_cost
    shaping: jax.Array  # f32[], weight of the belief-distance shaping (0 = off)
    gamma: jax.Array  # f32[], the discount the shaping is potential-based for


def make_params(goal_reward=1.0, step_cost=0.01, collision_penalty=0.1, shaping=0.1, gamma=0.99):
    """:class:`NavParams` from plain numbers."""
    f = jnp.float32
    return NavParams(
        jnp.asarray(goal_reward, f),
        jnp.asarray(step_cost, f),
        jnp.asarray(collision_penalty, f),
        jnp.asarray(shaping, f),
        jnp.asarray(gamma, f),
    )


class NavState(NamedTuple):
    """One episode: its map (read by the dynamics, never observed) and the robot's memory."""

    obstacles: jax.Array  # bool[P, P], the true map; True off the map
    size: jax.Array  # i32[2], (width, height)
    goal: jax.Array  # i32[2], (x, y)
    optimal: jax.Array  # i32[], shortest-path moves from the start (a metric, never observed)
    limit: jax.Array  # i32[], the episode's time limit in steps
    pos: jax.Array  # i32[2], (x, y)
    t: jax.Array  # i32[], steps taken
    heading: jax.Array  # i32[], the last move made (-1: none yet)
    known: jax.Array  # bool[P, P], cells the sensor has reported
    visited: jax.Array  # bool[P, P], cells the robot has stood on
    dist: jax.Array  # f32[P, P], belief distance to the goal (above)


@dataclass(frozen=True)
class NavWorld:
    """Static description of the navigator's world (hashable: safe to close over in ``jit``)."""

    canvas: int = 32
    """Side of the array every map is placed on (maps up to ``canvas x canvas``)."""
    radius: int = 5
    """Half-width of the observed window: it is ``2 * radius + 1`` cells wide."""
    sense_radius: int = 1
    """The sensor's reach (Chebyshev distance; 1: the 8 neighbours)."""
    heading: bool = True
    """Observe the last move made (one-hot)."""
    subgoal: bool = False
    """PLANNER-ASSISTED: observe the first move of a shortest path on the belief map (every
    move that starts one, with ``subgoal_ties``)."""
    sweeps: int = 8
    """Bellman relaxations of the belief distance per step."""
    subgoal_ties: bool = False
    """The planner's moves are every move that starts a shortest belief path (the subgoal
    observed as their multi-hot), not only the first of them in Action order."""

    def __post_init__(self):
        for name, low, high in (
            ("canvas", 4, 512),
            ("radius", 1, 32),
            ("sense_radius", 1, 8),
            ("sweeps", 1, 1024),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ValueError(f"{name}: got {value!r}, allowed an integer in [{low}, {high}]")
        for name in ("heading", "subgoal", "subgoal_ties"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: got {getattr(self, name)!r}, allowed true or false")

    # ------------------------------------------------------------------ shapes
    @property
    def window(self) -> int:
        """Side of the observed window."""
        return 2 * self.radius + 1

    @property
    def num_actions(self) -> int:
        return NUM_ACTIONS

    @property
    def extras(self) -> int:
        """Floats after the window: goal offset, heading, subgoal."""
        return 2 + NUM_ACTIONS * self.heading + NUM_ACTIONS * self.subgoal

    @property
    def observation_size(self) -> int:
        return len(CHANNELS) * self.window**2 + self.extras

    def spec(self) -> dict:
        """What a policy trained in this world observes and does (a policy file's header):
        everything that must match for the policy to act here. ``canvas`` is not part of it
        (the observation never depends on it)."""
        return {
            "observation": "belief-window",
            "channels": list(CHANNELS),
            "radius": self.radius,
            "sense_radius": self.sense_radius,
            "offset_clip": OFFSET_CLIP,
            "heading": self.heading,
            "subgoal": self.subgoal,
            "subgoal_ties": self.subgoal_ties,
            "actions": ["UP", "RIGHT", "DOWN", "LEFT"],
            "observation_size": self.observation_size,
        }

    # ------------------------------------------------------------------ belief
    def _inside(self, size):
        ys, xs = jnp.mgrid[0 : self.canvas, 0 : self.canvas]
        return (xs < size[0]) & (ys < size[1])

    def _sense(self, known, pos):
        ys, xs = jnp.mgrid[0 : self.canvas, 0 : self.canvas]
        r = self.sense_radius
        return known | ((jnp.abs(xs - pos[0]) <= r) & (jnp.abs(ys - pos[1]) <= r))

    def belief_obstacles(self, state: NavState):
        """bool[P, P]: what the robot believes blocked (sensed obstacles and the map's bounds)."""
        return (state.known & state.obstacles) | ~self._inside(state.size)

    def _sweeps(self, dist, blocked, goal, count: int):
        big = float(self.canvas * self.canvas)
        p = self.canvas
        wall = jnp.pad(blocked, 1, constant_values=True)

        def sweep(h, _):
            padded = jnp.pad(h, 1, constant_values=big)
            best = jnp.full_like(h, big)
            for dx, dy in MOVES[:4].tolist():
                rows, cols = slice(1 + dy, 1 + dy + p), slice(1 + dx, 1 + dx + p)
                best = jnp.minimum(best, jnp.where(wall[rows, cols], big, padded[rows, cols]))
            h = jnp.where(blocked, big, jnp.minimum(best + 1.0, big))
            return h.at[goal[1], goal[0]].set(0.0), None

        return jax.lax.scan(sweep, dist, None, length=count)[0]

    # ------------------------------------------------------------------ dynamics
    def reset(self, obstacles, size, start, goal, optimal, limit) -> tuple[jax.Array, NavState]:
        """Start an episode on one map (a :class:`~gridnav.world.procgen.MapBatch` row)."""
        ys, xs = jnp.mgrid[0 : self.canvas, 0 : self.canvas]
        inside = self._inside(size)
        manhattan = (jnp.abs(xs - goal[0]) + jnp.abs(ys - goal[1])).astype(jnp.float32)
        big = float(self.canvas * self.canvas)
        known = self._sense(jnp.zeros_like(obstacles), start) & inside
        state = NavState(
            obstacles=obstacles,
            size=size,
            goal=goal,
            optimal=optimal,
            limit=jnp.asarray(limit, jnp.int32),
            pos=start,
            t=jnp.int32(0),
            heading=jnp.int32(-1),
            known=known,
            visited=jnp.zeros_like(obstacles).at[start[1], start[0]].set(True),
            dist=jnp.where(inside, manhattan, big),
        )
        blocked = self.belief_obstacles(state)
        state = state._replace(dist=self._sweeps(state.dist, blocked, goal, self.sweeps))
        return self.observe(state), state

    def step(self, state: NavState, action, params: NavParams):
        """One move: ``(obs, state, reward, terminated, truncated, info)``; no reset."""
        move = jnp.asarray(MOVES[:4])[action]
        target = state.pos + move
        p = self.canvas
        on_canvas = (target >= 0).all() & (target < p).all()
        tx, ty = jnp.clip(target[0], 0, p - 1), jnp.clip(target[1], 0, p - 1)
        blocked = ~on_canvas | state.obstacles[ty, tx]
        pos = jnp.where(blocked, state.pos, target).astype(jnp.int32)
        reached = (pos == state.goal).all()
        t = state.t + 1
        truncated = (t >= state.limit) & ~reached
        known = self._sense(state.known, pos) & self._inside(state.size)
        moved = state._replace(
            pos=pos,
            t=t,
            heading=jnp.where(blocked, state.heading, action).astype(jnp.int32),
            known=known,
            visited=state.visited.at[pos[1], pos[0]].set(True),
        )
        dist = self._sweeps(state.dist, self.belief_obstacles(moved), state.goal, self.sweeps)
        moved = moved._replace(dist=dist)
        # phi(s) = -dist(s)[pos(s)]: each state's own belief distance at its own cell. Taking
        # the old belief for the new cell too (as a fixed map's potential would) pays a walk
        # into a dead end twice, in and out, and made such detours beat the shortest path
        # (tests/test_navworld.py); with each state's own belief the shaping telescopes.
        h_old = state.dist[state.pos[1], state.pos[0]]
        h_new = jnp.where(reached, 0.0, dist[pos[1], pos[0]])
        reward = (
            -params.step_cost
            - blocked * params.collision_penalty
            + reached * params.goal_reward
            + params.shaping * (h_old - params.gamma * h_new)
        ).astype(jnp.float32)
        info = {"collided": blocked, "reached_goal": reached}
        return self.observe(moved), moved, reward, reached, truncated, info

    # ------------------------------------------------------------------ observation
    def _neighbour_dist(self, state: NavState):
        """f32[4]: the belief distance of each neighbour, ``big`` where it is believed blocked."""
        blocked = jnp.pad(self.belief_obstacles(state), 1, constant_values=True)
        big = float(self.canvas * self.canvas)
        dist = jnp.pad(state.dist, 1, constant_values=big)
        x, y = state.pos[0] + 1, state.pos[1] + 1
        moves = jnp.asarray(MOVES[:4])
        nx, ny = x + moves[:, 0], y + moves[:, 1]
        return jnp.where(blocked[ny, nx], big, dist[ny, nx]), big

    def subgoal_move(self, state: NavState):
        """i32[]: the move to the believed-free neighbour with the smallest belief distance
        (ties: the first in Action order); -1 when no neighbour is believed free."""
        h, big = self._neighbour_dist(state)
        return jnp.where(h.min() < big, jnp.argmin(h), -1).astype(jnp.int32)

    def planner_moves(self, state: NavState):
        """bool[4]: the belief planner's moves, the imitation target and (planner-assisted) the
        subgoal observed: with ``subgoal_ties`` every move to a believed-free neighbour of the
        smallest belief distance, else only the first of them (:meth:`subgoal_move`); none
        when no neighbour is believed free."""
        if not self.subgoal_ties:
            return jax.nn.one_hot(self.subgoal_move(state), NUM_ACTIONS) > 0
        h, big = self._neighbour_dist(state)
        return (h == h.min()) & (h < big)

    def observe(self, state: NavState) -> jax.Array:
        """f32[observation_size]: the window's channels (flattened), then the extras."""
        r, side = self.radius, self.window
        obstacle = self.belief_obstacles(state)
        free = state.known & ~state.obstacles
        ys, xs = jnp.mgrid[0 : self.canvas, 0 : self.canvas]
        goal = (xs == state.goal[0]) & (ys == state.goal[1])
        # Off the canvas is off the map: a known obstacle, nothing else.
        planes = jnp.stack(
            [
                jnp.pad(obstacle, r, constant_values=True),
                *(jnp.pad(plane, r) for plane in (free, state.visited, goal)),
            ]
        ).astype(jnp.float32)
        window = jax.lax.dynamic_slice(planes, (0, state.pos[1], state.pos[0]), (4, side, side))
        offset = jnp.clip(state.goal - state.pos, -OFFSET_CLIP, OFFSET_CLIP) / OFFSET_CLIP
        parts = [window.reshape(-1), offset.astype(jnp.float32)]
        if self.heading:
            parts.append(jax.nn.one_hot(state.heading, NUM_ACTIONS))
        if self.subgoal:
            parts.append(self.planner_moves(state).astype(jnp.float32))
        return jnp.concatenate(parts)


def window_of(world: NavWorld, obs) -> np.ndarray:
    """f32[..., 4, S, S]: the window channels of observations ``obs`` (for tests and figures)."""
    obs = np.asarray(obs)
    n = len(CHANNELS) * world.window**2
    return obs[..., :n].reshape(*obs.shape[:-1], len(CHANNELS), world.window, world.window)
