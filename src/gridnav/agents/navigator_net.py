"""The navigator's actor-critic network: a small CNN over the belief window and an MLP head.

``params`` is a plain dict of arrays (a pytree), so it saves to an ``.npz`` leaf by leaf and
exports to ONNX without a framework. Input: one observation of
:class:`~gridnav.world.navworld.NavWorld` (the window's channels flattened, then the extras).

    window f32[4, S, S] -> conv 3x3 (c1, stride 1, SAME) -> ReLU
                        -> conv 3x3 (c2, stride 2, SAME) -> ReLU -> flatten
    concat extras       -> dense (hidden) -> ReLU -> policy logits f32[4], value f32[]
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

CHANNELS_IN = 4


def conv_out(side: int) -> int:
    """Side of the second conv's output (stride 2, SAME padding)."""
    return math.ceil(side / 2)


def init(key, window: int, extras: int, conv=(16, 32), hidden: int = 128) -> dict:
    """He-normal weights, zero biases; the policy head scaled by 0.01 (near-uniform start)."""
    c1, c2 = conv
    flat = conv_out(window) ** 2 * c2 + extras
    shapes = {
        "conv1": (3, 3, CHANNELS_IN, c1),
        "conv2": (3, 3, c1, c2),
        "dense": (flat, hidden),
        "policy": (hidden, 4),
        "value": (hidden, 1),
    }
    fan_in = {"conv1": 9 * CHANNELS_IN, "conv2": 9 * c1, "dense": flat, "policy": hidden}
    fan_in["value"] = hidden
    scale = {"policy": 0.01, "value": 1.0}
    keys = jax.random.split(key, len(shapes))
    params = {}
    for k, (name, shape) in zip(keys, shapes.items(), strict=True):
        gain = scale.get(name, math.sqrt(2.0))
        w = jax.random.normal(k, shape, jnp.float32) * (gain / math.sqrt(fan_in[name]))
        params[name] = {"w": w, "b": jnp.zeros(shape[-1], jnp.float32)}
    return params


def _conv(x, layer, stride: int):
    """3x3 SAME convolution of ``x`` f32[B, S, S, C] as one matmul over its 3x3 patches.

    XLA's CPU convolution ran the weight gradient below one GFLOP/s here (a PPO minibatch of
    4,096 windows took 24 s); patches gathered by static slices and a dense matmul run at the
    matmul's rate, forward and backward, with the same values up to summation order."""
    side = x.shape[1]
    padded = jnp.pad(x, ((0, 0), (1, 1), (1, 1), (0, 0)))
    out = -(-side // stride)
    span = stride * (out - 1) + 1
    patches = jnp.concatenate(
        [
            padded[:, dy : dy + span : stride, dx : dx + span : stride]
            for dy in range(3)
            for dx in range(3)
        ],
        axis=-1,
    )
    w = layer["w"].reshape(-1, layer["w"].shape[-1])  # HWIO -> (3 * 3 * I, O), rows dy, dx, i
    return jax.nn.relu(patches @ w + layer["b"])


def apply(params: dict, obs, window: int):
    """``(logits f32[..., 4], value f32[...])`` for observations ``obs`` f32[..., D]."""
    lead = obs.shape[:-1]
    obs = obs.reshape(-1, obs.shape[-1])
    n = CHANNELS_IN * window * window
    image = obs[:, :n].reshape(-1, CHANNELS_IN, window, window).transpose(0, 2, 3, 1)
    x = _conv(_conv(image, params["conv1"], 1), params["conv2"], 2)
    x = jnp.concatenate([x.reshape(x.shape[0], -1), obs[:, n:]], axis=-1)
    x = jax.nn.relu(x @ params["dense"]["w"] + params["dense"]["b"])
    logits = x @ params["policy"]["w"] + params["policy"]["b"]
    value = (x @ params["value"]["w"] + params["value"]["b"])[:, 0]
    return logits.reshape(*lead, 4), value.reshape(lead)


def count_macs(window: int, extras: int, conv=(16, 32), hidden: int = 128) -> int:
    """Multiply-accumulates of one forward pass for one observation."""
    c1, c2 = conv
    out = conv_out(window)
    flat = out * out * c2 + extras
    return window**2 * 9 * CHANNELS_IN * c1 + out**2 * 9 * c1 * c2 + flat * hidden + hidden * 5
