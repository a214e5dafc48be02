"""How gridnav's batched training time grows with the number of experiments and the map size.

    python benchmarks/scaling.py [--experiments 1 10 100 1000] [--sizes 10 20 50]
                                 [--out BENCHMARKS.md]

Two sweeps for DQN and PPO with their default configs and the default ``WorldConfig``:
experiments (the paper map, 1..1000 experiments) and map size (maps from
``gridnav.world.maps.generate_map(seed, size, size)``). It draws ``benchmarks/scaling.png`` (log
scales), prints a table and writes it, with the env-throughput table of
``benchmarks/env_throughput.py``, into sections of ``--out`` (other sections are kept).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

import common  # noqa: E402  (the sibling module the benchmarks share)

ALGOS = ("dqn", "ppo")


def time_run(algo: str, grid_map, experiments: int, episodes: int, seed: int = 0) -> dict:
    """Compile and run seconds of one batched gridnav run, with its step counts and success."""
    from gridnav.experiments import runner

    learner, params = common.default_learner(algo, grid_map)
    r = runner.train(learner, params, experiments, episodes, seed)
    steps = int(r.env_steps.sum())
    # The steps the batch computed: every row a chunk ran, finished or not (lockstep), from the
    # work the runner counted (the rows each chunk ran x its iterations, kept as FLOPs done).
    row_iterations = r.flops_done / learner.flops_per_iteration()
    computed = round(row_iterations * learner.steps_per_iteration)
    return {
        "algo": algo,
        "map": f"{grid_map.width}x{grid_map.height}",
        "cells": grid_map.width * grid_map.height,
        "experiments": experiments,
        "episodes": episodes,
        "compile_s": r.compile_s,
        "run_s": r.run_s,
        "total_s": r.compile_s + r.run_s,
        "env_steps": steps,
        "max_steps": int(r.env_steps.max()),
        "steps_per_s": steps / r.run_s if r.run_s else float("nan"),
        "computed_steps": computed,
        "computed_per_s": computed / r.run_s if r.run_s else float("nan"),
        "success": float(r.eval_success.mean()),
        "optimal": int(grid_map.optimal_length),
        "collisions": float(r.collisions.sum(axis=1).mean()),
    }


def sweep_experiments(counts, episodes: int, big_episodes: int, big_from: int, log) -> list[dict]:
    from gridnav.world.maps import paper_map

    rows = []
    for algo in ALGOS:
        for n in counts:
            m = big_episodes if n >= big_from else episodes
            row = time_run(algo, paper_map(), n, m)
            row["sweep"] = "experiments"
            rows.append(row)
            log(row)
    return rows


def sweep_maps(sizes, experiments: int, episodes: int, map_seed: int, log) -> list[dict]:
    from gridnav.world.maps import generate_map

    rows = []
    for algo in ALGOS:
        for size in sizes:
            grid_map = generate_map(map_seed, size, size)
            row = time_run(algo, grid_map, experiments, episodes)
            row["sweep"] = "map size"
            rows.append(row)
            log(row)
    return rows


COLOURS = {"dqn": "tab:blue", "ppo": "tab:orange"}


def _plot_experiments(ax, rows: list[dict], algo: str) -> None:
    """One learner's experiments sweep: run and compile + run seconds, and the one-by-one line."""
    colour = COLOURS[algo]
    n = [r["experiments"] for r in rows]
    ax.plot(n, [r["run_s"] for r in rows], "o-", color=colour, label=f"{algo.upper()} run")
    ax.plot(n, [r["total_s"] for r in rows], "s:", color=colour,
            label=f"{algo.upper()} compile + run")  # fmt: skip
    # The smallest run's time per env step times each row's steps: the cost of running
    # the experiments one after another.
    one = rows[0]
    per_step = one["run_s"] / one["env_steps"]
    ax.plot(n, [per_step * r["env_steps"] for r in rows], "--", color=colour,
            alpha=0.4, label=f"{algo.upper()} one by one (N = {one['experiments']} "
            "time per step)")  # fmt: skip
    for r in rows:
        if r["episodes"] != rows[0]["episodes"]:
            ax.annotate(
                f"M = {r['episodes']}",
                (r["experiments"], r["run_s"]),
                textcoords="offset points",
                xytext=(-45, 8 if algo == "dqn" else -14),
                fontsize=8,
            )


