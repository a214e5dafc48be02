"""Small multilayer perceptrons in plain JAX: parameters are a list of ``{"w", "b"}`` dicts.

Weights use a scaled normal init (He for hidden layers), never an orthogonal one: a batched QR
inside a vmap over 100 experiments deadlocked XLA's CPU thread pool (jax 0.4, 2 CPU cores).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def mlp_init(key, sizes: tuple[int, ...], last_scale: float = 1.0) -> list[dict]:
    """Parameters for an MLP with layer widths ``sizes`` (input first, output last)."""
    params = []
    keys = jax.random.split(key, len(sizes) - 1)
    for i, (k, m, n) in enumerate(zip(keys, sizes[:-1], sizes[1:], strict=True)):
        last = i == len(sizes) - 2
        scale = (1.0 / m) ** 0.5 * last_scale if last else (2.0 / m) ** 0.5
        params.append(
            {"w": jax.random.normal(k, (m, n), jnp.float32) * scale, "b": jnp.zeros(n, jnp.float32)}
        )
    return params


def mlp_apply(params: list[dict], x: jax.Array) -> jax.Array:
    """``x``: f32[..., in] -> f32[..., out]; ReLU between layers, linear output."""
    for layer in params[:-1]:
        x = jax.nn.relu(x @ layer["w"] + layer["b"])
    return x @ params[-1]["w"] + params[-1]["b"]


def count_macs(sizes: tuple[int, ...]) -> int:
    """Multiply-accumulates of one forward pass for one input."""
    return sum(m * n for m, n in zip(sizes[:-1], sizes[1:], strict=True))
