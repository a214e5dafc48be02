"""Tabular Q-learning (Watkins 1989), the ancestor the paper names, for one experiment.

The table is indexed by the robot's cell (it sees the world as a lookup table, not through the
observation encoding): ``Q[s, a] += alpha * (r + gamma * (1 - terminated) * max Q[s'] - Q[s, a])``,
epsilon-greedy with a linear decay. A zero-initialised table is optimistic under step costs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from gridnav import validation as v
from gridnav.env import GridNavEnv, auto_reset
from gridnav.episodes import EpisodeLog, active, empty_log, freeze, record_step


@dataclass(frozen=True)
class QLearningConfig:
    """Hyper-parameters of tabular Q-learning."""

    alpha: float = 0.5
    """Step size, in (0, 1]."""
    gamma: float = 0.95
    """Discount factor, in (0, 1]."""
    eps_start: float = 1.0
    """Initial exploration rate."""
    eps_end: float = 0.05
    """Final exploration rate."""
    eps_decay_steps: int = 3_000
    """Env steps of the linear decay from eps_start to eps_end."""
    q_init: float = 5.0
    """Initial value of every table entry."""

    def __post_init__(self):
        v.finite("alpha", self.alpha, 0, 1, low_open=True)
        v.finite("gamma", self.gamma, 0, 1, low_open=True)
        v.finite("eps_start", self.eps_start, 0, 1)
        v.finite("eps_end", self.eps_end, 0, 1)
        v.positive_int("eps_decay_steps", self.eps_decay_steps)
        v.finite("q_init", self.q_init)


class QLearningState(NamedTuple):
    """Training state of one experiment."""

    table: jax.Array  # f32[H * W, A], indexed by cell id y * W + x
    env_state: object
    obs: jax.Array
    log: EpisodeLog
    key: jax.Array
    step: jax.Array  # i32[]


class QLearning:
    """Tabular Q-learning; one env step and one table update per iteration."""

    name = "qlearning"
    steps_per_iteration = 1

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

    def iterate(self, state: QLearningState, env_params) -> QLearningState:
        """One epsilon-greedy step and its table update."""
        c = self.config
        key, k_eps, k_rand, k_env, k_reset = jax.random.split(state.key, 5)
        s = self._cell(state.env_state)
        explore = jax.random.uniform(k_eps) < self.epsilon(state.step)
        rand = jax.random.randint(k_rand, (), 0, self.env.num_actions)
        action = jnp.where(explore, rand, jnp.argmax(state.table[s]))
        obs, env_state, reward, term, trunc, info = self.env.step(
            k_env, state.env_state, action, env_params
        )
        s_next = self._cell(env_state)
        target = reward + c.gamma * (1.0 - term) * state.table[s_next].max()
        table = state.table.at[s, action].add(c.alpha * (target - state.table[s, action]))
        table = freeze(active(state.log), table, state.table)
        done = term | trunc
        log = record_step(state.log, reward, info["collided"], info["reached_goal"], done)
        obs, env_state = auto_reset(self.env, k_reset, env_params, obs, env_state, done)
        return QLearningState(table, env_state, obs, log, key, state.step + 1)
