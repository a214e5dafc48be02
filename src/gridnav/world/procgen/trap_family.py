"""The ``trap`` family on device: a U-shaped wall opening towards the start.

The JAX twin of ``gridnav.world.families._trap`` (see ``trap_box`` there for the ranges): with
``row = H // 2``, ``depth = max(2, W // 5)`` and ``spread = max(1, H // 5)``, the U's bottom
column, open end and two arms are drawn uniformly; start ``(0, row)``, goal ``(W - 1, row)``.
The U never touches the border, so the goal is always reachable around it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def trap_layout(key, width, height, canvas: int):
    """``(obstacles bool[canvas, canvas], start, goal, solvable)``."""
    row = height // 2
    depth, spread = jnp.maximum(2, width // 5), jnp.maximum(1, height // 5)
    k1, k2, k3, k4 = jax.random.split(key, 4)
    x_bottom = jax.random.randint(k1, (), jnp.maximum(3, width // 2), width - 1)
    x_open = jax.random.randint(k2, (), 1, x_bottom - depth + 1)
    y_low = jax.random.randint(k3, (), 1, row - spread + 1)
    y_high = jax.random.randint(k4, (), row + spread, height - 1)
    ys, xs = jnp.mgrid[0:canvas, 0:canvas]
    arms = ((ys == y_low) | (ys == y_high)) & (xs >= x_open) & (xs <= x_bottom)
    bottom = (xs == x_bottom) & (ys >= y_low) & (ys <= y_high)
    obstacles = arms | bottom | (xs >= width) | (ys >= height)
    start = jnp.stack([0, row]).astype(jnp.int32)
    goal = jnp.stack([width - 1, row]).astype(jnp.int32)
    return obstacles, start, goal, jnp.array(True)
