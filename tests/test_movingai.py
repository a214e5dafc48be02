"""Tests for the MovingAI benchmark formats (Sturtevant 2012) in gridnav.world.mapfiles (``.map``,
``.scen``, the ``movingai:`` spec of load_map) and the octile A* of gridnav.world.planners.

Every map and scenario file here is written by hand, and every expected length is worked out by
hand in the comments: a straight move costs 1, a diagonal sqrt(2) = 1.41421356..., and a
diagonal needs both cells beside it free (no corner cutting).
"""

import heapq
import itertools
import math
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_one_error_line, run_cli

from gridnav.world.mapfiles import (
    MovingAIScenario,
    format_movingai_map,
    load_map,
    movingai_scen_path,
    parse_movingai_map,
    parse_movingai_scen,
    read_movingai,
    read_movingai_map,
    read_movingai_scen,
)
from gridnav.world.maps import generate_map, neighbours
from gridnav.world.planners import astar, octile_astar, octile_distance, octile_length

R2 = math.sqrt(2)

# Asymmetric 4 x 3 with every symbol. The file's first row is the top (y = 2):
#   y=2  @..G    (0, 2) blocked '@'; (3, 2) ground 'G' is free
#   y=1  .T.W    (1, 1) trees, (3, 1) water: blocked
#   y=0  S.O.    (0, 0) swamp: free; (2, 0) out of bounds 'O': blocked
ASYM = "type octile\nheight 3\nwidth 4\nmap\n@..G\n.T.W\nS.O.\n"
ASYM_BLOCKED = {(0, 2), (1, 1), (3, 1), (2, 0)}

# 6 x 3 corridor where the least octile length is not the fewest moves:
#   y=2  ......
#   y=1  ...@..    (3, 1) blocked
#   y=0  .....@    (5, 0) blocked
CORRIDOR = "type octile\nheight 3\nwidth 6\nmap\n......\n...@..\n.....@\n"

# Its scenarios, in file coordinates from the TOP-left (file y = 2 - gridnav y), tab-separated:
#  line 2: gridnav (0, 0) -> (5, 1): right 4 along y = 0, up, right: 6 straight moves = 6.
#          A 5-move path (dx = 5 needs 5 moves) with one diagonal up would be 4 + sqrt 2, but
#          it must stay on y = 0 up to x = 3 ((5, 0) is blocked) and on y = 1 from x = 4
#          ((3, 1) is blocked), so the diagonal is (3, 0) -> (4, 1), which cuts (3, 1). The
#          other 5-move paths have 3 diagonals (2 up, 1 down): 2 + 3 sqrt 2 = 6.2426 > 6.
#  line 3: gridnav (0, 2) -> (5, 2): the top row, 5 straight moves = 5.
#  line 4: gridnav (0, 0) -> (2, 2): two diagonals, their side cells (1, 0), (0, 1), (2, 1),
#          (1, 2) all free: 2 sqrt 2 = 2.8284271247.
#  line 5: gridnav (4, 0) -> (5, 2): (4, 0) -> (5, 1) would cut (5, 0), so up to (4, 1), then
#          the diagonal to (5, 2) (sides (5, 1), (4, 2) free): 1 + sqrt 2 = 2.4142135624.
#  line 6: gridnav (2, 1) -> (4, 1): every diagonal out of x = 2 into x = 3 touches (3, 1)
#          (as its target or a side cell), so x = 3 is entered straight at (3, 0) or (3, 2),
#          and leaving it diagonally to (4, 1) cuts (3, 1) again: 4 straight moves = 4.
CORRIDOR_SCEN = (
    "version 1\n"
    "1\tcorridor.map\t6\t3\t0\t2\t5\t1\t6.00000000\n"
    "1\tcorridor.map\t6\t3\t0\t0\t5\t0\t5.00000000\n"
    "0\tcorridor.map\t6\t3\t0\t2\t2\t0\t2.82842712\n"
    "0\tcorridor.map\t6\t3\t4\t2\t5\t0\t2.41421356\n"
    "1\tcorridor.map\t6\t3\t2\t1\t4\t1\t4.00000000\n"
)
CORRIDOR_CELLS = [  # (start, goal, hand-computed octile length), gridnav cells
    ((0, 0), (5, 1), 6.0),
    ((0, 2), (5, 2), 5.0),
    ((0, 0), (2, 2), 2 * R2),
    ((4, 0), (5, 2), 1 + R2),
    ((2, 1), (4, 1), 4.0),
]

