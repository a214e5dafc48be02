"""gridnav.world.navworld: the navigator's world.

- The information rule, as properties over procedural maps and random walks: the belief
  window never shows a cell the robot has not sensed (the sensed cells rebuilt from the
  positions it stood on), shows the sensed ones as they are, the bounds as obstacles and the
  visited channel as the cells stood on; and nothing the robot has not sensed changes any
  observation or reward (flip every unsensed cell: the same episode, bit for bit).
- The dynamics, step by step on small maps: collisions (obstacles, the map's bounds, the
  canvas's), the goal terminates, the time limit truncates, the heading follows moves only.
- The planner-assisted subgoal: along a shortest path on an empty map and on a fully sensed
  one; followed as a policy it reaches the goal of held-out maps of every family, collision-free.
- The shaping is potential-based (phi = -the state's own belief distance at its own cell),
  whatever the policy: at gamma 1 its sum over an episode is D_0(p_0) - D_T(p_T), though the
  belief distance rises as the robot senses; under the default rewards a detour into a trap
  never beats the shortest path.

Compiling is the expensive part: the maps come from one jitted ``procgen.draw`` of one shape
(shared with ``test_procgen.py`` in one process) and each world's episode is one program.
"""

from __future__ import annotations

import functools
from collections import deque

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gridnav.agents.navigator import time_limit
from gridnav.world import procgen
from gridnav.world.actions import MOVES, Action
from gridnav.world.maps import neighbours
from gridnav.world.navworld import CHANNELS, NavWorld, make_params, window_of
from gridnav.world.planners import astar

N = 200
"""Maps per draw (as in test_procgen.py: the same compiled programs)."""
CANVAS = 32
"""The canvas maps are drawn on (as in test_procgen.py); cropped to each world's."""
SMALL = 12
"""The canvas of the property tests: maps of 8 to 12 cells a side."""
T = 48
"""Steps of a property-test episode."""
SHAPING_ONLY = make_params(
    goal_reward=0.0, step_cost=0.0, collision_penalty=0.0, shaping=1.0, gamma=1.0
)
"""Every reward term off but the shaping, at weight 1 and gamma 1: reward = phi(s') - phi(s)."""

_draw = procgen.draw  # jitted itself: family, canvas and placement static
if not hasattr(_draw, "lower"):  # one program per (family, placement), never op by op
    _draw = jax.jit(_draw, static_argnames=("family", "canvas", "placement"))


def draw(family, seeds, sizes) -> procgen.MapBatch:
    """``N`` maps of ``family`` (its own start and goal) as host arrays; sizes i32[N, 2]."""
    batch = _draw(
        jnp.asarray(seeds, jnp.uint32),
        family,
        jnp.asarray(sizes, jnp.int32),
        CANVAS,
        "family",
        jnp.full(N, 0.3, jnp.float32),
        jnp.full(N, 0.3, jnp.float32),
    )
    return jax.tree.map(np.asarray, batch)


@functools.cache
def pool(family: str) -> procgen.MapBatch:
    """N maps of ``family`` from random training seeds, random sizes 8..12 (not only square)."""
    rng = np.random.default_rng(procgen.FAMILIES.index(family))
    seeds = rng.integers(0, procgen.HELD_OUT_BASE, N)
    b = draw(family, seeds, rng.integers(8, SMALL + 1, (N, 2)))
    assert (b.optimal > 0).all()
    return b._replace(obstacles=b.obstacles[:, :SMALL, :SMALL])


def bfs(obstacles, source) -> dict:
    """Moves from ``source`` to every free cell 4-connected to it."""
    dist, queue = {tuple(source): 0}, deque([tuple(source)])
    while queue:
        cell = queue.popleft()
        for nxt in neighbours(obstacles, *cell):
            if nxt not in dist:
                dist[nxt] = dist[cell] + 1
                queue.append(nxt)
    return dist


# --- one episode of a world, as one program -------------------------------------------------------


