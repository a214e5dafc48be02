"""Training speed of every learner on the paper's protocol, beside the machine's matmul rate.

    python benchmarks/train_speed.py [--experiments 100] [--episodes 500] [--algos dqn,ppo]
                                     [--diagnostics-cost REPEATS] [--write]

Prints, per learner: compile time, run time, env steps of the slowest experiment, and FLOPs
counted from the network shapes (``flops_per_iteration``) two ways:

- **done**: what the batch computed, the rows each chunk ran times its iterations
  (``TrainResult.flops_done``). All N rows advance in lockstep until the runner compacts to
  the stragglers, so finished rows still compute. GFLOP/s is this over the run time, and
  "x done" the run time over this work at the matmul rate measured here (NumPy 1024x1024):
  how close the arithmetic runs to the machine's rate.
- **needed**: each experiment's own iterations (its env steps over the iteration's), the work
  of the protocol itself. "x bound" is the run time over this work at the matmul rate: the
  FLOP bound, which lockstep waste counts against as well.

The 1024x1024 rate is out of reach of a learner's own products, which are many small ones (a
network per experiment). "shape GFLOP/s" is what the machine gives at the learner's own largest
product, measured here: N batched (rows x h) @ (h x h) in a loop inside ``jax.jit``, h the
widest hidden layer and rows the update's minibatch; "x shape" is the run time over the work needed
at that rate, a bound no implementation of these networks at this N beats by much.

``--diagnostics-cost R`` then measures what the training diagnostics cost (``training.parquet``):
one compiled chunk of ``DIAGNOSTICS_STEPS`` env steps per experiment runs R times with them and
R times without (the state's ``diag`` set to None, which every learner skips), alternating,
from fresh states (no experiment finishes, so both do exactly the same steps); the table shows
the medians and their ratio. ``--write`` puts both tables into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

import numpy as np  # noqa: E402
from common import (  # noqa: E402  (the benchmarks' shared module)
    default_learner,
    jax_chained_matmul_gflops,
    layer_shape,
    machine_line,
    matmul_gflops,
    md_table,
    update_section,
    versions_line,
)

DIAGNOSTICS_STEPS = 8_000
"""Env steps per experiment of the chunk the diagnostics' cost is measured on."""


