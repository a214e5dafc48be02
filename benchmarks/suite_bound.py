"""The FLOP bound of a suite: the arithmetic its experiments need, at this machine's matmul rate.

    python benchmarks/suite_bound.py RUN [RUN ...] [--experiments 100] [--write]

``RUN`` is a suite's output folder (``gridnav suite --out RUN``). For every map and learner of
it, each experiment's own env steps (the sum of its episode lengths in the map's
``episodes.parquet``) over the learner's env steps per iteration, rounded up, times its FLOPs
per iteration (``flops_per_iteration``, counted from the network shapes of the learner built
as the run's ``config.json`` builds it) is the work that experiment needs. Its mean over the
run's experiments, with a 95 % bootstrap interval, times ``--experiments`` is what a suite of
that many experiments a map needs on that map (runs of fewer experiments estimate it).

Their sum over the maps, divided by NumPy's float32 1024x1024 matmul rate measured in this run,
is a lower bound of that suite's training time on this machine by any implementation of the
same learners and settings: it counts no lockstep, no compile, no env step, no evaluation and
no report, and every FLOP at the machine's best rate. Q-learning and the random policy have no
networks (0 FLOPs): their rows give their env steps only. ``--write`` puts the table into
BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

import numpy as np  # noqa: E402
from common import (  # noqa: E402  (the benchmarks' shared module)
    load_average,
    machine_line,
    matmul_gflops,
    md_table,
    update_section,
    versions_line,
)


def map_work(run_dir: Path) -> list[dict]:
    """Per learner of one map's run folder: its experiments' own env steps and FLOPs needed."""
    import pyarrow.parquet as pq

    from gridnav.agents.registry import learner_classes
    from gridnav.experiments.config import StudyConfig
    from gridnav.experiments.study import study_map
    from gridnav.world.env import GridNavEnv

    config = StudyConfig.from_dict(json.loads((run_dir / "config.json").read_text()))
    grid_map = study_map(config)
    env = GridNavEnv.for_world(grid_map, config.world, config.observation)
    episodes = pq.read_table(run_dir / "episodes.parquet").to_pandas()
    rows = []
    for name, group in episodes.groupby("algorithm", sort=False):
        cls, _ = learner_classes(name)
        learner = cls(env, config.algos[name])
        steps = group.groupby("experiment")["length"].sum().to_numpy(np.int64)
        iterations = -(-steps // learner.steps_per_iteration)
        flops = iterations.astype(np.float64) * learner.flops_per_iteration()
        rows.append(
            {
                "map": run_dir.name,
                "size": f"{grid_map.width}x{grid_map.height}",
                "learner": name,
                "experiments": len(steps),
                "steps": steps,
                "flops": flops,
            }
        )
    return rows


def mean_interval(values: np.ndarray, draws: int = 2000, seed: int = 0) -> tuple[float, ...]:
    """(mean, lo, hi): the mean and its 95 % percentile-bootstrap interval."""
    rng = np.random.default_rng(seed)
    means = rng.choice(values, (draws, len(values))).mean(axis=1)
    return float(values.mean()), *(float(q) for q in np.percentile(means, [2.5, 97.5]))


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="suite output folders")
    parser.add_argument("--experiments", type=int, default=100, help="experiments a map")
    parser.add_argument("--write", action="store_true", help="update BENCHMARKS.md")
    args = parser.parse_args(argv)
    if args.experiments < 1:
        parser.error(f"--experiments: got {args.experiments}, allowed >= 1")
    folders = []
    for run in args.runs:
        maps = sorted(p for p in (run / "maps").glob("*") if (p / "episodes.parquet").exists())
        if not maps:
            parser.error(f"runs: {run} has no maps/<map>/episodes.parquet (a suite's --out)")
        folders += maps

    peak = matmul_gflops(1024)
    rows, totals = [], {}
    for folder in folders:
        for r in map_work(folder):
            steps = mean_interval(r["steps"].astype(np.float64))
            flops = mean_interval(r["flops"])
            scale = args.experiments / 1e12
            need = [f * scale for f in flops]
            totals.setdefault(r["learner"], np.zeros(3))
            totals[r["learner"]] += need
            rows.append(
                [
                    r["map"],
                    r["size"],
                    r["learner"],
                    r["experiments"],
                    f"{steps[0]:,.0f} [{steps[1]:,.0f}, {steps[2]:,.0f}]",
                    f"{need[0]:.2f} [{need[1]:.2f}, {need[2]:.2f}]",
                    f"{need[0] * 1e3 / peak:.1f}",
                ]
            )
    for name, t in totals.items():
        rows.append(
            [
                "**all maps**",
                "",
                name,
                "",
                "",
                f"{t[0]:.2f} [{t[1]:.2f}, {t[2]:.2f}]",
                f"**{t[0] * 1e3 / peak:.1f}**",
            ]
        )
    whole = sum(totals.values()) * 1e3 / peak
    headers = [
        "map",
        "size",
        "learner",
        "experiments run",
        "env steps / experiment [95% CI]",
        f"TFLOP needed at {args.experiments} experiments [95% CI]",
        "s at the matmul rate",
    ]
    table = md_table(headers, rows)
    print(f"float32 matmul, NumPy 1024x1024: {peak:.1f} GFLOP/s")
    print(table)
    print(
        f"\nAll learners, all {len(folders)} maps at {args.experiments} experiments: at least "
        f"{whole[0]:.0f} s [{whole[1]:.0f}, {whole[2]:.0f}] of arithmetic at that rate."
    )
    if args.write:
        runs = " ".join(str(r) for r in args.runs)
        body = "\n".join(
            [
                "## The FLOP bound of a suite",
                "",
                f"`python benchmarks/suite_bound.py {runs} --experiments {args.experiments} "
                "--write`: the FLOPs each experiment of those suite runs needed (its own env "
                "steps, in whole iterations, times the learner's FLOPs per iteration), their "
                f"mean times {args.experiments} experiments a map, and that work at NumPy's "
                f"1024x1024 float32 matmul rate measured in the run ({peak:.1f} GFLOP/s): a "
                "lower bound of the training time by any implementation of the same learners "
                "and settings on this machine. Intervals: 95 % bootstrap of the mean.",
                "",
                table,
                "",
                f"All learners, all {len(folders)} maps: at least {whole[0]:.0f} s "
                f"[{whole[1]:.0f}, {whole[2]:.0f}].",
                "",
                f"{machine_line()}. Load average at the end: {load_average()}. {versions_line()}.",
            ]
        )
        update_section(_HERE.parent / "BENCHMARKS.md", "suite-bound", body)
    return {"peak": peak, "totals": totals, "seconds": whole, "rows": rows}


if __name__ == "__main__":
    main()
