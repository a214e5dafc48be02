"""The training chunk's LLVM level: XLA's default against ``runner.LEVEL1``.

    python benchmarks/chunk_level.py [--algos dqn,ppo,qlearning,random] [--experiments 100]
                                     [--episodes 500] [--repeats 3] [--write]

Each learner (default config, paper map, default world, seed 0) runs the paper's protocol
through ``runner.train`` with its training chunks compiled at each level, ``--repeats`` times
each, the two alternating (the first level rotates each round). No persistent XLA cache: every
run compiles its programs, as a first study does. Prints the medians of the compile and the run
seconds (``TrainResult.compile_s`` and ``run_s``; the fresh states and the evaluation compile at
level 1 in both), whether the two levels gave the same results bit for bit (every experiment's
episode returns, lengths and collisions, its greedy path and the collisions on it), and the
level the runner picks for the learner (its ``level1_chunk``). Where the results differ, so may
the work the runs did (the stragglers differ): the GFLOP done (``TrainResult.flops_done``, the
rows each chunk ran times its iterations) and the rate beside it compare the speed per unit of
work. ``--write`` puts the table into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

from common import (  # noqa: E402  (the benchmarks' shared module)
    default_learner,
    machine_line,
    md_table,
    require_positive,
    update_section,
    versions_line,
)

LEVELS = ("default", "level 1")


def protocol(algo: str, level: str, experiments: int, episodes: int):
    """``runner.train``'s result with the chunks compiled at ``level`` (a subclass of the
    learner that says so; everything else as a study builds it)."""
    from gridnav.experiments import runner
    from gridnav.world.maps import paper_map

    learner, params = default_learner(algo, paper_map())
    forced = type(type(learner).__name__, (type(learner),), {"level1_chunk": level != "default"})
    return runner.train(forced(learner.env, learner.config), params, experiments, episodes, 0)


def same_results(a, b) -> bool:
    """Whether two ``TrainResult`` hold the same episodes and greedy paths, bit for bit."""
    import numpy as np

    fields = ("returns", "lengths", "collisions", "success", "eval_collisions", "eval_success")
    arrays = all(np.array_equal(getattr(a, f), getattr(b, f)) for f in fields)
    return arrays and a.paths == b.paths


def gflops(results) -> str:
    """The first run's GFLOP done and the median rate over the runs ("-" without a network):
    where the two levels' results differ, so may the work their runs did."""
    if not results[0].flops_done:
        return "-"
    rate = statistics.median(x.flops_done / x.run_s for x in results) / 1e9
    return f"{results[0].flops_done / 1e9:.1f}, {rate:.1f}"


def main(argv=None) -> list[list]:
    from gridnav.world.maps import paper_map

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", default="dqn,ppo,qlearning,random")
    parser.add_argument("--experiments", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--write", action="store_true", help="update BENCHMARKS.md")
    args = parser.parse_args(argv)
    require_positive(parser, args, ["experiments", "episodes", "repeats"])
    algos = [a for a in args.algos.split(",") if a]

    rows = []
    for algo in algos:
        runs = {level: [] for level in LEVELS}
        for r in range(args.repeats):
            for level in LEVELS[r % 2 :] + LEVELS[: r % 2]:
                runs[level].append(protocol(algo, level, args.experiments, args.episodes))
                last = runs[level][-1]
                print(algo, level, f"compile {last.compile_s:.2f} s, run {last.run_s:.2f} s")
        same = same_results(runs["default"][0], runs["level 1"][0])
        learner, _ = default_learner(algo, paper_map())
        picked = "level 1" if getattr(learner, "level1_chunk", False) else "default"
        for level in LEVELS:
            results = runs[level]
            rows.append(
                [
                    algo,
                    level,
                    f"{statistics.median(x.compile_s for x in results):.2f}",
                    f"{statistics.median(x.run_s for x in results):.2f}",
                    ", ".join(f"{x.compile_s:.2f} / {x.run_s:.2f}" for x in results),
                    gflops(results),
                    "yes" if same else "no",
                    "yes" if level == picked else "",
                ]
            )
    headers = ["learner", "chunk level", "compile s", "run s", "runs (compile / run s)"]
    headers += ["GFLOP done, GFLOP/s", "same results", "the runner's"]
    table = md_table(headers, rows)
    print()
    print(table)
    if args.write:
        body = "\n".join(
            [
                "## The training chunk's LLVM level",
                "",
                f"`python benchmarks/chunk_level.py --algos {args.algos} "
                f"--experiments {args.experiments} --episodes {args.episodes} "
                f"--repeats {args.repeats} --write`: the protocol ({args.experiments} x "
                f"{args.episodes}, paper map, seed 0) with the training chunks compiled at XLA's "
                "default level and at LLVM's level 1 (`runner.LEVEL1`), the two alternating, "
                f"{args.repeats} runs each (medians; no persistent XLA cache, so every run "
                'compiles, as a first study does). "same results": every episode and greedy '
                "path equal bit for bit between the two levels; GFLOP done: the first run's, "
                "with the median rate of the runs (where the results differ, so does the work "
                'their stragglers made); "the runner\'s": the level the runner compiles this '
                "learner's chunks at (`level1_chunk`).",
                "",
                table,
                "",
                f"{machine_line()}. {versions_line()}.",
            ]
        )
        update_section(_HERE.parent / "BENCHMARKS.md", "chunk-level", body)
    return rows


if __name__ == "__main__":
    main()
