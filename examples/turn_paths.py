"""Which shortest paths the turn-aware learners settle on (issue 17), read from the cells of
finished sweeps (``gridnav sweep docs/studies/configs/smoothness-escape-gamma.toml``, say).

On the paper map the one shortest path with two turns starts up the left edge, and every other
path that starts up makes four turns or more; the paths that start right make three. So a
learner whose values of the up branch are not yet those of its two-turn continuation rates the
first move up below the first move right, and the mean turns stop at three. For each cell and
learner it prints the share of final greedy paths by first move and by number of turns (of the
paths that reached the goal).

    python examples/turn_paths.py RUN_DIR [RUN_DIR ...]
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

FIRST_MOVES = {(0, 1): "up", (1, 0): "right", (0, -1): "down", (-1, 0): "left"}
MOST_TURNS = 5
"""Paths with more turns are counted together with this many."""


def _setting(config: dict, algo: str) -> str:
    """The cell's world and the learner settings a smoothness sweep varies."""
    world = config.get("world", {})
    mine = config.get("algos", {}).get(algo, {})
    shown = ("gamma", "eps_decay_fraction", "ent_coef", "count_bonus")
    return ", ".join(
        [
            f"seed {config.get('protocol', {}).get('seed', 0)}",
            *(f"{k} {mine[k]}" for k in shown if k in mine),
            f"turn cost {world.get('turn_cost', 0.0)}",
            f"warm-up {world.get('turn_warmup', 0)}",
        ]
    )


def cell_rows(cell: Path) -> list[dict]:
    """Per learner of one finished cell: its setting, the first moves and the turns of the
    greedy paths that reached the goal."""
    from gridnav.analysis.metrics import turns
    from gridnav.world.mapfiles import read_ascii

    config = json.loads((cell / "config.json").read_text())
    goal = tuple(read_ascii(cell / "map.txt").goal)
    rows = []
    for algo, paths in sorted(json.loads((cell / "paths.json").read_text()).items()):
        reached = [p for p in paths if len(p) > 1 and tuple(p[-1]) == goal]
        first = Counter(
            FIRST_MOVES.get((p[1][0] - p[0][0], p[1][1] - p[0][1]), "other") for p in reached
        )
        by_turns = Counter(min(turns(p), MOST_TURNS) for p in reached)
        rows.append(
            {
                "learner": algo,
                "setting": _setting(config, algo),
                "paths": len(paths),
                "reached": len(reached),
                "first": first,
                "turns": by_turns,
            }
        )
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="finished sweep folders")
    args = parser.parse_args(argv)
    turn_columns = [*(str(t) for t in range(MOST_TURNS)), f"{MOST_TURNS}+"]
    head = ["learner", "setting", "reached", "first up", "first right", *turn_columns]
    print("| " + " | ".join(head) + " |")
    print("|" + " --- |" * len(head))
    for run in args.runs:
        cells = sorted(p for p in (run / "cells").iterdir() if (p / "paths.json").exists())
        rows = [row for cell in cells for row in cell_rows(cell)]
        for r in sorted(rows, key=lambda r: (r["learner"], r["setting"])):
            counts = [str(r["turns"].get(t, 0)) for t in range(MOST_TURNS + 1)]
            print(
                f"| {r['learner']} | {r['setting']} | {r['reached']}/{r['paths']} | "
                f"{r['first'].get('up', 0)} | {r['first'].get('right', 0)} | "
                + " | ".join(counts)
                + " |"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
