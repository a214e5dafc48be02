"""Many maps in one env: :class:`MultiMapEnv` draws a map from a stack at every episode reset.

``params`` of a ``MultiMapEnv`` is an ``EnvParams`` with a leading map axis
(:func:`stack_params`, or :func:`stacked_params` for many maps at once); :func:`select_map`
takes one map's params out of it. The ``generalise`` scenario of the experiments layer trains
DQN on it.

JAX is imported inside functions only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


def stack_params(params_list):
    """Stack single-map ``EnvParams`` into one with a leading map axis."""
    import jax
    import jax.numpy as jnp

    return jax.tree.map(lambda *xs: jnp.stack(xs), *params_list)


def stacked_params(env, maps, world=None, discount=None):
    """``stack_params([env.make_params(m, world) for m in maps])``, with one vmapped potential
    table for all maps instead of one eager call per map (seconds for 1000 maps, not minutes).
    Each map's shaping uses ``world.potential``, so a map-free world stays map-free."""
    import jax
    import jax.numpy as jnp

    from gridnav.world.env import WorldConfig, cell_tables, potential_table

    world = world or WorldConfig()
    first = env.make_params(maps[0], world, discount=discount)
    for m in maps:
        if (m.width, m.height, m.connectivity) != (env.width, env.height, env.connectivity):
            raise ValueError(
                f"maps: got a {m.width}x{m.height} map with connectivity {m.connectivity}, "
                f"allowed only {env.width}x{env.height} maps with connectivity {env.connectivity}"
            )
    obstacles = jnp.asarray(np.stack([m.obstacles for m in maps]))
    goals = jnp.asarray(np.array([m.goal for m in maps], np.int32))
    starts = jnp.asarray(np.array([m.start for m in maps], np.int32))

    def table(o, g):
        return potential_table(world.potential, o, g, env.connectivity)

    dist = jax.jit(jax.vmap(table))(obstacles, goals)
    moves, cell_obs = cell_tables(np.asarray(obstacles), np.asarray(goals), env.connectivity)
    n = len(maps)
    per_map = ("obstacles", "start", "goal", "shaping_distance", "moves", "cell_obs")
    rest = {
        k: jnp.broadcast_to(v, (n, *v.shape))
        for k, v in first._asdict().items()
        if k not in per_map
    }
    return type(first)(
        obstacles=obstacles,
        start=starts,
        goal=goals,
        shaping_distance=dist,
        moves=jnp.asarray(moves),
        cell_obs=jnp.asarray(cell_obs),
        **rest,
    )


def select_map(params, index):
    """The single-map ``EnvParams`` at ``index`` of a stacked params pytree."""
    import jax

    return jax.tree.map(lambda a: a[index], params)


class MultiMapState(NamedTuple):
    """The inner env's state and the map the current episode runs on."""

    inner: object  # EnvState
    map_index: object  # i32[]


@dataclass(frozen=True)
class MultiMapEnv:
    """A :class:`~gridnav.world.env.GridNavEnv` whose every ``reset`` draws a map from a stack.

    ``params`` is an ``EnvParams`` with a leading map axis (:func:`stack_params`); the map of an
    episode is drawn uniformly from the reset's key and kept in the state, so ``step`` runs on
    it. The learners use it unchanged. All maps must have the inner env's size.
    """

    inner: object
    """The single-map env (its size, moves and observation encoding)."""

    width = property(lambda self: self.inner.width)
    height = property(lambda self: self.inner.height)
    connectivity = property(lambda self: self.inner.connectivity)
    observation = property(lambda self: self.inner.observation)
    num_actions = property(lambda self: self.inner.num_actions)
    observation_shape = property(lambda self: self.inner.observation_shape)
    observation_size = property(lambda self: self.inner.observation_size)

    def reset(self, key, params):
        """Draw a map index from ``key`` and start an episode on that map."""
        import jax

        count = params.obstacles.shape[0]
        index = jax.random.randint(key, (), 0, count)
        obs, state = self.inner.reset(key, select_map(params, index))
        return obs, MultiMapState(state, index)

    def step(self, key, state: MultiMapState, action, params):
        """One move on the episode's map (``GridNavEnv.step``'s return values)."""
        obs, inner, reward, term, trunc, info = self.inner.step(
            key, state.inner, action, select_map(params, state.map_index)
        )
        return obs, MultiMapState(inner, state.map_index), reward, term, trunc, info

    def observe(self, state: MultiMapState, params):
        """The inner env's observation of the episode's map."""
        return self.inner.observe(state.inner, select_map(params, state.map_index))
