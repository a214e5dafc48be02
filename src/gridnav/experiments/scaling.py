"""Defaults that scale with the map: the one rule, and where a study's config meets its map.

The learners' defaults were tuned on the paper's 10x10 map (87 free cells, a shortest path of
18 moves). On another map each setting the user did not give is that default scaled by two
factors of the map, both relative to the paper map's, never below 1 and rounded to halves (so
a map about the paper's size keeps its defaults exactly):

- ``area = F / 87``, F the map's free cells: how much there is to explore and remember;
- ``reach = L / 18``, L the shortest start-goal path in moves: how far the reward lies.

+----------------------------+--------------------------------------+--------------------------+
| setting                    | rule                                 | paper map                |
+============================+======================================+==========================+
| ``world.max_steps``        | max(2 x width x height, 4 x L)       | 200 (recorded as null:   |
|                            |                                      | the world's 2 x cells)   |
| ``*.gamma``                | 1 - (1 - default) / reach            | 0.95 DQN, 0.99 PPO       |
| ``*.eps_decay_steps``      | default x area x reach               | 1 000 (DQN)              |
| ``*.lr_decay_steps``       | default x area x reach (the update   | 10 000 (DQN)             |
|                            | budget: env steps of large steps)    |                          |
| ``*.buffer_size``          | default x area                       | 10 000 (DQN)             |
| ``*.hidden``               | each width x 2^round(log2(area) / 2) | (32, 32) DQN, (64, 64)   |
| ``*.lr_final_fraction``    | min(default, 0.1) where area x reach | 0.1 DQN, 1 PPO           |
|                            | > 1 (``FINAL_STEP``)                 |                          |
| ``*.greedy_average``       | 0.999 where area x reach > 1         | 0 (off, DQN)             |
|                            | (``GREEDY_AVERAGE``)                 |                          |
+----------------------------+--------------------------------------+--------------------------+

The rule reads the field names of a learner's config, so every network learner (a config with
``hidden``: DQN, PPO, the masked variants, a registered one) follows it. A table learner keeps
its defaults: tabular Q-learning explores by its optimistic start values, and with its γ and ε
schedule scaled it did worse on the 20x20 rooms (1/20 greedy successes against 7/20) and no
better elsewhere (``docs/studies/scaling.md``). The protocol's episodes are scaled only with
the reward (below). An explicit value (a config file's key, a command-line option, a field
that differs from its class default) always wins: :func:`scaled_config` fills only the
others, and its record says which value came from where (the manifest keeps it, the report
prints it).

A third quantity chooses the reward: ``misleading``, the share of reachable cells where some
move lowers the empty-grid distance to the goal (what the default ``manhattan`` potential
rewards) and none of those moves lowers the true one
(:func:`gridnav.world.misleading.misleading_fraction`; 0.02 on the paper map). From
``MISLEADING`` on (a maze: the bundled 11x11 one is at 0.43), that shaping pulls a learner into
dead ends again and again, so the rule trains under the sparse reward instead (``world.potential
none``), with the count bonus on the robot's own visits (``*.count_bonus 0.1``, the learners
that have one), a step size that ends at a tenth of its start (``FINAL_STEP``, as on a larger
map) and twice the protocol's episodes, since without the shaping
the only reward left is the goal's (``docs/studies/scaling.md``). Where the user gives any
setting of the reward (``REWARD_GIVEN``), the rule gives none of these: they were measured
together, with that reward.

The quantities use the whole map (its free cells, shortest path and distances): the
experimenter's knowledge when choosing hyper-parameters and the reward, never an input of the
learner (no observation uses them, and the rewards the rule picks are map-free; the
information rule is about those).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from gridnav.experiments.config import MAX_EPISODES

REFERENCE_FREE = 87
"""Free cells of the paper map, where the defaults were tuned."""
REFERENCE_PATH = 18
"""Shortest start-goal path of the paper map, in moves."""
MAX_BUFFER = 10_000_000
MAX_WIDTH = 4096
MAX_STEPS = 10**9
"""The largest replay, layer width and schedule the rule gives (the configs accept them; the
step counters are 32-bit)."""

MISLEADING = 0.25
"""The share of misleading cells from which the rule trains under the sparse reward (the
scale suite's maps: the 10x10 maze 0.19, the 20x20 rooms 0.18, the 20x20 maze 0.29; the
11x11 maze 0.43)."""
SPARSE_BONUS = 0.1
"""The count bonus the rule gives with the sparse reward (``docs/studies/scaling.md``)."""
SPARSE_EPISODES = 2
"""The factor of the protocol's episodes under the rule's sparse reward."""
FINAL_STEP = 0.1
"""The step size at a run's end, as a fraction of ``lr`` (``*.lr_final_fraction``), on a map
larger than the paper's (area x reach above 1) and under the rule's sparse reward: DQN's default
already; PPO's default step is constant, and the rule anneals it there. A full last step keeps
moving the policy with each rollout's noise: at a junction whose two ways both reach the goal,
PPO's greedy move then swung between them and its greedy route looped between two cells, while
its sampled episodes still arrived (the 20x20 rooms, the 20x20 random map at density 0.3, and
the 11x11 maze under the sparse reward, whose count bonus also drifts to the end;
``docs/studies/scaling.md``)."""

GREEDY_AVERAGE = 0.999
"""DQN's ``greedy_average`` on a map larger than the paper's (area x reach above 1): the greedy
policy (evaluation, saved policy) is a moving average of the online network over about the
last thousand updates; training is unchanged. DQN's greedy failures on the 20x20 maps were,
like PPO's, two-cell loops of experiments that had trained to the goal: the last updates flip
near-tied action values (``docs/studies/scaling.md``)."""

RULES = {
    "max_steps": "max(2 x width x height, 4 x shortest path)",
    "potential": f"none where misleading >= {MISLEADING}",
    "count_bonus": f"{SPARSE_BONUS} where misleading >= {MISLEADING}",
    "episodes": f"default x {SPARSE_EPISODES} where misleading >= {MISLEADING}",
    "greedy_average": f"{GREEDY_AVERAGE} where area x reach > 1",
    "lr_final_fraction": (
        f"min(default, {FINAL_STEP}) where area x reach > 1 or misleading >= {MISLEADING}"
    ),
    "gamma": "1 - (1 - default) / reach",
    "eps_decay_steps": "default x area x reach",
    "lr_decay_steps": "default x area x reach",
    "buffer_size": "default x area",
    "hidden": "default widths x 2^round(log2(area) / 2)",
}
"""Each scaled setting's rule in words (the report prints them)."""


