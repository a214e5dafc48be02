"""Whether a learner's results depend on how many experiments share its batch, and where.

    python benchmarks/batch_invariance.py [--algos dqn,ppo] [--rows 8] [--iterations 1]
                                          [--sizes 4,32,64,...] [--write]

The runner advances experiments in lockstep batches, compacts the last stragglers into a
smaller one, and runs a batch of 16 or more even rows as two halves (``runner._Compacting``,
``runner.parts_of``). A learner whose bits do not depend on the batch gives the same results
whichever way its experiments are batched; one whose bits do gets the same results only from the
same batches, which is why the runner's halves are a fixed rule and not the machine's choice.

1. **Learners**: fresh states of ``--rows`` experiments (paper map, default config, seed 0), one
   compiled chunk of ``--iterations`` iterations run on all rows at once and on the two halves
   apart; the leaves of the final state that differ, with the largest difference.
2. **Reductions**: the sum of squares of a row of ``n`` float32 (what the global-norm clip of
   PPO and DQN computes per parameter leaf), ``jit(vmap(sum(x * x)))`` over ``--rows`` rows at
   once against the two halves, for each ``n`` of ``--sizes``: equal or not.

``--write`` puts both tables into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

from common import (  # noqa: E402  (the benchmarks' shared module)
    default_learner,
    differing_leaves,
    machine_line,
    md_table,
    require_positive,
    update_section,
    versions_line,
)

SIZES = "4,32,64,128,384,512,640,768,800,1024,1536,2048,4096"


def learner_check(algo: str, rows: int, iterations: int) -> tuple[list[tuple[str, float]], int]:
    """(the leaves that differ after one chunk on ``rows`` rows against its two halves apart,
    the number of leaves)."""
    import jax
    import jax.numpy as jnp

    from gridnav.experiments import runner
    from gridnav.world.maps import paper_map

    learner, params = default_learner(algo, paper_map())
    state = runner.init_states(learner, params, rows, 100_000, 0)
    halves = [jnp.arange(rows // 2), jnp.arange(rows // 2, rows)]
    parts = [runner.take_rows(state, h) for h in halves]
    chunk = runner.make_chunk(learner, iterations)  # donates: every input is a fresh copy
    whole = chunk(jax.tree.map(jnp.copy, state), params)[1]
    apart = [chunk(p, params)[1] for p in parts]
    joined = jax.tree.map(lambda *x: jnp.concatenate(x), *apart)
    return differing_leaves(whole, joined), len(jax.tree.leaves(whole))


def reduction_check(rows: int, n: int) -> bool:
    """Whether ``sum(x * x)`` per row of ``n`` float32 gives the same bits at ``rows`` rows as
    over the two halves apart."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    square_sum = jax.jit(jax.vmap(lambda x: jnp.sum(x * x)))
    x = jax.random.normal(jax.random.key(n), (rows, n), jnp.float32)
    apart = np.concatenate([square_sum(x[: rows // 2]), square_sum(x[rows // 2 :])])
    return bool(np.array_equal(np.asarray(square_sum(x)), apart))


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", default="dqn,ppo")
    parser.add_argument("--rows", type=int, default=8, help="an even batch (the paper's tail: 8)")
    parser.add_argument("--iterations", type=int, default=1)
    parser.add_argument("--sizes", default=SIZES, help="row lengths n of the reduction check")
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args(argv)
    require_positive(parser, args, ("rows", "iterations"))
    if args.rows < 2 or args.rows % 2:
        parser.error(f"--rows: got {args.rows}, allowed an even number >= 2")
    try:
        sizes = [int(s) for s in args.sizes.split(",")]
    except ValueError:
        parser.error(f"--sizes: got {args.sizes!r}, allowed comma-separated integers >= 1")
    if min(sizes) < 1:
        parser.error(f"--sizes: got {args.sizes!r}, allowed comma-separated integers >= 1")

    learners = {a: learner_check(a, args.rows, args.iterations) for a in args.algos.split(",")}
    reductions = {n: reduction_check(args.rows, n) for n in sizes}

    half = args.rows // 2
    rows = []
    for algo, (diffs, total) in learners.items():
        worst = max(diffs, key=lambda d: d[1]) if diffs else None
        where = f"{worst[1]:.1e} in `{worst[0]}`" if worst else "-"
        rows.append([algo, "yes" if not diffs else "no", f"{len(diffs)} of {total}", where])
    first = md_table(
        ["learner", f"{args.rows} rows = {half} + {half}", "leaves that differ", "largest |diff|"],
        rows,
    )
    second = md_table(
        ["n (f32 per row)", f"sum of squares: {args.rows} rows = {half} + {half}"],
        [[f"{n:,}", "yes" if ok else "no"] for n, ok in reductions.items()],
    )
    print(first + "\n\n" + second)
    if args.write:
        body = (
            "## Batch invariance: does a result depend on the batch it ran in?\n\n"
            f"`python benchmarks/batch_invariance.py --algos {args.algos} --rows {args.rows} "
            f"--iterations {args.iterations} --write`: one compiled chunk of "
            f"{args.iterations} iteration(s) on {args.rows} fresh experiments at once, and on "
            "the two halves apart (paper map, default configs, seed 0); then the sum of squares "
            "of a row of n float32, the global-norm clip's per-leaf reduction, over the same "
            "batches.\n\n"
            f"{first}\n\n{second}\n\n{machine_line()} {versions_line()}\n"
        )
        print(f"wrote {update_section(_HERE.parent / 'BENCHMARKS.md', 'batch-invariance', body)}")
    return {"learners": learners, "reductions": reductions}


if __name__ == "__main__":
    main()
