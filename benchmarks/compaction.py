"""The stragglers' tail: what an iteration costs per batch size, and compacting further.

    python benchmarks/compaction.py [--algos dqn,ppo] [--rows 1,2,8,16,100] [--experiments 100]
                                    [--episodes 500] [--repeats 5] [--protocol-repeats 2]
                                    [--write]

Part 1, the cost of one iteration against the rows it advances: one compiled chunk of
``ITERATIONS`` iterations from fresh states (no experiment finishes within it), median of
``--repeats`` timed calls after a warm-up, per batch size of ``--rows``.

Part 2, the paper's protocol (``--experiments`` x ``--episodes``, paper map, default world and
learner, seed 0) advanced by ``runner.train`` under three rules, ``--protocol-repeats`` times
each, the order rotated: the runner's, one compaction at most (``_Compacting.floor =
COMPACT_MIN_ROWS``); compacting each time the active rows thin out to an eighth, down to one
row (``floor = 1``); below ``COMPACT_MIN_ROWS``, compacting whenever half the rows have
finished (``floor = 1``, ``tail_fraction = 2``); and the stragglers in parts of two rows,
gathered again whenever one part fewer would do (``_Compacting.part_rows = 2``: one program
for the whole tail, however few rows remain). Prints compile and run seconds (no persistent
XLA cache: every run compiles its programs, as a first study does), the batch sizes run, the
GFLOP done (the rows each chunk ran times its iterations) and needed (each experiment's own
iterations), the slowest experiment's env steps, and how many experiments' episode logs
(lengths and collisions) equal those under the first rule, and which rule is the runner's. A
rule that compacts further runs PPO's last rows in other batch sizes, so its bits, and its
stragglers, change (``benchmarks/batch_invariance.py``): compare run seconds with the work
needed beside them.
With ``--write`` both tables go into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

from common import (  # noqa: E402
    default_learner,
    machine_line,
    md_table,
    require_positive,
    train_gridnav,
    update_section,
    versions_line,
)

ITERATIONS = 20
"""Iterations per timed chunk in part 1."""


def iteration_ms(algo: str, rows: int, repeats: int) -> float:
    """Median milliseconds of one iteration of ``algo`` advancing ``rows`` experiments."""
    import jax

    from gridnav.experiments import runner
    from gridnav.world.maps import paper_map

    learner, params = default_learner(algo, paper_map())
    chunk = runner.make_chunk(learner, ITERATIONS)
    fresh = lambda: runner.init_states(learner, params, rows, 10_000, seed=0)  # noqa: E731
    jax.block_until_ready(chunk(fresh(), params))  # compile and warm up
    times = []
    for _ in range(repeats):
        state = fresh()
        jax.block_until_ready(state)
        start = time.perf_counter()
        ran, _ = jax.block_until_ready(chunk(state, params))
        times.append((time.perf_counter() - start) / int(ran) * 1e3)
    return statistics.median(times)


def protocol(algo: str, rule: tuple, experiments: int, episodes: int):
    """``runner.train`` on the paper map with ``rule`` = (floor, tail_fraction, part_rows):
    ``runner._Compacting``'s first two, the learner's ``tail_part_rows`` the third."""
    from gridnav.agents.registry import learner_classes
    from gridnav.experiments import runner
    from gridnav.world.maps import paper_map

    cls, learner = runner._Compacting, learner_classes(algo)[0]
    before = cls.floor, cls.tail_fraction, learner.__dict__.get("tail_part_rows", _UNSET)
    cls.floor, cls.tail_fraction = rule[:2]
    learner.tail_part_rows = rule[2]
    try:
        return train_gridnav(algo, paper_map(), experiments, episodes, seed=0)
    finally:
        cls.floor, cls.tail_fraction = before[:2]
        if before[2] is _UNSET:
            del learner.tail_part_rows
        else:
            learner.tail_part_rows = before[2]


_UNSET = object()


def runners_rule(algo: str) -> tuple:
    """The rule the runner applies to ``algo`` (its learner's ``tail_part_rows``, or none)."""
    from gridnav.agents.registry import learner_classes
    from gridnav.experiments import runner

    part = getattr(learner_classes(algo)[0], "tail_part_rows", None)
    return (runner.COMPACT_MIN_ROWS, runner.COMPACT_FRACTION, part)


def gflop_needed(algo: str, result) -> float:
    """Each experiment's own iterations (its env steps, in whole iterations) times the FLOPs of
    one iteration, summed over the experiments."""
    import numpy as np

    from gridnav.world.maps import paper_map

    learner, _ = default_learner(algo, paper_map())
    per = learner.steps_per_iteration
    iterations = np.ceil(np.asarray(result.env_steps) / per).sum()
    return float(iterations) * learner.flops_per_iteration() / 1e9


def main(argv=None) -> tuple[list, list]:
    import numpy as np

    from gridnav.experiments import runner

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", default="dqn,ppo")
    parser.add_argument("--rows", default="1,2,8,16,100")
    parser.add_argument("--experiments", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--protocol-repeats", type=int, default=2)
    parser.add_argument("--write", action="store_true", help="update BENCHMARKS.md")
    args = parser.parse_args(argv)
    require_positive(parser, args, ["experiments", "episodes", "repeats", "protocol_repeats"])
    algos = [a for a in args.algos.split(",") if a]
    sizes = [int(r) for r in args.rows.split(",") if r]
    if not sizes or min(sizes) < 1:
        parser.error(f"--rows: got {args.rows!r}, allowed a comma-separated list of sizes >= 1")

    cost = []
    for algo in algos:
        ms = {r: iteration_ms(algo, r, args.repeats) for r in sizes}
        one = ms[min(sizes)]
        for r in sizes:
            cost.append([algo, r, f"{ms[r]:.3f}", f"{ms[r] / r:.3f}", f"{ms[r] / one:.1f}x"])
            print(cost[-1], flush=True)
    cost_table = md_table(
        ["learner", "rows", "ms / iteration", "ms / row-iteration", f"of {min(sizes)} row(s)"],
        cost,
    )

    eighth = runner.COMPACT_FRACTION
    rules = {
        "once": (runner.COMPACT_MIN_ROWS, eighth, None),
        "down to one row, by eighths": (1, eighth, None),
        "down to one row, by halves": (1, 2, None),
        "once, then in parts of 2 rows": (runner.COMPACT_MIN_ROWS, eighth, 2),
    }
    whole = []
    for algo in algos:
        runs = {name: [] for name in rules}
        for r in range(args.protocol_repeats):  # rotated: no rule always runs first
            names = list(rules)
            for name in names[r % len(names) :] + names[: r % len(names)]:
                runs[name].append(protocol(algo, rules[name], args.experiments, args.episodes))
                print(algo, name, f"run {runs[name][-1].run_s:.1f} s", flush=True)
        base = runs[next(iter(rules))][0]
        for name, results in runs.items():
            first = results[0]
            same = (first.lengths == base.lengths).all(axis=1)
            same &= (first.collisions == base.collisions).all(axis=1)
            whole.append(
                [
                    algo,
                    name,
                    f"{statistics.median(x.compile_s for x in results):.1f}",
                    f"{statistics.median(x.run_s for x in results):.1f}",
                    ", ".join(f"{x.run_s:.1f}" for x in results),
                    " → ".join(str(s) for s in first.extra.get("batch_sizes", ())),
                    f"{(first.flops_done or 0.0) / 1e9:.1f}",
                    f"{gflop_needed(algo, first):.1f}",
                    f"{int(np.max(first.env_steps)):,}",
                    f"{int(same.sum())} of {len(same)}",
                    "yes" if rules[name] == runners_rule(algo) else "",
                ]
            )
    headers = ["learner", "compaction", "compile s", "run s", "runs (s)", "batch sizes"]
    headers += ["GFLOP done", "GFLOP needed", "slowest (steps)", "same episode logs"]
    headers += ["the runner's"]
    whole_table = md_table(headers, whole)
    print()
    print(cost_table)
    print()
    print(whole_table)
    if args.write:
        body = "\n".join(
            [
                "## The stragglers' tail: compacting further",
                "",
                f"`python benchmarks/compaction.py --algos {args.algos} --rows {args.rows} "
                f"--experiments {args.experiments} --episodes {args.episodes} "
                f"--repeats {args.repeats} --protocol-repeats {args.protocol_repeats} "
                "--write`. One iteration's cost per batch size (one compiled chunk of "
                f"{ITERATIONS} iterations from fresh states, paper map, median of "
                f"{args.repeats}):",
                "",
                cost_table,
                "",
                f"The protocol ({args.experiments} x {args.episodes}, paper map, seed 0) with "
                f"each compaction rule, {args.protocol_repeats} runs each, in the "
                "same run, the order rotated (compile and run s: medians; every run compiles, "
                'no persistent cache); "same episode logs" counts the experiments whose episode '
                'lengths and collisions equal those under the first rule, compacting once; "the '
                "runner's\": the rule the runner applies to the learner:",
                "",
                whole_table,
                "",
                f"{machine_line()}. {versions_line()}.",
            ]
        )
        update_section(_HERE.parent / "BENCHMARKS.md", "compaction", body)
    return cost, whole


if __name__ == "__main__":
    main()