@functools.cache
def episode(world: NavWorld):
    """jit: ``(obstacles, size, start, goal, actions i32[S], follow, params) -> dict``: an
    episode of S steps (no reset at the goal) taking ``actions``, or the subgoal's move where
    ``follow``; per-state entries have S + 1 rows (the reset first)."""

    def run(obstacles, size, start, goal, actions, follow, params):
        obs0, s0 = world.reset(obstacles, size, start, goal, jnp.int32(0), jnp.int32(10**6))

        def body(s, a):
            a = jnp.where(follow, jnp.maximum(world.subgoal_move(s), 0), a)
            obs, s2, r, term, trunc, info = world.step(s, a, params)
            per_state = (obs, s2.pos, s2.known, s2.visited, s2.dist, s2.heading)
            return s2, (per_state, (a, r, term, trunc, info["collided"], info["reached_goal"]))

        _, (per_state, per_step) = jax.lax.scan(body, s0, actions)
        first = (obs0, s0.pos, s0.known, s0.visited, s0.dist, s0.heading)
        per_state = [jnp.concatenate([f[None], x]) for f, x in zip(first, per_state, strict=True)]
        names = ("obs", "pos", "known", "visited", "dist", "heading")
        out = dict(zip(names, per_state, strict=True))
        names = ("action", "reward", "terminated", "truncated", "collided", "reached")
        out.update(zip(names, per_step, strict=True))
        return out

    jitted = jax.jit(run)

    def call(obstacles, size, start, goal, actions, follow=False, params=SHAPING_ONLY):
        out = jitted(
            jnp.asarray(obstacles),
            jnp.asarray(size, jnp.int32),
            jnp.asarray(start, jnp.int32),
            jnp.asarray(goal, jnp.int32),
            jnp.asarray(actions, jnp.int32),
            jnp.asarray(follow),
            params,
        )
        return {k: np.asarray(v) for k, v in out.items()}

    return call


WORLDS = {r: NavWorld(canvas=SMALL, radius=4, sense_radius=r, subgoal=True) for r in (1, 2)}


class Case:
    """A map of the pool, a start on it, a sensor and a walk."""

    def __init__(self, family, index, start_pick, sense_radius, actions, follow):
        b = pool(family)
        self.family, self.index = family, index
        self.obstacles = b.obstacles[index]
        self.size = tuple(int(v) for v in b.size[index])
        self.goal = tuple(int(v) for v in b.goal[index])
        w, h = self.size
        self.own = self.obstacles[:h, :w]
        self.start = tuple(int(v) for v in b.start[index])
        if start_pick is not None:  # any free cell connected to the goal
            cells = sorted(c for c in bfs(self.own, self.goal) if c != self.goal)
            self.start = cells[start_pick % len(cells)]
        self.world = WORLDS[sense_radius]
        self.actions = np.asarray(actions, np.int32)
        self.follow = follow

    def run(self, obstacles=None):
        obstacles = self.obstacles if obstacles is None else obstacles
        return episode(self.world)(
            obstacles, self.size, self.start, self.goal, self.actions, self.follow
        )

    def __repr__(self):
        return (
            f"Case({self.family!r}, map {self.index}, size {self.size}, start {self.start}, "
            f"goal {self.goal}, sense {self.world.sense_radius}, follow {self.follow})"
        )


