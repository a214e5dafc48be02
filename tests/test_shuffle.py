"""The sorting-network shuffle gives JAX's permutations bit for bit (gridnav/agents/shuffle.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gridnav.agents.shuffle import permutation, rounds, sort_by_key


@pytest.mark.slow
@pytest.mark.parametrize("n", [1, 2, 3, 5, 64, 100, 128, 1625, 1626])
def test_permutation_is_jax_permutation_bit_for_bit(n):
    keys = jax.random.split(jax.random.key(7), 300)
    ours = jax.jit(jax.vmap(lambda k: permutation(k, n)))(keys)
    theirs = jax.vmap(lambda k: jax.random.permutation(k, n))(keys)
    assert ours.dtype == theirs.dtype
    np.testing.assert_array_equal(ours, theirs)


def test_rounds_follow_jax_rule():
    assert [rounds(n) for n in (1, 2, 1625, 1626)] == [0, 1, 1, 2]


@pytest.mark.slow
@pytest.mark.parametrize("n", [7, 64, 128])
def test_ties_keep_their_order_as_a_stable_sort_does(n):
    rng = np.random.default_rng(0)
    for high in (1, 3, 2**32):  # all equal, many ties, the extremes of uint32
        keys = rng.integers(0, high, size=(200, n), dtype=np.uint64).astype(np.uint32)
        keys[:, 0] = np.uint32(2**32 - 1)  # the padding's key among the real ones
        keys = jnp.asarray(keys)
        positions = jnp.broadcast_to(jnp.arange(n, dtype=jnp.int32), keys.shape)
        _, stable = jax.lax.sort_key_val(keys, positions)
        np.testing.assert_array_equal(jax.jit(jax.vmap(sort_by_key))(keys), stable)


def test_one_key_sorts_to_itself():
    np.testing.assert_array_equal(sort_by_key(jnp.zeros(1, jnp.uint32)), [0])