# 3 x 3 with a swamp 'S' as the only way between the bottom and top rows:
#   y=2  ...
#   y=1  @S@
#   y=0  ...
# Every diagonal into or out of (1, 1) has (0, 1) or (2, 1) as a side cell, so it is crossed
# straight. Space-separated fields and 'version 1.0':
#  line 2: gridnav (1, 0) -> (1, 2): up, up = 2.
#  line 3: gridnav (0, 0) -> (2, 2): right, up, up, right = 4 (no diagonal is legal on the way).
#  line 4: gridnav (0, 2) -> (2, 0): the mirror image = 4.
SWAMP = "type octile\nheight 3\nwidth 3\nmap\n...\n@S@\n...\n"
SWAMP_SCEN = (
    "version 1.0\n"
    "0 swamp.map 3 3 1 2 1 0 2\n"
    "1 swamp.map 3 3 0 2 2 0 4.0\n"
    "1 swamp.map 3 3 0 0 2 2 4.0\n"
    "\n"
)
SWAMP_CELLS = [((1, 0), (1, 2), 2.0), ((0, 0), (2, 2), 4.0), ((0, 2), (2, 0), 4.0)]


def write(folder, name: str, text: str):
    path = folder / name
    path.write_text(text)
    return path


def corridor(tmp_path, scen: str | None = CORRIDOR_SCEN, scen_name: str = "corridor.map.scen"):
    """The corridor map (and, unless ``scen`` is None, its .scen) written under tmp_path."""
    path = write(tmp_path, "corridor.map", CORRIDOR)
    if scen is not None:
        write(tmp_path, scen_name, scen)
    return path


def cells(obstacles) -> set:
    return {(int(x), int(y)) for y, x in np.argwhere(obstacles)}


# --- .map ----------------------------------------------------------------------------------------


def test_map_round_trip_flips_y_on_an_asymmetric_map(tmp_path):
    obs = read_movingai_map(write(tmp_path, "asym.map", ASYM))
    assert obs.dtype == bool and obs.shape == (3, 4)  # [H, W]
    assert cells(obs) == ASYM_BLOCKED
    assert obs[2, 0] and not obs[0, 0]  # the file's first row is y = 2: '@' top-left, 'S' free
    assert list(obs[0]) == [False, False, True, False]  # the file's LAST row "S.O." is y = 0
    # Written back: free as '.', blocked as '@', top row first; read again: the same cells.
    text = format_movingai_map(obs)
    assert text == "type octile\nheight 3\nwidth 4\nmap\n@...\n.@.@\n..@.\n"
    assert np.array_equal(parse_movingai_map(text), obs)


def test_map_round_trip_random_layouts():
    for seed in range(5):
        obs = generate_map(seed, 7, 4, density=0.3).obstacles
        assert np.array_equal(parse_movingai_map(format_movingai_map(obs)), obs)


def test_map_accepts_crlf_width_first_and_trailing_blank_lines():
    text = "type octile\r\nwidth 4\r\nheight 3\r\nmap\r\n@..G  \r\n.T.W\r\nS.O.\r\n\r\n\r\n"
    assert cells(parse_movingai_map(text)) == ASYM_BLOCKED


def test_swamp_is_passable_and_water_is_not():
    obs = parse_movingai_map(SWAMP)
    assert not obs[1, 1]  # 'S'
    assert cells(parse_movingai_map(SWAMP.replace("@S@", "@W@"))) == {(0, 1), (1, 1), (2, 1)}


