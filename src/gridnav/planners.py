"""Classic planners. Every path is a list of cells ``(x, y)`` from start to goal inclusive,
the same form as a learner's greedy path.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from gridnav.actions import MOVES


def distance_field(obstacles: jax.Array, goal: jax.Array, connectivity: int = 4) -> jax.Array:
    """Moves from every cell to ``goal`` by breadth-first relaxation; -1 where unreachable.

    ``obstacles`` is bool[H, W] (indexed [y, x]), ``goal`` i32[2] (x, y); returns i32[H, W].
    Pure JAX and vmappable over maps: each sweep relaxes d(c) = min(d(c), 1 + min_n d(n)) over the
    legal moves (diagonals never cut a blocked corner) until nothing changes.
    """
    obstacles = jnp.asarray(obstacles, bool)
    h, w = obstacles.shape
    big = jnp.int32(h * w + 1)
    free = ~obstacles
    padded_free = jnp.pad(free, 1, constant_values=False)

    def shifted(a, dx, dy, fill):
        # b[y, x] = a[y + dy, x + dx], `fill` outside the grid.
        p = jnp.pad(a, 1, constant_values=fill)
        return p[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w]

    legal = []
    for dx, dy in MOVES[:connectivity]:
        dx, dy = int(dx), int(dy)
        ok = shifted(free, dx, dy, False)
        if dx and dy:  # no corner cutting: both orthogonal neighbours must be free
            ok = ok & shifted(free, dx, 0, False) & shifted(free, 0, dy, False)
        legal.append((dx, dy, ok))
    del padded_free

    dist0 = jnp.full((h, w), big, jnp.int32).at[goal[1], goal[0]].set(0)
    dist0 = jnp.where(free, dist0, big)

    def sweep(dist):
        best = dist
        for dx, dy, ok in legal:
            cand = jnp.where(ok, shifted(dist, dx, dy, big) + 1, big)
            best = jnp.minimum(best, cand)
        return jnp.where(free, best, big)

    def cond(carry):
        return carry[1]

    def body(carry):
        dist, _ = carry
        new = sweep(dist)
        return new, jnp.any(new != dist)

    dist, _ = jax.lax.while_loop(cond, body, (dist0, jnp.array(True)))
    return jnp.where(dist >= big, -1, dist)
