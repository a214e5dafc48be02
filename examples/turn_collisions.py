"""Where a turn-aware learner's extra training collisions come from (issue 17), read from the
cells of finished sweeps (``gridnav sweep examples/smoothness-strong.toml`` and
``examples/smoothness-double.toml``).

For each cell (one learner, one world) it prints:

- the training collisions per experiment in bins of episodes (the late bins are where the
  policy has settled: exploration is at its floor and the learning rate decayed);
- for episodes 300 to 500, the 90th percentile of the collisions per experiment (the tail of
  experiments that keep colliding) and the mean collisions per episode that has any (above
  one: collisions come in runs, the same move into the same wall again);
- along the final greedy paths, the share of the four moves from each cell that are blocked
  (what an exploring move beside the path risks: a smoother path on the paper map runs
  along walls).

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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