HEADER = "type octile\nheight 3\nwidth 4\nmap\n"
ROWS = "@..G\n.T.W\nS.O.\n"
SYMBOLS = "allowed '.', 'G', 'S' (passable) or '@', 'O', 'T', 'W' (blocked)"


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "m.map: line 1: got '', allowed 'type octile'"),
        (
            "type grid\n" + HEADER[12:] + ROWS,
            "m.map: line 1: got 'type grid', allowed 'type octile'",
        ),
        (
            "type octile\nheight x\nwidth 4\nmap\n" + ROWS,
            "m.map: line 2: got 'height x', allowed 'height N' with N an integer in [2, 256]",
        ),
        (
            "type octile\nheight 3\nheight 3\nmap\n" + ROWS,
            "m.map: line 3: got 'height 3', allowed 'width N' with N an integer in [2, 256]",
        ),
        (
            "type octile\nheight 3\nwidth 512\nmap\n" + ROWS,
            "m.map: line 3: got width 512, allowed 'width N' with N an integer in [2, 256] "
            "(gridnav's MIN_SIZE to MAX_SIZE)",
        ),
        (
            "type octile\nheight 1\nwidth 4\nmap\n@..G\n",
            "m.map: line 2: got height 1, allowed 'height N' with N an integer in [2, 256] "
            "(gridnav's MIN_SIZE to MAX_SIZE)",
        ),
        (
            "type octile\nheight 3\n",
            "m.map: the file ends at line 2; allowed a header of 'type octile', 'height H', "
            "'width W', 'map'",
        ),
        (
            "type octile\nheight 3\nwidth 4\n",
            "m.map: the file ends at line 3; allowed a header of 'type octile', 'height H', "
            "'width W', 'map'",
        ),
        (
            "type octile\nheight 3\nwidth 4\nmaps\n" + ROWS,
            "m.map: line 4: got 'maps', allowed 'map'",
        ),
        (
            HEADER + "@..G\n.T.W\n",
            "m.map: got 2 map rows, the header says height 3; allowed exactly 3 rows",
        ),
        (
            HEADER + ROWS + "....\n",
            "m.map: got 4 map rows, the header says height 3; allowed exactly 3 rows",
        ),
        (
            HEADER + "@..G\n.T.\nS.O.\n",
            "m.map: line 6: got 3 symbols, the header says width 4; allowed exactly 4",
        ),
        (
            HEADER + "@..G\n\nS.O.\n",
            "m.map: line 6: got 0 symbols, the header says width 4; allowed exactly 4",
        ),
        (HEADER + "@..G\n.x.W\nS.O.\n", f"m.map: line 6, column 2: unknown symbol 'x'; {SYMBOLS}"),
        (HEADER + "@..G\n.T.W\nS.O#\n", f"m.map: line 7, column 4: unknown symbol '#'; {SYMBOLS}"),
    ],
)
def test_map_errors_name_file_line_value_and_rule(tmp_path, text, message):
    path = write(tmp_path, "m.map", text)
    with pytest.raises(ValueError) as err:
        read_movingai_map(path)
    assert str(err.value) == f"{tmp_path}/{message}"
    assert "\n" not in str(err.value)


def test_map_file_checks_are_shared(tmp_path):
    with pytest.raises(ValueError, match=r"gone\.map: no such file; allowed an existing MovingAI"):
        read_movingai_map(tmp_path / "gone.map")
    with pytest.raises(ValueError, match=r"bin\.map: looks binary"):
        read_movingai_map(write(tmp_path, "bin.map", "type octile\x00"))


# --- .scen ---------------------------------------------------------------------------------------


def test_scen_parsing_flips_y():
    obs = parse_movingai_map(CORRIDOR)
    scens = parse_movingai_scen(CORRIDOR_SCEN, obstacles=obs)
    assert len(scens) == 5
    first = scens[0]
    # File line "1 corridor.map 6 3 0 2 5 1 6": start (0, 2) from the top-left is gridnav
    # (0, 3 - 1 - 2) = (0, 0); goal (5, 1) is (5, 1).
    assert first == MovingAIScenario(1, "corridor.map", 6, 3, (0, 0), (5, 1), 6.0, 2)
    assert [(s.start, s.goal) for s in scens] == [(a, b) for a, b, _ in CORRIDOR_CELLS]
    assert [s.line for s in scens] == [2, 3, 4, 5, 6]
    assert [s.bucket for s in scens] == [1, 1, 0, 0, 1]


def test_scen_accepts_version_1_0_spaces_and_blank_lines(tmp_path):
    path = write(tmp_path, "swamp.map.scen", SWAMP_SCEN)
    scens = read_movingai_scen(path, parse_movingai_map(SWAMP))
    assert [(s.start, s.goal, s.optimal_length) for s in scens] == SWAMP_CELLS
    assert [s.line for s in scens] == [2, 3, 4]


