"""A synthetic run folder with the runner's schema, for testing statistics, figures and the report.

The numbers are made up but shaped like a real run: collisions fall over episodes, PPO learns
faster than DQN, the random agent never does; greedy paths are shortest paths, the fewest-turns
path, a detour with a reversal, or a failure that shuffles between two cells.
"""

from __future__ import annotations

import heapq
import json
import math
from collections import deque
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from gridnav.analysis.metrics import METRIC_KEYS, path_metrics
from gridnav.runfolder import (
    EPISODE_COLUMNS,
    EPISODE_SCHEMA,
    EVALUATION_COLUMNS,
    EVALUATION_SCHEMA,
    arrow_schema,
)
from gridnav.world.mapfiles import format_ascii, parse_ascii
from gridnav.world.maps import neighbours, paper_map

SMALL_MAP = """\
....G
.#.#.
.#...
...#.
S....
"""

LEARNERS = ("dqn", "ppo", "qlearning", "random")
# Per learner: initial collisions per episode, decay (episodes), floor, learning speed
# (episodes), greedy outcome weights over (shortest, fewest-turns, detour, failure).
PROFILES = {
    "dqn": (8.0, 5.0, 0.4, 4.0, (0.5, 0.2, 0.2, 0.1)),
    "ppo": (4.0, 4.0, 0.1, 3.0, (0.3, 0.6, 0.1, 0.0)),
    "qlearning": (10.0, 8.0, 0.6, 6.0, (0.4, 0.1, 0.3, 0.2)),
    "random": (12.0, 1e9, 0.0, 1e9, (0.0, 0.0, 0.0, 1.0)),
}


def bfs_path(grid_map):
    """A shortest path (breadth-first, first-found parents)."""
    start, goal = grid_map.start, grid_map.goal
    parent = {start: None}
    queue = deque([start])
    while queue:
        cell = queue.popleft()
        if cell == goal:
            break
        for nxt in neighbours(grid_map.obstacles, *cell, grid_map.connectivity):
            if nxt not in parent:
                parent[nxt] = cell
                queue.append(nxt)
    path, cell = [], goal
    while cell is not None:
        path.append(cell)
        cell = parent[cell]
    return path[::-1]


def fewest_turns_path(grid_map):
    """Among shortest paths, one with the fewest turns (Dijkstra on (cell, heading))."""
    start, goal = grid_map.start, grid_map.goal
    heap = [(0, 0, start, None, (start,))]
    best = {}
    while heap:
        steps, turns, cell, heading, path = heapq.heappop(heap)
        if cell == goal:
            return list(path)
        if best.get((cell, heading), (math.inf,)) <= (steps, turns):
            continue
        best[(cell, heading)] = (steps, turns)
        for nxt in neighbours(grid_map.obstacles, *cell, grid_map.connectivity):
            h = (nxt[0] - cell[0], nxt[1] - cell[1])
            t = turns + (heading is not None and h != heading)
            heapq.heappush(heap, (steps + 1, t, nxt, h, path + (nxt,)))
    raise AssertionError("unreachable goal")


