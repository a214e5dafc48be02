"""How a navigator policy fails under each act rule: cycles, not wrong turns.

    python benchmarks/navigator_act.py --policy P [--rules revisit,masked,greedy]
        [--sizes 10,20] [--maps 1000] [--write PAGE]

For every family and size, the held-out maps of ``gridnav navigator eval`` (the same seeds and
time limits) run under each act rule (:mod:`gridnav.agents.navigator_act`). Per rule: success
and SPL (mean with a 95 % bootstrap interval), blocked moves per episode, the episodes that
fail, and how many of those end in a cycle: their last ``--tail`` moves stand on at most four
distinct cells (a robot swinging between two cells, or bumping in place). ``--write PAGE`` puts
the table into the ``navigator-act`` section of that docs page.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from common import machine_line, md_table, update_section, versions_line


def _ci(values) -> str:
    from gridnav.analysis.stats import describe

    d = describe(np.asarray(values, np.float64), n_resamples=2000)
    return f"{d.mean:.3f} [{d.mean_lo:.3f}, {d.mean_hi:.3f}]"


def cycles(path, steps, reached, tail: int) -> int:
    """Failed episodes whose last ``tail`` moves stand on at most four distinct cells."""
    count = 0
    for p, n, ok in zip(path, steps, reached, strict=True):
        if not ok and len({tuple(c) for c in p[max(0, n + 1 - tail) : n + 1]}) <= 4:
            count += 1
    return count


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", required=True)
    parser.add_argument("--rules", default="revisit,masked,greedy")
    parser.add_argument("--families", default="all")
    parser.add_argument("--sizes", default="10,20")
    parser.add_argument("--maps", type=int, default=1000)
    parser.add_argument("--tail", type=int, default=60)
    parser.add_argument("--write", default=None, metavar="PAGE")
    args = parser.parse_args(argv)
    if args.maps < 1 or args.tail < 2:
        parser.error("--maps: allowed >= 1; --tail: allowed >= 2")

    from gridnav.agents.navigator import time_limit
    from gridnav.agents.navigator_config import check_act
    from gridnav.experiments.navigator import policyfile
    from gridnav.experiments.navigator.evaluate import held_out
    from gridnav.experiments.navigator.rollout import episodes
    from gridnav.world import procgen_spec

    rules = [check_act(r.strip()) for r in args.rules.split(",")]
    families = procgen_spec.check_families(args.families)
    sizes = procgen_spec.check_sizes(args.sizes)
    policy = policyfile.load(args.policy)
    per_cell = policy.header["config"]["steps_per_cell"]
    rows = []
    for family in families:
        for size in sizes:
            maps = held_out(family, size, args.maps, "family")
            limit = np.asarray(time_limit(maps.size, per_cell))
            optimal = np.asarray(maps.optimal, np.float64)
            world = policy.world(size)
            for rule in rules:
                ep = episodes(
                    world, policy.params, maps, limit, int(limit.max()), record=True, act=rule
                )
                reached, steps = np.asarray(ep.reached), np.asarray(ep.steps)
                spl = np.where(reached, optimal / np.maximum(steps, optimal), 0.0)
                fails = int((~reached).sum())
                rows.append(
                    [
                        f"{family} {size}x{size}",
                        rule,
                        _ci(reached),
                        _ci(spl),
                        f"{np.asarray(ep.collisions).mean():.3f}",
                        fails,
                        cycles(np.asarray(ep.path), steps, reached, args.tail),
                    ]
                )
                print("  ", *rows[-1], file=sys.stderr)
    headers = [
        "cell",
        "act rule",
        "success",
        "SPL",
        "collisions / episode",
        "failures",
        "failures ending in a cycle",
    ]
    command = (
        f"python benchmarks/navigator_act.py --policy {args.policy} --rules {','.join(rules)} "
        f"--sizes {','.join(map(str, sizes))} --maps {args.maps}"
        + (f" --write {args.write}" if args.write else "")
    )
    body = "\n\n".join(
        [
            f"`{command}`: {args.maps} held-out maps per cell (the seeds and time limits of "
            f"`gridnav navigator eval`); a failure ends in a cycle when its last {args.tail} "
            "moves stand on at most four distinct cells.",
            md_table(headers, rows),
            f"{machine_line()} {versions_line()}",
        ]
    )
    print(body)
    if args.write:
        print(f"wrote {update_section(Path(args.write), 'navigator-act', body)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
