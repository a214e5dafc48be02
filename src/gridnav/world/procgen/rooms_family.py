"""The ``rooms`` family on device: rooms behind one-cell walls, a door on a random spanning tree.

The JAX twin of ``gridnav.world.families._rooms`` at its default room count ``max(2, (side +
1) // 7)`` per axis: room interiors of nearly equal widths (the wider ones first), one door per
wall of a uniformly ordered Kruskal spanning tree of the room adjacency graph, each door at a
uniform cell of its wall, plus ``extra`` (a fraction) of the other walls' doors.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def room_count(side):
    """The family's default number of rooms along an axis of ``side`` cells."""
    return jnp.maximum(2, (side + 1) // 7)


def _spans(extent, count, most: int):
    """``(first i32[most], last i32[most])`` of the ``count`` rooms along one axis (entries at
    and past ``count`` are meaningless): widths differ by at most one, wider ones first."""
    base, wider = (extent - (count - 1)) // count, (extent - (count - 1)) % count
    k = jnp.arange(most)
    first = k * (base + 1) + jnp.minimum(k, wider)
    last = first + base + (k < wider) - 1
    return first, last


def rooms_layout(key, width, height, extra, canvas: int):
    """``(obstacles bool[canvas, canvas], start, goal, solvable)``; ``extra`` f32[] in [0, 1]."""
    most = max(2, (canvas + 1) // 7)
    nx, ny = room_count(width), room_count(height)
    x_first, x_last = _spans(width, nx, most)
    y_first, y_last = _spans(height, ny, most)
    ys, xs = jnp.mgrid[0:canvas, 0:canvas]
    k = jnp.arange(most)
    wall_x = jnp.where(k < nx - 1, x_last + 1, -1)  # the wall column right of room k
    wall_y = jnp.where(k < ny - 1, y_last + 1, -1)
    obstacles = (xs[..., None] == wall_x).any(-1) | (ys[..., None] == wall_y).any(-1)

    # Every possible wall between adjacent rooms: (room a, room b, door x, door y, in use).
    k_door, k_order, k_extra = jax.random.split(key, 3)
    u = jax.random.uniform(k_door, (most, most, 2))
    edges = []
    for j in range(most):
        for i in range(most):
            if i + 1 < most:  # wall column right of room (i, j)
                dy = y_first[j] + (u[j, i, 0] * (y_last[j] - y_first[j] + 1)).astype(jnp.int32)
                used = (i + 1 < nx) & (j < ny)
                edges.append((j * most + i, j * most + i + 1, wall_x[i], dy, used))
            if j + 1 < most:  # wall row above room (i, j)
                dx = x_first[i] + (u[j, i, 1] * (x_last[i] - x_first[i] + 1)).astype(jnp.int32)
                used = (i < nx) & (j + 1 < ny)
                edges.append((j * most + i, (j + 1) * most + i, dx, wall_y[j], used))
    a, b, door_x, door_y, used = (jnp.stack(column) for column in zip(*edges, strict=True))

    # Kruskal over the walls in a uniform random order, components as labels.
    order = jax.random.permutation(k_order, len(edges))

    def join(n, carry):
        label, tree = carry
        e = order[n]
        la, lb = label[a[e]], label[b[e]]
        take = used[e] & (la != lb)
        label = jnp.where(take & (label == la), lb, label)
        return label, tree.at[e].set(take)

    label0 = jnp.arange(most * most)
    _, tree = jax.lax.fori_loop(0, len(edges), join, (label0, jnp.zeros(len(edges), bool)))

    # `extra` of the remaining walls get a door too: the first round(extra * n) in a random order.
    others = used & ~tree
    score = jnp.where(others, jax.random.uniform(k_extra, (len(edges),)), 2.0)
    rank = jnp.argsort(jnp.argsort(score))
    opened = tree | (others & (rank < jnp.round(extra * others.sum())))
    door = opened[:, None, None] & (xs == door_x[:, None, None]) & (ys == door_y[:, None, None])
    obstacles = (obstacles & ~door.any(0)) | (xs >= width) | (ys >= height)
    start = jnp.zeros(2, jnp.int32)
    goal = jnp.stack([width - 1, height - 1]).astype(jnp.int32)
    return obstacles, start, goal, jnp.array(True)
