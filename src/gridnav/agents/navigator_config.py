"""How the navigator is trained: :class:`NavigatorConfig` (plain Python; the CLI's parser reads
its fields and their docstrings without importing JAX)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from gridnav.world.procgen_spec import FAMILIES, check_families, check_sizes

ACT_RULES = ("revisit", "masked", "greedy")
"""How a trained navigator picks its move (:mod:`gridnav.agents.navigator_act`), default first."""
DEFAULT_ACT = ACT_RULES[0]


ADDED_FIELDS = {"subgoal_ties": False}
"""Config and spec fields added after run folders and policy files were written, each with the
value under which the code behaves as it did before the field existed."""


def identity(fields: dict) -> dict:
    """A config or spec dict as it identifies a run or a policy: an added field at its earlier
    behaviour's value is left out, so a file written before the field still matches."""
    return {k: v for k, v in fields.items() if not (k in ADDED_FIELDS and v == ADDED_FIELDS[k])}


def check_act(act) -> str:
    """``act`` if it names a rule; a ValueError naming the allowed ones otherwise."""
    if act not in ACT_RULES:
        raise ValueError(f"act: got {act!r}, allowed one of " + ", ".join(ACT_RULES))
    return act


def _positive(name, value, kind=int, allow_zero=False):
    ok = isinstance(value, kind) and not isinstance(value, bool)
    if kind is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < 0 or (value == 0 and not allow_zero):
        what = "an integer" if kind is int else "a finite number"
        raise ValueError(f"{name}: got {value!r}, allowed {what} {'>=' if allow_zero else '>'} 0")


