"""The world's settings: rewards, shaping, episodes and turns (``WorldConfig``), without JAX.

The env (``gridnav.world.env``, which re-exports all of this) turns them into ``EnvParams``; they
live apart from it so that the command line can list every field as an option without
importing JAX.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gridnav.validation import choice

OBSERVATION_MODES = ("local", "onehot", "grid")
"""The observation encodings: ``local`` (what the robot knows: its position, the goal's, its 8
range sensors), ``onehot`` (its cell) and ``grid`` (the whole map: an oracle)."""
POTENTIALS = ("manhattan", "bfs", "none", "belief")
"""Shaping potentials. ``manhattan`` and ``none`` use only the robot's and the goal's positions;
``belief`` the obstacles the robot itself has sensed; ``bfs`` is an oracle: it is computed from
the whole obstacle map."""
BELIEF_SWEEPS = 4
"""Relaxation sweeps of the belief distance per env step (``potential = "belief"``)."""
ORACLE_POTENTIALS = ("bfs",)
DEFAULT_DISCOUNT = 0.99
"""The shaping's gamma when neither the world nor a learner gives one (the Gymnasium adapter,
whose learner is unknown). 0.99 is the usual discount of Gymnasium learners (SB3's default).
Set ``gamma`` to the learner's: a shaping gamma below the learner's pays w (gamma_l - gamma_s) h
per step for staying far from the goal, above it charges that much (see gridnav.world.exact)."""


@dataclass(frozen=True)
class WorldConfig:
    """Reward and episode settings of the world (validated)."""

    goal_reward: float = 1.0
    """Reward for reaching the goal (the episode then terminates)."""
    step_cost: float = 0.01
    """Cost paid on every step."""
    collision_penalty: float = 0.5
    """Extra cost of a blocked move (into an obstacle or off the grid)."""
    potential: str = "manhattan"
    """Shaping potential phi = -h(cell): `manhattan` (h = moves to the goal on an empty grid:
    |dx| + |dy| when 4-connected, max(|dx|, |dy|) when 8-connected; map-free, it uses only the
    robot's and the goal's positions), `belief` (h = shortest-path moves to the goal on the map
    the robot has sensed so far, unknown cells taken as free: map-free, it tightens from the
    Manhattan distance towards the true one as the robot explores; the heuristic of D* Lite),
    `bfs` (ORACLE: h = shortest-path moves to the goal, which uses the whole map) or `none` (no
    shaping: the paper's sparse reward)."""
    shaping: float = 0.5
    """Weight w of potential-based shaping F = w * (gamma * phi(s') - phi(s)), with phi(goal) = 0
    once reached; 0 turns it off (Ng et al. 1999; see the README's ablation)."""
    gamma: float | None = None
    """The shaping's gamma; None (default) uses each learner's own discount, which makes the
    shaping exactly policy-invariant (Ng et al. 1999): the optimal policy is the unshaped one.
    A fixed value that differs from the learner's is not: with 1, a Manhattan potential makes
    detours optimal on a maze. Every study checks its world exactly (gridnav.world.exact) first."""
    collision_terminal: bool = False
    """If true a collision ends the episode (terminated)."""
    max_steps: int | None = None
    """Time limit in steps; None means 2 * width * height."""
    heading: bool = False
    """Show the robot its heading (its last move, one-hot; none at an episode's start) in the
    local observation: map-free, a robot knows where it faces."""
    turn_cost: float = 0.0
    """Cost per right angle of heading change between two consecutive moves (a 45-degree turn
    pays half, a reversal twice; a blocked move keeps the heading and pays no turn). Needs
    heading (without it the cost would not be Markov); every study checks it exactly against
    the bound of gridnav.world.exact."""
    turn_warmup: int = 0
    """A curriculum for the turn cost: episode k of an experiment pays turn_cost * min(1,
    k / turn_warmup), so a learner first learns to reach the goal without hitting obstacles and
    only then to turn less (:func:`for_episode`). 0 (default) charges the full cost from the
    first episode; fewer than the protocol's episodes. The count is the learner's episode log,
    so in the dynamic scenario, whose second phase starts a fresh log on the changed map, the
    cost ramps in again there. The exact check runs at the full cost
    and on the turn-free world of the first episodes; the costs between lie below the full
    one, and passing is taken to hold from 0 up to the bound, as the bound's search assumes."""

    def shaping_gamma(self, discount: float | None = None) -> float:
        """The shaping's gamma for a learner of discount ``discount``."""
        if self.gamma is not None:
            return float(self.gamma)
        return float(DEFAULT_DISCOUNT if discount is None else discount)

    @property
    def oracle(self) -> bool:
        """True if the reward uses information a robot does not have (the whole map)."""
        return self.potential in ORACLE_POTENTIALS and self.shaping > 0

    @property
    def shaped(self) -> bool:
        """True if the reward has a shaping term."""
        return self.potential != "none" and self.shaping > 0

    def describe(self, connectivity: int = 4) -> dict:
        """The reward in words: ``formula``, ``potential``, ``information`` and ``values``, the
        text the report and the README state at the top (one definition, never retyped)."""
        h = "|dx| + |dy|" if connectivity == 4 else "max(|dx|, |dy|)"
        potentials = {
            "manhattan": f"phi(s) = -h(s), h = {h} to the goal (moves on an empty grid)",
            "bfs": "phi(s) = -h(s), h = shortest-path moves to the goal on the true map",
            "belief": "phi(s) = -h(s), h = shortest-path moves to the goal on the map the robot "
            f"has sensed so far, unknown cells free ({h} before anything is sensed; "
            f"{BELIEF_SWEEPS} relaxation sweeps per step, remembered across episodes)",
            "none": "none (the paper's sparse reward)",
        }
        information = (
            "ORACLE: the BFS potential is computed from the whole obstacle map, which the robot "
            "does not know"
            if self.oracle
            else "map-free: the robot's own position, the goal's position and what its own "
            "sensors report"
        )
        gamma = "each learner's own discount" if self.gamma is None else f"{self.gamma:g}"
        end = (
            "a collision ends the episode"
            if self.collision_terminal
            else "a collision does not end the episode"
        )
        formula = (
            "r = goal_reward * [goal reached] - step_cost - collision_penalty * [move blocked]"
        )
        if self.shaped:
            formula += " + w * (gamma_s * phi(s') - phi(s)), phi = 0 once the goal is reached"
        if self.turn_cost:
            formula += " - turn_cost * (right angles turned since the last move)"
            if self.turn_warmup:
                formula += f" (ramped in over the first {self.turn_warmup} episodes)"
        values = (
            f"goal_reward {self.goal_reward:g}, step_cost {self.step_cost:g}, "
            f"collision_penalty {self.collision_penalty:g}"
        )
        if self.shaped:
            values += f", w {self.shaping:g}, gamma_s {gamma}"
        if self.turn_cost:
            values += f", turn_cost {self.turn_cost:g}"
            if self.turn_warmup:
                values += f", turn_warmup {self.turn_warmup} episodes"
        if self.heading:
            values += "; the observation shows the robot's heading"
        limit = "2 x cells" if self.max_steps is None else str(self.max_steps)
        values += f"; {end}; time limit {limit} steps (truncation, bootstrapped)"
        return {
            "formula": formula,
            "potential": potentials[self.potential] if self.shaped else potentials["none"],
            "information": information,
            "values": values,
        }

    def __post_init__(self):
        names = ("goal_reward", "step_cost", "collision_penalty", "shaping")
        for name in (*names, "gamma") if self.gamma is not None else names:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name}: got {value!r}, allowed a finite number")
            if not math.isfinite(value):
                raise ValueError(f"{name}: got {value!r}, allowed a finite number")
        # Signs that would make wandering, colliding or avoiding the goal pay on every map.
        for name, why in (
            ("goal_reward", "a negative goal reward makes avoiding the goal optimal"),
            ("step_cost", "a negative step cost pays the robot to wander"),
            ("collision_penalty", "a negative penalty pays the robot to collide"),
            ("shaping", "a negative weight rewards moving away from the goal"),
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: got {getattr(self, name)!r}, allowed >= 0 ({why})")
        if self.goal_reward == 0 and self.step_cost == 0:
            raise ValueError(
                "goal_reward: got 0 with step_cost 0, allowed a positive goal reward or step "
                "cost (otherwise reaching the goal earns nothing)"
            )
        choice("potential", self.potential, POTENTIALS)
        if self.gamma is not None and not 0 < self.gamma <= 1:
            raise ValueError(f"gamma: got {self.gamma!r}, allowed a number in (0, 1] or none")
        if not isinstance(self.collision_terminal, bool):
            raise ValueError(
                f"collision_terminal: got {self.collision_terminal!r}, allowed true or false"
            )
        if self.max_steps is not None and (
            isinstance(self.max_steps, bool)
            or not isinstance(self.max_steps, int)
            or self.max_steps <= 0
        ):
            raise ValueError(f"max_steps: got {self.max_steps!r}, allowed an integer >= 1")
        self._check_turns()

    def _check_turns(self):
        """The heading, the turn cost and its warm-up (their own rules: the cost needs the
        heading, the warm-up needs the cost)."""
        if not isinstance(self.heading, bool):
            raise ValueError(f"heading: got {self.heading!r}, allowed true or false")
        cost = self.turn_cost
        if isinstance(cost, bool) or not isinstance(cost, int | float) or not math.isfinite(cost):
            raise ValueError(f"turn_cost: got {cost!r}, allowed a finite number >= 0")
        if cost < 0:
            raise ValueError(f"turn_cost: got {cost!r}, allowed >= 0 (a negative cost pays turns)")
        if cost > 0 and not self.heading:
            raise ValueError(
                f"turn_cost: got {cost!r} with heading false, allowed only with heading true "
                "(the cost depends on the last move, which the observation must then show)"
            )
        warmup = self.turn_warmup
        if isinstance(warmup, bool) or not isinstance(warmup, int) or warmup < 0:
            raise ValueError(f"turn_warmup: got {warmup!r}, allowed an integer >= 0 (episodes)")
        if warmup > 0 and not cost:
            raise ValueError(
                f"turn_warmup: got {warmup!r} with turn_cost 0, allowed only with a turn cost "
                "> 0 (it ramps that cost in)"
            )


def oracles_of(world: WorldConfig, observation: str) -> tuple[str, ...]:
    """The oracle information of a world and an observation encoding, in words (empty when the
    learners get only what a robot could know)."""
    out = []
    if world.oracle:
        out.append(f"the reward's {world.potential.upper()} potential uses the whole map")
    if observation == "grid":
        out.append("the grid observation shows the whole obstacle map")
    return tuple(out)
