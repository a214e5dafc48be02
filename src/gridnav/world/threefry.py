"""JAX's threefry hash lowered for the CPU without its loop: the same bits, less to compile.

Every ``split``, ``fold_in`` and random draw hashes with threefry2x32: five passes of four
rounds. For the CPU, JAX lowers the passes as a ``while`` loop, to keep programs small; for
other backends it writes them out. The arithmetic is the same either way, so the bits are too.
On XLA's CPU backend each such loop is a few kernels of its own to compile and, per pass, a
few thunks and buffer copies to run. PPO's training chunk has eleven loops, six of them
threefry's; written out, its passes fuse into the kernels around them.
``benchmarks/threefry_lowering.py`` counts the loops and kernels and times both lowerings.

Importing :mod:`gridnav.world.env` calls :func:`unroll_on_cpu`, which registers JAX's own
written-out lowering for the CPU as well, for the whole process (JAX code outside gridnav hashes
to the same bits). It reaches into JAX's private modules; on a JAX without them it changes
nothing and returns False (compile times then are those of the loop; the results are the same).
``tests/test_threefry.py`` checks that it takes effect on the JAX installed and that the bits
equal the loop's.
"""

from __future__ import annotations

import functools
import inspect

UNROLLED = False
"""Whether :func:`unroll_on_cpu` has registered the written-out lowering in this process."""


def _implementation():
    """JAX's module that defines the threefry2x32 primitive and its lowering (it moved)."""
    try:
        from jax._src.random import threefry2x32 as module  # recent JAX
    except ImportError:
        from jax._src import prng as module  # JAX 0.4
    return module


def _register(rolled: bool) -> None:
    """Register JAX's threefry2x32 lowering for the CPU, passes in a loop or written out."""
    from jax._src.interpreters import mlir

    module = _implementation()
    hash_passes = functools.partial(module._threefry2x32_lowering, use_rolled_loops=rolled)
    rule = mlir.lower_fun(hash_passes, multiple_results=True)
    mlir.register_lowering(module.threefry2x32_p, rule, platform="cpu")


def unroll_on_cpu() -> bool:
    """Lower threefry2x32 on the CPU as on the other backends, passes written out; True once
    registered (idempotent)."""
    global UNROLLED
    if UNROLLED:
        return True
    try:
        parameters = inspect.signature(_implementation()._threefry2x32_lowering).parameters
        if "use_rolled_loops" not in parameters:
            return False
        _register(rolled=False)
    except (ImportError, AttributeError, TypeError, ValueError):
        return False
    UNROLLED = True
    return True


def roll_on_cpu() -> None:
    """Put JAX's loop lowering back for the CPU (the tests compare the two)."""
    global UNROLLED
    _register(rolled=True)
    UNROLLED = False
