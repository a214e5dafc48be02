"""``gridnav navigate --map FILE``: the pretrained navigator (or ``--policy P``) on one map.

Writes ``route.json`` (``reached_goal``, ``steps``, ``collisions``, ``optimal``, ``spl`` and the
``path`` of cells walked), ``route.png`` (the true map with the route) and ``route.gif`` (the
walk as the robot saw it: the cells it has sensed darken into place as it goes).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from gridnav.agents.navigator_config import DEFAULT_ACT

FREE, UNKNOWN_FREE = (255, 255, 255), (236, 236, 236)
WALL, UNKNOWN_WALL = (40, 40, 40), (190, 190, 190)
TRAIL, ROBOT, GOAL, START = (70, 130, 220), (220, 50, 50), (40, 170, 80), (250, 190, 40)
MAX_FRAMES = 240


def run(policy, grid_map, limit: int | None = None, act: str = DEFAULT_ACT) -> dict:
    """The route of ``policy`` on ``grid_map`` (4-connected moves, rule ``act``) as a dict."""
    from gridnav.experiments.navigator.evaluate import _single_map_batch
    from gridnav.experiments.navigator.rollout import episodes

    batch = _single_map_batch(np.asarray(grid_map.obstacles), [(grid_map.start, grid_map.goal)])
    optimal = int(batch.optimal[0])
    if optimal < 0:
        raise ValueError(
            f"map: {grid_map.name} is unsolvable: no 4-connected path from start "
            f"{grid_map.start} to goal {grid_map.goal}"
        )
    if limit is None:
        per_cell = policy.header["config"]["steps_per_cell"]
        limit = math.ceil(per_cell * grid_map.width * grid_map.height)
    world = policy.world(int(batch.obstacles.shape[-1]))
    ep = episodes(
        world, policy.params, batch, np.asarray([limit], np.int32), limit, record=True, act=act
    )
    steps = int(ep.steps[0])
    path = np.asarray(ep.path[0])[: steps + 1].tolist()
    reached = bool(ep.reached[0])
    return {
        "map": grid_map.name,
        "width": grid_map.width,
        "height": grid_map.height,
        "start": list(grid_map.start),
        "goal": list(grid_map.goal),
        "reached_goal": reached,
        "steps": steps,
        "collisions": int(ep.collisions[0]),
        "optimal": optimal,
        "spl": round(optimal / max(steps, optimal), 4) if reached else 0.0,
        "limit": int(limit),
        "policy": str(policy.path),
        "planner_assisted": policy.planner_assisted,
        "act": act,
        "path": path,
    }


def _frame(obstacles, known, path, goal, start, cell: int) -> np.ndarray:
    h, w = obstacles.shape
    img = np.empty((h, w, 3), np.uint8)
    img[...] = UNKNOWN_FREE
    img[obstacles & ~known] = UNKNOWN_WALL
    img[~obstacles & known] = FREE
    img[obstacles & known] = WALL
    for x, y in path[:-1]:
        img[y, x] = TRAIL
    img[start[1], start[0]] = START
    img[goal[1], goal[0]] = GOAL
    x, y = path[-1]
    img[y, x] = ROBOT
    img = img[::-1]  # row 0 is y = 0, drawn at the bottom
    return np.repeat(np.repeat(img, cell, 0), cell, 1)


def write(route: dict, grid_map, out: Path, cell: int | None = None) -> Path:
    """``route.json``, ``route.png`` and ``route.gif`` into ``out``."""
    import io

    from PIL import Image

    from gridnav import runfolder
    from gridnav.experiments.animate import gif_bytes

    out.mkdir(parents=True, exist_ok=True)
    obstacles = np.asarray(grid_map.obstacles, bool)
    h, w = obstacles.shape
    cell = cell or max(2, min(24, 480 // max(h, w)))
    path = [tuple(c) for c in route["path"]]
    ys, xs = np.mgrid[0:h, 0:w]
    known = np.zeros_like(obstacles)
    frames = []
    stride = max(1, math.ceil(len(path) / MAX_FRAMES))
    for t, (x, y) in enumerate(path):
        known |= (np.abs(xs - x) <= 1) & (np.abs(ys - y) <= 1)
        if t % stride == 0 or t == len(path) - 1:
            frames.append(
                _frame(obstacles, known, path[: t + 1], grid_map.goal, grid_map.start, cell)
            )
    runfolder.atomic_write(out / "route.gif", lambda f: f.write(gif_bytes(frames)))
    full = _frame(obstacles, np.ones_like(obstacles), path, grid_map.goal, grid_map.start, cell)
    buf = io.BytesIO()
    Image.fromarray(full).save(buf, format="PNG")
    runfolder.atomic_write(out / "route.png", lambda f: f.write(buf.getvalue()))
    runfolder.write_json(out / "route.json", route)
    return out
