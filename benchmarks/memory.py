"""Peak memory of `gridnav train` at scale, beside the memory guard's estimate.

    python benchmarks/memory.py [--experiments 100,1000,5000] [--algos dqn,ppo] [--episodes 5]
                                [--write]

Each run is a fresh `gridnav train --algo A --experiments N` process on the paper map (few
episodes: the training state, not the episode count, sets the memory); its peak resident set
comes from the OS (``ru_maxrss`` of the finished child). The estimate is
``gridnav.experiments.study.estimate_state_bytes``, the number a run is refused on before it
starts (above ``MAX_STATE_BYTES``). Peak RSS also holds the Python interpreter, JAX and XLA's
compiled programs, so the table shows the measured peak above a run with 1 experiment (the
baseline) against the estimate. With ``--write`` the table goes into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

from common import machine_line, md_table, update_section, versions_line  # noqa: E402


def _run_child(cmd, env) -> tuple[int, float, bytes]:
    """Run ``cmd`` and return ``(exit status, its own peak RSS in bytes, stderr)``."""
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, usage.ru_maxrss * 1024.0, err  # Linux reports KiB


def measure(algo: str, experiments: int, episodes: int) -> dict:
    from gridnav.experiments.config import ProtocolConfig, StudyConfig
    from gridnav.experiments.study import estimate_state_bytes

    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            sys.executable, "-m", "gridnav.cli", "train", "--algo", algo, "--map", "paper",
            "--experiments", str(experiments), "--episodes", str(episodes), "--out",
            str(Path(tmp) / "run"), "--no-progress",
        ]  # fmt: skip
        env = {**os.environ, "GRIDNAV_CACHE_DIR": ""}
        t0 = time.perf_counter()
        code, rss, err = _run_child(cmd, env)
        wall = time.perf_counter() - t0
    if code:
        raise SystemExit(f"{algo} N={experiments}: exit {code}: {err.decode()[-300:]}")
    config = StudyConfig(
        methods=(algo,), protocol=ProtocolConfig(experiments=experiments, episodes=episodes)
    )
    return {"rss": rss, "wall": wall, "estimate": estimate_state_bytes(config, 12)}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", default="100,1000,5000")
    parser.add_argument("--algos", default="dqn,ppo")
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--write", action="store_true", help="update BENCHMARKS.md")
    args = parser.parse_args(argv)
    sizes = [int(x) for x in args.experiments.split(",") if x]
    algos = [a for a in args.algos.split(",") if a]
    rows = []
    for algo in algos:
        base = measure(algo, 1, args.episodes)
        for n in sizes:
            r = measure(algo, n, args.episodes)
            above = r["rss"] - base["rss"]
            ratio = above / r["estimate"] if r["estimate"] else float("nan")
            rows.append(
                [
                    algo,
                    f"{n:,}",
                    f"{r['rss'] / 2**20:,.0f}",
                    f"{above / 2**20:,.0f}",
                    f"{r['estimate'] / 2**20:,.0f}",
                    f"{ratio:.2f}",
                    f"{r['wall']:.1f}",
                ]
            )
            print(rows[-1], flush=True)
    headers = [
        "learner",
        "experiments",
        "peak RSS (MiB)",
        "above 1 experiment (MiB)",
        "guard's estimate (MiB)",
        "measured / estimate",
        "wall (s)",
    ]
    table = md_table(headers, rows)
    print()
    print(table)
    if args.write:
        body = "\n".join(
            [
                "## Memory at scale",
                "",
                f"`python benchmarks/memory.py --experiments {args.experiments} --algos "
                f"{args.algos} --episodes {args.episodes} --write`: peak resident memory of a "
                "fresh `gridnav train` process on the paper map (XLA cache off), beside the "
                "estimate the memory guard refuses a run on "
                "(`gridnav.experiments.study.estimate_state_bytes`).",
                "",
                table,
                "",
                f"{machine_line()}. {versions_line()}.",
            ]
        )
        update_section(_HERE.parent / "BENCHMARKS.md", "memory", body)


if __name__ == "__main__":
    main()
