"""Actions and the one place that says how a cell ``(x, y)`` maps onto array indices.

Cells are ``(x, y)`` with x to the right, y up and the origin at the lower-left cell (ROS REP 103).
Every grid array in gridnav is indexed ``grid[y, x]``: row 0 is the bottom row (y = 0). Pictures
and text drawn top-down flip the rows; nothing else does.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class Action(IntEnum):
    """A move of one cell. The first four are the 4-connected moves; 8-connected adds diagonals."""

    UP = 0
    RIGHT = 1
    DOWN = 2
    LEFT = 3
    UP_RIGHT = 4
    DOWN_RIGHT = 5
    DOWN_LEFT = 6
    UP_LEFT = 7


# i32[8, 2]: (dx, dy) of each Action, in Action order.
MOVES = np.array(
    [(0, 1), (1, 0), (0, -1), (-1, 0), (1, 1), (1, -1), (-1, -1), (-1, 1)], dtype=np.int32
)

# i32[8, 2]: the 8 neighbour offsets in the order the `local` observation reports them
# (clockwise from north: N, NE, E, SE, S, SW, W, NW).
NEIGHBOURS = np.array(
    [(0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)], dtype=np.int32
)

CONNECTIVITIES = (4, 8)


def _turn_units() -> np.ndarray:
    """f32[8, 8]: the angle between move ``a`` and move ``b`` in right angles (0, 0.5, 1, 1.5
    or 2): what one turn from heading ``a`` to ``b`` costs, in units of ``turn_cost``."""
    a = MOVES[:, None, :].astype(np.float64)
    b = MOVES[None, :, :].astype(np.float64)
    cos = (a * b).sum(-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.round(np.degrees(np.arccos(np.clip(cos, -1, 1))) / 90.0, 6).astype(np.float32)


TURN_UNITS = _turn_units()
"""f32[8, 8]: right angles between two moves (a 45-degree turn 0.5, a reversal 2)."""


def num_actions(connectivity: int) -> int:
    """Number of actions for a connectivity (4 or 8)."""
    if connectivity not in CONNECTIVITIES:
        raise ValueError(f"connectivity: got {connectivity!r}, allowed 4 or 8")
    return connectivity


def index(x: int, y: int) -> tuple[int, int]:
    """Array index ``(row, column)`` of cell ``(x, y)``: ``grid[index(x, y)]``."""
    return y, x


def cell_id(x, y, width):
    """Flat cell number ``y * width + x`` (the `onehot` observation's index)."""
    return y * width + x