def diagnostics_cost(algo: str, grid_map, experiments: int, env_steps: int, repeats: int):
    """(median s with diagnostics, median s without) of one compiled chunk of ``env_steps``
    env steps per experiment, from fresh states, the two alternating ``repeats`` times."""
    import statistics
    import time

    import jax

    from gridnav.agents.registry import learner_classes
    from gridnav.experiments import runner
    from gridnav.world.env import GridNavEnv, WorldConfig

    env = GridNavEnv.for_map(grid_map)
    cls, cfg = learner_classes(algo)
    config = cfg()
    learner = cls(env, config)
    params = env.make_params(grid_map, WorldConfig(), discount=getattr(config, "gamma", None))
    chunk = runner.make_chunk(learner, max(1, env_steps // learner.steps_per_iteration))

    def fresh(on: bool):  # episodes enough that no experiment finishes inside the chunk
        state = runner.init_states(learner, params, experiments, 100_000, 0)
        return jax.block_until_ready(state if on else state._replace(diag=None))

    programs = {on: chunk.lower(fresh(on), params).compile() for on in (True, False)}
    times = {True: [], False: []}
    for _ in range(repeats):
        for on in (True, False):
            state = fresh(on)
            t0 = time.perf_counter()
            jax.block_until_ready(programs[on](state, params))
            times[on].append(time.perf_counter() - t0)
    return statistics.median(times[True]), statistics.median(times[False])


def shape_rate(learner, experiments: int) -> float | None:
    """GFLOP/s of ``experiments`` batched (rows x h) @ (h x h) products in a compiled loop: the
    learner's widest hidden layer h at its update's minibatch rows (None without a network)."""
    shape = layer_shape(learner.config, experiments)
    return None if shape is None else jax_chained_matmul_gflops(*shape)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--algos", default="dqn,ppo,qlearning,random")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--diagnostics-cost", type=int, default=0, metavar="REPEATS")
    parser.add_argument("--write", action="store_true", help="update BENCHMARKS.md")
    args = parser.parse_args()

    from gridnav.experiments import runner
    from gridnav.world.maps import paper_map

    grid_map = paper_map()
    peak = matmul_gflops(1024)
    print(f"float32 matmul, NumPy 1024x1024: {peak:.1f} GFLOP/s")
    print(f"protocol: {args.experiments} experiments x {args.episodes} episodes, paper map\n")
    columns = [
        "learner",
        "compile s",
        "run s",
        "max steps",
        "GFLOP done",
        "GFLOP needed",
        "GFLOP/s",
        "x done",
        "x bound",
        "shape GFLOP/s",
        "x shape",
    ]
    rows, total = [], 0.0
    for name in args.algos.split(","):
        learner, params = default_learner(name, grid_map)
        r = runner.train(learner, params, args.experiments, args.episodes, args.seed)
        per_iteration = learner.flops_per_iteration()
        own = -(-np.asarray(r.env_steps, np.int64) // learner.steps_per_iteration)
        needed = float(per_iteration * own.sum())
        done = r.flops_done
        rate = done / r.run_s / 1e9 if r.run_s else 0.0
        ratios = [f"{r.run_s / (f / (peak * 1e9)):.1f}" if f > 0 else "-" for f in (done, needed)]
        own_rate = shape_rate(learner, args.experiments)
        if own_rate is None or needed <= 0:
            shape = ["-", "-"]
        else:
            shape = [f"{own_rate:.1f}", f"{r.run_s / (needed / (own_rate * 1e9)):.1f}"]
        total += r.compile_s + r.run_s
        rows.append(
            [
                name,
                f"{r.compile_s:.1f}",
                f"{r.run_s:.1f}",
                f"{int(r.env_steps.max()):,}",
                f"{done / 1e9:.1f}",
                f"{needed / 1e9:.1f}",
                f"{rate:.1f}",
                *ratios,
                *shape,
            ]
        )
    speed = md_table(columns, rows)
    print(speed)
    print(f"\nall learners, compile included: {total:.1f} s")
    if args.write:
        body = "\n".join(
            [
                "## Training speed against the FLOP bound",
                "",
                f"`python benchmarks/train_speed.py --experiments {args.experiments} "
                f"--episodes {args.episodes} --algos {args.algos} --write`: the paper's protocol "
                f"on the paper map, each learner alone, every default. FLOPs are counted from "
                "the network shapes: **done** is what the batch computed (the rows each chunk "
                "ran times its iterations; finished rows compute until the runner compacts), "
                "**needed** is each experiment's own iterations. `x done` is the run time over "
                "the work done at the matmul rate measured in this run "
                f"(NumPy 1024x1024, {peak:.1f} GFLOP/s); `x bound` is the run time over the "
                "work needed at that rate, the FLOP bound. `shape GFLOP/s` is the rate at the "
                "learner's own largest product (N batched (rows x h) @ (h x h) in a jitted loop: "
                "h its widest hidden layer, rows its update's minibatch), and `x shape` the run "
                "time over the work needed at that rate.",
                "",
                speed,
                "",
                f"{machine_line()}. {versions_line()}.",
            ]
        )
        update_section(_HERE.parent / "BENCHMARKS.md", "train-speed", body)
    if args.diagnostics_cost > 0:
        rows = []
        for name in [a for a in args.algos.split(",") if a in ("dqn", "ppo")]:
            on, off = diagnostics_cost(
                name, grid_map, args.experiments, DIAGNOSTICS_STEPS, args.diagnostics_cost
            )
            rows.append([name, f"{off:.2f}", f"{on:.2f}", f"{100 * (on / off - 1):+.1f}%"])
        table = md_table(["learner", "run s without", "run s with", "cost"], rows)
        print()
        print(table)
        if args.write:
            body = "\n".join(
                [
                    "## Training diagnostics: what they cost",
                    "",
                    f"`python benchmarks/train_speed.py --experiments {args.experiments} "
                    f"--episodes {args.episodes} --algos {args.algos} --diagnostics-cost "
                    f"{args.diagnostics_cost} --write`: median time of one compiled chunk of "
                    f"{DIAGNOSTICS_STEPS:,} env steps per experiment ({args.experiments} "
                    f"experiments, fresh states, paper map), {args.diagnostics_cost} runs each "
                    "with the diagnostics of `training.parquet` and without (the state's "
                    "`diag` None), alternating (the script prints the full protocol's "
                    "timings first).",
                    "",
                    table,
                    "",
                    f"{machine_line()}. {versions_line()}.",
                ]
            )
            update_section(_HERE.parent / "BENCHMARKS.md", "diagnostics-cost", body)


if __name__ == "__main__":
    main()
