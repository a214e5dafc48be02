"""What XLA does with a learner's training chunk: where its compile time and its run time go.

    python benchmarks/xla_profile.py [--experiments 100] [--algos dqn,ppo]
                                     [--iterations dqn=500,ppo=10] [--write]

For each learner (default config, the paper map, every default of the world) the runner's
training chunk (``runner.make_chunk``, fresh states from ``runner.init_states``) is compiled
once under ``jax.profiler.trace`` with the persistent XLA cache off, then run once to warm up
and once more traced. The traces are read back with ``jax.profiler.ProfileData``.

- **Compile**: the compiler's own phases as it reports them: HLO passes, the kernels it
  generates (one ``FusionCompiler::Compile`` per fused kernel), LLVM's code generation, the thunk
  emitter. Seconds summed over the compiler's threads (code generation runs on several), so they
  may add up to more than the wall time beside them.
- **Run**: every operation XLA executed, by kind (its name less the numeric suffix XLA gives
  each instance; ``ynn_fusion`` is a dot or a dot with its neighbours handed to the YNNPACK
  library), summed over the runtime's threads, with its count per iteration. Loop and
  executor events, which contain the others, are left out. Tracing costs about a microsecond
  per operation, so kinds of many tiny operations (``copy``) weigh more than they do untraced:
  the traced and the untraced run times are printed side by side.

Beside them, the float32 rate of the learner's own hidden-layer product batched over the N
experiments through ``jax.jit`` (the forward shape: minibatch rows x width @ width x width),
and NumPy's 1024 x 1024 rate, both measured in this run. ``--write`` puts the tables into
BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import collections
import re
import sys
import tempfile
import time
from pathlib import Path

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

from common import (  # noqa: E402  (the benchmarks' shared module)
    default_learner,
    jax_batched_matmul_gflops,
    layer_shape,
    load_average,
    machine_line,
    matmul_gflops,
    md_table,
    update_section,
    versions_line,
    xla_cache,
)

DEFAULT_ITERATIONS = {"dqn": 500, "ppo": 10, "qlearning": 500, "random": 500}
"""Iterations per traced chunk: a few seconds of run each at N = 100."""

COMPILE_PHASES = (
    ("whole compile", "PjRtCpuClient::Compile"),
    ("HLO passes before layout assignment", "HLO passes through layout assignment"),
    ("HLO passes after layout assignment", "HLO passes after layout assignment"),
    ("fused kernels generated", "FusionCompiler::Compile"),
    ("LLVM code generation", "JitCompiler::Compile"),
    ("thunk emitter", "ThunkEmitter::EmitEntryComputation"),
)
"""(row, the event XLA's compiler names it by): the phases the compile table shows."""

CONTAINERS = ("ThunkExecutor", "while", "call", "conditional")
"""Run events that contain others (a loop's body runs inside its ``while`` event)."""


def trace(call, folder: Path) -> list[tuple[str, str, int]]:
    """``(thread, event, duration ns)`` of every event ``call()`` left in a profiler trace."""
    import jax
    from jax.profiler import ProfileData

    with jax.profiler.trace(str(folder)):
        call()
    files = sorted(folder.rglob("*.xplane.pb"), key=lambda p: p.stat().st_mtime)
    if not files:
        raise RuntimeError(f"the profiler wrote no trace under {folder}")
    data = ProfileData.from_file(str(files[-1]))
    return [
        (line.name, event.name, event.duration_ns)
        for plane in data.planes
        for line in plane.lines
        for event in line.events
    ]


def kind_of(name: str) -> str:
    """An operation's kind: its name less XLA's instance suffix (``ynn_fusion.16`` ->
    ``ynn_fusion``, ``copy.3`` -> ``copy``); an ``end: X`` event is X's completion."""
    name = name.removeprefix("end: ")
    return re.sub(r"(\.\d+)+$", "", name)


def run_kinds(events, iterations: int) -> list[dict]:
    """Per kind of the runtime's leaf operations: ms per iteration, share, count per
    iteration; largest first."""
    time_ns, count = collections.Counter(), collections.Counter()
    for thread, name, ns in events:
        kind = kind_of(name)
        if not thread.startswith("tf_XLAEigen") or kind.startswith(CONTAINERS):
            continue
        time_ns[kind] += ns
        if not name.startswith("end: "):
            count[kind] += 1
    total = sum(time_ns.values()) or 1
    return [
        {
            "kind": kind,
            "ms": ns / 1e6 / iterations,
            "share": ns / total,
            "count": count[kind] / iterations,
        }
        for kind, ns in time_ns.most_common()
    ]


def compile_phases(events) -> list[dict]:
    """Per phase of ``COMPILE_PHASES``: seconds (summed over threads) and how many events."""
    rows = []
    for label, event in COMPILE_PHASES:
        mine = [ns for _, name, ns in events if name == event or name.startswith(event + " (")]
        rows.append({"phase": label, "s": sum(mine) / 1e9, "count": len(mine)})
    return rows


def profile(algo: str, experiments: int, iterations: int, folder: Path) -> dict:
    """The compile phases and the run's kinds of ``algo``'s chunk of ``iterations``."""
    import jax

    from gridnav.experiments import runner
    from gridnav.world.mapfiles import load_map

    learner, params = default_learner(algo, load_map("paper"))
    chunk = runner.make_chunk(learner, iterations)

    def fresh():
        return jax.block_until_ready(runner.init_states(learner, params, experiments, 500, seed=0))

    lowered = chunk.lower(fresh(), params)
    box = {}

    def timed(name, call):
        """``call()`` into ``box[name]`` with its seconds (inside a trace: the trace's own start
        and stop not counted)."""
        t0 = time.perf_counter()
        box[name] = call()
        box[name + "_s"] = time.perf_counter() - t0

    compile_events = trace(lambda: timed("program", lowered.compile), folder / f"{algo}-compile")
    program = box["program"]
    jax.block_until_ready(program(fresh(), params))  # warm-up
    state = fresh()
    timed("untraced", lambda: jax.block_until_ready(program(state, params)))
    state = fresh()
    run_events = trace(
        lambda: timed("traced", lambda: jax.block_until_ready(program(state, params))),
        folder / f"{algo}-run",
    )
    ran = int(box["traced"][0])
    if ran < 1:
        raise RuntimeError(f"{algo}: the traced chunk ran no iteration")
    shape = layer_shape(learner.config, experiments)
    return {
        "algo": algo,
        "iterations": ran,
        "compile_wall": box["program_s"],
        "phases": compile_phases(compile_events),
        "untraced_ms": box["untraced_s"] / ran * 1e3,
        "traced_ms": box["traced_s"] / ran * 1e3,
        "kinds": run_kinds(run_events, ran),
        "shape": shape,
        "dot_gflops": None if shape is None else jax_batched_matmul_gflops(*shape, shape[-1]),
    }


def parse_iterations(text: str) -> dict[str, int]:
    """``dqn=500,ppo=10`` -> {"dqn": 500, "ppo": 10}, over ``DEFAULT_ITERATIONS``."""
    out = dict(DEFAULT_ITERATIONS)
    for item in filter(None, text.split(",")):
        name, _, value = item.partition("=")
        if not value.isdigit() or int(value) < 1:
            raise ValueError(f"--iterations: got {item!r}, allowed NAME=N with N >= 1")
        out[name] = int(value)
    return out


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", type=int, default=100)
    parser.add_argument("--algos", default="dqn,ppo")
    parser.add_argument("--iterations", default="", help="per learner, e.g. dqn=500,ppo=10")
    parser.add_argument("--top", type=int, default=12, help="kinds shown per learner")
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args(argv)
    if args.experiments < 1 or args.top < 1:
        parser.error("--experiments and --top: allowed >= 1")
    try:
        iterations = parse_iterations(args.iterations)
    except ValueError as err:
        parser.error(str(err))

    import warnings

    warnings.filterwarnings("ignore", message="Some donated buffers were not usable")
    start_load = load_average()
    peak = matmul_gflops(1024)
    results = []
    with tempfile.TemporaryDirectory() as folder, xla_cache(None):  # every compile is cold
        for algo in args.algos.split(","):
            results.append(profile(algo, args.experiments, iterations[algo], Path(folder)))

    compile_rows = [
        [r["algo"], p["phase"], f"{p['s']:.2f}", f"{p['count']:,}"]
        for r in results
        for p in r["phases"]
    ]
    run_rows = []
    for r in results:
        for k in r["kinds"][: args.top]:
            run_rows.append(
                [
                    r["algo"],
                    k["kind"],
                    f"{k['ms']:.2f}",
                    f"{100 * k['share']:.1f}%",
                    f"{k['count']:,.1f}",
                ]
            )
    summary_rows = [
        [
            r["algo"],
            f"{r['iterations']:,}",
            f"{r['compile_wall']:.2f}",
            f"{r['untraced_ms']:.3f}",
            f"{r['traced_ms']:.3f}",
            "-"
            if r["shape"] is None
            else "{} x ({} x {w} @ {w} x {w})".format(*r["shape"][:2], w=r["shape"][2]),
            "-" if r["dot_gflops"] is None else f"{r['dot_gflops']:.1f}",
        ]
        for r in results
    ]
    command = "python benchmarks/xla_profile.py " + " ".join(argv or sys.argv[1:])
    body = "\n".join(
        [
            f"`{command.strip()}`: the runner's training chunk of each learner (default config,"
            f" paper map, {args.experiments} experiments, fresh states) compiled once with the"
            " XLA cache off and run once traced by `jax.profiler` (the script's docstring says"
            " how the events are read). NumPy 1024x1024 float32 matmul in this run:"
            f" {peak:.1f} GFLOP/s.",
            "",
            md_table(
                [
                    "learner",
                    "iterations",
                    "compile s (wall)",
                    "ms / iteration",
                    "ms / iteration traced",
                    "the learner's hidden-layer product",
                    "its GFLOP/s (jax.jit)",
                ],
                summary_rows,
            ),
            "",
            "Compile, by the compiler's phases (seconds summed over its threads):",
            "",
            md_table(["learner", "phase", "s", "events"], compile_rows),
            "",
            f"Run, the {args.top} largest kinds of operation (traced; summed over threads):",
            "",
            md_table(["learner", "kind", "ms / iteration", "share", "per iteration"], run_rows),
            "",
            f"{machine_line()} (load average {start_load} at the start). {versions_line()}.",
        ]
    )
    print(body)
    if args.write:
        print("wrote", update_section(_HERE.parent / "BENCHMARKS.md", "xla-profile", body))
    return results


if __name__ == "__main__":
    main()
