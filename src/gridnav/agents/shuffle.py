"""``jax.random.permutation(key, n)``, the same integers, through a sorting network.

JAX shuffles ``arange(n)`` by a stable sort of ``n`` random 32-bit keys (one round of sorting
while ``3 log n <= log(2**32 - 1)``, i.e. ``n <= 1625``). XLA's CPU backend sorts through a
comparator call per comparison: in PPO's update at 100 experiments the eight sorts of 128 keys
took about a tenth of an iteration (``benchmarks/xla_profile.py``, kind ``sort``). A stable sort
by key orders the pairs (key, position) lexicographically, a total order, so any correct sort on
those pairs gives the same permutation. A bitonic network sorts them in ``log2(m) (log2(m) + 1)
/ 2`` vectorised compare-and-swap stages (``m``, ``n`` rounded up to a power of two, padded
with pairs that order after every real one): a few fused kernels of plain comparisons and
selects, which XLA runs several times faster than its sort here. ``tests/test_shuffle.py``
checks the bits against JAX's on many keys and on keys with ties.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np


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
    pos = jnp.arange(m, dtype=jnp.int32)
    size = 2
    while size <= m:  # merge bitonic runs of `size`, comparing elements `half` apart
        half = size // 2
        while half >= 1:
            pairs = (m // (2 * half), 2, half)
            k, p = key.reshape(pairs), pos.reshape(pairs)
            k_lo, k_hi, p_lo, p_hi = k[:, 0], k[:, 1], p[:, 0], p[:, 1]
            starts = np.arange(pairs[0]) * 2 * half
            descending = jnp.asarray((starts & size) != 0)[:, None]  # static per block
            lo_after = (k_lo > k_hi) | ((k_lo == k_hi) & (p_lo > p_hi))
            swap = lo_after ^ descending
            key = jnp.stack([jnp.where(swap, k_hi, k_lo), jnp.where(swap, k_lo, k_hi)], 1)
            pos = jnp.stack([jnp.where(swap, p_hi, p_lo), jnp.where(swap, p_lo, p_hi)], 1)
            key, pos = key.reshape(m), pos.reshape(m)
            half //= 2
        size *= 2
    return pos[:n]


def permutation(key: jax.Array, n: int) -> jax.Array:
    """i32[n], bit for bit ``jax.random.permutation(key, n)`` (a static int ``n``)."""
    if rounds(n) != 1:  # n = 1, or beyond 1625: JAX's own
        return jax.random.permutation(key, n)
    _, subkey = jax.random.split(key)  # JAX's one round: split, 32 random bits per element
    return sort_by_key(jax.random.bits(subkey, (n,), jnp.uint32))
