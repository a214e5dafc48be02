"""The registry of methods: one record per learner, and the classic planners.

Every layer above the agents (runner, study, suite, sweep, report, plots, CLI) asks this module
which learners exist and what each is, and never names one. A new learner is its agent module
(the :class:`gridnav.agents.contracts.Learner` contract: ``init``, ``iterate``, ``greedy_action``,
``policy_params`` / ``with_policy``), its config dataclass, and one :func:`register` call::

    register(LearnerRecord(
        name="mine", label="Mine", agent="mypkg.mine:Mine", config="mypkg.mine:MineConfig",
        color="#117733", scores="q", network="q_values"))

The record names its classes as ``"module:Class"`` strings, imported on first use: the config
import stays JAX-free (the command line lists its fields as options without loading JAX).
"""

from __future__ import annotations

import importlib
import re
from dataclasses import dataclass

PLANNERS = ("astar", "fewest_turns", "sensing")
"""The classic planners a study can set beside the learners (they train nothing)."""

_NAME = re.compile(r"^[a-z][a-z0-9_]*$")
_SCORES = ("q", "logits", "")


@dataclass(frozen=True)
class LearnerRecord:
    """What the layers above need to know of one learner."""

    name: str
    """Its registry name: the ``--algo`` value, the config key, the policy file's stem."""
    label: str
    """Its display name in tables, figures and reports."""
    agent: str | type
    """``"module:Class"`` of the agent (imports JAX), or the class itself;
    ``Class(env, config)`` builds it."""
    config: str | type
    """``"module:Class"`` of its frozen config dataclass (keep that module JAX-free), or the
    class itself."""
    color: str
    """Its colour in every figure (hex)."""
    scores: str = "q"
    """What its saved policy scores are: ``"q"`` (action values), ``"logits"``, or ``""`` (it
    saves no policy: the random reference)."""
    network: str | None = None
    """The agent's method ``(params, obs f32[N, D]) -> f32[N, A]`` that scores observations;
    ``None`` for a tabular policy (``params["table"]`` indexed by the robot's cell)."""
    exportable: bool = False
    """Its policy is an MLP that ``gridnav export`` writes as ONNX / npz (a masked learner's
    is not: its shield is not in the network)."""
    turn_aware: bool = False
    """``gridnav reproduce --turn-aware C`` trains a heading-aware companion of it."""
    default: bool = True
    """One of ``gridnav reproduce``'s default methods."""
    suite: bool = False
    """One of ``gridnav suite``'s default methods."""
    cached: bool = True
    """Its compiled chunks may be cached by (class, env, config): its ``__init__`` keeps
    ``env`` and ``config`` and builds everything else from them."""

    def __post_init__(self):
        if not _NAME.match(self.name):
            raise ValueError(
                f"name: got {self.name!r}, allowed lower-case letters, digits and _ "
                "(starting with a letter)"
            )
        if self.name in PLANNERS:
            raise ValueError(f"name: got {self.name!r}, allowed a name that is not a planner's")
        for field in ("agent", "config"):
            value = getattr(self, field)
            if (
                isinstance(value, str)
                and value.count(":") != 1
                or not isinstance(value, str | type)
            ):
                raise ValueError(f"{field}: got {value!r}, allowed 'module:Class' or a class")
        if self.scores not in _SCORES:
            raise ValueError(f"scores: got {self.scores!r}, allowed one of q, logits or ''")


_RECORDS: dict[str, LearnerRecord] = {}


def register(record: LearnerRecord) -> LearnerRecord:
    """Add ``record`` (after every learner already there, in tables and figures); registering
    the same record twice is a no-op, a different record under a taken name is refused."""
    known = _RECORDS.get(record.name)
    if known is not None and known != record:
        raise ValueError(f"name: {record.name!r} is already a registered learner")
    _RECORDS[record.name] = record
    return record


def unregister(name: str) -> None:
    """Remove a learner (tests register toy learners and take them out again)."""
    _RECORDS.pop(name, None)


def learner(name: str) -> LearnerRecord:
    """The record of ``name``; an unknown name is refused, listing the registered ones."""
    if name not in _RECORDS:
        from gridnav.validation import choice

        choice("algo", name, learner_names())
    return _RECORDS[name]


def records() -> tuple[LearnerRecord, ...]:
    """Every registered learner, in registration order (the house order)."""
    return tuple(_RECORDS.values())


def learner_names() -> tuple[str, ...]:
    return tuple(_RECORDS)


def method_names() -> tuple[str, ...]:
    """Every method a study accepts: the learners, then the planners."""
    return learner_names() + PLANNERS


def default_methods() -> tuple[str, ...]:
    """The paper's study: its learners and references, and the classic planners. The masked
    learners double the training bill, so they are asked for by name."""
    return tuple(r.name for r in records() if r.default) + PLANNERS


def suite_methods() -> tuple[str, ...]:
    """The suite's default methods: its learners, Sensing A* (it knows only what it sensed)
    and A* (it knows the map)."""
    return tuple(r.name for r in records() if r.suite) + ("sensing", "astar")


def _load(path: str | type):
    if isinstance(path, type):
        return path
    module, _, attr = path.partition(":")
    return getattr(importlib.import_module(module), attr)


def learner_classes(name: str):
    """``(LearnerClass, ConfigClass)`` of a learner name (imports JAX; the config alone is
    :func:`config_class`'s)."""
    record = learner(name)
    return _load(record.agent), _load(record.config)


def config_class(name: str):
    """The config dataclass of a learner name, without importing JAX."""
    return _load(learner(name).config)


def __getattr__(name: str):
    # The names of earlier versions, read live: a learner registered later is in them.
    live = {
        "LEARNERS": learner_names,
        "METHODS": method_names,
        "DEFAULT_METHODS": default_methods,
        "SUITE_METHODS": suite_methods,
    }
    if name in live:
        return live[name]()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


_C = "gridnav.agents.configs"
for _record in (
    LearnerRecord(
        "dqn", "DQN", "gridnav.agents.dqn:DQN", f"{_C}:DQNConfig", "#D55E00",
        network="q_values", exportable=True, turn_aware=True, suite=True,
    ),
    LearnerRecord(
        "ppo", "PPO", "gridnav.agents.ppo:PPO", f"{_C}:PPOConfig", "#0072B2",
        scores="logits", network="logits", exportable=True, turn_aware=True, suite=True,
    ),
    LearnerRecord(
        "qlearning", "Q-learning", "gridnav.agents.qlearning:QLearning",
        f"{_C}:QLearningConfig", "#009E73", suite=True,
    ),
    LearnerRecord(
        "random", "Random", "gridnav.agents.random_policy:RandomPolicy", f"{_C}:RandomConfig",
        "#999999", scores="",
    ),
    LearnerRecord(
        "dqn_safe", "DQN+mask", "gridnav.agents.dqn:DQN", f"{_C}:SafeDQNConfig", "#E69F00",
        network="q_values", default=False,
    ),
    LearnerRecord(
        "ppo_safe", "PPO+mask", "gridnav.agents.ppo:PPO", f"{_C}:SafePPOConfig", "#56B4E9",
        scores="logits", network="logits", default=False,
    ),
):  # fmt: skip
    register(_record)
del _record