def test_scen_without_a_map_checks_its_own_size():
    (s,) = parse_movingai_scen("version 1\n0\tx.map\t10\t20\t3\t0\t9\t19\t1.5\n")
    assert (s.start, s.goal, s.width, s.height) == ((3, 19), (9, 0), 10, 20)
    with pytest.raises(ValueError, match=r"^scen: line 2: goal: got \(10, 19\), allowed a cell"):
        parse_movingai_scen("version 1\n0\tx.map\t10\t20\t3\t0\t10\t19\t1.5\n")


FIELDS = "bucket, map, map width, map height, start x, start y, goal x, goal y, optimal length"


@pytest.mark.parametrize(
    "line, message",
    [
        ("1\tc.map\t6\t3\t0\t2\t5\t1", f"line 2: got 8 fields, allowed 9 ({FIELDS})"),
        ("1\tc.map\t6\t3\t0\t2\t5\t1\t6\t7", f"line 2: got 10 fields, allowed 9 ({FIELDS})"),
        ("b\tc.map\t6\t3\t0\t2\t5\t1\t6", "line 2: bucket: got 'b', allowed an integer >= 0"),
        (
            "1\tc.map\t6.0\t3\t0\t2\t5\t1\t6",
            "line 2: map width: got '6.0', allowed an integer >= 0",
        ),
        ("1\tc.map\t6\t3\t-1\t2\t5\t1\t6", "line 2: start x: got '-1', allowed an integer >= 0"),
        ("1\tc.map\t6\t3\t0\ty\t5\t1\t6", "line 2: start y: got 'y', allowed an integer >= 0"),
        ("1\tc.map\t6\t3\t0\t2\t5\t1e0\t6", "line 2: goal y: got '1e0', allowed an integer >= 0"),
        (
            "1\tc.map\t6\t3\t0\t2\t5\t1\tsix",
            "line 2: optimal length: got 'six', allowed a finite number >= 0",
        ),
        (
            "1\tc.map\t6\t3\t0\t2\t5\t1\tnan",
            "line 2: optimal length: got 'nan', allowed a finite number >= 0",
        ),
        (
            "1\tc.map\t6\t3\t0\t2\t5\t1\t-6",
            "line 2: optimal length: got '-6', allowed a finite number >= 0",
        ),
        (
            "1\tc.map\t7\t3\t0\t2\t5\t1\t6",
            "line 2: map size: got 7x3, the map is 6x3; allowed the map's width and height",
        ),
        (
            "1\tc.map\t6\t4\t0\t2\t5\t1\t6",
            "line 2: map size: got 6x4, the map is 6x3; allowed the map's width and height",
        ),
        (
            "1\tc.map\t6\t3\t6\t2\t5\t1\t6",
            "line 2: start: got (6, 2), allowed a cell of the 6x3 map (0 <= x < 6, 0 <= y < 3, "
            "y counted down from the top)",
        ),
        (
            "1\tc.map\t6\t3\t0\t2\t5\t3\t6",
            "line 2: goal: got (5, 3), allowed a cell of the 6x3 map (0 <= x < 6, 0 <= y < 3, "
            "y counted down from the top)",
        ),
        (
            "1\tc.map\t6\t3\t3\t1\t5\t1\t6",
            "line 2: start: got (3, 1) (gridnav cell (3, 1)), which is blocked; allowed a "
            "passable cell",
        ),
        (
            "1\tc.map\t6\t3\t0\t2\t5\t2\t6",
            "line 2: goal: got (5, 2) (gridnav cell (5, 0)), which is blocked; allowed a "
            "passable cell",
        ),
    ],
)
def test_bad_scen_lines(tmp_path, line, message):
    path = write(tmp_path, "c.map.scen", f"version 1\n{line}\n")
    with pytest.raises(ValueError) as err:
        read_movingai_scen(path, parse_movingai_map(CORRIDOR))
    assert str(err.value) == f"{path}: {message}"


def test_bad_scen_line_number_counts_file_lines(tmp_path):
    good = CORRIDOR_SCEN.splitlines()[1]
    path = write(tmp_path, "c.scen", f"version 1\n{good}\n\n{good}\n1\tc.map\t6\t3\n")
    with pytest.raises(ValueError, match=r"c\.scen: line 5: got 4 fields"):
        read_movingai_scen(path, parse_movingai_map(CORRIDOR))


