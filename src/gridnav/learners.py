"""The registry of methods: learners (trained by the runner) and classic planners."""

from __future__ import annotations

LEARNERS = ("dqn", "ppo", "qlearning", "random")
PLANNERS = ("astar", "fewest_turns")
METHODS = LEARNERS + PLANNERS


def learner_classes(name: str):
    """``(LearnerClass, ConfigClass)`` of a learner name (imports JAX)."""
    if name == "dqn":
        from gridnav.dqn import DQN, DQNConfig

        return DQN, DQNConfig
    if name == "ppo":
        from gridnav.ppo import PPO, PPOConfig

        return PPO, PPOConfig
    if name == "qlearning":
        from gridnav.qlearning import QLearning, QLearningConfig

        return QLearning, QLearningConfig
    if name == "random":
        from gridnav.random_policy import RandomConfig, RandomPolicy

        return RandomPolicy, RandomConfig
    from gridnav.validation import choice

    choice("algo", name, LEARNERS)
    raise AssertionError("unreachable")
