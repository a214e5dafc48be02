"""Per-episode records kept inside the training state, in fixed-size arrays.

An experiment records exactly its first ``M`` episodes. Once the M-th has ended it is *finished*:
the learner freezes its whole state (see :func:`freeze`) while the other experiments carry on.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class EpisodeLog(NamedTuple):
    """Records of one experiment. Arrays are indexed by episode."""

    returns: jax.Array  # f32[M], undiscounted return
    lengths: jax.Array  # i32[M], steps
    collisions: jax.Array  # i32[M], blocked moves
    success: jax.Array  # bool[M], reached the goal
    count: jax.Array  # i32[], episodes finished (<= M)
    steps: jax.Array  # i32[], env steps taken while active
    ep_return: jax.Array  # f32[], running return of the current episode
    ep_length: jax.Array  # i32[]
    ep_collisions: jax.Array  # i32[]

    @property
    def num_episodes(self) -> int:
        """M, the number of episodes this log records."""
        return self.returns.shape[-1]


def empty_log(num_episodes: int) -> EpisodeLog:
    """A log for ``num_episodes`` episodes with nothing recorded."""
    m = num_episodes
    zero_i = jnp.zeros((), jnp.int32)
    return EpisodeLog(
        returns=jnp.zeros(m, jnp.float32),
        lengths=jnp.zeros(m, jnp.int32),
        collisions=jnp.zeros(m, jnp.int32),
        success=jnp.zeros(m, bool),
        count=zero_i,
        steps=zero_i,
        ep_return=jnp.zeros((), jnp.float32),
        ep_length=zero_i,
        ep_collisions=zero_i,
    )


def active(log: EpisodeLog) -> jax.Array:
    """True while fewer than M episodes have finished."""
    return log.count < log.num_episodes


def record_step(log: EpisodeLog, reward, collided, reached, done) -> EpisodeLog:
    """Account one env step; when ``done`` the episode is written at slot ``count``.

    A step taken after the experiment finished changes nothing.
    """
    live = active(log)
    ep_return = log.ep_return + reward
    ep_length = log.ep_length + 1
    ep_collisions = log.ep_collisions + collided.astype(jnp.int32)
    write = done & live
    i = jnp.minimum(log.count, log.num_episodes - 1)

    def put(arr, value):
        return arr.at[i].set(jnp.where(write, value, arr[i]))

    # The record arrays are guarded by `write` already; freezing them again with a select over
    # all M slots every step cost more than the rest of a DQN env step at N = 100.
    running = freeze(
        live,
        (
            log.count + write.astype(jnp.int32),
            log.steps + 1,
            jnp.where(done, 0.0, ep_return),
            jnp.where(done, 0, ep_length),
            jnp.where(done, 0, ep_collisions),
        ),
        (log.count, log.steps, log.ep_return, log.ep_length, log.ep_collisions),
    )
    return EpisodeLog(
        put(log.returns, ep_return),
        put(log.lengths, ep_length),
        put(log.collisions, ep_collisions),
        put(log.success, reached),
        *running,
    )


def freeze(live, new, old):
    """``new`` where ``live`` else ``old``, leaf by leaf (a finished experiment keeps ``old``)."""
    return jax.tree.map(lambda n, o: jnp.where(live, n, o), new, old)


# ---------------------------------------------------------------------------------------------
# Training diagnostics: sums since the chunk began, kept in the learner's state
# ---------------------------------------------------------------------------------------------
# A learner with diagnostics names them in ``diagnostics`` and keeps ``state.diag`` f32[K + 2]:
# the sums of its K values over the updates made, the number of updates, and the number of
# iterations run. The runner zeroes it at the start of every chunk and reads it at the end, so
# ``iterate`` keeps its contract (state in, state out) and the numbers ride along with the
# state through vmap, compaction and checkpoints.


def empty_diag(names) -> jax.Array:
    """f32[K + 2] of zeros for the diagnostics ``names``."""
    return jnp.zeros(len(names) + 2, jnp.float32)


def add_diag(diag, values, updated, ran) -> jax.Array:
    """``diag`` plus one iteration: ``values`` f32[K] counted where ``updated`` (a learning
    update happened), the iteration counted where ``ran`` (the experiment was active)."""
    values = jnp.asarray(values, jnp.float32)
    return diag + jnp.concatenate(
        [jnp.where(updated, values, 0.0), jnp.stack([updated, ran]).astype(jnp.float32)]
    )