@pytest.mark.parametrize("first", ["", "version 2", "version", "1\tc.map\t6\t3\t0\t2\t5\t1\t6"])
def test_bad_scen_version_line(tmp_path, first):
    path = write(tmp_path, "c.scen", first + "\n")
    with pytest.raises(ValueError) as err:
        read_movingai_scen(path)
    assert str(err.value) == (
        f"{path}: line 1: got {first!r}, allowed 'version 1' or 'version 1.0'"
    )


# --- read_movingai and the movingai: spec ---------------------------------------------------------


def test_read_movingai_first_scenario_by_default(tmp_path):
    m = read_movingai(corridor(tmp_path))
    assert (m.start, m.goal, m.connectivity, m.name) == ((0, 0), (5, 1), 8, "corridor#0")
    assert cells(m.obstacles) == {(3, 1), (5, 0)}
    assert m.optimal_length == 5  # moves (breadth-first), not the octile length 6


def test_load_map_movingai_spec(tmp_path):
    path = corridor(tmp_path)
    m = load_map(f"movingai:{path}")
    assert m == read_movingai(path) and m.connectivity == 8
    m2 = load_map(f"movingai:{path}#2")
    assert (m2.start, m2.goal, m2.name) == ((0, 0), (2, 2), "corridor#2")
    m4 = load_map(f"movingai:{path}#4", connectivity=4)  # the caller asks for 4
    assert m4.connectivity == 4 and m4.optimal_length == 4
    assert load_map(f"movingai:{path}#4", connectivity=8).connectivity == 8
    for i, (start, goal, _) in enumerate(CORRIDOR_CELLS):
        m = load_map(f"movingai:{path}#{i}")
        assert (m.start, m.goal, m.name) == (start, goal, f"corridor#{i}")


def test_load_map_movingai_spec_finds_name_scen_too(tmp_path):
    path = corridor(tmp_path, scen_name="corridor.scen")
    assert movingai_scen_path(path) == tmp_path / "corridor.scen"
    assert load_map(f"movingai:{path}#1").start == (0, 2)
    write(tmp_path, "corridor.map.scen", CORRIDOR_SCEN)
    with pytest.raises(ValueError, match=r"corridor\.map: two scenario files beside it"):
        load_map(f"movingai:{path}")


def test_movingai_without_scen_uses_corners(tmp_path):
    m = load_map(f"movingai:{corridor(tmp_path, scen=None)}")
    assert (m.start, m.goal, m.name, m.connectivity) == ((0, 0), (5, 2), "corridor", 8)
    # (0, 0) blocked: (1, 0) and (0, 1) are both 1 away; the tie goes to the corner's row.
    path = write(tmp_path, "corner.map", "type octile\nheight 3\nwidth 4\nmap\n...@\n....\n@...\n")
    m = load_map(f"movingai:{path}")
    # (3, 2) blocked: (2, 2) and (3, 1) are both 1 away; the tie goes to the corner's row.
    assert (m.start, m.goal) == ((1, 0), (2, 2))


def test_movingai_unreachable_goal_is_one_line_naming_the_file(tmp_path):
    # ASYM's corners: (0, 0) and (3, 2). From (0, 0) only (1, 0) and (0, 1) are reachable:
    # (1, 0) -> (2, 1) cuts 'O' (2, 0) and (0, 1) -> (1, 2) cuts 'T' (1, 1).
    path = write(tmp_path, "asym.map", ASYM)
    with pytest.raises(ValueError) as err:
        load_map(f"movingai:{path}")
    assert str(err.value) == (
        f"{path}: obstacles: no 8-connected path from start (0, 0) to goal (3, 2); allowed "
        "only solvable maps"
    )
    # The same through a scenario line names the .scen and the line.
    scen = write(tmp_path, "asym.map.scen", "version 1\n0\tasym.map\t4\t3\t0\t2\t3\t0\t9\n")
    with pytest.raises(ValueError) as err:
        load_map(f"movingai:{path}#0")
    assert str(err.value) == (
        f"{scen}: line 2: obstacles: no 8-connected path from start (0, 0) to goal (3, 2); "
        "allowed only solvable maps"
    )


