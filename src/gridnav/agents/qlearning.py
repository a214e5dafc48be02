"""Tabular Q-learning (Watkins 1989), the ancestor the paper names, for one experiment.

The table is indexed by the robot's cell (it sees the world as a lookup table, not through the
observation encoding): ``Q[s, a] += alpha * (r + gamma * (1 - terminated) * max Q[s'] - Q[s, a])``,
epsilon-greedy with a linear decay. The table starts at ``q_init`` (5 by default), above every
true value: optimistic, so untried moves get tried.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from gridnav.agents.configs import QLearningConfig  # noqa: F401  (re-exported)
from gridnav.agents.episodes import EpisodeLog, active, empty_log, record_step
from gridnav.world.env import GridNavEnv, auto_reset, for_episode


class QLearningState(NamedTuple):
    """Training state of one experiment."""

    table: jax.Array  # f32[H * W, A], indexed by cell id y * W + x
    env_state: object
    obs: jax.Array
    log: EpisodeLog
    key: jax.Array
    step: jax.Array  # i32[]


class QLearning:
    """Tabular Q-learning; every env step updates the table."""

    name = "qlearning"
    steps_per_iteration = 8
    compacts = False
    """The runner does not compact this learner's stragglers (``runner._Compacting``): a table
    update costs so little that the second compiled program (seconds, on a cold XLA cache)
    would cost more than the steps it saves. Each experiment's updates are its own, so the
    results are the same either way."""
    level1_chunk = True
    """The runner compiles the training chunk at LLVM's level 1 (``runner.LEVEL1``): a little
    faster to compile, the same bits as XLA's default level (tested)."""

    def __init__(self, env: GridNavEnv, config: QLearningConfig | None = None):
        self.env = env
        self.config = config or QLearningConfig()

    def flops_per_iteration(self) -> int:
        """A handful of scalar operations: negligible, counted as zero."""
        return 0

    def _cell(self, env_state):
        return env_state.pos[1] * self.env.width + env_state.pos[0]

    def init(self, key, env_params, num_episodes: int) -> QLearningState:
        """A table of ``q_init`` and the first episode started."""
        k_reset, key = jax.random.split(key)
        obs, env_state = self.env.reset(k_reset, env_params)
        cells = self.env.width * self.env.height
        table = jnp.full((cells, self.env.num_actions), self.config.q_init, jnp.float32)
        return QLearningState(
            table, env_state, obs, empty_log(num_episodes), key, jnp.zeros((), jnp.int32)
        )

    def epsilon(self, step):
        """Linear decay from eps_start to eps_end over eps_decay_steps, then constant."""
        c = self.config
        frac = jnp.clip(step / c.eps_decay_steps, 0.0, 1.0)
        return c.eps_start + frac * (c.eps_end - c.eps_start)

    def greedy_action(self, state: QLearningState, obs, env_state, key):
        """argmax of the table row of the robot's cell."""
        del obs, key
        return jnp.argmax(state.table[self._cell(env_state)])

    def policy_params(self, state: QLearningState):
        """What a saved policy needs: the table."""
        return {"table": state.table}

    def with_policy(self, state: QLearningState, policy) -> QLearningState:
        """``state`` acting with a saved ``policy`` (the inverse of :meth:`policy_params`)."""
        return state._replace(table=policy["table"])

    def iterate(self, state: QLearningState, env_params) -> QLearningState:
        """``steps_per_iteration`` epsilon-greedy steps, each with its table update."""
        c, n = self.config, self.steps_per_iteration
        key, k_bits, k_env = jax.random.split(state.key, 3)
        bits = jax.random.bits(k_bits, (2, n), jnp.uint32)
        uniforms = (bits[0] >> 8).astype(jnp.float32) * (2.0**-24)
        randoms = (bits[1] % self.env.num_actions).astype(jnp.int32)

        def one(st: QLearningState, xs):
            u, rand = xs
            s = self._cell(st.env_state)
            action = jnp.where(u < self.epsilon(st.step), rand, jnp.argmax(st.table[s]))
            obs, env_state, reward, term, trunc, info = self.env.step(
                k_env, st.env_state, action, for_episode(env_params, st.log.count)
            )
            s_next = self._cell(env_state)
            target = reward + c.gamma * (1.0 - term) * st.table[s_next].max()
            # A finished experiment adds zero: cheaper than selecting over the whole table.
            delta = jnp.where(active(st.log), c.alpha * (target - st.table[s, action]), 0.0)
            table = st.table.at[s, action].add(delta)
            done = term | trunc
            log = record_step(st.log, reward, info["collided"], info["reached_goal"], done)
            obs, env_state = auto_reset(self.env, k_env, env_params, obs, env_state, done)
            return QLearningState(table, env_state, obs, log, st.key, st.step + 1), None

        state, _ = jax.lax.scan(one, state, (uniforms, randoms))
        return state._replace(key=key)
