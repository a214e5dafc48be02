"""The networks' dense layer: its weight gradient contracts a transposed copy of the inputs.

XLA's CPU backend runs autodiff's batched weight gradient (a contraction over the batch rows,
the middle axis once experiments are vmapped) through a slow general contraction; the layer
transposes first. The gradient then differs from autodiff's in float summation order only,
which an experiment amplifies over thousands of updates, so the learners' results cannot be
identical to the plain layer's bit for bit: the test here checks them statistically over 100
experiments instead, as benchmarks/train_speed.py measures the speed.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gridnav.agents import networks
from gridnav.agents.dqn import DQN, DQNConfig
from gridnav.agents.networks import dense, mlp_apply, mlp_init
from gridnav.agents.ppo import PPO, PPOConfig
from gridnav.experiments.runner import train
from gridnav.world.env import GridNavEnv, WorldConfig
from gridnav.world.maps import generate_map


def _plain_mlp(params, x):
    for layer in params[:-1]:
        x = jax.nn.relu(x @ layer["w"] + layer["b"])
    return x @ params[-1]["w"] + params[-1]["b"]


@pytest.mark.slow
def test_dense_is_a_matmul_forward_and_its_gradients_match_autodiff():
    keys = jax.random.split(jax.random.key(0), 7)
    params = jax.vmap(lambda k: mlp_init(k, (12, 32, 32, 4)))(keys)
    x = jax.random.normal(jax.random.key(1), (7, 32, 12))
    target = jax.random.normal(jax.random.key(2), (7, 32, 4))

    def loss(apply):
        return jax.vmap(lambda p, x, t: ((apply(p, x) - t) ** 2).mean())

    np.testing.assert_array_equal(
        jax.jit(jax.vmap(mlp_apply))(params, x), jax.jit(jax.vmap(_plain_mlp))(params, x)
    )
    ours = jax.jit(jax.grad(lambda p: loss(mlp_apply)(p, x, target).sum()))(params)
    plain = jax.jit(jax.grad(lambda p: loss(_plain_mlp)(p, x, target).sum()))(params)
    for a, b in zip(jax.tree.leaves(ours), jax.tree.leaves(plain), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    # the input's gradient too (the dueling head's trunk and PPO's shared input need it)
    gx = jax.grad(lambda x: (dense(x, params[0]["w"][0]) ** 2).sum())(x[0])
    np.testing.assert_allclose(gx, jax.grad(lambda x: ((x @ params[0]["w"][0]) ** 2).sum())(x[0]))
    # inputs with more than one leading axis: the weight gradient sums over all of them
    w0 = params[0]["w"][0]
    gw = jax.grad(lambda w: (dense(x[:2], w) ** 2).sum())(w0)
    want = jax.grad(lambda w: ((x[:2] @ w) ** 2).sum())(w0)
    # a float32 sum's rounding error scales with its largest terms, not with an element whose
    # terms cancel to near zero (how far it rounds depends on the host: on one
    # AVX-512 host such an element was off by 6e-5 of itself, 5e-8 of the largest term)
    np.testing.assert_allclose(gw, want, rtol=1e-5, atol=1e-6 * float(np.abs(want).max()))


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["dqn", "ppo"])
def test_learners_with_the_layer_agree_statistically_with_the_plain_matmul(algo, monkeypatch):
    grid = generate_map(3, 6, 6)
    env = GridNavEnv.for_map(grid)
    params = env.make_params(grid, WorldConfig())
    if algo == "dqn":
        make = lambda: DQN(env, DQNConfig(buffer_size=2000, learning_starts=64))  # noqa: E731
    else:
        make = lambda: PPO(env, PPOConfig(n_steps=64))  # noqa: E731
    ours = train(make(), params, 100, 25, seed=0)
    monkeypatch.setattr(networks, "dense", jnp.matmul)  # mlp_apply looks it up when traced
    plain = train(make(), params, 100, 25, seed=0)
    for name in ("collisions", "success", "lengths"):
        a = getattr(ours, name).sum(axis=1).astype(float)
        b = getattr(plain, name).sum(axis=1).astype(float)
        se = np.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
        assert abs(a.mean() - b.mean()) <= 3 * se + 1e-9, (name, a.mean(), b.mean(), se)
    assert abs(ours.eval_success.mean() - plain.eval_success.mean()) <= 0.15