def test_four_connected_keeps_goals_reachable(tmp_path):
    # A diagonal needs both side cells free, so two straight moves can replace it: corridor line
    # 4, (0, 0) -> (2, 2), is 2 diagonal moves 8-connected and 4 straight moves 4-connected.
    path = corridor(tmp_path)
    assert load_map(f"movingai:{path}#2").optimal_length == 2
    assert load_map(f"movingai:{path}#2", connectivity=4).optimal_length == 4
    # 2 x 2 with (0, 0), (1, 1) blocked: the corners' free cells are (1, 0) and (0, 1) (ties go
    # to the corner's row), joined only by a diagonal that cuts both blocked corners: no path
    # in either mode.
    path = write(tmp_path, "diag.map", "type octile\nheight 2\nwidth 2\nmap\n.@\n@.\n")
    with pytest.raises(ValueError, match=r"diag\.map: obstacles: no 8-connected path from start "):
        load_map(f"movingai:{path}")
    with pytest.raises(ValueError, match=r"diag\.map: obstacles: no 4-connected path"):
        load_map(f"movingai:{path}", connectivity=4)


@pytest.mark.parametrize(
    "spec, message",
    [
        ("movingai:", "map: got 'movingai:', allowed 'movingai:PATH.map' or"),
        ("movingai:.map", "map: got 'movingai:.map', allowed 'movingai:PATH.map' or"),
        ("movingai:x.txt", "map: got 'movingai:x.txt', allowed 'movingai:PATH.map' or"),
        ("movingai:x.map#", "map: got 'movingai:x.map#', allowed"),
        ("movingai:x.map#-1", "map: got 'movingai:x.map#-1', allowed"),
        ("movingai:x.map#one", "map: got 'movingai:x.map#one', allowed"),
        ("movingai:gone.map", "gone.map: no such file; allowed an existing MovingAI map"),
    ],
)
def test_bad_movingai_specs(spec, message):
    with pytest.raises(ValueError) as err:
        load_map(spec)
    assert str(err.value).startswith(message)


def test_movingai_scenario_index_errors(tmp_path):
    path = corridor(tmp_path)
    scen = tmp_path / "corridor.map.scen"
    with pytest.raises(ValueError) as err:
        load_map(f"movingai:{path}#5")
    assert str(err.value) == (f"{scen}: scenario #5: the file has 5 scenario lines; allowed 0 to 4")
    scen.write_text("version 1\n")
    with pytest.raises(ValueError, match=r"scenario #0: the file has no scenario lines"):
        load_map(f"movingai:{path}")
    scen.unlink()
    with pytest.raises(ValueError) as err:
        load_map(f"movingai:{path}#1")
    assert str(err.value) == (
        f"{path}: scenario #1: no corridor.map.scen or corridor.scen beside it; allowed a map "
        "with a .scen file"
    )
    with pytest.raises(ValueError, match=r"scenario: got True, allowed an integer >= 0"):
        read_movingai(path, scenario=True)
    with pytest.raises(ValueError, match=r"^connectivity: got 6, allowed 4 or 8$"):
        read_movingai(path, connectivity=6)


SAMPLE = Path(__file__).parent / "data" / "sample.map"


def test_a_bare_map_path_is_read_by_its_header():
    # the sample's .scen holds two scenarios; the bare path and movingai: read the same map
    for scenario in (None, 0, 1):
        suffix = "" if scenario is None else f"#{scenario}"
        bare, spec = load_map(f"{SAMPLE}{suffix}"), load_map(f"movingai:{SAMPLE}{suffix}")
        assert bare == spec
        assert bare.connectivity == 8  # the benchmark's octile moves, as for movingai:
        scen = read_movingai_scen(SAMPLE.parent / "sample.map.scen")[scenario or 0]
        assert octile_astar(bare.obstacles, bare.start, bare.goal)[1] == pytest.approx(
            scen.optimal_length, abs=1e-6
        )
    assert load_map(str(SAMPLE), connectivity=4).connectivity == 4


