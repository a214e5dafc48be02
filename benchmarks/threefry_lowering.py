"""The threefry hash written out against JAX's CPU loop: compile time, kernels, run time.

    python benchmarks/threefry_lowering.py [--experiments 100] [--algos dqn,ppo,qlearning,random]
                                           [--repeats 5] [--run-pairs 9] [--write]

``gridnav.world.threefry`` lowers JAX's threefry2x32 for the CPU with its five passes written
out, as JAX does for other backends, instead of the ``while`` loop JAX uses for the CPU. This
script measures both in one process: for each learner (default config, the paper map, N
experiments) it lowers the fresh-state program (``init``) and the training chunk
(``runner.make_chunk``) under each lowering, then compiles them with the XLA cache off
``--repeats`` times, the two lowerings alternated (in-memory caches cleared before each), and
gives the median wall and CPU seconds (CPU: all of the process's threads; XLA generates code on
several). The kernels are counted in the optimized chunk (``fusion`` instructions and ``while``
loops). Then the two compiled chunks run from the same fresh states ``--run-pairs`` times,
alternated, and the table gives the median ratio of their run times, and whether their final
states are equal bit for bit. ``--write`` puts the table into BENCHMARKS.md.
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
    default_learner,
    load_average,
    machine_line,
    md_table,
    require_positive,
    same_leaves,
    update_section,
    versions_line,
)

LOWERINGS = ("loop", "written out")


def use(lowering: str) -> None:
    """Register ``lowering`` for the CPU and forget every compiled program."""
    import jax

    from gridnav.world import threefry

    if lowering == "loop":
        threefry.roll_on_cpu()
    elif not threefry.unroll_on_cpu():
        raise RuntimeError("this JAX lacks what gridnav.world.threefry needs")
    jax.clear_caches()


def lowered_programs(algo: str, experiments: int, lowering: str):
    """``(init lowered, chunk lowered, chunk args)`` of ``algo`` under ``lowering``."""
    import jax

    from gridnav.experiments import runner
    from gridnav.world.mapfiles import load_map

    use(lowering)
    learner, params = default_learner(algo, load_map("paper"))
    init = jax.jit(
        jax.vmap(learner.init, in_axes=(0, None, None)),
        static_argnums=2,
        compiler_options=runner.one_shot(),  # as runner.init_states compiles it
    )
    keys = runner.experiment_keys(0, experiments)
    chunk = runner.make_chunk(learner, max(1, 2000 // learner.steps_per_iteration))
    state = init(keys, params, 500)
    return init.lower(keys, params, 500), chunk.lower(state, params), (learner, params)


def measure(algo: str, experiments: int, repeats: int, pairs: int) -> dict:
    import jax
    import numpy as np

    from gridnav.experiments import runner

    times = {name: {"wall": [], "cpu": []} for name in LOWERINGS}
    compiled = {}
    for r in range(repeats):
        for name in LOWERINGS if r % 2 == 0 else LOWERINGS[::-1]:
            # lowered again each time: a lowered program keeps what it compiled
            init, chunk, (learner, params) = lowered_programs(algo, experiments, name)
            wall, cpu = time.perf_counter(), time.process_time()
            init.compile()
            compiled[name] = chunk.compile()
            times[name]["wall"].append(time.perf_counter() - wall)
            times[name]["cpu"].append(time.process_time() - cpu)
    text = {name: compiled[name].as_text() for name in LOWERINGS}
    ratios, finals = [], {}
    for p in range(pairs):
        seconds = {}
        for name in LOWERINGS if p % 2 == 0 else LOWERINGS[::-1]:
            state = jax.block_until_ready(runner.init_states(learner, params, experiments, 500))
            t0 = time.perf_counter()
            _, out = compiled[name](state, params)
            jax.block_until_ready(out)
            seconds[name] = time.perf_counter() - t0
            finals[name] = out
        ratios.append(seconds["written out"] / seconds["loop"])
    same = same_leaves(finals["loop"], finals["written out"])
    use("written out")  # gridnav's default again
    return {
        "algo": algo,
        **{
            f"{name}_{what}": float(np.median(times[name][what]))
            for name in LOWERINGS
            for what in ("wall", "cpu")
        },
        **{f"{name}_fusions": text[name].count(" fusion(") for name in LOWERINGS},
        **{f"{name}_loops": text[name].count(" while(") for name in LOWERINGS},
        "run_ratio": float(np.median(ratios)),
        "same": same,
    }


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", type=int, default=100)
    parser.add_argument("--algos", default="dqn,ppo,qlearning,random")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--run-pairs", type=int, default=9)
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args(argv)
    require_positive(parser, args, ("experiments", "repeats", "run_pairs"))

    import warnings

    import jax

    import gridnav.world.env  # noqa: F401  (its import registers gridnav's lowering: done first)

    warnings.filterwarnings("ignore", message="Some donated buffers were not usable")
    jax.config.update("jax_enable_compilation_cache", False)  # every compile is cold
    start_load = load_average()
    rows = [
        measure(a, args.experiments, args.repeats, args.run_pairs) for a in args.algos.split(",")
    ]
    table = [
        [
            r["algo"],
            f"{r['loop_wall']:.2f}",
            f"{r['written out_wall']:.2f}",
            f"{r['written out_wall'] / r['loop_wall']:.2f}",
            f"{r['loop_cpu']:.2f}",
            f"{r['written out_cpu']:.2f}",
            f"{r['written out_cpu'] / r['loop_cpu']:.2f}",
            f"{r['loop_fusions']} / {r['loop_loops']}",
            f"{r['written out_fusions']} / {r['written out_loops']}",
            f"{r['run_ratio']:.2f}",
            "yes" if r["same"] else "NO",
        ]
        for r in rows
    ]
    command = "python benchmarks/threefry_lowering.py " + " ".join(argv or sys.argv[1:])
    body = "\n".join(
        [
            f"`{command.strip()}`: each learner's fresh-state program and training chunk"
            f" ({args.experiments} experiments, paper map, every default) compiled cold under"
            " JAX's CPU lowering of threefry (a loop) and written out (gridnav's, see"
            " `gridnav.world.threefry`), alternated in one process: medians of"
            f" {args.repeats} compiles, and of {args.run_pairs} alternated runs of the two"
            " chunks from the same fresh states.",
            "",
            md_table(
                [
                    "learner",
                    "compile wall s, loop",
                    "written out",
                    "ratio",
                    "compile CPU s, loop",
                    "written out",
                    "ratio",
                    "chunk kernels / loops, loop",
                    "written out",
                    "chunk run time ratio",
                    "same final state",
                ],
                table,
            ),
            "",
            f"{machine_line()} (load average {start_load} at the start). {versions_line()}.",
        ]
    )
    print(body)
    if args.write:
        print("wrote", update_section(_HERE.parent / "BENCHMARKS.md", "threefry-lowering", body))
    return rows


if __name__ == "__main__":
    main()