@dataclass(frozen=True)
class NavigatorConfig:
    """How the navigator is trained (validated; the run folder's ``config.json``)."""

    families: tuple = FAMILIES
    """Map families trained on (names of gridnav.world.FAMILIES)."""
    sizes: tuple = (10, 20)
    """Map sides trained on (each in [8, 32]; every map is square)."""
    subgoal: bool = False
    """PLANNER-ASSISTED: observe the first move of a shortest path on the belief map (every
    move that starts one, with subgoal_ties)."""
    subgoal_ties: bool = False
    """The belief planner's moves, imitated (and observed with subgoal), are every move that
    starts a shortest belief path, not the first of them in Action order: among tied moves
    PPO's own return picks."""
    radius: int = 5
    """Half-width of the observed window (2 * radius + 1 cells)."""
    heading: bool = True
    """Observe the last move made."""
    sweeps: int = 8
    """Belief-distance relaxations per step."""
    envs: int = 128
    """Worlds stepped together (a multiple of twice the number of families)."""
    n_steps: int = 64
    """Steps per world per update (rollout length)."""
    queue: int = 2
    """Fresh maps per world per update."""
    updates: int = 80
    """PPO updates in all."""
    epochs: int = 4
    """Passes over each rollout."""
    minibatches: int = 4
    """Minibatches per pass."""
    lr: float = 1e-3
    """Adam's learning rate (annealed linearly to 0 over the updates)."""
    gamma: float = 0.99
    """Discount."""
    gae_lambda: float = 0.95
    """GAE's lambda."""
    clip: float = 0.2
    """PPO's ratio clip epsilon."""
    vf_coef: float = 0.5
    """Weight of the value loss."""
    ent_coef: float = 0.005
    """Weight of the entropy bonus."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip."""
    imitation: float = 1.0
    """Weight of an auxiliary cross-entropy towards the belief planner's move (the subgoal) on
    the states the policy itself visits, DAgger-style. The planner reads only the robot's own
    belief, so the trained policy stays map-free; with subgoal off it never sees the planner at
    run time. 0: PPO alone."""
    conv: tuple = (16, 32)
    """Channels of the two conv layers."""
    hidden: int = 128
    """Width of the dense layer."""
    density: tuple = (0.05, 0.35)
    """Range of the random family's obstacle density."""
    extra: tuple = (0.0, 0.5)
    """Range of the rooms family's extra-door fraction."""
    steps_per_cell: float = 1.0
    """Time limit of an episode: this times the map's cells."""
    goal_reward: float = 1.0
    """Reward for reaching the goal."""
    step_cost: float = 0.01
    """Cost of every step."""
    collision_penalty: float = 0.1
    """Extra cost of a blocked move."""
    shaping: float = 0.1
    """Weight of the map-free belief-distance shaping (potential-based at gamma)."""
    seed: int = 0
    """Seed of the network's init and the map stream."""

    def __post_init__(self):
        object.__setattr__(self, "families", check_families(self.families))
        object.__setattr__(self, "sizes", check_sizes(self.sizes))
        for name in ("envs", "n_steps", "queue", "updates", "epochs", "minibatches", "hidden"):
            _positive(name, getattr(self, name))
        _positive("seed", self.seed, allow_zero=True)
        blocks = 2 * len(self.families)
        if self.envs % blocks:
            raise ValueError(
                f"envs: got {self.envs}, allowed a multiple of {blocks} (twice the families)"
            )
        if (self.envs * self.n_steps) % self.minibatches:
            raise ValueError(
                f"minibatches: got {self.minibatches}, allowed a divisor of envs * n_steps "
                f"({self.envs * self.n_steps})"
            )
        for name in ("lr", "steps_per_cell", "goal_reward"):
            _positive(name, getattr(self, name), float)
        for name in ("clip", "vf_coef", "ent_coef", "max_grad_norm", "step_cost", "imitation"):
            _positive(name, getattr(self, name), float, allow_zero=True)
        for name in ("collision_penalty", "shaping"):
            _positive(name, getattr(self, name), float, allow_zero=True)
        for name in ("gamma", "gae_lambda"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value <= 1:
                raise ValueError(f"{name}: got {value!r}, allowed a number in (0, 1]")
        for name, high in (("density", 0.4), ("extra", 1.0)):
            low_high = tuple(getattr(self, name))
            if len(low_high) != 2 or not 0 <= low_high[0] <= low_high[1] <= high:
                raise ValueError(
                    f"{name}: got {low_high!r}, allowed a range (low, high) in [0, {high}]"
                )
            object.__setattr__(self, name, low_high)
        if len(tuple(self.conv)) != 2 or any(
            not isinstance(c, int) or isinstance(c, bool) or c < 1 for c in self.conv
        ):
            raise ValueError(f"conv: got {self.conv!r}, allowed two positive channel counts")
        object.__setattr__(self, "conv", tuple(self.conv))
        self._check_world()
        if self.subgoal_ties and not self.subgoal and self.imitation == 0:
            raise ValueError(
                "subgoal_ties: got true with subgoal off and imitation 0, where nothing uses "
                "the planner's moves; allowed with --subgoal or an imitation weight above 0"
            )

    def _check_world(self):
        for name, high in (("radius", 32), ("sweeps", 1024)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= high:
                raise ValueError(f"{name}: got {value!r}, allowed an integer in [1, {high}]")
        for name in ("subgoal", "subgoal_ties", "heading"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: got {getattr(self, name)!r}, allowed true or false")

    @property
    def canvas(self) -> int:
        """The training canvas: the largest size trained on."""
        return max(self.sizes)

    @property
    def world(self):
        """The :class:`~gridnav.world.navworld.NavWorld` trained in."""
        from gridnav.world.navworld import NavWorld

        return NavWorld(
            self.canvas, self.radius, 1, self.heading, self.subgoal, self.sweeps, self.subgoal_ties
        )

    @property
    def params(self):
        """The reward settings as :class:`~gridnav.world.navworld.NavParams`."""
        from gridnav.world.navworld import make_params

        return make_params(
            self.goal_reward, self.step_cost, self.collision_penalty, self.shaping, self.gamma
        )

    @property
    def steps_per_update(self) -> int:
        return self.envs * self.n_steps

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


@dataclass(frozen=True)
class FinetuneConfig:
    """How a trained navigator is fine-tuned on one fixed map (``gridnav train --init-from P``):
    the sizes of its PPO updates. Everything else (the reward, the discount, the clip, the loss
    weights, the imitation term, the time limit) is the policy's own training config."""

    n_steps: int = 64
    """Steps of each experiment per PPO update (the rollout crosses episode ends)."""
    epochs: int = 2
    """Passes over each rollout."""
    minibatches: int = 2
    """Minibatches per pass (a divisor of n_steps)."""
    lr: float = 1e-4
    """Adam's learning rate, constant (a fresh Adam state: the policy file holds none)."""

    def __post_init__(self):
        for name in ("n_steps", "epochs", "minibatches"):
            _positive(name, getattr(self, name))
        _positive("lr", self.lr, float)
        if self.n_steps % self.minibatches:
            raise ValueError(
                f"minibatches: got {self.minibatches}, allowed a divisor of n_steps "
                f"({self.n_steps})"
            )

    def to_dict(self) -> dict:
        return asdict(self)
