"""Path metrics: hand-computed cases for length, SPL and smoothness."""

import math
import subprocess
import sys

import numpy as np
import pytest

from gridnav.analysis.metrics import (
    METRIC_KEYS,
    heading_change,
    heading_change_per_move,
    headings,
    length_ratio,
    path_length,
    path_metrics,
    reversals,
    spl,
    success,
    turns,
)

STRAIGHT = [(0, 0), (1, 0), (2, 0), (3, 0)]
L_SHAPE = [(0, 0), (1, 0), (2, 0), (2, 1), (2, 2)]
REVERSAL = [(0, 0), (1, 0), (0, 0)]
STAIRCASE = [(0, 0), (1, 0), (1, 1), (2, 1), (2, 2), (3, 2), (3, 3)]


def test_straight_line_has_no_heading_change():
    assert path_length(STRAIGHT) == 3
    assert turns(STRAIGHT) == 0
    assert reversals(STRAIGHT) == 0
    assert heading_change(STRAIGHT) == 0.0
    np.testing.assert_allclose(headings(STRAIGHT), [0.0, 0.0, 0.0])


def test_l_shape_is_one_quarter_turn():
    assert turns(L_SHAPE) == 1
    assert reversals(L_SHAPE) == 0
    assert heading_change(L_SHAPE) == pytest.approx(math.pi / 2)
    assert heading_change_per_move(L_SHAPE) == pytest.approx(math.pi / 2 / 4)
    np.testing.assert_allclose(headings(L_SHAPE), [0, 0, math.pi / 2, math.pi / 2])


def test_reversal_counts_pi_not_zero():
    assert turns(REVERSAL) == 1
    assert reversals(REVERSAL) == 1
    assert heading_change(REVERSAL) == pytest.approx(math.pi)
    # Up then down, and a diagonal reversal, too.
    assert heading_change([(0, 0), (0, 1), (0, 0)]) == pytest.approx(math.pi)
    assert reversals([(0, 0), (1, 1), (0, 0)]) == 1
    assert heading_change([(1, 1), (0, 0), (1, 1)]) == pytest.approx(math.pi)


def test_staircase_turns_at_every_step():
    assert path_length(STAIRCASE) == 6
    assert turns(STAIRCASE) == 5
    assert reversals(STAIRCASE) == 0
    assert heading_change(STAIRCASE) == pytest.approx(5 * math.pi / 2)
    assert heading_change_per_move(STAIRCASE) == pytest.approx(5 * math.pi / 2 / 6)


def test_heading_change_wraps_across_minus_pi():
    # LEFT (pi) then DOWN (-pi/2) is a quarter turn, not three quarters.
    path = [(2, 2), (1, 2), (1, 1)]
    assert heading_change(path) == pytest.approx(math.pi / 2)
    # DOWN_LEFT (-3pi/4) then UP_LEFT (3pi/4) is a quarter turn across the wrap.
    assert heading_change([(2, 2), (1, 1), (0, 2)]) == pytest.approx(math.pi / 2)


def test_stationary_steps_are_ignored():
    stay = [(0, 0), (0, 0), (1, 0), (1, 0), (1, 0), (2, 0), (2, 0), (2, 1), (2, 1)]
    assert path_length(stay) == 3
    assert turns(stay) == 1
    assert heading_change(stay) == pytest.approx(math.pi / 2)
    assert len(headings(stay)) == 3
    # A collision between two moves in the same direction is not a turn.
    assert turns([(0, 0), (1, 0), (1, 0), (2, 0)]) == 0
    assert heading_change([(0, 0), (0, 0), (0, 0)]) == 0.0
    assert heading_change_per_move([(0, 0), (0, 0)]) == 0.0


def test_eight_connected_45_degree_turns():
    # RIGHT, UP_RIGHT, UP: two 45-degree turns.
    path = [(0, 0), (1, 0), (2, 1), (2, 2)]
    assert turns(path) == 2
    assert reversals(path) == 0
    assert heading_change(path) == pytest.approx(math.pi / 2)
    assert heading_change([(0, 0), (1, 1), (2, 1)]) == pytest.approx(math.pi / 4)
    # UP_RIGHT then DOWN_RIGHT: 90 degrees; UP_RIGHT then LEFT: 135 degrees.
    assert heading_change([(0, 0), (1, 1), (2, 0)]) == pytest.approx(math.pi / 2)
    assert heading_change([(0, 0), (1, 1), (0, 1)]) == pytest.approx(3 * math.pi / 4)


def test_success_uses_the_last_cell():
    assert success(L_SHAPE, (2, 2))
    assert not success(L_SHAPE, (2, 0))  # passed through, did not end there
    assert not success([], (0, 0))
    assert success(np.array(STRAIGHT), np.array([3, 0]))


def test_length_ratio_and_spl():
    assert length_ratio(6, 4) == pytest.approx(1.5)
    assert math.isnan(length_ratio(6, 4, success=False))
    assert spl(True, 4, 4) == 1.0
    assert spl(True, 4, 8) == pytest.approx(0.5)
    assert spl(False, 4, 4) == 0.0
    # max(p, l) keeps SPL <= 1 even if a path were shorter than the stated optimum.
    assert spl(True, 4, 2) == 1.0


@pytest.mark.parametrize("bad", [0, -1, None, math.inf])
def test_optimal_length_must_be_positive(bad):
    with pytest.raises(ValueError, match="optimal"):
        spl(True, bad, 3)
    with pytest.raises(ValueError, match="optimal"):
        length_ratio(3, bad)


def test_bad_path_shape_is_rejected():
    with pytest.raises(ValueError, match="path"):
        path_length([(0, 0, 0), (1, 0, 0)])


def test_path_metrics_keys_and_values():
    m = path_metrics(L_SHAPE, (2, 2), 4)
    assert tuple(m) == METRIC_KEYS
    assert m["success"] is True
    assert m["path_length"] == 4
    assert m["optimal_length"] == 4
    assert m["length_ratio"] == 1.0
    assert m["spl"] == 1.0
    assert m["turns"] == 1
    assert m["reversals"] == 0
    assert m["heading_change"] == pytest.approx(math.pi / 2)
    assert m["heading_change_per_move"] == pytest.approx(math.pi / 8)

    failed = path_metrics(REVERSAL, (5, 5), 10)
    assert tuple(failed) == METRIC_KEYS
    assert failed["success"] is False
    assert math.isnan(failed["length_ratio"])
    assert failed["spl"] == 0.0
    assert failed["reversals"] == 1

    unknown = path_metrics(L_SHAPE, (2, 2), None)
    assert math.isnan(unknown["spl"]) and math.isnan(unknown["length_ratio"])


def test_importing_metrics_does_not_load_jax():
    code = "import sys, gridnav.analysis.metrics; print('jax' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