def _plot_maps(ax, rows: list[dict], algo: str) -> None:
    """One learner's map sweep: run seconds against cells, each point named by its map."""
    ax.plot([r["cells"] for r in rows], [r["run_s"] for r in rows], "o-",
            color=COLOURS[algo], label=f"{algo.upper()} run")  # fmt: skip
    for r in rows:
        ax.annotate(r["map"], (r["cells"], r["run_s"]), textcoords="offset points",
                    xytext=(4, -10), fontsize=8)  # fmt: skip


def _label_axes(ax1, ax2, exp_rows: list[dict], map_rows: list[dict]) -> None:
    for ax in (ax1, ax2):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    ax1.set_xlabel(f"independent experiments N (one batched run, M = {exp_rows[0]['episodes']})"
                   if exp_rows else "independent experiments N")  # fmt: skip
    ax1.set_ylabel("wall time (s)")
    ax1.set_title("experiments (paper map 10x10)")
    if map_rows:
        r0 = map_rows[0]
        ax2.set_title(f"map size ({r0['experiments']} experiments x {r0['episodes']} episodes)")
    ax2.set_xlabel("map cells (width x height)")
    ax2.set_ylabel("run time (s), compile excluded")


def plot(exp_rows: list[dict], map_rows: list[dict], path) -> Path:
    """Two log-log panels: seconds against experiments, seconds against map cells."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for algo in ALGOS:
        rows = [r for r in exp_rows if r["algo"] == algo]
        if rows:
            _plot_experiments(ax1, rows, algo)
        rows = [r for r in map_rows if r["algo"] == algo]
        if rows:
            _plot_maps(ax2, rows, algo)
    _label_axes(ax1, ax2, exp_rows, map_rows)
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _row(r: dict) -> list:
    return [
        r["sweep"],
        r["algo"].upper(),
        r["map"],
        r["experiments"],
        r["episodes"],
        f"{r['compile_s']:.1f}",
        f"{r['run_s']:.2f}",
        f"{r['total_s'] / r['experiments']:.3f}",
        f"{r['env_steps']:,}",
        f"{r['steps_per_s']:,.0f}",
        f"{r['computed_steps']:,}",
        f"{r['computed_per_s']:,.0f}",
        f"{100 * r['success']:.0f}%",
        r["optimal"],
    ]


TABLE_HEADERS = [
    "sweep",
    "learner",
    "map",
    "N",
    "episodes",
    "compile s",
    "run s",
    "s / experiment (incl. compile)",
    "env steps (all N)",
    "env steps / s",
    "steps computed (all rows)",
    "computed steps / s",
    "greedy success",
    "optimal moves",
]


def experiments_note(args) -> str:
    """The bullet on the experiments sweep (and its shorter runs from --big-from on)."""
    big = [n for n in args.experiments if n >= args.big_from]
    return (
        f"- Experiments sweep: the paper map, N = {', '.join(map(str, args.experiments))}, "
        f"{args.episodes} episodes"
        + (
            f" (N >= {args.big_from}: {args.big_episodes} episodes, to keep the default run "
            "short; its early episodes are the long exploratory ones, so it is not 1/5 of a "
            "500-episode run)"
            if big and args.big_episodes != args.episodes
            else ""
        )
        + "."
    )


def build_report(rows: list[dict], args, png: Path, elapsed: float) -> str:
    """The Markdown section of ``--out``: how the sweeps ran, their table and the plot."""
    machine = common.machine_line()
    notes = [
        "## Scaling: experiments and map size",
        "",
        f"Generated by `python benchmarks/scaling.py` in {elapsed:.0f} s. "
        f"Machine: {machine} ({args.load_start} at the start; the machine is shared). "
        f"Versions: {common.versions_line(('matplotlib',))}.",
        "",
        experiments_note(args),
        f"- Map sweep: `generate_map({args.map_seed}, s, s)` for s = "
        f"{', '.join(map(str, args.sizes))} (default density, start lower-left, goal "
        f"upper-right; time limit 2 x cells), {args.map_experiments} experiments x "
        f"{args.map_episodes} episodes (fewer than the protocol's 500: on the larger maps the "
        "early episodes run to the time limit).",
        f"- Learners: `DQNConfig()` and `PPOConfig()`; world `{common.world_line()}` (time limit "
        "scales with the map).",
        "- All N experiments of a row advance together in one compiled program; run s excludes "
        "compilation, env steps / s counts the steps of all N experiments. Steps computed "
        "counts every row the program advanced, finished experiments included, until the runner "
        "compacts to the stragglers (runs of fewer than 64 experiments never compact): where it "
        "is far above the env steps, the batch waited for its slowest experiments.",
        f"- Plot: [`{png.name}`]({png.as_posix()}); the dashed line is the smallest run's time "
        "per env step times each run's env steps, the cost of running the experiments one after "
        "another at that rate.",
        "",
        common.md_table(TABLE_HEADERS, [_row(r) for r in rows]),
        "",
        f"![scaling]({png.as_posix()})",
    ]
    return "\n".join(notes)


def throughput_section(argv: list[str]) -> str:
    """Run benchmarks/env_throughput.py's main and render its rows."""
    import env_throughput

    rows = env_throughput.main(argv)
    headers = ["envs", "steps", "compile s", "median s", "steps/s (median)", "steps/s (best)",
               "episodes"]  # fmt: skip
    table = [
        [
            r["envs"],
            r["steps"],
            f"{r['compile_s']:.2f}",
            f"{r['run_s']:.4f}",
            f"{r['steps_per_s']:,.0f}",
            f"{r['best_steps_per_s']:,.0f}",
            r["episodes"],
        ]
        for r in rows
    ]
    cmd = " ".join(["python benchmarks/env_throughput.py", *argv]).strip()
    return "\n".join(
        [
            "## Env throughput (random actions, vmapped, auto-reset)",
            "",
            f"Generated by `{cmd}` (called from `benchmarks/scaling.py`): the pure JAX world on "
            "the paper map with every default, random actions drawn inside the compiled loop, "
            "median of 5 timed repeats.",
            "",
            common.md_table(headers, table),
        ]
    )


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", type=int, nargs="+", default=[1, 10, 100, 1000])
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--big-from", type=int, default=1000, help="N from which --big-episodes")
    parser.add_argument("--big-episodes", type=int, default=100)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 20, 50])
    parser.add_argument("--map-experiments", type=int, default=10)
    parser.add_argument("--map-episodes", type=int, default=100)
    parser.add_argument("--map-seed", type=int, default=0)
    parser.add_argument("--out", default="BENCHMARKS.md")
    parser.add_argument("--png", default=str(_HERE / "scaling.png"))
    parser.add_argument("--no-throughput", action="store_true", help="skip env_throughput.py")
    args = parser.parse_args(argv)
    positive = ("episodes", "big_from", "big_episodes", "map_experiments", "map_episodes")
    common.require_positive(parser, args, positive)
    if any(n < 1 for n in args.experiments) or any(s < 2 for s in args.sizes):
        parser.error("--experiments: allowed integers >= 1; --sizes: integers >= 2")
    return args


