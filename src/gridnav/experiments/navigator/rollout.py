"""Greedy episodes of a navigator policy over a batch of maps, all in one compiled program."""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from gridnav.agents import navigator_net as net
from gridnav.world.navworld import NavWorld, make_params


class Episodes(NamedTuple):
    """One greedy episode per map (leading axis: the map)."""

    reached: jax.Array  # bool[N]
    steps: jax.Array  # i32[N], moves made (to the goal, or the limit)
    collisions: jax.Array  # i32[N]
    path: jax.Array | None  # i32[N, L + 1, 2], cells walked (the last one repeated after the end)


@functools.partial(jax.jit, static_argnames=("world", "length", "record"))
def greedy_episodes(world: NavWorld, params: dict, maps, limit, length: int, record=False):
    """Run ``params`` greedily on every map of ``maps`` (a MapBatch on ``world.canvas``) for at
    most ``limit`` i32[N] steps each (``length``, static, is the largest limit)."""
    env_params = make_params()

    def one(m, lim):
        obs, state = world.reset(m.obstacles, m.size, m.start, m.goal, m.optimal, lim)

        def body(carry, _):
            state, obs, done, steps, coll = carry
            logits, _ = net.apply(params, obs, world.window)
            o2, s2, _, term, trunc, info = world.step(state, jnp.argmax(logits), env_params)
            live = ~done
            state = jax.tree.map(lambda a, b: jnp.where(live, a, b), s2, state)
            obs = jnp.where(live, o2, obs)
            steps = steps + live
            coll = coll + (live & info["collided"])
            return (state, obs, done | term | trunc, steps, coll), state.pos

        init = (state, obs, jnp.array(False), jnp.int32(0), jnp.int32(0))
        (state, _, _, steps, coll), cells = jax.lax.scan(body, init, None, length=length)
        reached = (state.pos == state.goal).all()
        path = jnp.concatenate([m.start[None], cells]) if record else None
        return Episodes(reached, steps, coll, path)

    return jax.vmap(one)(maps, limit)
