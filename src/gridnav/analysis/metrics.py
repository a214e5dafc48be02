"""Path metrics: success, length, SPL and smoothness (turns, reversals, heading change).

Pure NumPy functions (no JAX), cheap to import. A path is a sequence of cells ``(x, y)``,
``i32[T, 2]`` or a list of tuples, from the first cell to the last. It may repeat a cell when the
robot stayed put (a collision); such stationary steps are not moves and carry no heading.

A *move* is a pair of consecutive cells that differ. Its heading is
``atan2(dy, dx)`` in radians, in ``(-pi, pi]`` (x right, y up: RIGHT is 0, UP is pi/2). The heading
change between two consecutive moves is the absolute angle between them, in ``[0, pi]``: a
90-degree turn counts pi/2, a 45-degree turn pi/4 and a reversal pi (the largest, never 0).
"""

from __future__ import annotations

import math

import numpy as np

# Heading changes smaller than this (radians) are float noise, not turns.
ANGLE_TOL = 1e-9

METRIC_KEYS = (
    "success",
    "path_length",
    "optimal_length",
    "length_ratio",
    "spl",
    "turns",
    "reversals",
    "heading_change",
    "heading_change_per_move",
)


def _as_cells(path) -> np.ndarray:
    cells = np.asarray(path, dtype=np.int64)
    if cells.size == 0:
        return cells.reshape(0, 2)
    if cells.ndim != 2 or cells.shape[1] != 2:
        raise ValueError(
            f"path: got an array of shape {cells.shape}, allowed a sequence of (x, y) cells "
            "(shape [T, 2])"
        )
    return cells


def _moves(path) -> np.ndarray:
    """i64[M, 2]: the (dx, dy) of each move, stationary steps dropped."""
    cells = _as_cells(path)
    steps = np.diff(cells, axis=0)
    return steps[np.any(steps != 0, axis=1)]


def _check_length(name: str, value) -> float:
    if value is None or isinstance(value, bool):
        raise ValueError(f"{name}: got {value!r}, allowed a number >= 0")
    value = float(value)
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name}: got {value}, allowed a finite number >= 0")
    return value


def _check_optimal(value) -> float:
    if value is None or isinstance(value, bool):
        raise ValueError(f"optimal: got {value!r}, allowed a number > 0")
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(
            f"optimal: got {value}, allowed a finite number > 0 (start and goal must differ)"
        )
    return value


def success(path, goal) -> bool:
    """1 if the path ends on the goal, else 0: ``S = [path[-1] == goal]`` (False if empty)."""
    cells = _as_cells(path)
    if len(cells) == 0:
        return False
    gx, gy = (int(c) for c in goal)
    return bool(cells[-1, 0] == gx and cells[-1, 1] == gy)


def path_length(path) -> int:
    """Number of moves: ``p = #{t : path[t + 1] != path[t]}`` (stationary steps not counted).

    For the unit-step paths of a grid robot (diagonals included) this is the number of moves,
    each of cost 1, the same unit as the planners' optimal length.
    """
    return int(len(_moves(path)))


def length_ratio(path_len, optimal, success: bool = True) -> float:
    """Path length over optimal length: ``p / l``; ``nan`` on failure (``success`` false).

    ``p >= l`` for any successful path, so 1 means optimal. ``optimal`` must be > 0.
    """
    if not success:
        return math.nan
    return _check_length("path_len", path_len) / _check_optimal(optimal)


def spl(success, optimal, path_len) -> float:
    """Success weighted by path length (Anderson et al. 2018): ``S * l / max(p, l)``.

    ``S`` is 1 on success, else 0; ``l`` the optimal length (> 0), ``p`` the path's length.
    Lies in [0, 1]; 1 means the goal was reached along a shortest path.
    """
    optimal = _check_optimal(optimal)
    if not success:
        return 0.0
    path_len = _check_length("path_len", path_len)
    return optimal / max(path_len, optimal)


def headings(path) -> np.ndarray:
    """f64[M]: the heading of each move, ``theta_k = atan2(dy_k, dx_k)`` in ``(-pi, pi]``.

    Stationary steps are skipped, so ``M = path_length(path)``.
    """
    moves = _moves(path)
    return np.arctan2(moves[:, 1], moves[:, 0]).astype(np.float64)


def _heading_changes(path) -> np.ndarray:
    """f64[M - 1]: ``|wrap(theta_{k+1} - theta_k)|`` in ``[0, pi]``, wrap onto ``(-pi, pi]``."""
    theta = headings(path)
    if len(theta) < 2:
        return np.zeros(0)
    diff = np.abs(np.diff(theta)) % (2 * np.pi)
    # The absolute wrapped angle: min(d, 2 pi - d); a reversal gives exactly pi.
    change = np.minimum(diff, 2 * np.pi - diff)
    return np.where(change < ANGLE_TOL, 0.0, change)


def turns(path) -> int:
    """Number of heading changes: ``#{k : theta_{k+1} != theta_k}`` over consecutive moves."""
    return int(np.count_nonzero(_heading_changes(path) > 0))


def reversals(path) -> int:
    """Number of 180-degree heading changes: ``#{k : |wrap(theta_{k+1} - theta_k)| = pi}``."""
    return int(np.count_nonzero(np.abs(_heading_changes(path) - np.pi) < ANGLE_TOL))


def heading_change(path) -> float:
    """Total absolute heading change in radians: ``sum_k |wrap(theta_{k+1} - theta_k)|``.

    A 90-degree turn adds pi/2, a 45-degree turn pi/4, a reversal pi (never 0).
    """
    return float(np.sum(_heading_changes(path)))


def heading_change_per_move(path) -> float:
    """Total heading change over the number of moves: ``heading_change / p``; 0 with no moves."""
    p = path_length(path)
    return heading_change(path) / p if p else 0.0


def path_metrics(path, goal, optimal_length) -> dict:
    """All metrics of one path, with the keys of ``METRIC_KEYS`` in that order.

    ``optimal_length`` is the shortest start-goal length (> 0), or None if unknown or the goal
    is unreachable; then ``length_ratio`` and ``spl`` are ``nan``. ``length_ratio`` is also
    ``nan`` when the path fails to reach ``goal``.
    """
    ok = success(path, goal)
    p = path_length(path)
    if optimal_length is None:
        ratio, weighted = math.nan, math.nan
    else:
        ratio = length_ratio(p, optimal_length, ok)
        weighted = spl(ok, optimal_length, p)
    return {
        "success": ok,
        "path_length": p,
        "optimal_length": optimal_length,
        "length_ratio": ratio,
        "spl": weighted,
        "turns": turns(path),
        "reversals": reversals(path),
        "heading_change": heading_change(path),
        "heading_change_per_move": heading_change_per_move(path),
    }
