"""Maps drawn inside the compiled program: every family of :mod:`gridnav.world.families`, at
any size from 8x8 to 32x32, on a fixed square canvas so that maps of all sizes share one shape.

A map of ``width x height`` cells sits at the canvas's lower-left corner; the cells outside it
are obstacles, so a move off the map is a collision as on a map of its own size. Each map is a
pure function of its family, its size, its layout parameters and one integer **seed**
(``map_key(seed)``): the same seed always gives the same map. Training draws seeds below
:data:`HELD_OUT_BASE` and held-out evaluation uses seeds from it up (:func:`held_out_seeds`), so
no held-out map can ever be a training map. The NumPy generators in ``gridnav.world.families``
stay the reference; ``tests/test_procgen.py`` checks that both draw from the same distribution.

Start and goal: ``placement="family"`` keeps each family's own (lower-left to upper-right; the
trap's on its middle row), as the NumPy reference does; ``placement="random"`` draws both
uniformly among the cells connected to the family's start, the goal at least a quarter of the
map's width plus height away (in moves) where such a cell exists. Every map carries its
shortest-path length (``optimal``, -1 if unsolvable): a metric of the evaluation (SPL), never
shown to a learner.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from gridnav.world.planners import distance_field
from gridnav.world.procgen.maze_family import maze_layout
from gridnav.world.procgen.random_family import random_layout
from gridnav.world.procgen.rooms_family import rooms_layout
from gridnav.world.procgen.trap_family import trap_layout
from gridnav.world.procgen_spec import (  # noqa: F401  (re-exported)
    FAMILIES,
    MAX_SIZE,
    MIN_SIZE,
    PLACEMENTS,
    check_families,
    check_sizes,
)

HELD_OUT_BASE = 2**31
"""Seeds at and above this are held out: training draws only seeds below it."""
_ROOT = 0x6E6176  # "nav": the key every map seed is folded into


class MapBatch(NamedTuple):
    """Maps on a ``P x P`` canvas (leading axis: the map)."""

    obstacles: jax.Array  # bool[N, P, P], indexed [y, x]; True outside each map too
    size: jax.Array  # i32[N, 2], (width, height)
    start: jax.Array  # i32[N, 2], (x, y)
    goal: jax.Array  # i32[N, 2], (x, y)
    optimal: jax.Array  # i32[N], shortest-path moves from start to goal (-1: unsolvable)
    family: jax.Array  # i32[N], index into FAMILIES
    seed: jax.Array  # u32[N], the map's seed


def map_key(seed) -> jax.Array:
    """The PRNG key of map ``seed`` (an integer in [0, 2**32))."""
    return jax.random.fold_in(jax.random.key(_ROOT), jnp.asarray(seed, jnp.uint32))


def training_seeds(key, count: int) -> jax.Array:
    """u32[count] seeds below :data:`HELD_OUT_BASE`, drawn from ``key``."""
    return jax.random.bits(key, (count,), jnp.uint32) & jnp.uint32(HELD_OUT_BASE - 1)


def held_out_seeds(count: int, offset: int = 0) -> jax.Array:
    """u32[count]: the held-out seeds ``HELD_OUT_BASE + offset + i``, none a training seed."""
    if not 0 <= offset <= HELD_OUT_BASE - count:
        raise ValueError(f"offset: got {offset!r}, allowed 0 <= offset <= 2**31 - {count}")
    return jnp.uint32(HELD_OUT_BASE + offset) + jnp.arange(count, dtype=jnp.uint32)


def _layout(family: str, key, width, height, density, extra, canvas: int):
    if family == "random":
        return random_layout(key, width, height, density, canvas)
    if family == "maze":
        return maze_layout(key, width, height, canvas)
    if family == "rooms":
        return rooms_layout(key, width, height, extra, canvas)
    return trap_layout(key, width, height, canvas)


def _pick(key, mask):
    """A uniform cell (x, y) among ``mask`` bool[P, P] (any cell if the mask is empty)."""
    canvas = mask.shape[-1]
    g = jax.random.gumbel(key, mask.shape)
    flat = jnp.argmax(jnp.where(mask, g, -jnp.inf).reshape(-1))
    return jnp.stack([flat % canvas, flat // canvas]).astype(jnp.int32)


def _place(key, obstacles, start, goal, width, height):
    """Random start and goal among the cells connected to the family's start."""
    k1, k2 = jax.random.split(key)
    reach = distance_field(obstacles, start, 4) >= 0
    new_start = _pick(k1, reach)
    dist = distance_field(obstacles, new_start, 4)
    far = dist >= jnp.maximum(1, (width + height) // 4)
    new_goal = _pick(k2, jnp.where(far.any(), far, reach & (dist > 0)))
    return new_start, new_goal


def draw_one(
    seed, family: str, width, height, canvas: int, placement: str = "family", density=0.2, extra=0.0
) -> MapBatch:
    """Map ``seed`` of ``family`` (a static name) at ``width x height`` (traced ints), without
    the batch axis. ``density`` (random) and ``extra`` (rooms) are the family's parameters."""
    key = map_key(seed)
    k_layout, k_place = jax.random.split(key)
    width, height = jnp.asarray(width, jnp.int32), jnp.asarray(height, jnp.int32)
    obstacles, start, goal, ok = _layout(
        family,
        k_layout,
        width,
        height,
        jnp.asarray(density, jnp.float32),
        jnp.asarray(extra, jnp.float32),
        canvas,
    )
    if placement == "random":
        start, goal = _place(k_place, obstacles, start, goal, width, height)
    optimal = distance_field(obstacles, goal, 4)[start[1], start[0]]
    return MapBatch(
        obstacles=obstacles,
        size=jnp.stack([width, height]),
        start=start,
        goal=goal,
        optimal=jnp.where(ok, optimal, -1),
        family=jnp.int32(FAMILIES.index(family)),
        seed=jnp.asarray(seed, jnp.uint32),
    )


@functools.partial(jax.jit, static_argnames=("family", "canvas", "placement"))
def draw(
    seeds, family: str, sizes, canvas: int, placement: str = "family", density=0.2, extra=0.0
) -> MapBatch:
    """Maps ``seeds`` u32[N] of one ``family`` at ``sizes`` i32[N, 2] (jit-able; ``family``,
    ``canvas`` and ``placement`` static). ``density`` and ``extra``: scalars or f32[N]."""
    if placement not in PLACEMENTS:
        raise ValueError(f"placement: got {placement!r}, allowed one of {', '.join(PLACEMENTS)}")
    n = seeds.shape[0]
    density = jnp.broadcast_to(jnp.asarray(density, jnp.float32), (n,))
    extra = jnp.broadcast_to(jnp.asarray(extra, jnp.float32), (n,))

    def one(seed, size, d, e):
        return draw_one(seed, family, size[0], size[1], canvas, placement, d, e)

    return jax.vmap(one)(seeds, sizes, density, extra)


def concat(batches) -> MapBatch:
    """One batch of the maps of ``batches``, in order."""
    return jax.tree.map(lambda *xs: jnp.concatenate(xs), *batches)


def to_grid_map(batch: MapBatch, i: int):
    """Map ``i`` of ``batch`` as a host :class:`~gridnav.world.maps.GridMap` of its own size."""
    import numpy as np

    from gridnav.world.maps import GridMap

    w, h = (int(v) for v in np.asarray(batch.size[i]))
    obstacles = np.asarray(batch.obstacles[i])[:h, :w]
    family = FAMILIES[int(batch.family[i])]
    name = f"{family}-{w}x{h}-seed{int(batch.seed[i])}"
    start = tuple(int(v) for v in np.asarray(batch.start[i]))
    goal = tuple(int(v) for v in np.asarray(batch.goal[i]))
    return GridMap(obstacles, start, goal, 4, name)