def _halves(x: float) -> float:
    """``x`` rounded to the nearest half, never below 1."""
    return max(1.0, math.floor(2 * x + 0.5) / 2)


@dataclass(frozen=True)
class MapScale:
    """The map's quantities the rule reads, and its two factors."""

    width: int
    """Cells across."""
    height: int
    """Cells up."""
    free_cells: int
    """Cells that are not obstacles."""
    shortest_path: int
    """Moves of the shortest start-goal path."""
    misleading: float = 0.0
    """The share of reachable cells where the ``manhattan`` potential misleads
    (:func:`gridnav.world.misleading.misleading_fraction`)."""

    @classmethod
    def of(cls, grid_map) -> MapScale:
        """The scale of a ``GridMap``."""
        from gridnav.world.misleading import misleading_fraction

        free = grid_map.width * grid_map.height - int(grid_map.num_obstacles)
        misleading = round(misleading_fraction(grid_map), 3)
        return cls(grid_map.width, grid_map.height, free, int(grid_map.optimal_length), misleading)

    @property
    def sparse(self) -> bool:
        """Whether the rule trains under the sparse reward: ``misleading >= MISLEADING``."""
        return self.misleading >= MISLEADING

    @property
    def area(self) -> float:
        """Free cells relative to the paper map's, rounded to halves, at least 1."""
        return _halves(self.free_cells / REFERENCE_FREE)

    @property
    def reach(self) -> float:
        """Shortest path relative to the paper map's, rounded to halves, at least 1."""
        return _halves(self.shortest_path / REFERENCE_PATH)

    @property
    def width_factor(self) -> int:
        """The factor of every hidden layer's width: 2^round(log2(area) / 2)."""
        return 2 ** math.floor(math.log2(self.area) / 2 + 0.5)

    def to_dict(self) -> dict:
        return {
            "width": self.width,
            "height": self.height,
            "free_cells": self.free_cells,
            "shortest_path": self.shortest_path,
            "area": self.area,
            "reach": self.reach,
            "misleading": self.misleading,
        }


def step_limit(scale: MapScale) -> int:
    """The episode step limit of the rule: max(2 x width x height, 4 x shortest path)."""
    return max(2 * scale.width * scale.height, 4 * scale.shortest_path)


def scaled_value(field: str, default, scale: MapScale):
    """The rule's value of a learner setting ``field`` whose class default is ``default`` (the
    paper map's value); None for a setting the rule does not scale."""
    if field == "gamma":
        if scale.reach == 1:
            return default
        return round(1 - (1 - default) / scale.reach, 4)
    if field in ("eps_decay_steps", "lr_decay_steps"):
        return min(MAX_STEPS, int(round(default * scale.area * scale.reach)))
    if field == "buffer_size":
        return min(MAX_BUFFER, int(round(default * scale.area)))
    if field == "hidden":
        return tuple(min(MAX_WIDTH, w * scale.width_factor) for w in default)
    if field == "lr_final_fraction":
        return min(default, FINAL_STEP) if scale.area * scale.reach > 1 else default
    if field == "greedy_average":
        return GREEDY_AVERAGE if scale.area * scale.reach > 1 else default
    return None


REWARD_GIVEN = ("world.potential", "world.shaping", "world.gamma")
"""Settings of the reward: where the user gives any of them, the reward is the user's, and the
rule gives none of its sparse reward's settings (its count bonus, step size and episodes were
measured with that reward only)."""


