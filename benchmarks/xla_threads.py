"""XLA's CPU thread pool: what a training chunk costs alone and beside others, with JAX's default
pool and with a pool of one thread.

    python benchmarks/xla_threads.py [--algos dqn,ppo] [--rows 50] [--programs 1,2,4]
                                     [--repeats 4] [--write]

JAX's CPU client sizes its thread pool by the CPUs the process may use when it starts. Each
row runs one learner's compiled training chunk (``runner.make_chunk``, ``--rows`` experiments,
the paper map, every default) as ``--programs`` copies at once on as many threads, in a fresh
process: with the default pool, and with a pool made while the process was held to one CPU (the
mask restored right after, so the threads may use every core again; Linux only). The medians
over ``--repeats`` rounds of the wall and of the process's CPU time say how much of the CPU
goes into work and how much into the pool's threads waiting for it; the last column checks that
the final states have the same bits as the default pool's. With ``--write`` the table goes into
BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import sys
from pathlib import Path

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

from common import (  # noqa: E402
    checkout_env,
    machine_line,
    md_table,
    require_positive,
    run_fresh,
    update_section,
    versions_line,
)

POOLS = ("default", "one thread")


def _child(algo: str, rows: int, programs: int, repeats: int, pool: str) -> dict:
    """In this (fresh) process: the chunk's walls and CPU seconds, and a digest of its states."""
    if pool == "one thread":  # the pool is sized when JAX's client is made: make it on one CPU
        mask = os.sched_getaffinity(0)
        before = set(os.listdir("/proc/self/task"))
        os.sched_setaffinity(0, {min(mask)})
    import time
    from concurrent.futures import ThreadPoolExecutor

    import jax
    import numpy as np

    jax.config.update("jax_enable_compilation_cache", False)
    jax.devices()  # the client and its pool
    if pool == "one thread":
        os.sched_setaffinity(0, mask)
        for tid in set(os.listdir("/proc/self/task")) - before:  # the threads made meanwhile
            os.sched_setaffinity(int(tid), mask)

    from gridnav.agents.registry import learner_classes
    from gridnav.experiments import runner
    from gridnav.world.env import GridNavEnv, WorldConfig
    from gridnav.world.mapfiles import load_map

    grid_map = load_map("paper")
    env = GridNavEnv.for_map(grid_map)
    cls, cfg = learner_classes(algo)
    learner = cls(env, cfg())
    params = env.make_params(
        grid_map, WorldConfig(), discount=getattr(learner.config, "gamma", None)
    )
    init = jax.jit(jax.vmap(learner.init, in_axes=(0, None, None)), static_argnums=2)
    chunk = runner.make_chunk(learner, max(1, 2000 // learner.steps_per_iteration))
    states = [init(runner.experiment_keys(0, rows), params, 500) for _ in range(programs)]
    jax.block_until_ready(chunk(init(runner.experiment_keys(0, rows), params, 500), params))

    def one(state):
        return jax.block_until_ready(chunk(state, params)[1])

    walls, cpus = [], []
    with ThreadPoolExecutor(programs) as threads:
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            states = list(threads.map(one, states))
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
    digest = hashlib.sha256()
    for leaf in jax.tree.leaves(states[0]):
        if jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key):
            leaf = jax.random.key_data(leaf)
        digest.update(np.asarray(leaf).tobytes())
    return {"walls": walls, "cpus": cpus, "digest": digest.hexdigest()}


def measure(algo: str, rows: int, programs: int, repeats: int, pool: str) -> dict:
    """:func:`_child` in a fresh interpreter (this checkout's ``src`` first on its path)."""
    args = ["--child", algo, str(rows), str(programs), str(repeats), pool]
    command = [sys.executable, __file__, *args]
    done = run_fresh(command, checkout_env(), f"{algo} x{programs} ({pool})")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", default="dqn,ppo")
    parser.add_argument("--rows", type=int, default=50)
    parser.add_argument("--programs", default="1,2,4")
    parser.add_argument("--repeats", type=int, default=4)
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args(argv)
    require_positive(parser, args, ("rows", "repeats"))
    if not hasattr(os, "sched_setaffinity"):
        parser.error("a pool of one thread needs os.sched_setaffinity (Linux)")
    try:
        counts = [int(k) for k in args.programs.split(",")]
    except ValueError:
        counts = [0]
    if not counts or min(counts) < 1:
        parser.error(f"--programs: got {args.programs!r}, allowed positive integers, a,b,...")

    rows = []
    for algo in args.algos.split(","):
        for programs in counts:
            seen = {}
            for pool in POOLS:
                seen[pool] = measure(algo, args.rows, programs, args.repeats, pool)
            for pool, got in seen.items():
                wall, cpu = statistics.median(got["walls"]), statistics.median(got["cpus"])
                rows.append(
                    {
                        "learner": algo,
                        "programs": programs,
                        "pool": pool,
                        "wall_s": wall,
                        "cpu_s": cpu,
                        "same_bits": got["digest"] == seen["default"]["digest"],
                    }
                )
    table = md_table(
        ["learner", "programs at once", "pool", "wall s", "CPU s", "CPU / wall", "same bits"],
        [
            [
                r["learner"],
                r["programs"],
                r["pool"],
                f"{r['wall_s']:.3f}",
                f"{r['cpu_s']:.3f}",
                f"{r['cpu_s'] / r['wall_s']:.2f}",
                "yes" if r["same_bits"] else "no",
            ]
            for r in rows
        ],
    )
    print(table)
    if args.write:
        command = (
            f"python benchmarks/xla_threads.py --algos {args.algos} --rows {args.rows} "
            f"--programs {args.programs} --repeats {args.repeats} --write"
        )
        body = (
            "## XLA's CPU thread pool: a chunk alone and beside others\n\n"
            f"`{command}`: one learner's training chunk ({args.rows} experiments, paper map) "
            "run as that many copies at once on as many threads, in a fresh process with "
            "JAX's default thread pool and with one made while the process was held to one "
            f"CPU; medians of {args.repeats} rounds of the wall and of the process's CPU time "
            "(every thread), and whether the final state has the default pool's bits.\n\n"
            f"{table}\n\n{machine_line()}.\n{versions_line()}\n"
        )
        print("wrote", update_section(_HERE.parent / "BENCHMARKS.md", "xla-threads", body))
    return rows


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        algo, rows, programs, repeats, pool = sys.argv[2:7]
        print(json.dumps(_child(algo, int(rows), int(programs), int(repeats), pool)))
    else:
        main()
