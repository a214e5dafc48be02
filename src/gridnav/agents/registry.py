"""The registry of methods: learners (trained by the runner) and classic planners."""

from __future__ import annotations

LEARNERS = ("dqn", "ppo", "qlearning", "random", "dqn_safe", "ppo_safe")
PLANNERS = ("astar", "fewest_turns", "sensing")
METHODS = LEARNERS + PLANNERS
# The paper's study: its two learners, the two references and the classic planners. The masked
# learners ("DQN+mask", "PPO+mask") double the training bill, so they are asked for by name.
DEFAULT_METHODS = ("dqn", "ppo", "qlearning", "random", "astar", "fewest_turns", "sensing")


def learner_classes(name: str):
    """``(LearnerClass, ConfigClass)`` of a learner name (imports JAX)."""
    if name == "dqn":
        from gridnav.agents.dqn import DQN, DQNConfig

        return DQN, DQNConfig
    if name == "ppo":
        from gridnav.agents.ppo import PPO, PPOConfig

        return PPO, PPOConfig
    if name == "qlearning":
        from gridnav.agents.qlearning import QLearning, QLearningConfig

        return QLearning, QLearningConfig
    if name == "dqn_safe":
        from gridnav.agents.dqn import DQN, SafeDQNConfig

        return DQN, SafeDQNConfig
    if name == "ppo_safe":
        from gridnav.agents.ppo import PPO, SafePPOConfig

        return PPO, SafePPOConfig
    if name == "random":
        from gridnav.agents.random_policy import RandomConfig, RandomPolicy

        return RandomPolicy, RandomConfig
    from gridnav.validation import choice

    choice("algo", name, LEARNERS)
    raise AssertionError("unreachable")