def test_a_bare_map_path_keeps_the_header_errors(tmp_path):
    path = write(tmp_path, "corridor.map", CORRIDOR.replace("height 3", "height 4"))
    with pytest.raises(ValueError, match=r"corridor\.map: got 3 map rows, the header says height"):
        load_map(str(path))
    renamed = write(tmp_path, "corridor.grid", CORRIDOR)  # the header, not the suffix, decides
    good = write(tmp_path, "good.map", CORRIDOR)
    assert np.array_equal(load_map(str(renamed)).obstacles, load_map(f"movingai:{good}").obstacles)


def test_a_file_with_no_known_header_gets_one_line_listing_the_formats(tmp_path):
    path = write(tmp_path, "plain.map", "#..G\n....\nS...\n")
    with pytest.raises(ValueError) as err:
        load_map(str(path))
    assert str(err.value) == (
        f"{path}: unknown map file type '.map' and no known header (line 1 '#..G'); allowed a "
        "MovingAI map (first line 'type octile'), an ASCII .txt ('#' obstacle, '.' free, 'S' "
        "start, 'G' goal), a ROS map_server .yaml (give the YAML, not the image), or an "
        "explicit 'movingai:PATH.map[#N]'"
    )
    binary = tmp_path / "image.bin"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
    with pytest.raises(ValueError, match=r"image\.bin: unknown map file type '\.bin' and no known"):
        load_map(str(binary))
    result = run_cli("map", str(path))
    assert_one_error_line(result, "plain.map", "no known header")
    assert "MovingAI" in result.err and "ROS" in result.err and "ASCII" in result.err


def test_other_specs_keep_connectivity_4_by_default():
    assert load_map("paper").connectivity == 4
    assert load_map("random:3").connectivity == 4


def test_cli_map_command_reads_movingai(tmp_path):
    path = corridor(tmp_path)
    result = run_cli("map", f"movingai:{path}#2", "--connectivity", "8")
    assert result.code == 0, result.err
    assert result.out.splitlines()[:3] == ["..G...", "...#..", "S....#"]
    assert "start (0, 0), goal (2, 2), shortest path 2 moves" in result.out
    bad = run_cli("map", f"movingai:{write(tmp_path, 'asym.map', ASYM)}", "--connectivity", "8")
    assert_one_error_line(bad, "asym.map", "no 8-connected path")


# --- octile A* -----------------------------------------------------------------------------------


def test_octile_distance_and_length_by_hand():
    assert octile_distance((0, 0), (4, 2)) == pytest.approx(2 + 2 * R2)  # 2 diagonal, 2 straight
    assert octile_distance((3, 1), (3, 1)) == 0
    assert octile_length([(0, 0)]) == 0
    assert octile_length([(0, 0), (1, 1), (1, 2), (0, 3)]) == pytest.approx(1 + 2 * R2)
    with pytest.raises(ValueError, match=r"path: step 1 from \(1, 1\) to \(3, 1\) is not a unit"):
        octile_length([(0, 0), (1, 1), (3, 1)])


def test_octile_astar_open_room():
    # Empty 5 x 5: (0, 0) -> (4, 2) is 2 diagonals + 2 straight = 2 + 2 sqrt 2 = 4.8284.
    path, length = octile_astar(np.zeros((5, 5), bool), (0, 0), (4, 2))
    assert length == pytest.approx(2 + 2 * R2, abs=1e-12)
    assert len(path) == 5 and path[0] == (0, 0) and path[-1] == (4, 2)
    assert octile_astar(np.zeros((5, 5), bool), (2, 2), (2, 2)) == ([(2, 2)], 0.0)


def test_octile_astar_does_not_cut_corners():
    # y=1  .G
    # y=0  S@     (0, 0) -> (1, 1) would cut (1, 0): up then right = 2.
    obs = parse_movingai_map("type octile\nheight 2\nwidth 2\nmap\n..\n.@\n")
    assert octile_astar(obs, (0, 0), (1, 1)) == ([(0, 0), (0, 1), (1, 1)], 2.0)


def test_octile_optimum_is_not_the_fewest_moves_path():
    # The corridor, (0, 0) -> (5, 1) (see CORRIDOR_SCEN line 2): fewest moves is 5, with three
    # diagonals (2 + 3 sqrt 2 = 6.2426); least length is 6 straight moves.
    obs = parse_movingai_map(CORRIDOR)
    path, length = octile_astar(obs, (0, 0), (5, 1))
    assert path == [(0, 0), (1, 0), (2, 0), (3, 0), (4, 0), (4, 1), (5, 1)]
    assert length == 6.0
    fewest = astar(obs, (0, 0), (5, 1), 8)
    assert len(fewest) - 1 == 5 < len(path) - 1
    assert octile_length(fewest) == pytest.approx(2 + 3 * R2, abs=1e-12)


