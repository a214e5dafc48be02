"""Training speed of every learner on the paper's protocol, beside the machine's matmul rate.

    python benchmarks/train_speed.py [--experiments 100] [--episodes 500] [--algos dqn,ppo]

Prints, per learner: compile time, run time, env steps of the slowest experiment (all N
advance in lockstep, so it sets the cost), FLOPs per experiment counted from the network shapes
and the iterations actually run, and the achieved rate against float32 matmul measured here.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

from common import matmul_gflops, train_gridnav  # noqa: E402  (the benchmarks' shared module)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--algos", default="dqn,ppo,qlearning,random")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    from gridnav.world.maps import paper_map

    grid_map = paper_map()
    peak = matmul_gflops(1024)
    print(f"float32 matmul, NumPy 1024x1024: {peak:.1f} GFLOP/s")
    print(f"protocol: {args.experiments} experiments x {args.episodes} episodes, paper map\n")
    header = (
        f"{'learner':<10} {'compile s':>9} {'run s':>7} {'total s':>8} {'max steps':>9} "
        f"{'GFLOP/exp':>9} {'GFLOP/s':>8} {'x FLOP bound':>12}"
    )
    print(header)
    print("-" * len(header))
    total = 0.0
    for name in args.algos.split(","):
        r = train_gridnav(name, grid_map, args.experiments, args.episodes, args.seed)
        flops = r.flops_per_experiment * args.experiments
        rate = flops / r.run_s / 1e9 if r.run_s else 0.0
        bound = flops / (peak * 1e9)
        ratio = f"{r.run_s / bound:.1f}" if bound > 0 else "-"
        total += r.compile_s + r.run_s
        print(
            f"{name:<10} {r.compile_s:9.1f} {r.run_s:7.1f} {r.compile_s + r.run_s:8.1f} "
            f"{int(r.env_steps.max()):9d} {r.flops_per_experiment / 1e9:9.2f} {rate:8.1f} "
            f"{ratio:>12}"
        )
    print(f"\nall learners, compile included: {total:.1f} s")


if __name__ == "__main__":
    main()
