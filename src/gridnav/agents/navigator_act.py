"""How a trained navigator picks its move at run time: the act rule.

The navigator's policy sees a window of its belief and no more, so it is memoryless beyond what
that window shows. Run greedily (argmax) in a deterministic world, such a policy can cycle for
ever: two cells whose windows no longer change (every cell of the cycle visited) send the robot
back and forth, and a move into a wall repeats, since a bump leaves the state as it was. A
memoryless policy under partial observation can need randomness to reach its goal at all
(Singh, Jaakkola and Jordan, 1994). The rules:

- ``greedy``: the most probable move, always (what the policy alone does);
- ``masked``: the most probable move among those the observation does not show blocked (the
  window's obstacle channel at the four neighbours; the sensor reports all eight, so the robot
  never bumps);
- ``revisit`` (the default): ``masked``, and on a cell the robot has stood on before (it came
  back, or it bumped) a move drawn from the policy's own distribution over the allowed moves.
  A first visit takes the masked argmax, so a greedy route that never bumps and never comes
  back to a cell is unchanged.

All three read only the observation and the robot's own memory of where it has stood: the
rule is map-free, and it never calls a planner. Draws come from a fixed key per map (its place
in the evaluated batch) and step, so an evaluation is reproducible.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from gridnav.agents.navigator_config import ACT_RULES, DEFAULT_ACT, check_act
from gridnav.world.actions import MOVES

__all__ = ["ACT_RULES", "DEFAULT_ACT", "allowed_logits", "blocked_moves", "check_act", "choose"]
_MASKED = -1e9


def neighbour_indices(radius: int) -> np.ndarray:
    """i32[4]: where the obstacle channel of each move's target cell sits in an observation
    (the window is channel-major, rows y and columns x, the robot at ``(radius, radius)``)."""
    side = 2 * radius + 1
    return np.asarray(
        [(radius + dy) * side + (radius + dx) for dx, dy in MOVES[:4].tolist()], np.int32
    )


def blocked_moves(obs, radius: int) -> jax.Array:
    """bool[..., 4]: the moves whose target cell the observation ``obs`` shows as an obstacle
    (or off the map), in Action order."""
    return obs[..., neighbour_indices(radius)] > 0.5


def allowed_logits(logits, obs, radius: int) -> jax.Array:
    """``logits`` with the moves into cells shown blocked pushed to -1e9 (unchanged where every
    move is shown blocked, which a solvable map never gives)."""
    blocked = blocked_moves(obs, radius)
    masked = jnp.where(blocked, _MASKED, logits)
    return jnp.where(blocked.all(-1, keepdims=True), logits, masked)


def choose(act: str, logits, obs, radius: int, revisit, key) -> jax.Array:
    """i32[]: the move of rule ``act`` for one observation; ``revisit`` (bool[]) says the robot
    has stood on its cell before, ``key`` is drawn from only then (rule ``revisit``)."""
    if act == "greedy":
        return jnp.argmax(logits).astype(jnp.int32)
    logits = allowed_logits(logits, obs, radius)
    best = jnp.argmax(logits)
    if act == "masked":
        return best.astype(jnp.int32)
    if act == "revisit":
        return jnp.where(revisit, jax.random.categorical(key, logits), best).astype(jnp.int32)
    return check_act(act)  # raises: no other rule exists
