"""Where a turn-aware learner's extra training collisions come from (issue 17), read from the
cells of finished sweeps (``gridnav sweep docs/studies/configs/smoothness-strong.toml`` and
``docs/studies/configs/smoothness-double.toml``).

For each cell (one learner, one world) it prints:

- the training collisions per experiment in bins of episodes (the late bins are where the
  policy has settled: exploration is at its floor and the learning rate decayed);
- for episodes 300 to 500, the 90th percentile of the collisions per experiment (the tail of
  experiments that keep colliding) and the mean collisions per episode that has any (above
  one: collisions come in runs, the same move into the same wall again);
- along the final greedy paths, the share of the four moves from each cell that are blocked
  (what an exploring move beside the path risks: a smoother path on the paper map runs
  along walls);
- then, per map, how many shortest paths make each number of turns (the few smoothest paths
  are what a turn-aware learner has to single out).

    python examples/turn_collisions.py RUN_DIR [RUN_DIR ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

BINS = (0, 10, 50, 100, 200, 300, 500)
LATE = 300
"""First episode counted as late."""


def _blocked_share(paths: list, obstacles) -> float:
    """Mean over the paths of the share of blocked 4-neighbour moves per cell (goal excluded)."""
    import numpy as np

    height, width = obstacles.shape

    def blocked(x, y):
        return not (0 <= x < width and 0 <= y < height) or bool(obstacles[y, x])

    shares = [
        np.mean(
            [
                sum(blocked(x + dx, y + dy) for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1))) / 4
                for x, y in path[:-1]
            ]
        )
        for path in paths
        if len(path) > 1
    ]
    return float(np.mean(shares)) if shares else float("nan")


def shortest_paths_by_turns(grid) -> dict[int, int]:
    """How many shortest paths from start to goal make each number of turns (4-connected):
    a count over the graph of moves that lie on some shortest path, per (cell, heading)."""
    from collections import Counter, deque

    from gridnav.world.maps import neighbours

    def bfs(source):
        dist, queue = {source: 0}, deque([source])
        while queue:
            cell = queue.popleft()
            for nxt in neighbours(grid.obstacles, *cell, 4):
                if nxt not in dist:
                    dist[nxt] = dist[cell] + 1
                    queue.append(nxt)
        return dist

    start, goal = tuple(grid.start), tuple(grid.goal)
    from_start, to_goal = bfs(start), bfs(goal)
    length = from_start[goal]
    on_path = sorted(
        (d, c) for c, d in from_start.items() if d + to_goal.get(c, length + 1) == length
    )
    counts = {(start, None): Counter({0: 1})}  # (cell, heading) -> turns -> paths
    for _, cell in on_path:
        for (here, heading), turns in [(k, v) for k, v in counts.items() if k[0] == cell]:
            for nxt in neighbours(grid.obstacles, *cell, 4):
                step = from_start.get(nxt) == from_start[cell] + 1
                if not step or from_start[nxt] + to_goal[nxt] != length:
                    continue
                move = (nxt[0] - here[0], nxt[1] - here[1])
                extra = int(heading is not None and move != heading)
                target = counts.setdefault((nxt, move), Counter())
                for t, n in turns.items():
                    target[t + extra] += n
    total = Counter()
    for (cell, _), turns in counts.items():
        if cell == goal:
            total.update(turns)
    return dict(sorted(total.items()))


def cell_row(cell: Path) -> dict:
    """The numbers of one finished cell (a run folder)."""
    import numpy as np
    import pyarrow.parquet as pq

    from gridnav.world.mapfiles import read_ascii

    config = json.loads((cell / "config.json").read_text())
    table = pq.read_table(cell / "episodes.parquet").to_pydict()
    grid = read_ascii(cell / "map.txt")
    paths = json.loads((cell / "paths.json").read_text())
    rows = []
    for algo in sorted(set(table["algorithm"])):
        mine = np.asarray(table["algorithm"]) == algo
        episode = np.asarray(table["episode"])[mine]
        collisions = np.asarray(table["collisions"])[mine]
        experiment = np.asarray(table["experiment"])[mine]
        n = len(set(experiment.tolist()))
        late = episode >= LATE
        per_experiment = np.bincount(experiment[late], weights=collisions[late], minlength=n)
        runs = collisions[late][collisions[late] > 0]
        world = config.get("world", {})
        rows.append(
            {
                "learner": algo,
                "world": f"heading {world.get('heading', False)}, turn cost "
                f"{world.get('turn_cost', 0.0)}, warm-up {world.get('turn_warmup', 0)}",
                "bins": [
                    collisions[(episode >= a) & (episode < b)].sum() / n
                    for a, b in zip(BINS[:-1], BINS[1:], strict=True)
                ],
                "total": collisions.sum() / n,
                "late_p90": float(np.percentile(per_experiment, 90)),
                "per_colliding_episode": float(runs.mean()) if runs.size else 0.0,
                "blocked_share": _blocked_share(paths.get(algo, []), np.asarray(grid.obstacles)),
            }
        )
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="finished sweep folders")
    args = parser.parse_args(argv)
    bins = [f"{a}-{b}" for a, b in zip(BINS[:-1], BINS[1:], strict=True)]
    head = ["learner", "world", *bins, "total", "late p90", "per colliding ep.", "blocked share"]
    print("| " + " | ".join(head) + " |")
    print("|" + " --- |" * len(head))
    for run in args.runs:
        cells = sorted(p for p in (run / "cells").iterdir() if (p / "episodes.parquet").exists())
        rows = [row for cell in cells for row in cell_row(cell)]
        for r in sorted(rows, key=lambda r: (r["learner"], r["world"])):
            values = [f"{v:.1f}" for v in r["bins"]]
            print(
                f"| {r['learner']} | {r['world']} | "
                + " | ".join(values)
                + f" | {r['total']:.1f} | {r['late_p90']:.0f} | {r['per_colliding_episode']:.2f}"
                f" | {r['blocked_share']:.3f} |"
            )
    from gridnav.world.mapfiles import read_ascii

    maps = {(c / "map.txt").read_text() for run in args.runs for c in (run / "cells").iterdir()}
    for text in sorted(maps):
        first = next(
            c
            for run in args.runs
            for c in (run / "cells").iterdir()
            if (c / "map.txt").read_text() == text
        )
        by_turns = shortest_paths_by_turns(read_ascii(first / "map.txt"))
        print(
            f"\nshortest paths by turns on {first.name}'s map: "
            + ", ".join(f"{t} turns: {n}" for t, n in by_turns.items())
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