cases = st.builds(
    Case,
    st.sampled_from(procgen.FAMILIES),
    st.integers(0, N - 1),
    st.none() | st.integers(0, 10_000),
    st.sampled_from(sorted(WORLDS)),
    st.lists(st.integers(0, 3), min_size=T, max_size=T),
    st.booleans(),
)
PROPERTY = settings(
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def expected_walk(case: Case, actions):
    """Positions i32[S + 1, 2] of ``actions`` by the rule (a move into an obstacle or off the
    map stays) and whether each step collided: an independent model of the dynamics."""
    w, h = case.size
    pos, path, collided = case.start, [case.start], []
    for a in actions:
        x, y = pos[0] + int(MOVES[a][0]), pos[1] + int(MOVES[a][1])
        blocked = not (0 <= x < w and 0 <= y < h) or case.own[y, x]
        collided.append(blocked)
        pos = pos if blocked else (x, y)
        path.append(pos)
    return np.array(path), np.array(collided)


def sensed_cells(case: Case, positions) -> np.ndarray:
    """bool[SMALL, SMALL]: in-map cells within the sensor's Chebyshev reach of a position."""
    ys, xs = np.mgrid[0:SMALL, 0:SMALL]
    w, h = case.size
    r = case.world.sense_radius
    near = np.zeros((SMALL, SMALL), bool)
    for x, y in positions:
        near |= (np.abs(xs - x) <= r) & (np.abs(ys - y) <= r)
    return near & (xs < w) & (ys < h)


@pytest.mark.slow
@PROPERTY
@given(cases)
def test_the_belief_window_shows_only_what_the_sensor_reported(case):
    out = case.run()
    path, collided = expected_walk(case, out["action"])
    np.testing.assert_array_equal(out["pos"], path)
    np.testing.assert_array_equal(out["collided"], collided)
    world, r, side = case.world, case.world.radius, case.world.window
    w, h = case.size
    windows = window_of(world, out["obs"])  # [S + 1, 4, side, side]
    assert windows.shape == (T + 1, len(CHANNELS), side, side)
    o, f, v, g = (CHANNELS.index(c) for c in ("obstacle", "free", "visited", "goal"))
    offsets = np.arange(side) - r
    for t in range(T + 1):
        sensed = sensed_cells(case, path[: t + 1])
        np.testing.assert_array_equal(out["known"][t], sensed)
        stood = np.zeros((h, w), bool)
        stood[path[: t + 1, 1], path[: t + 1, 0]] = True
        np.testing.assert_array_equal(out["visited"][t][:h, :w], stood)
        # the cell under window entry [i, j] is (x, y) = (px - r + j, py - r + i)
        xs, ys = np.meshgrid(path[t, 0] + offsets, path[t, 1] + offsets)
        on_map = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
        cx, cy = np.clip(xs, 0, w - 1), np.clip(ys, 0, h - 1)
        seen = sensed[cy, cx] & on_map
        blocked = case.own[cy, cx]
        win = windows[t]
        at = f"t={t}, robot at {tuple(path[t])}"
        shown = (win[o] == 1) | (win[f] == 1)
        assert not (shown & on_map & ~seen).any(), f"{at}: a cell shown but never sensed"
        assert not ((win[o] == 1) & (win[f] == 1)).any(), at
        np.testing.assert_array_equal(win[o], ~on_map | (seen & blocked), err_msg=at)
        np.testing.assert_array_equal(win[f], seen & ~blocked, err_msg=at)
        np.testing.assert_array_equal(win[v], on_map & stood[cy, cx], err_msg=at)
        np.testing.assert_array_equal(win[g], (xs == case.goal[0]) & (ys == case.goal[1]), at)
    # the heading: the last move made, kept through collisions (-1, no one-hot, before any)
    heading, last = out["heading"], -1
    for t, (a, hit) in enumerate(zip(out["action"], collided, strict=True)):
        last = last if hit else int(a)
        assert heading[t + 1] == last
        hot = out["obs"][t + 1][len(CHANNELS) * side**2 + 2 :][:4]
        np.testing.assert_array_equal(hot, np.eye(4)[last] if last >= 0 else np.zeros(4))


@pytest.mark.slow
@PROPERTY
@given(cases)
def test_what_the_robot_never_sensed_changes_no_observation_and_no_reward(case):
    out = case.run()
    w, h = case.size
    unsensed = ~out["known"][-1]
    unsensed[h:, :] = unsensed[:, w:] = False  # off the map stays blocked
    flipped = case.obstacles ^ unsensed
    again = case.run(flipped)
    for name in ("obs", "pos", "reward", "terminated", "collided", "dist"):
        np.testing.assert_array_equal(again[name], out[name], err_msg=name)


@PROPERTY
@given(cases)
def test_the_shaping_telescopes_to_the_start_distance_less_the_end_distance(case):
    """reward_t = D_t(p_t) - D_{t+1}(p_{t+1}) (0 at the goal), D_t the belief distance of state
    t: summed to the episode's end T, D_0(p_0) - D_T(p_T) (D_T(p_T) = 0 at the goal), for any
    walk. The belief distance never falls and never passes the true distance."""
    out = case.run()
    pos, dist = out["pos"], out["dist"]
    ends = np.flatnonzero(out["terminated"])
    steps = int(ends[0]) + 1 if len(ends) else T
    at = np.array([dist[t][pos[t][1], pos[t][0]] for t in range(steps + 1)])
    if len(ends):
        assert at[steps] == 0 and tuple(pos[steps]) == case.goal
    assert out["reward"][:steps].sum() == pytest.approx(at[0] - at[steps], abs=1e-4)
    w, h = case.size
    inside = ~case.own
    assert (np.diff(dist[:, :h, :w], axis=0)[:, inside] >= 0).all(), "a belief distance fell"
    true = bfs(case.own, case.goal)
    for t in range(steps + 1):
        cell = tuple(pos[t])
        assert dist[t][cell[1], cell[0]] <= true[cell], f"t={t}: above the true distance"


# --- dynamics, step by step ----------------------------------------------------------------------

SMALL_MAP = """\
.....G
......
......
S#....
"""
"""6 x 4 on an 8 x 8 canvas: start (0, 0), an obstacle at (1, 0), goal (5, 3)."""

DYN = NavWorld(canvas=8, radius=2, subgoal=True)
NO_SHAPING = make_params(shaping=0.0)


def ascii_map(text: str, canvas: int = 8):
    """(obstacles bool[canvas, canvas] True off the map, size, start, goal) of a text map."""
    rows = text.splitlines()[::-1]  # the top line is the highest y
    h, w = len(rows), len(rows[0])
    obstacles = np.ones((canvas, canvas), bool)
    for y, row in enumerate(rows):
        for x, ch in enumerate(row):
            obstacles[y, x] = ch == "#"
            if ch == "S":
                start = (x, y)
            if ch == "G":
                goal = (x, y)
    return obstacles, (w, h), start, goal


@functools.cache
def dyn_programs(world: NavWorld):
    return jax.jit(world.reset), jax.jit(world.step)


def start(text=SMALL_MAP, world=DYN, limit=100):
    obstacles, size, s, g = ascii_map(text, world.canvas)
    reset, _ = dyn_programs(world)
    return reset(
        jnp.asarray(obstacles),
        jnp.asarray(size, jnp.int32),
        jnp.asarray(s, jnp.int32),
        jnp.asarray(g, jnp.int32),
        jnp.int32(0),
        jnp.int32(limit),
    )


def step(state, action, params=NO_SHAPING, world=DYN):
    _, stepper = dyn_programs(world)
    obs, state, reward, term, trunc, info = stepper(state, jnp.int32(action), params)
    return obs, state, float(reward), bool(term), bool(trunc), {k: bool(v) for k, v in info.items()}


def heading_of(world, obs):
    """The heading one-hot of an observation (after the window and the goal offset)."""
    n = len(CHANNELS) * world.window**2 + 2
    return np.asarray(obs)[n : n + 4]


def subgoal_of(world, obs):
    return np.asarray(obs)[-4:]


@pytest.mark.slow
def test_a_move_into_an_obstacle_is_a_collision_that_stays_and_pays():
    _, s = start()
    _, s2, reward, term, trunc, info = step(s, Action.RIGHT)  # (1, 0) is an obstacle
    assert tuple(np.asarray(s2.pos)) == (0, 0) and int(s2.t) == 1
    assert info == {"collided": True, "reached_goal": False} and not term and not trunc
    assert reward == pytest.approx(-0.01 - 0.1)
    # with the shaping on: shaping * (h - gamma * h'), the cell's belief distance before and
    # after (the same cell, the same belief: h' = h)
    _, s2, reward, *_ = step(s, Action.RIGHT, make_params())
    h, h2 = float(s.dist[0, 0]), float(s2.dist[0, 0])
    assert h2 == h > 0
    assert reward == pytest.approx(-0.01 - 0.1 + 0.1 * (h - 0.99 * h2))
    # a free move pays the step cost alone
    _, s3, reward, _, _, info = step(s, Action.UP)
    assert tuple(np.asarray(s3.pos)) == (0, 1) and not info["collided"]
    assert reward == pytest.approx(-0.01)


def walk(state, actions, params=NO_SHAPING, world=DYN):
    rows = []
    for a in actions:
        obs, state, reward, term, trunc, info = step(state, a, params, world)
        rows.append((tuple(int(v) for v in np.asarray(state.pos)), reward, term, trunc, info))
    return state, rows


def test_a_move_off_the_map_or_the_canvas_is_a_collision():
    _, s = start()
    U, R, D, L = Action.UP, Action.RIGHT, Action.DOWN, Action.LEFT
    # off the canvas (left, down), then up the first column to its top and up again (off the
    # 6 x 4 map, still on the 8 x 8 canvas), along row 1 to its end and right again
    actions = [L, D, U, U, U, U, D, D, R, R, R, R, R, R]
    _, rows = walk(s, actions)
    cells = [r[0] for r in rows]
    assert cells == [
        (0, 0), (0, 0), (0, 1), (0, 2), (0, 3), (0, 3), (0, 2), (0, 1),
        (1, 1), (2, 1), (3, 1), (4, 1), (5, 1), (5, 1),
    ]  # fmt: skip
    collided = [r[4]["collided"] for r in rows]
    assert collided == [True, True, False, False, False, True] + [False] * 7 + [True]
    for _, reward, term, trunc, info in rows:
        assert not term and not trunc
        assert reward == pytest.approx(-0.01 - 0.1 * info["collided"])
    # a map as large as the canvas: the canvas's edge on the right and at the top
    full = "\n".join(["......G."] + ["........"] * 6 + [".......S"]) + "\n"
    _, s = start(full)
    _, rows = walk(s, [R, U, U, U, U, U, U, U, U])
    assert [r[0] for r in rows][0] == (7, 0) and rows[0][4]["collided"]
    assert rows[-1][0] == (7, 7) and rows[-1][4]["collided"]
    assert [r[4]["collided"] for r in rows[1:-1]] == [False] * 7


PATH_TO_GOAL = [Action.UP] + [Action.RIGHT] * 5 + [Action.UP] * 2


def test_reaching_the_goal_terminates_and_pays_the_goal_reward():
    _, s = start()
    _, rows = walk(s, PATH_TO_GOAL)
    assert [r[0] for r in rows][-1] == (5, 3)
    assert [r[2] for r in rows] == [False] * 7 + [True]
    assert [r[4]["reached_goal"] for r in rows] == [False] * 7 + [True]
    assert not any(r[3] for r in rows)
    assert rows[-1][1] == pytest.approx(1.0 - 0.01)
    # the shaping at the goal counts the goal's potential as 0
    _, s = start()
    s, rows = walk(s, PATH_TO_GOAL[:-1], make_params())
    h_old = float(s.dist[2, 5])
    assert step(s, Action.UP, make_params())[2] == pytest.approx(1.0 - 0.01 + 0.1 * h_old)


def test_the_time_limit_truncates_without_terminating():
    _, s = start(limit=3)
    _, rows = walk(s, [Action.UP, Action.RIGHT, Action.RIGHT])
    assert [r[3] for r in rows] == [False, False, True]
    assert not any(r[2] for r in rows)
    assert rows[-1][1] == pytest.approx(-0.01)  # no reward for the time-out itself
    # reached on the limit's last step: terminated, not truncated
    _, s = start(limit=len(PATH_TO_GOAL))
    _, rows = walk(s, PATH_TO_GOAL)
    assert (rows[-1][2], rows[-1][3]) == (True, False)
    assert not any(r[3] for r in rows)


def test_the_heading_follows_successful_moves_only():
    obs, s = start()
    assert int(s.heading) == -1 and not heading_of(DYN, obs).any()
    obs, s, *_ = step(s, Action.RIGHT)  # collision before any move: still none
    assert int(s.heading) == -1 and not heading_of(DYN, obs).any()
    obs, s, *_ = step(s, Action.UP)
    assert int(s.heading) == Action.UP
    np.testing.assert_array_equal(heading_of(DYN, obs), [1, 0, 0, 0])
    obs, s, *_ = step(s, Action.RIGHT)
    assert int(s.heading) == Action.RIGHT
    obs, s, *_ = step(s, Action.DOWN)  # into the obstacle at (1, 0): keeps RIGHT
    assert int(s.heading) == Action.RIGHT
    np.testing.assert_array_equal(heading_of(DYN, obs), [0, 1, 0, 0])
    obs, s, *_ = step(s, Action.LEFT)
    np.testing.assert_array_equal(heading_of(DYN, obs), [0, 0, 0, 1])


def empty_map(start, goal, side=8) -> str:
    """A ``side x side`` text map without obstacles."""
    rows = [["."] * side for _ in range(side)]
    rows[side - 1 - start[1]][start[0]] = "S"
    rows[side - 1 - goal[1]][goal[0]] = "G"
    return "".join("".join(r) + "\n" for r in rows)


def manhattan(a, b) -> int:
    return abs(a[0] - b[0]) + abs(a[1] - b[1])


@pytest.mark.parametrize("goal", [(7, 7), (3, 4), (0, 5)])
def test_on_an_empty_map_the_subgoal_points_along_a_shortest_path(goal):
    cells = [(x, y) for x in range(8) for y in range(8) if (x, y) != goal]
    for cell in cells:  # from every start: the first move brings the goal one move closer
        obs, _ = start(empty_map(cell, goal))
        hot = subgoal_of(DYN, obs)
        assert hot.sum() == 1 and set(np.unique(hot)) == {0, 1}
        dx, dy = MOVES[int(hot.argmax())]
        assert manhattan((cell[0] + dx, cell[1] + dy), goal) == manhattan(cell, goal) - 1, cell
    for corner in [(0, 0), (7, 0), (0, 7), (7, 7)]:  # followed, a shortest path to the goal
        if corner == goal:
            continue
        obs, s = start(empty_map(corner, goal))
        for _ in range(manhattan(corner, goal)):
            obs, s, _, term, _, info = step(s, int(subgoal_of(DYN, obs).argmax()))
            assert not info["collided"]
        assert term and tuple(np.asarray(s.pos)) == goal


WALLS = """\
.#.....G
.#.###..
.#...#..
.###.#.#
...#.#..
.#.#.##.
.#......
S#.#.##.
"""


def reset_args(obstacles, size, start, goal, limit=100):
    """``NavWorld.reset``'s arguments for a text map's arrays from ``start`` (optimal unset)."""
    i32 = jnp.int32
    return (
        jnp.asarray(obstacles),
        jnp.asarray(size, i32),
        jnp.asarray(start, i32),
        jnp.asarray(goal, i32),
        i32(0),
        i32(limit),
    )


def test_with_the_whole_map_sensed_the_subgoal_follows_the_true_shortest_path():
    world = NavWorld(canvas=8, radius=2, sense_radius=8, sweeps=64, subgoal=True)
    obstacles, size, s0, goal = ascii_map(WALLS)
    true = bfs(obstacles, goal)
    reset, _ = dyn_programs(world)
    checked = 0
    for cell, d in true.items():
        if d == 0:
            continue
        obs, _ = reset(*reset_args(obstacles, size, cell, goal))
        hot = subgoal_of(world, obs)
        dx, dy = MOVES[int(hot.argmax())]
        assert hot.sum() == 1
        assert true.get((cell[0] + dx, cell[1] + dy)) == d - 1, f"from {cell}"
        checked += 1
    assert checked == len(true) - 1 > 30


TIES = NavWorld(canvas=8, radius=2, sense_radius=8, sweeps=64, subgoal=True, subgoal_ties=True)


def test_with_ties_the_subgoal_is_every_move_that_starts_a_shortest_path():
    obstacles, size, _, goal = ascii_map(WALLS)
    true = bfs(obstacles, goal)
    reset, _ = dyn_programs(TIES)
    first_reset, _ = dyn_programs(NavWorld(canvas=8, radius=2, sense_radius=8, sweeps=64))
    several = 0
    for cell, d in true.items():
        if d == 0:
            continue
        args = reset_args(obstacles, size, cell, goal)
        obs, state = reset(*args)
        moves = {a for a in range(4) if subgoal_of(TIES, obs)[a] == 1}
        # by hand: the moves onto a free neighbour one move closer to the goal
        closer = {
            a
            for a in range(4)
            if true.get((cell[0] + int(MOVES[a][0]), cell[1] + int(MOVES[a][1]))) == d - 1
        }
        assert moves == closer, f"from {cell}"
        assert np.array_equal(np.asarray(TIES.planner_moves(state)), [a in moves for a in range(4)])
        # without ties the planner's move is the first of them in Action order
        _, plain = first_reset(*args)
        assert int(TIES.subgoal_move(plain)) == min(moves)
        several += len(moves) > 1
    assert several >= 3  # the map has cells where moves tie


def test_the_imitation_term_of_tied_moves_is_the_log_of_their_summed_probability():
    from gridnav.agents.navigator import imitation_term

    logp = jnp.log(jnp.asarray([[0.1, 0.2, 0.3, 0.4], [0.25, 0.25, 0.25, 0.25]]))
    expert = jnp.asarray([[False, True, False, True], [False, False, False, False]])
    # the second state has no planner move: it is left out of the mean
    assert float(imitation_term(logp, expert, True)) == pytest.approx(-np.log(0.6), rel=1e-6)
    one = jnp.asarray([[False, False, True, False], [True, False, False, False]])
    both = (-np.log(0.3) - np.log(0.25)) / 2
    assert float(imitation_term(logp, one, False)) == pytest.approx(both, rel=1e-6)
    assert float(imitation_term(logp, one, True)) == pytest.approx(both, rel=1e-6)
    valid = jnp.asarray([True, False])
    assert float(imitation_term(logp, one, False, valid)) == pytest.approx(-np.log(0.3), rel=1e-6)


# --- the subgoal as a policy on held-out maps ---------------------------------------------------

FOLLOW = NavWorld(canvas=20, radius=5, subgoal=True)
PER_FAMILY = 24


@functools.cache
def followed():
    """The subgoal follower on PER_FAMILY held-out maps of each family (10x10 and 20x20, half
    each), the time limit the trainer's (2 steps per cell), shaping-only rewards: per episode
    reached, collisions, steps, optimal, limit, total reward, D_0(p_0), and the sum of the
    belief distance's rises under the robot."""
    maps = []
    sizes = np.repeat([[10, 10], [20, 20]], N // 2, 0)
    order = np.r_[0 : PER_FAMILY // 2, N // 2 : N // 2 + PER_FAMILY // 2]
    for k, family in enumerate(procgen.FAMILIES):
        b = draw(family, procgen.held_out_seeds(N, offset=k * N), sizes)
        assert (b.seed >= procgen.HELD_OUT_BASE).all()
        maps.append(jax.tree.map(lambda x, o=order: x[o], b))
    m = jax.tree.map(lambda *xs: np.concatenate(xs), *maps)
    limit = np.asarray(time_limit(jnp.asarray(m.size), 2.0))

    def one(obstacles, size, start, goal, limit):
        _, s = FOLLOW.reset(obstacles, size, start, goal, jnp.int32(0), limit)
        h0 = s.dist[start[1], start[0]]

        def go(c):
            return ~c[1]

        def body(c):
            s, _, coll, total, rises = c
            a = jnp.maximum(FOLLOW.subgoal_move(s), 0)
            _, s2, r, term, trunc, info = FOLLOW.step(s, a, SHAPING_ONLY)
            done = term | trunc
            rise = s2.dist[s2.pos[1], s2.pos[0]] - s.dist[s2.pos[1], s2.pos[0]]
            return s2, done, coll + info["collided"], total + r, rises + jnp.where(done, 0, rise)

        init = (s, jnp.array(False), jnp.int32(0), jnp.float32(0), jnp.float32(0))
        s, _, coll, total, rises = jax.lax.while_loop(go, body, init)
        return (s.pos == goal).all(), coll, s.t, total, h0, rises

    run = jax.jit(jax.vmap(one))
    out = run(m.obstacles[:, :20, :20], m.size, m.start, m.goal, jnp.asarray(limit))
    names = ("reached", "collisions", "steps", "total", "h0", "rises")
    result = {k: np.asarray(v) for k, v in zip(names, out, strict=True)}
    result.update(optimal=m.optimal, limit=limit, family=m.family)
    return result


@pytest.mark.slow
def test_the_subgoal_follower_reaches_every_held_out_goal_without_a_collision():
    r = followed()
    assert len(r["reached"]) == PER_FAMILY * len(procgen.FAMILIES)
    for k, family in enumerate(procgen.FAMILIES):
        rows = r["family"] == k
        assert r["reached"][rows].all(), f"{family}: {(~r['reached'][rows]).sum()} missed"
        assert (r["collisions"][rows] == 0).all(), family
        assert (r["steps"][rows] >= r["optimal"][rows]).all(), family
        assert (r["steps"][rows] <= r["limit"][rows]).all(), family


def test_the_shaping_is_potential_based_so_its_sum_is_the_start_distance():
    """With gamma = 1 a potential-based shaping F = Phi(s') - Phi(s), Phi(s) = -dist[pos] of
    the state, sums to D_0(p_0) over any episode that reaches the goal, whatever the path."""
    r = followed()
    np.testing.assert_allclose(r["total"], r["h0"], atol=1e-3)
    # not for want of a changing belief: the belief distance rose under the robot on the way
    assert (r["rises"] >= 0).all() and (r["rises"] > 0).any()


@functools.cache
def trap_episodes():
    """On every 10th trap map of the pool, under the default rewards: (map, shortest path's
    moves and discounted return, the subgoal follower's moves and return)."""
    params, gamma = make_params(), 0.99
    run, b = episode(WORLDS[1]), pool("trap")
    steps = [tuple(m) for m in MOVES[:4].tolist()]
    rows = []
    for i in range(0, N, 10):
        w, h = (int(v) for v in b.size[i])
        args = (b.obstacles[i], (w, h), tuple(b.start[i]), tuple(b.goal[i]))
        path = astar(b.obstacles[i][:h, :w], args[2], args[3])
        hops = np.diff(np.asarray(path), axis=0).tolist()
        moves = [steps.index(tuple(d)) for d in hops]
        direct = run(*args, np.r_[moves, np.zeros(T - len(moves))], False, params)
        detour = run(*args, np.zeros(T), True, params)
        out = [i]
        for ep in (direct, detour):
            ends = np.flatnonzero(ep["terminated"])
            end = int(ends[0]) + 1 if len(ends) else None
            g = float((ep["reward"][:end] * gamma ** np.arange(end)).sum()) if end else None
            out += [end, g]
        rows.append(tuple(out))
    return rows


def test_the_subgoal_follower_walks_into_the_traps_dead_end():
    rows = trap_episodes()
    assert all(r[1] is not None and r[3] is not None for r in rows), "an episode never ended"
    detours = [r for r in rows if r[3] > r[1]]
    assert len(detours) >= len(rows) // 2


def test_under_the_default_rewards_a_detour_into_a_trap_never_pays():
    for i, n_direct, g_direct, n_detour, g_detour in trap_episodes():
        assert g_direct >= g_detour, (
            f"trap map {i} of the pool: the shortest path's {n_direct} moves return "
            f"{g_direct:.3f}, the subgoal follower's {n_detour} moves {g_detour:.3f}"
        )