def write_fake_run(
    run_dir,
    *,
    experiments: int = 3,
    episodes: int = 20,
    grid: str = "paper",
    seed: int = 0,
    learners=LEARNERS,
    planners: bool = True,
) -> Path:
    """Write a complete synthetic run folder into ``run_dir`` (created) and return it.

    ``grid`` is "paper" (the 10x10 paper map) or "small" (a 5x5 map); ``learners`` picks which
    of the four learners appear and ``planners`` whether A* and fewest-turns rows are written.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    grid_map = paper_map() if grid == "paper" else parse_ascii(SMALL_MAP, name="small")
    ascii_map = format_ascii(grid_map)
    max_steps = 4 * grid_map.width * grid_map.height
    optimal = grid_map.optimal_length
    shortest = bfs_path(grid_map)
    smooth = fewest_turns_path(grid_map)
    nxt = shortest[1]
    detour = [shortest[0], nxt, shortest[0], *shortest[1:]]  # one step out and back
    failure = [shortest[0], nxt] * 10

    ep_rows = {k: [] for k in EPISODE_COLUMNS}
    ev_rows = {k: [] for k in EVALUATION_COLUMNS}
    paths = {}

    def add_eval(algo, exp, path, train_collisions, first_success):
        shape = path_metrics(path, grid_map.goal, optimal)
        # the path metrics that are evaluation columns, as the study writes them
        row = {k: shape[k] for k in METRIC_KEYS if k in EVALUATION_COLUMNS}
        row.update(
            algorithm=algo,
            experiment=exp,
            eval_collisions=0 if shape["success"] else int(rng.integers(0, 5)),
            train_collisions=train_collisions,
            first_success_episode=first_success,
        )
        for k, v in row.items():
            ev_rows[k].append(v)

    for algo in learners:
        c0, decay, floor, speed, weights = PROFILES[algo]
        paths[algo] = []
        for exp in range(experiments):
            ep = np.arange(episodes)
            collisions = rng.poisson(c0 * np.exp(-ep / decay) + floor)
            success = rng.random(episodes) < (1 - np.exp(-ep / speed)) * 0.97 + 0.02
            if algo == "random":
                success = rng.random(episodes) < 0.05
            length = np.where(success, optimal + rng.geometric(0.3, episodes) - 1, max_steps)
            ret = success * 1.0 - 0.01 * length - 0.1 * collisions
            for k, v in (
                ("algorithm", [algo] * episodes),
                ("experiment", [exp] * episodes),
                ("episode", ep),
                ("return", ret),
                ("length", length),
                ("collisions", collisions),
                ("success", success),
            ):
                ep_rows[k].extend(list(v))
            first = int(np.argmax(success)) if success.any() else -1
            choice = int(rng.choice(4, p=weights))
            path = [shortest, smooth, detour, failure][choice]
            paths[algo].append([list(c) for c in path])
            add_eval(algo, exp, path, int(collisions.sum()), first)
    for algo, path in (("astar", shortest), ("fewest_turns", smooth)) if planners else ():
        paths[algo] = [[list(c) for c in path]]
        add_eval(algo, 0, path, 0, -1)

    ep_schema = arrow_schema(EPISODE_SCHEMA)  # the writer's schema, not a copy
    ev_schema = arrow_schema(EVALUATION_SCHEMA)
    ep_rows = {k: [v.item() if hasattr(v, "item") else v for v in vs] for k, vs in ep_rows.items()}
    pq.write_table(pa.table(ep_rows, schema=ep_schema), run_dir / "episodes.parquet")
    pq.write_table(pa.table(ev_rows, schema=ev_schema), run_dir / "evaluation.parquet")

    config = {
        "map": {"name": grid_map.name, "ascii": ascii_map, "connectivity": 4},
        "world": {
            "goal_reward": 1.0,
            "step_cost": 0.01,
            "collision_penalty": 0.1,
            "max_steps": max_steps,
        },
        "env": {"observation": "local"},
        "protocol": {"experiments": experiments, "episodes": episodes, "seed": seed},
        "algos": {
            "dqn": {"learning_rate": 0.001, "gamma": 0.99},
            "ppo": {"learning_rate": 0.0003, "clip_eps": 0.2},
        },
    }
    manifest = {
        "gridnav_version": "0.1.0",
        "git_revision": "0123456789abcdef0123456789abcdef01234567",
        "created": "2024-07-01T12:00:00+00:00",
        "python": "3.11.2",
        "packages": {"jax": "0.4.35", "numpy": "2.1.0", "optax": "0.2.3"},
        "machine": {"platform": "Linux-x86_64", "cpu_count": 2},
        "seeds": {a: [seed * 1000 + i for i in range(experiments)] for a in learners},
        "timings": {a: {"compile_s": 1.5, "run_s": 4.25} for a in learners},
        "wall_s": 25.0,
    }
    (run_dir / "config.json").write_text(json.dumps(config, indent=2), encoding="utf-8")
    (run_dir / "map.txt").write_text(ascii_map, encoding="utf-8")
    (run_dir / "paths.json").write_text(json.dumps(paths), encoding="utf-8")
    (run_dir / "manifest.json").write_text(json.dumps(manifest, indent=2), encoding="utf-8")
    return run_dir
