"""Map-free exploration aids: a count-based novelty bonus from the robot's own odometry.

The robot knows which cell it is in (the position is part of every observation), so it can count
how often it has entered each cell in this experiment: ``n(c)``. A learner with
``count_bonus = b > 0`` adds ``b / sqrt(n(c'))`` to the reward of every step that ends in ``c'``
(after counting it), as in count-based exploration (Strehl & Littman 2008; Bellemare et al.
2016). It uses no map: only positions the robot itself has been at. The bonus shrinks as cells
are revisited, so late in training the learner optimises the world's reward again; episode
records and evaluations always report the world's reward alone.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def empty_counts(height: int, width: int) -> jax.Array:
    """i32[H, W] of zeros: no cell entered yet."""
    return jnp.zeros((height, width), jnp.int32)


def count_and_bonus(counts: jax.Array, position: jax.Array, coef: float):
    """Count one entry into ``position`` (x, y) and return ``(counts, coef / sqrt(n))``.

    ``n`` is the new count of the cell (>= 1), so the first entry earns ``coef``.
    """
    counts = counts.at[position[1], position[0]].add(1)
    n = counts[position[1], position[0]].astype(jnp.float32)
    return counts, coef * jax.lax.rsqrt(n)


def with_count_bonus(reward, counts, position, coef: float):
    """``(learned reward, counts)`` of a step that ends in ``position``: with ``coef > 0`` the
    entry is counted and its bonus added to ``reward``; otherwise both come back unchanged
    (``counts`` is then None: the learner keeps none)."""
    if not coef > 0:
        return reward, counts
    counts, bonus = count_and_bonus(counts, position, coef)
    return reward + bonus, counts
