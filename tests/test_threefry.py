"""The written-out threefry lowering (gridnav.world.threefry): in effect, and the same bits."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gridnav.world import threefry
from gridnav.world.env import GridNavEnv  # importing the env registers the lowering


def _draws():
    """Random numbers through every path the learners take: split, fold_in, bits, normal,
    categorical, permutation, vmapped over keys as the runner does, and a PPO and a DQN init."""
    from gridnav.agents.dqn import DQN
    from gridnav.agents.ppo import PPO
    from gridnav.world.env import WorldConfig
    from gridnav.world.mapfiles import load_map

    def one(key):
        a, b = jax.random.split(key)
        c = jax.random.fold_in(b, 7)
        return (
            jax.random.key_data(jax.random.split(a, 3)),
            jax.random.bits(c, (5,), jnp.uint32),
            jax.random.normal(a, (4, 3)),
            jax.random.categorical(b, jnp.log(jnp.array([0.1, 0.2, 0.3, 0.4]))),
            jax.random.permutation(c, 16),
        )

    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.key(3), i))(jnp.arange(6))
    grid = load_map("paper")
    env = GridNavEnv.for_map(grid)
    params = env.make_params(grid, WorldConfig())
    inits = [
        jax.jit(jax.vmap(learner.init, in_axes=(0, None, None)), static_argnums=2)(
            keys, params, 3
        ).params
        for learner in (PPO(env), DQN(env))
    ]
    leaves = jax.tree.leaves((jax.jit(jax.vmap(one))(keys), inits))
    return [np.asarray(x) for x in leaves]


def test_the_lowering_is_written_out_on_this_jax():
    assert threefry.UNROLLED  # a JAX where this fails needs gridnav.world.threefry updated
    text = jax.jit(lambda k: jax.random.bits(k, (8,), jnp.uint32)).lower(jax.random.key(0))
    assert "while" not in text.as_text()
    assert threefry.unroll_on_cpu()  # a second call changes nothing


@pytest.mark.slow
def test_written_out_and_loop_give_the_same_bits():
    unrolled = _draws()
    try:
        threefry.roll_on_cpu()
        jax.clear_caches()  # lower again, with the loop
        text = jax.jit(lambda k: jax.random.bits(k, (8,), jnp.uint32)).lower(jax.random.key(0))
        assert "while" in text.as_text()
        rolled = _draws()
    finally:
        threefry.unroll_on_cpu()
        jax.clear_caches()
    assert len(rolled) == len(unrolled)
    for got, want in zip(unrolled, rolled, strict=True):
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("missing", ["_threefry2x32_lowering", "threefry2x32_p"])
def test_a_jax_without_the_private_names_is_left_as_it_is(monkeypatch, missing):
    module = threefry._implementation()
    monkeypatch.setattr(threefry, "UNROLLED", False)
    monkeypatch.delattr(module, missing)
    assert threefry.unroll_on_cpu() is False
    assert threefry.UNROLLED is False
