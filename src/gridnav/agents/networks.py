"""Small multilayer perceptrons in plain JAX: parameters are a list of ``{"w", "b"}`` dicts.

Weights use a scaled normal init (He for hidden layers), never an orthogonal one: a batched QR
inside a vmap over 100 experiments deadlocked XLA's CPU thread pool (jax 0.4, 2 CPU cores).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def mlp_init(key, sizes: tuple[int, ...], last_scale: float = 1.0) -> list[dict]:
    """Parameters for an MLP with layer widths ``sizes`` (input first, output last)."""
    return mlp_inits(key, [(sizes, last_scale)])[0]


def mlp_inits(key, nets: list[tuple[tuple[int, ...], float]]) -> list[list[dict]]:
    """Parameters for several MLPs, ``nets`` = ``[(sizes, last_scale), ...]``: the same numbers
    as ``mlp_init`` on each of ``jax.random.split(key, len(nets))`` (one net: ``key`` itself).

    One normal sampler draws every layer of every net, each layer's weights the first m * n
    draws of its own key, scaled inside the sampler: bit for bit what a scaled draw per layer
    gives (threefry is partitionable, so draw i depends on i alone, and XLA folds the scale into
    the sampler either way), but XLA compiles one sampler, not one per layer (about 0.6 s each
    on this CPU; tests/test_learners.py checks the bits). Where threefry is not partitionable
    (``jax_threefry_partitionable`` off, the default before JAX 0.5) a draw depends on how many
    are drawn, so each layer gets its own sampler there, as before."""
    net_keys = [key] if len(nets) == 1 else list(jax.random.split(key, len(nets)))
    layers = [len(sizes) - 1 for sizes, _ in nets]
    if len(set(layers)) == 1:  # nets of one depth: one split for all of them
        keys = jax.vmap(lambda k: jax.random.split(k, layers[0]))(jnp.stack(net_keys))
        keys = keys.reshape(-1, *keys.shape[2:])
    else:
        split = [jax.random.split(k, n) for k, n in zip(net_keys, layers, strict=True)]
        keys = jnp.concatenate(split)
    shapes, scales = [], []
    for sizes, last_scale in nets:
        pairs = list(zip(sizes[:-1], sizes[1:], strict=True))
        shapes += pairs
        scales += [(2.0 / m) ** 0.5 for m, _ in pairs[:-1]]
        scales.append((1.0 / pairs[-1][0]) ** 0.5 * last_scale)
    if jax.config.jax_threefry_partitionable:
        longest = max(m * n for m, n in shapes)
        draws = jax.vmap(lambda k, scale: jax.random.normal(k, (longest,), jnp.float32) * scale)(
            keys, jnp.asarray(scales, jnp.float32)
        )
        weights = [draws[i, : m * n].reshape(m, n) for i, (m, n) in enumerate(shapes)]
    else:
        weights = [
            jax.random.normal(k, shape, jnp.float32) * scale
            for k, shape, scale in zip(keys, shapes, scales, strict=True)
        ]
    params = [
        {"w": w, "b": jnp.zeros(n, jnp.float32)} for w, (_, n) in zip(weights, shapes, strict=True)
    ]
    out, first = [], 0
    for n in layers:
        out.append(params[first : first + n])
        first += n
    return out


def uniform_mlp_init(key, sizes: tuple[int, ...]) -> list[dict]:
    """Parameters for an MLP drawn as PyTorch's ``nn.Linear`` draws its own: weights and biases
    uniform in +-1/sqrt(fan_in). It stands for Stable-Baselines3's networks where gridnav's
    learner is set beside them (``DQNConfig.init``); a ReLU layer's weights come out at about
    0.4 times the He init's standard deviation."""
    pairs = list(zip(sizes[:-1], sizes[1:], strict=True))
    keys = jax.random.split(key, 2 * len(pairs))
    params = []
    for i, (m, n) in enumerate(pairs):
        bound = 1.0 / m**0.5
        params.append(
            {
                "w": jax.random.uniform(keys[2 * i], (m, n), jnp.float32, -bound, bound),
                "b": jax.random.uniform(keys[2 * i + 1], (n,), jnp.float32, -bound, bound),
            }
        )
    return params


@jax.custom_vjp
def dense(x: jax.Array, w: jax.Array) -> jax.Array:
    """``x @ w`` whose weight gradient contracts a transposed copy of ``x``.

    Autodiff's weight gradient ``x.T @ g`` contracts the batch rows, which are ``x``'s middle
    axis once the learners vmap over experiments; XLA's CPU backend runs such a batched dot
    through a slow general contraction. Transposing ``x`` first (behind an optimization
    barrier, so XLA does not fold the transpose back into the dot) makes it a plain batched
    matmul. The values are the same up to float summation order."""
    return x @ w


def _dense_fwd(x, w):
    return x @ w, (x, w)


def _dense_bwd(res, g):
    x, w = res
    # rows over every leading axis, so an x of any rank gets a weight gradient of w's shape
    rows, grads = x.reshape(-1, x.shape[-1]), g.reshape(-1, g.shape[-1])
    xt = jax.lax.optimization_barrier(rows.T)
    return g @ jnp.swapaxes(w, -1, -2), xt @ grads


dense.defvjp(_dense_fwd, _dense_bwd)


def mlp_apply(params: list[dict], x: jax.Array) -> jax.Array:
    """``x``: f32[..., in] -> f32[..., out]; ReLU between layers, linear output."""
    for layer in params[:-1]:
        x = jax.nn.relu(dense(x, layer["w"]) + layer["b"])
    return dense(x, params[-1]["w"]) + params[-1]["b"]


def count_macs(sizes: tuple[int, ...]) -> int:
    """Multiply-accumulates of one forward pass for one input."""
    return sum(m * n for m, n in zip(sizes[:-1], sizes[1:], strict=True))
