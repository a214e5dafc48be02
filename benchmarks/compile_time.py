"""What XLA compiles for each learner of the paper's study, and how long it takes.

    python benchmarks/compile_time.py [--experiments 100] [--algos dqn,ppo,qlearning,random]
                                      [--stragglers 8] [--write]

A study compiles, per learner: ``init`` (the batched fresh states), the training ``chunk``
(``runner.make_chunk``, the while loop around the vmapped ``iterate``) for the N experiments,
the same chunk for the compacted stragglers (``runner._Compacting``, for the learners that
compact: ``--stragglers`` rows, the paper study's DQN batch of 8, or the part size of a learner
that says ``tail_part_rows``, PPO's 2; random's episodes all end by the time limit together, so
it never gets there) and the greedy ``eval`` rollout. A batch that the
runner runs as two halves (``runner.parts_of``: 100 rows as 2 x 50) compiles its program for a
half. For each program the table gives its size (StableHLO lines as lowered, instructions of
the optimized HLO), the seconds of lowering and of its first compile into an empty persistent
cache (``cold``, what a first study pays), then of loading it from that cache once the
in-memory caches are cleared (``warm``, what a later study pays). The paper map and every
default; the programs compile one after another, so each number is one core's work.
``--write`` puts the table into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

from common import (  # noqa: E402  (the benchmarks' shared module)
    load_average,
    machine_line,
    md_table,
    require_positive,
    update_section,
    versions_line,
    xla_cache,
)


def programs(algo: str, experiments: int, episodes: int, stragglers: int) -> list[dict]:
    """What a study compiles for ``algo``: per program its sizes, the seconds of lowering and
    of a first compile (into an empty persistent cache), of loading it back (in-memory caches
    cleared, the persistent one warm) and of loading it from gridnav's program cache."""
    import jax

    from gridnav.agents.registry import learner_classes
    from gridnav.experiments import programs as program_cache
    from gridnav.experiments import runner
    from gridnav.world.env import GridNavEnv, WorldConfig
    from gridnav.world.mapfiles import load_map

    grid_map = load_map("paper")
    env = GridNavEnv.for_map(grid_map)
    cls, cfg = learner_classes(algo)
    learner = cls(env, cfg())
    gamma = getattr(learner.config, "gamma", None)
    params = env.make_params(grid_map, WorldConfig(), discount=gamma)
    keys = runner.experiment_keys(0, experiments)
    init = jax.jit(
        jax.vmap(learner.init, in_axes=(0, None, None)),
        static_argnums=2,
        compiler_options=runner.one_shot(),  # as runner.init_states compiles it
    )
    rows = [measure("init", init, (keys, params, episodes))]
    state = init(keys, params, episodes)
    chunk = runner.make_chunk(learner, max(1, 2000 // learner.steps_per_iteration))
    for label, size in chunk_programs(learner, experiments, stragglers):
        part = jax.tree.map(lambda x, n=size: x[:n], state)
        rows.append(measure(label, chunk, (part, params)))
    rollouts = runner._rollouts(learner, int(params.max_steps))
    rows.append(measure("eval", rollouts, (state, params, runner.evaluation_keys(0, experiments))))
    jax.clear_caches()  # the in-memory ones; the persistent cache now holds every program
    folder = tempfile.mkdtemp()  # the program cache's files, removed below
    for i, row in enumerate(rows):
        fn, fargs = row.pop("call")
        t0 = time.perf_counter()
        lowered = fn.lower(*fargs)
        t1 = time.perf_counter()
        lowered.compile()
        row["warm_s"] = time.perf_counter() - t1
        row["warm_all_s"] = time.perf_counter() - t0
        path = Path(folder) / f"{i}.exe"
        if not program_cache._save(path, row.pop("compiled")):
            raise RuntimeError(f"{algo} {row['program']}: the program did not serialise")
        t0 = time.perf_counter()
        loaded = program_cache._load(path)  # as a warm study loads it, file read included
        row["loaded_s"] = time.perf_counter() - t0
        if loaded is None:
            raise RuntimeError(f"{algo} {row['program']}: the saved program did not load")
    shutil.rmtree(folder)
    return rows


def chunk_programs(learner, experiments: int, stragglers: int) -> list[tuple[str, int]]:
    """The training chunks a study of ``experiments`` compiles for ``learner``: (label, rows of
    one part), one program per part size. The whole batch runs as ``runner.parts_of`` parts; a
    compacting learner's stragglers as ``stragglers`` rows in parts, or, where the learner says
    ``tail_part_rows``, as parts of that many rows whatever remains."""
    from gridnav.experiments import runner

    batches = [experiments]
    if experiments >= runner.COMPACT_MIN_ROWS and getattr(learner, "compacts", True):
        batches.append(stragglers)
    chunks = []
    for batch in batches:
        parts = runner.parts_of(batch)
        label = f"chunk x{batch}" + (f" ({parts} x {batch // parts})" if parts > 1 else "")
        chunks.append((label, batch // parts))
    tail = getattr(learner, "tail_part_rows", None)
    if tail is not None and len(chunks) > 1:
        chunks[-1] = (f"chunk, tail in parts of {tail}", tail)
    return chunks


def measure(name, fn, args) -> dict:
    """Sizes and lower/compile seconds of one program, compiled for the first time."""
    t0 = time.perf_counter()
    lowered = fn.lower(*args)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    return {
        "compiled": compiled,  # compiled here, not loaded from XLA's cache: it serialises whole
        "program": name,
        "stablehlo": lowered.as_text().count("\n"),
        "hlo": sum(1 for line in compiled.as_text().splitlines() if " = " in line),
        "lower_s": t1 - t0,
        "compile_s": t2 - t1,
        "call": (fn, args),
    }


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--algos", default="dqn,ppo,qlearning,random")
    parser.add_argument(
        "--stragglers", type=int, default=8, help="rows of the compacted chunk (the paper's: 8)"
    )
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args(argv)
    require_positive(parser, args, ("experiments", "episodes", "stragglers"))

    import warnings

    warnings.filterwarnings("ignore", message="Some donated buffers were not usable")
    rows = []
    with tempfile.TemporaryDirectory() as cache, xla_cache(cache):  # empty: first compiles cold
        for algo in args.algos.split(","):
            for row in programs(algo, args.experiments, args.episodes, args.stragglers):
                rows.append({"learner": algo, **row})

    table = []
    for algo in dict.fromkeys(r["learner"] for r in rows):
        mine = [r for r in rows if r["learner"] == algo]
        for r in mine:
            table.append(
                [
                    algo,
                    r["program"],
                    f"{r['stablehlo']:,}",
                    f"{r['hlo']:,}",
                    f"{r['lower_s']:.2f}",
                    f"{r['compile_s']:.2f}",
                    f"{r['warm_s']:.2f}",
                    f"{r['loaded_s']:.2f}",
                ]
            )
        cold = sum(r["lower_s"] + r["compile_s"] for r in mine)
        warm = sum(r["warm_all_s"] for r in mine)
        loaded = sum(r["loaded_s"] for r in mine)
        table.append(
            [
                algo,
                "**all**",
                "",
                "",
                "",
                f"**{cold:.2f}** (lower incl.)",
                f"**{warm:.2f}** (lower incl.)",
                f"**{loaded:.2f}**",
            ]
        )
    headers = [
        "learner",
        "program",
        "StableHLO lines",
        "HLO instructions",
        "lower s",
        "compile s (cold)",
        "compile s (warm cache)",
        "load s (program cache)",
    ]
    text = md_table(headers, table)
    print(text)
    print(f"\nload average {load_average()}")
    if args.write:
        body = (
            "## Compile time per learner\n\n"
            f"`python benchmarks/compile_time.py --experiments {args.experiments} --write` "
            "(the paper map, every default; each program lowered and compiled with the XLA "
            "cache off, then loaded from a warm persistent cache). Rows are the programs a "
            "study compiles per learner; `all` is their sum with lowering. `init` and `eval` "
            "run once, so they compile at LLVM's level 1 with XLA:CPU's older loop emitters "
            "(`runner.ONE_SHOT`); the chunks at level 1 "
            "where the learner says `level1_chunk` (DQN, Q-learning, random; PPO's at "
            "XLA's default, `benchmarks/chunk_level.py`). The last column loads the program "
            "as `gridnav.experiments.programs` does (a warm study's way): no tracing, no "
            "lowering, where the warm XLA cache still needs both.\n\n"
            f"{text}\n\n{machine_line()}.\n{versions_line()}\n"
        )
        print("wrote", update_section(_HERE.parent / "BENCHMARKS.md", "compile-time", body))
    return rows


if __name__ == "__main__":
    main()
