"""What fewer gradient updates would buy and cost: a finished sweep's compute beside its learning.

    gridnav sweep docs/studies/configs/update-budget.toml --out runs/update-budget
    python benchmarks/update_budget.py [--sweep runs/update-budget] [--write]

The speed goals of the paper study (a warm ``gridnav reproduce`` within 15 s on two cores) are
out of reach at the default settings: both learners already run at the rate this CPU reaches
for their own matrix shapes (``benchmarks/train_speed.py``), so only doing less work would get
there, and the work is the learners' updates. This script reads a sweep that varies how often
they update (``docs/studies/configs/update-budget.toml``: DQN's ``train_freq``, PPO's
``epochs``) and prints, per map and learner, each setting's compute from the cells'
``manifest.json`` (GFLOP done and the slowest experiment's env steps, both determined by the
seeds; run seconds, measured, with the cell's other learner training beside it) next to its
learning from ``sweep_cells.csv`` (success, greedy paths of A* length, training collisions with
their 95 % bootstrap interval). Every ratio is against the same map's cell at the learner's
default setting. ``--write`` puts the table into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

from common import machine_line, md_table, update_section, versions_line  # noqa: E402

from gridnav.experiments.config import flatten  # noqa: E402


def learner_fields(fields: list[str], learner: str) -> tuple[list[str], list[str]]:
    """(the fields every learner shares, such as ``map``; the fields of ``learner``'s config)."""
    own = [f for f in fields if f.startswith(f"algos.{learner}.")]
    shared = [f for f in fields if not f.startswith("algos.")]
    return shared, own


def _as_written(value) -> str:
    """A swept value as ``sweep_cells.csv`` spells it (floats to 6 significant digits)."""
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def budget_rows(sweep: Path) -> list[dict]:
    """One row per done cell and learner: its swept values, compute and learning, and the
    ratios to the same shared values' cell at the learner's default."""
    index = json.loads((sweep / "cells.json").read_text())
    fields, defaults = index["fields"], flatten(index["base"])
    with open(sweep / "sweep_cells.csv", newline="") as f:
        learning = list(csv.DictReader(f))
    done = [c for c in index["cells"] if c["status"] == "done"]
    if not done:
        raise SystemExit(f"--sweep: {sweep} has no finished cell (run `gridnav sweep` first)")
    rows = []
    for cell in done:
        timings = json.loads((sweep / cell["path"] / "manifest.json").read_text())["timings"]
        for learner, t in timings.items():
            shared, own = learner_fields(fields, learner)
            match = [
                r
                for r in learning
                if r["algorithm"] == learner
                and all(r[f] == _as_written(cell["overrides"][f]) for f in shared + own)
            ]
            if len(match) != 1:
                raise SystemExit(
                    f"{sweep}: sweep_cells.csv has no single row for {learner} in "
                    f"cell {cell['cell_id']}"
                )
            rows.append(
                {
                    "shared": {f: cell["overrides"][f] for f in shared},
                    "learner": learner,
                    "own": {f: cell["overrides"][f] for f in own},
                    "default": all(cell["overrides"][f] == defaults[f] for f in own),
                    "gflop": t["gflop_done"],
                    "steps_max": t["env_steps_max"],
                    "run_s": t["run_s"],
                    **{k: match[0][k] for k in ("n", "success", "greedy_optimal")},
                    "collisions": float(match[0]["train_collisions"]),
                    "lo": float(match[0]["train_collisions_lo"]),
                    "hi": float(match[0]["train_collisions_hi"]),
                }
            )
    for r in rows:
        ref = [
            d
            for d in rows
            if d["default"] and d["learner"] == r["learner"] and d["shared"] == r["shared"]
        ]
        r["ref"] = ref[0] if ref else None
    return rows


def _ratio(a: float, b: float | None) -> str:
    return "-" if not b else f"{a / b:.2f}x"


def table(rows: list[dict]) -> str:
    ordered = sorted(rows, key=lambda r: (str(r["shared"]), r["learner"]))
    body = []
    for r in ordered:
        ref = r["ref"]
        body.append(
            [
                ", ".join(str(v) for v in r["shared"].values()),
                r["learner"],
                ", ".join(f"{k.split('.')[-1]} {v}" for k, v in r["own"].items())
                + (" (default)" if r["default"] else ""),
                f"{r['gflop']:.1f}",
                _ratio(r["gflop"], ref and ref["gflop"]),
                f"{r['steps_max']:,}",
                f"{r['run_s']:.1f}",
                _ratio(r["run_s"], ref and ref["run_s"]),
                f"{float(r['success']):.0%}",
                f"{r['greedy_optimal']}/{r['n']}",
                f"{r['collisions']:,.0f} [{r['lo']:,.0f}, {r['hi']:,.0f}]",
                _ratio(r["collisions"], ref and ref["collisions"]),
            ]
        )
    headers = [
        "map",
        "learner",
        "updates",
        "GFLOP done",
        "of default",
        "slowest (steps)",
        "run s",
        "of default",
        "greedy success",
        "greedy optimal",
        "train collisions [95% CI]",
        "of default",
    ]
    return md_table(headers, body)


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sweep", default="runs/update-budget", help="a finished sweep folder")
    parser.add_argument("--write", action="store_true", help="update BENCHMARKS.md")
    args = parser.parse_args(argv)
    sweep = Path(args.sweep)
    if not (sweep / "cells.json").is_file() or not (sweep / "sweep_cells.csv").is_file():
        parser.error(f"--sweep: {sweep} is not a sweep folder with its report written")
    rows = budget_rows(sweep)
    text = table(rows)
    print(text)
    if args.write:
        body = "\n".join(
            [
                "## Fewer updates: what they would buy and cost",
                "",
                f"`gridnav sweep docs/studies/configs/update-budget.toml --out {args.sweep}`, then "
                f"`python benchmarks/update_budget.py --sweep {args.sweep} --write`: the paper's "
                "protocol (100 x 500, seed 0) per cell, DQN updating every `train_freq` env "
                "steps and PPO making `epochs` passes over each rollout. GFLOP done and the "
                "slowest experiment's steps follow from the seeds; run s is measured, with the "
                "cell's other learner training beside it; 'of default' compares with the same "
                "map's cell at the learner's default. Greedy success and optimal: the final "
                "greedy path reaches the goal, in A*'s number of moves.",
                "",
                text,
                "",
                f"{machine_line()}. {versions_line()}.",
            ]
        )
        update_section(_HERE.parent / "BENCHMARKS.md", "update-budget", body)
    return rows


if __name__ == "__main__":
    main()
