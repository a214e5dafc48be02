"""The ``random`` family on device: scattered obstacles, redrawn until the corners connect.

The JAX twin of ``gridnav.world.families._random``: exactly ``round(density * (W * H - 2))``
obstacles on the map's cells other than start ``(0, 0)`` and goal ``(W - 1, H - 1)``, each such
set equally likely, redrawn until the goal is 4-connected to the start.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from gridnav.world.planners import distance_field

# Draws before giving up on one map. At density 0.4 a 10x10 layout connects about 1 draw in 9,
# so 200 draws fail with probability below 1e-9; a map that still fails is flagged unsolvable
# (``MapBatch.solvable``) rather than hanging the compiled program.
RANDOM_TRIES = 200


def scatter(key, width, height, density, canvas: int):
    """One draw: bool[canvas, canvas] obstacles (True outside the ``width x height`` map too)."""
    ys, xs = jnp.mgrid[0:canvas, 0:canvas]
    inside = (xs < width) & (ys < height)
    corner = ((xs == 0) & (ys == 0)) | ((xs == width - 1) & (ys == height - 1))
    candidate = inside & ~corner
    count = jnp.round(density * (width * height - 2)).astype(jnp.int32)
    # The `count` candidates with the smallest uniform keys: a uniformly random subset.
    u = jnp.where(candidate, jax.random.uniform(key, (canvas, canvas)), 2.0)
    order = jnp.argsort(u.reshape(-1))
    rank = jnp.zeros(canvas * canvas, jnp.int32).at[order].set(jnp.arange(canvas * canvas))
    chosen = (rank.reshape(canvas, canvas) < count) & candidate
    return chosen | ~inside


def random_layout(key, width, height, density, canvas: int):
    """``(obstacles bool[canvas, canvas], start i32[2], goal i32[2], solvable bool[])``."""
    start = jnp.zeros(2, jnp.int32)
    goal = jnp.stack([width - 1, height - 1]).astype(jnp.int32)

    def connected(obstacles):
        return distance_field(obstacles, goal, 4)[0, 0] >= 0

    def again(carry):
        _, tries, ok, _ = carry
        return ~ok & (tries < RANDOM_TRIES)

    def draw(carry):
        key, tries, _, _ = carry
        key, sub = jax.random.split(key)
        obstacles = scatter(sub, width, height, density, canvas)
        return key, tries + 1, connected(obstacles), obstacles

    empty = jnp.zeros((canvas, canvas), bool)
    _, _, ok, obstacles = jax.lax.while_loop(again, draw, (key, 0, jnp.array(False), empty))
    return obstacles, start, goal, ok
