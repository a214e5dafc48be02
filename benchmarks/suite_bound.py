"""The FLOP bound of a suite: the arithmetic its experiments need, at this machine's matmul rate.

    python benchmarks/suite_bound.py RUN [RUN ...] [--experiments 100] [--write]

``RUN`` is a suite's output folder (``gridnav suite --out RUN``). For every map and learner of
it, each experiment's own env steps (the sum of its episode lengths in the map's
``episodes.parquet``) over the learner's env steps per iteration, rounded up, times its FLOPs
per iteration (``flops_per_iteration``, counted from the network shapes of the learner built
as the run's ``config.json`` builds it) is the work that experiment needs. Its mean over the
run's experiments, with a 95 % bootstrap interval, times ``--experiments`` is what a suite of
that many experiments a map needs on that map (runs of fewer experiments estimate it).

Their sum over the maps, divided by the best float32 matmul rate NumPy reaches in this run
(``PEAK_SIZES``), is a lower bound of that suite's training time on this machine by any
implementation of the same learners and settings: it counts no lockstep, no compile, no env
step, no evaluation and no report, and every FLOP at the machine's best rate. The FLOPs are
the learners' own count, which includes work a leaner implementation could skip: the first
layer's input gradient, PPO's second critic pass per rollout step and the frozen updates
before ``learning_starts`` and after an experiment's last episode (about 7 % of DQN's count and
8 % of PPO's on the paper map), so the bound holds with that margin taken off; the updates'
elementwise work (Adam, the losses) is not counted, which goes the other way. Q-learning and
the random policy have no networks (0 FLOPs): their rows give their env steps only.
``--write`` puts the table into BENCHMARKS.md.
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


PEAK_SIZES = (1024, 2048, 4096)
"""The machine's rate is the best of three medians of NumPy's float32 n x n matmul per size: a
bound wants the fastest arithmetic seen, not a typical one."""
DRAWS = 2000
"""Bootstrap resamples per map and learner; a total resamples every map independently."""


def bootstrap_means(values: np.ndarray, seed: int) -> np.ndarray:
    """f64[DRAWS]: the means of ``DRAWS`` resamples of ``values`` (with replacement)."""
    rng = np.random.default_rng(seed)
    return rng.choice(values, (DRAWS, len(values))).mean(axis=1)


def interval(mean: float, draws: np.ndarray) -> tuple[float, float, float]:
    """(mean, lo, hi): ``mean`` and the 95 % percentile interval of its bootstrap ``draws``."""
    return mean, *(float(q) for q in np.percentile(draws, [2.5, 97.5]))


def provenance(run: Path) -> str:
    """One line naming what a suite run was: its name, protocol, methods and revision."""
    suite = json.loads((run / "suite.json").read_text())
    manifest = json.loads((run / "manifest.json").read_text())
    protocol = suite["protocol"]
    return (
        f'`{run}`: suite "{suite["name"]}", {len(suite["maps"])} maps, '
        f"{protocol['experiments']} experiments x {protocol['episodes']} episodes, seed "
        f"{protocol['seed']}, methods {', '.join(suite['methods'])}, gridnav commit "
        f"{manifest['git_revision'][:7]}"
    )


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
    names = [folder.name for folder in folders]
    if len(set(names)) < len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        parser.error(f"runs: map {twice[0]} is in more than one run; allowed each map once")

    peak = max(matmul_gflops(n, 3) for n in PEAK_SIZES for _ in range(3))
    rows, totals = [], {}  # totals: learner -> [mean, bootstrap draws], TFLOP at N
    scale = args.experiments / 1e12
    for folder in folders:
        for r in map_work(folder):
            seed = len(rows)
            steps = r["steps"].astype(np.float64)
            steps = interval(steps.mean(), bootstrap_means(steps, seed))
            draws = bootstrap_means(r["flops"], seed) * scale
            need = interval(r["flops"].mean() * scale, draws)
            total = totals.setdefault(r["learner"], [0.0, np.zeros(DRAWS)])
            total[0] += need[0]
            total[1] += draws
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
    for name, (mean, draws) in totals.items():
        t = interval(mean, draws)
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
    whole = interval(sum(m for m, _ in totals.values()), sum(d for _, d in totals.values()))
    whole = np.asarray(whole) * 1e3 / peak
    totals = {name: interval(mean, draws) for name, (mean, draws) in totals.items()}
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
    print(f"float32 matmul, NumPy, best of {PEAK_SIZES}: {peak:.1f} GFLOP/s")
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
                f"mean times {args.experiments} experiments a map, and that work at the best "
                f"float32 matmul rate NumPy reached in the run ({peak:.1f} GFLOP/s, sizes "
                f"{', '.join(f'{n}²' for n in PEAK_SIZES)}): a "
                "lower bound of the training time by any implementation of the same learners "
                "and settings on this machine, less the few per cent of the learners' FLOP count "
                "that a leaner implementation could skip (the script's docstring says which). "
                "Intervals: 95 % bootstrap of the mean; the totals resample every map "
                "independently.",
                "",
                "The runs:",
                "",
                *(f"- {provenance(run)}." for run in args.runs),
                "",
                table,
                "",
                f"All learners, all {len(folders)} maps: at least {whole[0]:.0f} s "
                f"[{whole[1]:.0f}, {whole[2]:.0f}].",
                "",
                f"{machine_line()}. {versions_line()}.",
            ]
        )
        update_section(_HERE.parent / "BENCHMARKS.md", "suite-bound", body)
    return {"peak": peak, "totals": totals, "seconds": whole, "rows": rows}


if __name__ == "__main__":
    main()
