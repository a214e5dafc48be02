"""The registry of methods: learners (trained by the runner) and classic planners."""

from __future__ import annotations

LEARNERS = ("dqn", "ppo", "qlearning", "random", "dqn_safe", "ppo_safe")
PLANNERS = ("astar", "fewest_turns", "sensing")
METHODS = LEARNERS + PLANNERS
# The paper's study: its two learners, the two references and the classic planners. The masked
# learners ("DQN+mask", "PPO+mask") double the training bill, so they are asked for by name.
DEFAULT_METHODS = ("dqn", "ppo", "qlearning", "random", "astar", "fewest_turns", "sensing")
SUITE_METHODS = ("dqn", "ppo", "qlearning", "sensing", "astar")
"""The suite's default methods: the three learners, Sensing A* (it knows only what it sensed)
and A* (it knows the map)."""


def learner_classes(name: str):
    """``(LearnerClass, ConfigClass)`` of a learner name (imports JAX; the config alone is
    :func:`config_class`'s)."""
    config = config_class(name)  # refuses an unknown name
    if name in ("dqn", "dqn_safe"):
        from gridnav.agents.dqn import DQN as cls
    elif name in ("ppo", "ppo_safe"):
        from gridnav.agents.ppo import PPO as cls
    elif name == "qlearning":
        from gridnav.agents.qlearning import QLearning as cls
    else:
        from gridnav.agents.random_policy import RandomPolicy as cls
    return cls, config


def config_class(name: str):
    """The config dataclass of a learner name, without importing JAX (the command line lists
    its fields as options)."""
    from gridnav.agents import configs

    classes = {
        "dqn": configs.DQNConfig,
        "ppo": configs.PPOConfig,
        "qlearning": configs.QLearningConfig,
        "random": configs.RandomConfig,
        "dqn_safe": configs.SafeDQNConfig,
        "ppo_safe": configs.SafePPOConfig,
    }
    if name not in classes:
        from gridnav.validation import choice

        choice("algo", name, LEARNERS)
    return classes[name]
