"""The uniformly random policy: a reference learner that never learns."""

from __future__ import annotations

from typing import NamedTuple

import jax

from gridnav.agents.configs import RandomConfig  # noqa: F401  (re-exported)
from gridnav.agents.episodes import EpisodeLog, empty_log, record_step
from gridnav.world.env import GridNavEnv, auto_reset, for_episode


class RandomState(NamedTuple):
    """State of one experiment."""

    env_state: object
    obs: jax.Array
    log: EpisodeLog
    key: jax.Array


class RandomPolicy:
    """Uniform actions; ``steps_per_iteration`` env steps per iteration (no learning, so
    batching steps only saves loop overhead)."""

    name = "random"
    steps_per_iteration = 16
    level1_chunk = True
    """The runner compiles the training chunk at LLVM's level 1 (``runner.LEVEL1``): a little
    faster to compile, the same bits as XLA's default level (tested)."""

    def __init__(self, env: GridNavEnv, config: RandomConfig | None = None):
        self.env = env
        self.config = config or RandomConfig()

    def flops_per_iteration(self) -> int:
        """No network: zero FLOPs."""
        return 0

    def init(self, key, env_params, num_episodes: int) -> RandomState:
        """First episode started, nothing recorded."""
        k_reset, key = jax.random.split(key)
        obs, env_state = self.env.reset(k_reset, env_params)
        return RandomState(env_state, obs, empty_log(num_episodes), key)

    def greedy_action(self, state, obs, env_state, key):
        """A uniform action (the random policy has nothing greedy to follow)."""
        return jax.random.randint(key, (), 0, self.env.num_actions)

    def policy_params(self, state):
        """Nothing to save."""
        return {}

    def with_policy(self, state, policy):
        """The random policy has nothing to load: ``state`` unchanged."""
        del policy
        return state

    def iterate(self, state: RandomState, env_params) -> RandomState:
        """``steps_per_iteration`` uniformly random steps."""
        key, k_act, k_env = jax.random.split(state.key, 3)
        actions = jax.random.randint(k_act, (self.steps_per_iteration,), 0, self.env.num_actions)

        def one(s: RandomState, action):
            obs, env_state, reward, term, trunc, info = self.env.step(
                k_env, s.env_state, action, for_episode(env_params, s.log.count)
            )
            done = term | trunc
            log = record_step(s.log, reward, info["collided"], info["reached_goal"], done)
            obs, env_state = auto_reset(self.env, k_env, env_params, obs, env_state, done)
            return RandomState(env_state, obs, log, s.key), None

        state, _ = jax.lax.scan(one, state, actions)
        return state._replace(key=key)
