"""Episodes of a navigator policy over a batch of maps, all in one compiled program, each move
chosen by an act rule (:mod:`gridnav.agents.navigator_act`)."""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from gridnav.agents import navigator_net as net
from gridnav.agents.navigator_act import choose
from gridnav.agents.navigator_config import DEFAULT_ACT
from gridnav.world.navworld import NavWorld, make_params


class Episodes(NamedTuple):
    """One episode per map (leading axis: the map)."""

    reached: jax.Array  # bool[N]
    steps: jax.Array  # i32[N], moves made (to the goal, or the limit)
    collisions: jax.Array  # i32[N]
    path: jax.Array | None  # i32[N, L + 1, 2], cells walked (the last one repeated after the end)


@functools.partial(jax.jit, static_argnames=("world", "length", "record", "act"))
def episodes(
    world: NavWorld,
    params: dict,
    maps,
    limit,
    length: int,
    record=False,
    act: str = DEFAULT_ACT,
    seed: int = 0,
):
    """Run ``params`` on every map of ``maps`` (a MapBatch on ``world.canvas``) for at most
    ``limit`` i32[N] steps each (``length``, static, is the largest limit), moving by rule
    ``act``. Map ``i`` draws (rule ``revisit`` only) at step ``t`` from
    ``fold_in(fold_in(PRNGKey(seed), i), t)``, so a map's episode depends on nothing of the
    batch around it but its place in it."""
    env_params = make_params()
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(seed), i))(
        jnp.arange(limit.shape[0])
    )

    def one(m, lim, key):
        obs, state = world.reset(m.obstacles, m.size, m.start, m.goal, m.optimal, lim)

        def body(carry, t):
            state, obs, again, done, steps, coll = carry
            logits, _ = net.apply(params, obs, world.window)
            # Step t's key is fold_in(key, t), not split(key, length)[t]: the draw at a step
            # must not depend on the longest limit of the batch (it would, on a JAX where
            # threefry is not partitionable).
            action = choose(act, logits, obs, world.radius, again, jax.random.fold_in(key, t))
            o2, s2, _, term, trunc, info = world.step(state, action, env_params)
            live = ~done
            # Stood here before this arrival (a bump keeps the robot where it stood).
            again = jnp.where(live, state.visited[s2.pos[1], s2.pos[0]], again)
            state = jax.tree.map(lambda a, b: jnp.where(live, a, b), s2, state)
            obs = jnp.where(live, o2, obs)
            steps = steps + live
            coll = coll + (live & info["collided"])
            return (state, obs, again, done | term | trunc, steps, coll), state.pos

        init = (state, obs, jnp.array(False), jnp.array(False), jnp.int32(0), jnp.int32(0))
        carry, cells = jax.lax.scan(body, init, jnp.arange(length))
        state, steps, coll = carry[0], carry[4], carry[5]
        reached = (state.pos == state.goal).all()
        path = jnp.concatenate([m.start[None], cells]) if record else None
        return Episodes(reached, steps, coll, path)

    return jax.vmap(one)(maps, limit, keys)


def greedy_episodes(world: NavWorld, params: dict, maps, limit, length: int, record=False):
    """:func:`episodes` with rule ``greedy``: the policy's most probable move, always."""
    return episodes(world, params, maps, limit, length, record, "greedy")
