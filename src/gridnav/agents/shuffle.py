"""``jax.random.permutation(key, n)``, the same integers, through a sorting network.

JAX shuffles ``arange(n)`` by a stable sort of ``n`` random 32-bit keys (one round of sorting
while ``3 log n <= log(2**32 - 1)``, i.e. ``n <= 1625``). XLA's CPU backend sorts through a
comparator call per comparison: in PPO's update at 100 experiments the eight sorts of 128 keys
took about a tenth of an iteration (``benchmarks/xla_profile.py``, kind ``sort``). A stable sort
by key orders the pairs (key, position) lexicographically, a total order, so any correct sort on
those pairs gives the same permutation. A bitonic network sorts them:
``m`` (``n`` rounded up to a power of two, padded with pairs that order after every real one)
elements in ``log2(m) (log2(m) + 1) / 2`` compare-and-swap stages of plain vectorised
comparisons and selects, one loop body for all of them, which XLA runs several times faster
than its sort here. ``tests/test_shuffle.py`` checks the bits against JAX's on many keys and on
keys with ties.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp


def rounds(n: int) -> int:
    """Sorting rounds ``jax.random.permutation`` spends on ``arange(n)`` (its static rule)."""
    return math.ceil(3 * math.log(max(1, n)) / math.log(2**32 - 1))


def sort_by_key(keys: jax.Array) -> jax.Array:
    """i32[n]: the positions of ``keys`` (u32[n]) in stable ascending order, the values of
    ``lax.sort_key_val(keys, arange(n))[1]``."""
    n = keys.shape[-1]
    m = 1 << max(0, (n - 1).bit_length())
    # padding: the largest key at positions >= n, after every real pair in (key, position) order
    key = jnp.concatenate([keys, jnp.full(m - n, jnp.iinfo(jnp.uint32).max, jnp.uint32)])
    pos_index = jnp.arange(m, dtype=jnp.int32)  # each slot's place, for the stages' masks
    pos = pos_index
    if m == 1:
        return pos[:n]
    # the stages: merge bitonic runs of `size` (2, 4, ... m), comparing elements `half` apart
    stages = [(1 << b, 1 << c) for b in range(1, m.bit_length()) for c in range(b - 1, -1, -1)]
    sizes, halves = (jnp.asarray(s, jnp.int32) for s in zip(*stages, strict=True))

    def across(x, half):  # (x[i + half], x[i - half]), wrapping around
        twice = jnp.concatenate([x, x])
        return (
            jax.lax.dynamic_slice(twice, (half,), (m,)),
            jax.lax.dynamic_slice(twice, (m - half,), (m,)),
        )

    def stage(t, carry):
        # one loop body for every stage: unrolled, the network added kernels per stage to the
        # learner's program, each compiled on its own
        key, pos = carry
        size, half = sizes[t], halves[t]
        lower = (pos_index & half) == 0  # the pair's first element
        ascending = (pos_index & size) == 0
        (k_up, k_down), (p_up, p_down) = across(key, half), across(pos, half)
        k_other, p_other = jnp.where(lower, k_up, k_down), jnp.where(lower, p_up, p_down)
        other_after = (k_other > key) | ((k_other == key) & (p_other > pos))
        keep = jnp.where(lower == ascending, other_after, ~other_after)  # min first, or max
        return jnp.where(keep, key, k_other), jnp.where(keep, pos, p_other)

    _, pos = jax.lax.fori_loop(0, len(stages), stage, (key, pos))
    return pos[:n]


def permutation(key: jax.Array, n: int) -> jax.Array:
    """i32[n], bit for bit ``jax.random.permutation(key, n)`` (a static int ``n``)."""
    if rounds(n) != 1:  # n = 1, or beyond 1625: JAX's own
        return jax.random.permutation(key, n)
    _, subkey = jax.random.split(key)  # JAX's one round: split, 32 random bits per element
    return sort_by_key(jax.random.bits(subkey, (n,), jnp.uint32))