def sparse_reward(config, scale: MapScale) -> bool:
    """Whether the rule gives ``config`` its sparse reward on a map of ``scale``: the map
    misleads (``scale.sparse``) and the user chose nothing of the reward (``REWARD_GIVEN``)."""
    return scale.sparse and not any(_explicit(config, name) for name in REWARD_GIVEN)


def rule_values(config, scale: MapScale) -> dict:
    """``{dotted name: value}`` of every setting the rule scales for ``config``'s learners
    (``world.max_steps``, ``dqn.gamma``, ...), whoever gave the values in ``config``."""
    out = {"world.max_steps": step_limit(scale)}
    for name in config.learners:
        algo = config.algos[name]
        if not hasattr(algo, "hidden"):
            continue  # a table (Q-learning): its optimistic start explores; see below
        for f in dataclasses.fields(algo):
            if f.default is dataclasses.MISSING:
                continue
            value = scaled_value(f.name, f.default, scale)
            if value is not None:
                out[f"{name}.{f.name}"] = value
    if sparse_reward(config, scale):  # after the scaled ones: it may set the final step too
        out["world.potential"] = "none"
        episodes = _default(config, "protocol.episodes") * SPARSE_EPISODES
        out["protocol.episodes"] = min(MAX_EPISODES, episodes)
        for name in config.learners:
            algo = config.algos[name]
            if hasattr(algo, "count_bonus"):
                out[f"{name}.count_bonus"] = SPARSE_BONUS
            if hasattr(algo, "lr_final_fraction"):
                field = f"{name}.lr_final_fraction"
                out[field] = min(_default(config, field), FINAL_STEP)
    return out


def _part(config, prefix: str):
    """The config object that holds the settings named ``prefix.*``."""
    if prefix in ("world", "protocol"):
        return getattr(config, prefix)
    return config.algos[prefix]


def _default(config, name: str):
    """The class default of setting ``name`` (``world.max_steps``, ``dqn.gamma``)."""
    prefix, field = name.split(".", 1)
    return next(f.default for f in dataclasses.fields(_part(config, prefix)) if f.name == field)


def _explicit(config, name: str) -> bool:
    """Whether the user gave setting ``name``: named in ``config.given`` (a config file's key or
    an option), or a field whose value differs from its class default (a config built in
    Python)."""
    if name in config.given:
        return True
    prefix, field = name.split(".", 1)
    return getattr(_part(config, prefix), field) != _default(config, name)


def scaled_config(config, grid_map):
    """``(config, record)``: ``config`` with every setting the rule scales and the user did not
    give set to the rule's value for ``grid_map``, and the record of it (the map's scale, the
    rule, and each setting's value and source, ``"rule"`` or ``"user"``)."""
    scale = MapScale.of(grid_map)
    parts = {"world": config.world, "protocol": config.protocol, **config.algos}
    settings = []
    for name, value in rule_values(config, scale).items():
        prefix, field = name.split(".", 1)
        user = _explicit(config, name)
        if not user:
            stored = value
            if name == "world.max_steps" and value == 2 * scale.width * scale.height:
                stored = None  # the world's own default: None means 2 x cells
            parts[prefix] = dataclasses.replace(parts[prefix], **{field: stored})
        obj = parts[prefix]
        shown = getattr(obj, field)
        if name == "world.max_steps" and shown is None:
            shown = 2 * scale.width * scale.height
        settings.append(
            {
                "name": name,
                "value": list(shown) if isinstance(shown, tuple) else shown,
                "source": "user" if user else "rule",
                "rule": RULES[field],
            }
        )
    world, protocol = parts.pop("world"), parts.pop("protocol")
    resolved = dataclasses.replace(config, world=world, protocol=protocol, algos=parts)
    record = {
        "rule": "gridnav.experiments.scaling",
        "map": scale.to_dict(),
        "sparse_from": MISLEADING,
        "settings": settings,
    }
    return resolved, record


def changed_words(record: dict, config) -> str:
    """The settings the rule set to a value other than the class default, as one line (empty
    when the map keeps every default: the paper map's and those of about its size)."""
    parts = []
    for s in record["settings"]:
        if s["source"] != "rule":
            continue
        field = s["name"].split(".", 1)[1]
        default = _default(config, s["name"])
        value = tuple(s["value"]) if isinstance(s["value"], list) else s["value"]
        if field == "max_steps" and default is None:
            m = record["map"]
            default = 2 * m["width"] * m["height"]
        if value != default:
            shown = ",".join(map(str, value)) if isinstance(value, tuple) else str(value)
            parts.append(f"{s['name']} {shown}")
    if not parts:
        return ""
    m = record["map"]
    return (
        f"defaults from the map ({m['width']}x{m['height']}, {m['free_cells']} free cells, "
        f"shortest path {m['shortest_path']}; area x{m['area']:g}, reach x{m['reach']:g}, "
        f"misleading {m.get('misleading', 0):g}): " + ", ".join(parts)
    )