def main(argv=None) -> list[dict]:
    args = parse_args(argv)
    args.load_start = common.load_average()
    t0 = time.perf_counter()

    def log(r):
        print(
            f"{r['sweep']:<12} {r['algo']:<4} {r['map']:>6} N={r['experiments']:<5} "
            f"M={r['episodes']:<4} compile {r['compile_s']:5.1f} s  run {r['run_s']:7.2f} s  "
            f"{r['steps_per_s']:>12,.0f} steps/s  success {100 * r['success']:.0f}%",
            flush=True,
        )

    exp_rows = sweep_experiments(
        args.experiments, args.episodes, args.big_episodes, args.big_from, log
    )
    map_rows = sweep_maps(args.sizes, args.map_experiments, args.map_episodes, args.map_seed, log)
    png = plot(exp_rows, map_rows, args.png)
    out = Path(args.out)
    try:
        png_ref = png.resolve().relative_to(out.resolve().parent)
    except ValueError:
        png_ref = png
    elapsed = time.perf_counter() - t0
    report = build_report(exp_rows + map_rows, args, png_ref, elapsed)
    print(report)
    common.update_section(out, "scaling", report)
    if not args.no_throughput:
        section = throughput_section([])
        print(section)
        common.update_section(out, "env_throughput", section)
    print(f"wrote {out} and {png} in {time.perf_counter() - t0:.0f} s")
    return exp_rows + map_rows


if __name__ == "__main__":
    main()
