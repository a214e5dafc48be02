"""Did a learner fail to learn, or does only its final greedy snapshot fail? Read from a run
folder or a suite folder (issue 13: DQN on the 20x20 maps).

Per map and learner it prints how many experiments:

- reached the goal at least once while training;
- ended training well: the median length of their last ``LAST`` episodes is at most
  ``NEAR`` times the shortest path (those episodes still explore a little, epsilon-greedy or
  sampled, so they are near-greedy, not greedy);
- reach the goal with the final greedy policy (the run's evaluation);
- of the experiments that ended training well, fail greedily anyway, and of those how many
  greedy paths end in a loop between two cells (the path's last moves alternate between two
  cells until the time limit).

A high count in that last column means the policy the learner acted with while training was
good, and the final snapshot's greedy argmax is not: near-tied action values whose order the
last updates flipped (DQN's "policy churn", Schaul et al. 2022).

    python examples/greedy_vs_training.py RUN_OR_SUITE_DIR [...]
"""

from __future__ import annotations

import argparse
import json
from itertools import pairwise
from pathlib import Path

LAST = 20
"""Training episodes counted at the end of each experiment."""
NEAR = 1.1
"""A median episode length at most this times the shortest path counts as ending well."""


def _two_cell_loop(path: list) -> bool:
    """True if the path ends alternating between two cells (its last 10 positions)."""
    tail = [tuple(c) for c in path[-10:]]
    alternates = all(a != b for a, b in pairwise(tail))
    return len(tail) == 10 and len(set(tail)) == 2 and alternates


def run_rows(run: Path) -> list[dict]:
    """One row per learner of one run folder."""
    import numpy as np
    import pyarrow.parquet as pq

    episodes = pq.read_table(run / "episodes.parquet").to_pydict()
    evaluation = pq.read_table(run / "evaluation.parquet").to_pydict()
    paths = json.loads((run / "paths.json").read_text())
    rows = []
    for algo in sorted(set(episodes["algorithm"])):
        if algo not in paths:
            continue
        mine = np.asarray(episodes["algorithm"]) == algo
        experiment = np.asarray(episodes["experiment"])[mine]
        length = np.asarray(episodes["length"])[mine]
        success = np.asarray(episodes["success"])[mine]
        rows_eval = [i for i, a in enumerate(evaluation["algorithm"]) if a == algo]
        optimal = float(evaluation["optimal_length"][rows_eval[0]])
        greedy = {evaluation["experiment"][i]: bool(evaluation["success"][i]) for i in rows_eval}
        found = ended_well = failed_anyway = loops = 0
        for e in sorted(greedy):
            lengths = length[experiment == e]
            found += bool(success[experiment == e].any())
            well = bool(np.median(lengths[-LAST:]) <= NEAR * optimal)
            ended_well += well
            if well and not greedy[e]:
                failed_anyway += 1
                loops += _two_cell_loop(paths[algo][e])
        rows.append(
            {
                "map": run.name,
                "learner": algo,
                "experiments": len(greedy),
                "found": found,
                "ended_well": ended_well,
                "greedy": sum(greedy.values()),
                "failed_anyway": failed_anyway,
                "loops": loops,
            }
        )
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders or suite folders")
    args = parser.parse_args(argv)
    head = ["run", "map", "learner", "experiments", "found the goal in training",
            "ended training well", "greedy success", "ended well, greedy fails",
            "of which two-cell loops"]  # fmt: skip
    print("| " + " | ".join(head) + " |")
    print("|" + " --- |" * len(head))
    for run in args.runs:
        folders = sorted((run / "maps").iterdir()) if (run / "maps").is_dir() else [run]
        for folder in folders:
            for r in run_rows(folder):
                print(
                    f"| {run.name} | {r['map']} | {r['learner']} | {r['experiments']} | "
                    f"{r['found']} | {r['ended_well']} | {r['greedy']} | "
                    f"{r['failed_anyway']} | {r['loops']} |"
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
