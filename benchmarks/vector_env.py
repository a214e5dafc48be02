"""Gymnasium vector env steps per second: gridnav's JAX vector env against SyncVectorEnv.

    python benchmarks/vector_env.py [--envs 1,16,256,4096] [--seconds 1.0] [--repeats 5]
                                    [--write]

Both are built by ``gym.make_vec("gridnav/GridNav-v0", num_envs=N, ...)`` on the paper map, one
with ``vectorization_mode="vector_entry_point"`` (every env in one jitted call), one with
``"sync"`` (N Python envs, a jitted call each), both in the SAME_STEP autoreset mode, stepped
with the same uniformly random actions (drawn before timing). Each measurement steps for about
``--seconds`` after a warm-up (compilation excluded); the table shows the median of
``--repeats`` measurements, per mode, and the ratio of the medians. Steps are env steps (one
vector step of N envs is N steps). With ``--write`` the table goes into BENCHMARKS.md.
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

from common import load_average, machine_line, md_table, update_section, versions_line  # noqa: E402


def _make(mode: str, n: int):
    import gymnasium as gym
    from gymnasium.vector import AutoresetMode

    import gridnav  # noqa: F401  (registers the ids)

    if mode == "sync":
        return gym.make_vec(
            "gridnav/GridNav-v0",
            num_envs=n,
            vectorization_mode="sync",
            vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
        )
    return gym.make_vec("gridnav/GridNav-v0", num_envs=n, vectorization_mode="vector_entry_point")


def rate(mode: str, n: int, seconds: float, repeats: int) -> list[float]:
    """Env steps per second, ``repeats`` times."""
    import numpy as np

    env = _make(mode, n)
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 4, (64, n))
    for a in actions[:3]:  # warm-up: compile, first calls
        env.step(a)
    out = []
    for _ in range(repeats):
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            env.step(actions[steps % len(actions)])
            steps += 1
        out.append(steps * n / (time.perf_counter() - t0))
    env.close()
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="1,16,256,4096")
    parser.add_argument("--seconds", type=float, default=1.0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--write", action="store_true", help="update BENCHMARKS.md")
    args = parser.parse_args(argv)
    rows = []
    for n in [int(x) for x in args.envs.split(",") if x]:
        jax_rates = rate("vector_entry_point", n, args.seconds, args.repeats)
        sync_rates = rate("sync", n, args.seconds, args.repeats)
        fast, slow = statistics.median(jax_rates), statistics.median(sync_rates)
        rows.append([f"{n:,}", f"{fast:,.0f}", f"{slow:,.0f}", f"{fast / slow:,.1f}x"])
        print(rows[-1], flush=True)
    headers = ["envs", "vector_entry_point (steps/s)", "sync (steps/s)", "ratio"]
    table = md_table(headers, rows)
    print()
    print(table)
    if args.write:
        body = "\n".join(
            [
                "## Gymnasium vector env: one jitted call against N Python envs",
                "",
                f"`python benchmarks/vector_env.py --envs {args.envs} --seconds {args.seconds} "
                f"--repeats {args.repeats} --write`: env steps per second of "
                '`gym.make_vec("gridnav/GridNav-v0", num_envs=N, vectorization_mode=...)` on '
                "the paper map, random actions, SAME_STEP autoreset in both, compilation "
                f"excluded; median of {args.repeats} measurements of about {args.seconds} s.",
                "",
                table,
                "",
                f"{machine_line()}. Load average at the end: {load_average()}. {versions_line()}.",
            ]
        )
        update_section(_HERE.parent / "BENCHMARKS.md", "vector-env", body)


if __name__ == "__main__":
    main()
