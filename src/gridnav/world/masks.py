"""Action masks from the robot's own sensing: the moves its neighbour sensors say are free.

A robot senses the occupancy of its 8 neighbour cells (walls count as occupied), exactly the
occupancy bits of the `local` observation. A move is allowed when its target cell is free and, for
a diagonal, both orthogonal neighbours it passes are free too (no corner cutting), the same rule
as :meth:`gridnav.world.env.GridNavEnv.step`. So an allowed move never collides and every move that
does not collide is allowed.

:func:`allowed_actions` computes the mask from the robot's position and the map, so it works for
every observation mode; :func:`allowed_from_occupancy` computes it from the 8 occupancy bits alone
(``obs[4:12]`` of the `local` observation) and gives the same mask. The helpers below it act on a
mask: a masked argmax, a uniform draw over the allowed moves and masked logits.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from gridnav.world.actions import MOVES, NEIGHBOURS

# A logit this low gets probability exactly 0 under softmax in float32, yet stays finite, so
# p * log p is 0 rather than NaN in an entropy.
MASKED_LOGIT = -1e9


def _neighbour_index(dx: int, dy: int) -> int:
    """Position of the offset (dx, dy) in ``NEIGHBOURS`` (the `local` observation's order)."""
    return int(np.flatnonzero(((dx, dy) == NEIGHBOURS).all(axis=1))[0])


# i32[8, 3]: for each Action, the neighbour index of its target cell and of the two cells a
# diagonal passes, (target x, own y) and (own x, target y); a straight move repeats its target.
_CELLS_OF_MOVE = np.array(
    [
        (
            _neighbour_index(dx, dy),
            _neighbour_index(dx, 0) if dx else _neighbour_index(dx, dy),
            _neighbour_index(0, dy) if dy else _neighbour_index(dx, dy),
        )
        for dx, dy in MOVES.tolist()
    ],
    dtype=np.int32,
)


def neighbour_occupancy(env, pos, obstacles) -> jax.Array:
    """bool[8]: which of the 8 neighbours (N, NE, E, SE, S, SW, W, NW) of ``pos`` i32[2] (x, y)
    are walls or obstacles of ``obstacles`` bool[H, W] ([y, x]).

    The same bits as ``obs[4:12]`` of the `local` observation, in any observation mode.
    """
    cells = pos + jnp.asarray(NEIGHBOURS)  # i32[8, 2], (x, y)
    x, y = cells[:, 0], cells[:, 1]
    inside = (x >= 0) & (x < env.width) & (y >= 0) & (y < env.height)
    xs = jnp.clip(x, 0, env.width - 1)
    ys = jnp.clip(y, 0, env.height - 1)
    return ~inside | obstacles[ys, xs]


def allowed_from_occupancy(occupied, connectivity: int) -> jax.Array:
    """bool[..., A] of the moves that 8 neighbour occupancy bits bool[..., 8] allow.

    A move is allowed iff its target neighbour is free and, for a diagonal, both orthogonal
    neighbours it passes are free; ``A = connectivity`` (4 or 8).
    """
    occupied = jnp.asarray(occupied, bool)
    cells = jnp.asarray(_CELLS_OF_MOVE[:connectivity])  # i32[A, 3]
    return ~jnp.any(occupied[..., cells], axis=-1)


def allowed_actions(env, obs, env_state, env_params) -> jax.Array:
    """bool[A]: the moves the robot's own sensing allows in ``env_state`` (never a collision).

    Computed from ``env_state.pos`` and ``env_params.obstacles`` with the env's neighbour rule
    (walls occupied, no corner cutting), so it does not depend on the observation mode; it equals
    ``allowed_from_occupancy(obs[4:12], ...)`` for the `local` observation. ``obs`` is unused.
    """
    del obs
    return allowed_at(env, env_state.pos, env_params.obstacles)


def allowed_at(env, pos, obstacles) -> jax.Array:
    """bool[A]: the moves allowed at ``pos`` i32[2] on ``obstacles`` bool[H, W] (see above)."""
    return allowed_from_occupancy(neighbour_occupancy(env, pos, obstacles), env.connectivity)


def no_bumps(num_actions: int) -> jax.Array:
    """bool[A] of False: no move felt blocked yet (a new episode, or the robot just moved)."""
    return jnp.zeros(num_actions, bool)


def felt_blocked(felt, action, collided) -> jax.Array:
    """bool[A]: the moves felt blocked since the robot last moved, after it tried ``action``.

    A collision adds ``action`` to ``felt``; a move that went through clears it (a new cell).
    The robot feels a collision (it did not move), and in this deterministic world a move that
    collided collides again for as long as the robot stays where it is, facing the same way,
    which it does until a move goes through. It needs no sensing of the map.
    """
    hit = jnp.arange(felt.shape[-1]) == action
    return jnp.where(collided, felt | hit, False)


def not_felt(felt) -> jax.Array:
    """bool[A]: the moves a learner with ``bump_escape`` may try, those not ``felt`` blocked
    (all of them in the impossible case that every move was felt blocked)."""
    return ~felt | felt.all()


def masked_argmax(values, allowed) -> jax.Array:
    """argmax of ``values`` f32[..., A] over the allowed entries of ``allowed`` bool[..., A].

    Where nothing is allowed it returns 0 (the plain argmax of an all-equal row).
    """
    return jnp.argmax(jnp.where(allowed, values, -jnp.inf), axis=-1)


def random_allowed(bits, allowed) -> jax.Array:
    """A uniform draw from the allowed actions, from ``bits`` u32[] random bits.

    The ``k``-th allowed action with ``k = bits mod (number allowed)`` (bias below 8 / 2**32);
    action 0 where nothing is allowed.
    """
    count = jnp.maximum(allowed.sum(), 1).astype(jnp.uint32)
    k = (bits % count).astype(jnp.int32)
    return jnp.argmax(jnp.cumsum(allowed) > k)


def mask_logits(logits, allowed) -> jax.Array:
    """``logits`` with the disallowed entries set to ``MASKED_LOGIT`` (probability 0)."""
    return jnp.where(allowed, logits, MASKED_LOGIT)