def test_octile_astar_unreachable_blocked_and_four_connected():
    obs = parse_movingai_map(ASYM)
    assert octile_astar(obs, (0, 0), (3, 2)) is None  # see the unreachable test above
    assert octile_astar(obs, (0, 0), (2, 0)) is None  # goal on 'O'
    # Swamp map, 4-connected: Manhattan moves of cost 1; (0, 0) -> (2, 2) is 4.
    path, length = octile_astar(parse_movingai_map(SWAMP), (0, 0), (2, 2), connectivity=4)
    assert length == 4.0 and len(path) == 5
    with pytest.raises(ValueError, match=r"connectivity: got 6, allowed 4 or 8"):
        octile_astar(obs, (0, 0), (3, 2), connectivity=6)
    with pytest.raises(ValueError, match=r"goal: got \(4, 0\), allowed a cell inside"):
        octile_astar(obs, (0, 0), (4, 0))


@pytest.mark.parametrize(
    "map_text, scen_text, expected",
    [(CORRIDOR, CORRIDOR_SCEN, CORRIDOR_CELLS), (SWAMP, SWAMP_SCEN, SWAMP_CELLS)],
    ids=["corridor", "swamp"],
)
def test_octile_astar_reproduces_scen_optimal_lengths(tmp_path, map_text, scen_text, expected):
    map_path = write(tmp_path, "m.map", map_text)
    write(tmp_path, "m.map.scen", scen_text)
    obs = read_movingai_map(map_path)
    scens = read_movingai_scen(tmp_path / "m.map.scen", obs)
    assert len(scens) == len(expected)
    for i, (scen, (start, goal, by_hand)) in enumerate(zip(scens, expected, strict=True)):
        assert scen.optimal_length == pytest.approx(by_hand, abs=1e-6)  # the file matches the hand
        m = load_map(f"movingai:{map_path}#{i}")
        assert (m.start, m.goal) == (start, goal)
        path, length = octile_astar(m.obstacles, m.start, m.goal, m.connectivity)
        assert abs(length - scen.optimal_length) <= 1e-6
        assert octile_length(path) == length
        for a, b in itertools.pairwise(path):  # every step a legal gridnav move
            assert b in set(neighbours(m.obstacles, *a, 8))


def _dijkstra(obs, start, goal) -> float:
    """Reference: plain Dijkstra over ``neighbours`` with weights 1 / sqrt 2; inf if none."""
    best = {start: 0.0}
    heap = [(0.0, start)]
    while heap:
        d, cell = heapq.heappop(heap)
        if cell == goal:
            return d
        if d > best[cell]:
            continue
        for nxt in neighbours(obs, *cell, 8):
            nd = d + (R2 if nxt[0] != cell[0] and nxt[1] != cell[1] else 1.0)
            if nd < best.get(nxt, math.inf):
                best[nxt] = nd
                heapq.heappush(heap, (nd, nxt))
    return math.inf


def test_octile_astar_matches_dijkstra_on_random_maps():
    rng = np.random.default_rng(7)
    for seed in range(30):
        obs = generate_map(seed, 9, 7, density=(0.2, 0.35), connectivity=8).obstacles
        free = [(int(x), int(y)) for y, x in np.argwhere(~obs)]
        start, goal = (free[i] for i in rng.choice(len(free), 2, replace=False))
        result = octile_astar(obs, start, goal)
        reference = _dijkstra(obs, start, goal)
        if result is None:
            assert reference == math.inf
        else:
            assert result[1] == pytest.approx(reference, abs=1e-9)
            assert result[0][0] == start and result[0][-1] == goal


def test_error_messages_are_one_line(tmp_path):
    path = write(tmp_path, "m.map", HEADER + "@..G\n.x.W\nS.O.\n")
    with pytest.raises(ValueError) as err:
        load_map(f"movingai:{path}")
    assert re.fullmatch(
        r"[^\n]*m\.map: line 6, column 2: unknown symbol 'x'; [^\n]*", str(err.value)
    )
