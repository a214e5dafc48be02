"""The ``maze`` family on device: a randomized depth-first-search (recursive backtracker) maze.

The JAX twin of ``gridnav.world.families._maze``, with the same layout rules: passage cells at
even ``(x, y)``, walls between them, a DFS spanning tree of the lattice from ``(0, 0)`` whose
every step picks uniformly among the unvisited lattice neighbours (in up, right, down, left
order), and on an even side the extra line of one-cell dead ends. The stack lives in a fixed
array and the walk runs a fixed ``2 * cells - 1`` iterations (each lattice cell is pushed once
and popped once), so the program has static shapes whatever the map's size.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_STEPS = jnp.array([(0, 1), (1, 0), (0, -1), (-1, 0)], jnp.int32)  # (di, dj), Action order


def carve(key, cols, rows, canvas: int):
    """bool[canvas, canvas] walls (True) of a DFS maze on the ``cols x rows`` lattice, lattice
    cell ``(i, j)`` at canvas cell ``(2 i, 2 j)``; everything off the carved tree is wall."""
    side = (canvas + 1) // 2  # the largest lattice the canvas holds
    cells = side * side
    ii, jj = jnp.meshgrid(jnp.arange(side), jnp.arange(side))  # [j, i]
    # Lattice cells outside this maze count as visited, so the walk never enters them.
    visited = ((ii >= cols) | (jj >= rows)).at[0, 0].set(True)
    walls = jnp.ones((canvas, canvas), bool).at[0, 0].set(False)
    stack = jnp.zeros(cells, jnp.int32)
    draws = jax.random.uniform(key, (2 * cells,))

    def body(k, carry):
        visited, walls, stack, top = carry
        cell = stack[jnp.maximum(top - 1, 0)]
        i, j = cell % side, cell // side
        ni, nj = i + _STEPS[:, 0], j + _STEPS[:, 1]
        inside = (ni >= 0) & (ni < side) & (nj >= 0) & (nj < side)
        open_ = inside & ~visited[jnp.clip(nj, 0, side - 1), jnp.clip(ni, 0, side - 1)]
        options = open_.sum()
        # the r-th open option in step order, r uniform in [0, options)
        r = jnp.minimum((draws[k] * options).astype(jnp.int32), jnp.maximum(options - 1, 0))
        pick = jnp.argmax(open_ & (jnp.cumsum(open_) == r + 1))
        go = (top > 0) & (options > 0)
        gi, gj = ni[pick], nj[pick]
        visited = visited.at[gj, gi].set(visited[gj, gi] | go)
        wy, wx = j + gj, i + gi  # the wall cell between the two lattice cells
        walls = walls.at[wy, wx].set(walls[wy, wx] & ~go)
        walls = walls.at[2 * gj, 2 * gi].set(walls[2 * gj, 2 * gi] & ~go)
        stack = stack.at[top].set(jnp.where(go, gj * side + gi, stack[top]))
        top = jnp.where(go, top + 1, jnp.where(top > 0, top - 1, 0))
        return visited, walls, stack, top

    carry = (visited, walls, stack, jnp.int32(1))
    return jax.lax.fori_loop(0, 2 * cells - 1, body, carry)[1]


def maze_layout(key, width, height, canvas: int):
    """``(obstacles bool[canvas, canvas], start, goal, solvable)`` of a ``width x height`` maze
    (solvable by construction: the free cells form a tree holding both corners)."""
    cols, rows = (width + 1) // 2, (height + 1) // 2
    walls = carve(key, cols, rows, canvas)
    ys, xs = jnp.mgrid[0:canvas, 0:canvas]
    lattice = (xs < 2 * cols - 1) & (ys < 2 * rows - 1)
    obstacles = jnp.where(lattice, walls, True)
    even_w, even_h = width % 2 == 0, height % 2 == 0
    # An even side: its extra line's cells beside a passage are one-cell dead ends.
    column = even_w & (xs == width - 1) & (ys < 2 * rows - 1) & (ys % 2 == 0)
    row = even_h & (ys == height - 1) & (xs < 2 * cols - 1) & (xs % 2 == 0)
    obstacles = obstacles & ~column & ~row
    both = even_w & even_h
    corner = (xs == width - 1) & (ys == height - 1)
    beside = (xs == width - 2) & (ys == height - 1)
    obstacles = jnp.where(both & corner, False, jnp.where(both & beside, True, obstacles))
    obstacles = obstacles | (xs >= width) | (ys >= height)
    start = jnp.zeros(2, jnp.int32)
    goal = jnp.stack([width - 1, height - 1]).astype(jnp.int32)
    return obstacles, start, goal, jnp.array(True)
