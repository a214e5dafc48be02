"""What batching a suite's maps of one shape saves: one compiled program for all of them against
one program per map, measured in the same run.

    python benchmarks/suite_batching.py [--experiments 20] [--episodes 100] [--algos ...]

On the 10x10 maps of the default suite (``gridnav.experiments.suite.DEFAULT_MAPS``), each learner
trains once with every map in one batch (``train_batch`` on all maps: one compile) and once map
by map (``train_batch`` on each map: one compile each), with XLA's disk cache off so every
compile is paid. Prints wall seconds (compile + run), the ratio, and how many experiments had
the same episode lengths both ways: same keys and the same program per experiment, but the
batch size changes XLA's floating-point summation order, so over a long run a few network
learners' experiments drift apart (Q-learning's tables stay equal); writes the table to the
``suite-batching`` section of BENCHMARKS.md with ``--write``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

from common import (  # noqa: E402  (the benchmarks' shared module)
    machine_line,
    md_table,
    require_positive,
    update_section,
    versions_line,
)


def ten_by_ten_maps():
    from gridnav.experiments.suite import DEFAULT_MAPS, SuiteConfig, resolve_maps

    maps = resolve_maps(SuiteConfig(maps=DEFAULT_MAPS))
    return [m for m in maps if m.size == "10x10"]


def timed(learner, maps, world, n, m, seed):
    from gridnav.experiments.suite import train_batch

    t0 = time.perf_counter()
    results = train_batch(learner, maps, world, n, m, seed=seed)
    return time.perf_counter() - t0, results


def measure(name: str, maps, n: int, m: int, seed: int) -> dict:

    from gridnav.agents.registry import learner_classes
    from gridnav.world.env import GridNavEnv, WorldConfig

    cls, cfg = learner_classes(name)
    learner = cls(GridNavEnv.for_map(maps[0].grid_map), cfg())
    world = WorldConfig()
    batched_s, batched = timed(learner, maps, world, n, m, seed)
    alone_s, same = 0.0, 0
    for i, one in enumerate(maps):
        seconds, (result,) = timed(learner, [one], world, n, m, seed)
        alone_s += seconds
        same += int((result.lengths == batched[i].lengths).all(axis=1).sum())
    compile_batched = batched[0].compile_s
    return {
        "learner": name,
        "maps": len(maps),
        "batched_s": batched_s,
        "batched_compile_s": compile_batched,
        "alone_s": alone_s,
        "ratio": alone_s / batched_s,
        "same": f"{same}/{n * len(maps)}",
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", type=int, default=20)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--algos", default="qlearning,dqn,ppo")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--write", action="store_true", help="update BENCHMARKS.md")
    args = parser.parse_args(argv)
    require_positive(parser, args, ("experiments", "episodes"))

    import jax

    jax.config.update("jax_enable_compilation_cache", False)
    maps = ten_by_ten_maps()
    rows = []
    for name in [a.strip() for a in args.algos.split(",") if a.strip()]:
        r = measure(name, maps, args.experiments, args.episodes, args.seed)
        rows.append(
            [
                r["learner"],
                r["maps"],
                f"{r['batched_s']:.1f}",
                f"{r['batched_compile_s']:.1f}",
                f"{r['alone_s']:.1f}",
                f"{r['ratio']:.1f}x",
                r["same"],
            ]
        )
        print(rows[-1], flush=True)
    headers = [
        "learner",
        "maps",
        "one batch (s)",
        "of which compile (s)",
        "map by map (s)",
        "saved (ratio)",
        "experiments with identical episodes",
    ]
    table = md_table(headers, rows)
    body = "\n".join(
        [
            "## Suite: batching the maps of one shape",
            "",
            f"`python benchmarks/suite_batching.py --experiments {args.experiments} --episodes "
            f"{args.episodes}{' --write' if args.write else ''}`: the {len(maps)} 10x10 maps of "
            "the default suite, each learner once in one compiled program and once map by map "
            "(XLA's disk cache off, so every compile is paid), in the same run.",
            "",
            table,
            "",
            f"{machine_line()}. {versions_line()}.",
        ]
    )
    print()
    print(table)
    if args.write:
        update_section(_HERE.parent / "BENCHMARKS.md", "suite-batching", body)


if __name__ == "__main__":
    main()
