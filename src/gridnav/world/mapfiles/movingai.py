"""MovingAI benchmark maps and scenarios (Sturtevant 2012): a ``.map`` is a short header and
rows of symbols, the first row the top of the map; a ``.scen`` lists start/goal pairs counted
from the top-left with their optimal octile lengths. See :func:`parse_movingai_map`,
:func:`parse_movingai_scen` and :func:`read_movingai`."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gridnav.world.mapfiles._common import _as_path, _nearest_free, read_text
from gridnav.world.maps import MAX_SIZE, MIN_SIZE, GridMap

MOVINGAI_PASSABLE = ".GS"
"""``.map`` symbols gridnav treats as free: ``.`` and ``G`` (ground) and ``S`` (swamp, passable
in the benchmark's octile lengths)."""
MOVINGAI_BLOCKED = "@OTW"
"""``.map`` symbols gridnav treats as obstacles: ``@`` and ``O`` (out of bounds), ``T`` (trees)
and ``W`` (water)."""
SCEN_FIELDS = (
    "bucket",
    "map",
    "map width",
    "map height",
    "start x",
    "start y",
    "goal x",
    "goal y",
    "optimal length",
)
"""The nine fields of a ``.scen`` scenario line, in order."""

_MOVINGAI_SYMBOLS = "allowed '.', 'G', 'S' (passable) or '@', 'O', 'T', 'W' (blocked)"
_MOVINGAI_HEADER = "a header of 'type octile', 'height H', 'width W', 'map'"


@dataclass(frozen=True)
class MovingAIScenario:
    """One scenario line of a MovingAI ``.scen`` file, its cells in gridnav's convention."""

    bucket: int
    """The benchmark's difficulty bucket (lengths grouped in steps of 4)."""
    map_name: str
    """The map file the line names (as written; gridnav does not check it)."""
    width: int
    """The map width the line states."""
    height: int
    """The map height the line states."""
    start: tuple[int, int]
    """The start cell (x, y), y up (the file's y, counted down from the top, flipped)."""
    goal: tuple[int, int]
    """The goal cell (x, y), y up."""
    optimal_length: float
    """The benchmark's optimal octile length (straight 1, diagonal sqrt(2), no corner cutting)."""
    line: int
    """The line of the file (1-based) the scenario comes from."""


def _header_value(source: str, lines: list[str], i: int, key: str) -> int:
    """The integer of header line ``i`` (0-based) ``key N``, N in [MIN_SIZE, MAX_SIZE]."""
    allowed = f"allowed '{key} N' with N an integer in [{MIN_SIZE}, {MAX_SIZE}]"
    if i >= len(lines):
        raise ValueError(f"{source}: the file ends at line {i}; allowed {_MOVINGAI_HEADER}")
    parts = lines[i].split()
    digits = len(parts) == 2 and parts[1].isascii() and parts[1].isdecimal()
    if not digits or parts[0] != key or len(parts[1]) > 9:
        raise ValueError(f"{source}: line {i + 1}: got {lines[i]!r}, {allowed}")
    value = int(parts[1])
    if not MIN_SIZE <= value <= MAX_SIZE:
        raise ValueError(
            f"{source}: line {i + 1}: got {key} {value}, {allowed} (gridnav's MIN_SIZE to MAX_SIZE)"
        )
    return value


def _movingai_header(source: str, lines: list[str]) -> tuple[int, int]:
    """``(height, width)`` of the four header lines; height and width may come in either
    order."""
    if not lines or lines[0].split() != ["type", "octile"]:
        got = lines[0] if lines else ""
        raise ValueError(f"{source}: line 1: got {got!r}, allowed 'type octile'")
    first = lines[1].split()[:1] if len(lines) > 1 else []
    keys = ("width", "height") if first == ["width"] else ("height", "width")
    sizes = {key: _header_value(source, lines, i, key) for i, key in enumerate(keys, start=1)}
    if len(lines) < 4:
        raise ValueError(f"{source}: the file ends at line 3; allowed {_MOVINGAI_HEADER}")
    if lines[3].strip() != "map":
        raise ValueError(f"{source}: line 4: got {lines[3]!r}, allowed 'map'")
    return sizes["height"], sizes["width"]


def parse_movingai_map(text: str, source: str = "map") -> np.ndarray:
    """The obstacles ``bool[H, W]`` (indexed ``[y, x]``, row 0 the bottom) of a MovingAI
    ``.map``: the header ``type octile``, ``height H``, ``width W``, ``map``, then ``H`` rows of
    ``W`` symbols, the first row the TOP of the map (so file row ``i`` holds ``y = H - 1 - i``).

    ``.``, ``G`` and ``S`` are free, ``@``, ``O``, ``T`` and ``W`` obstacles (see
    ``MOVINGAI_PASSABLE``, ``MOVINGAI_BLOCKED``). Swamp ``S`` is free: it is passable in the
    benchmark's octile lengths, at the cost of ground; water ``W`` is an obstacle. CRLF line ends,
    trailing spaces and blank lines after the rows are ignored. A missing or malformed header, a
    side outside [MIN_SIZE, MAX_SIZE], a row count or row width other than the header's, and an
    unknown symbol (with its line and column) are each a ``ValueError`` naming ``source``.
    """
    if not isinstance(text, str):
        raise ValueError(f"{source}: got {type(text).__name__}, allowed MovingAI map text (a str)")
    lines = [line.rstrip("\r").rstrip(" \t") for line in text.split("\n")]
    while lines and not lines[-1]:
        lines.pop()
    height, width = _movingai_header(source, lines)
    rows = lines[4:]
    if len(rows) != height:
        raise ValueError(
            f"{source}: got {len(rows)} map rows, the header says height {height}; allowed "
            f"exactly {height} rows"
        )
    symbols = MOVINGAI_PASSABLE + MOVINGAI_BLOCKED
    for i, row in enumerate(rows, start=5):
        if len(row) != width:
            raise ValueError(
                f"{source}: line {i}: got {len(row)} symbols, the header says width {width}; "
                f"allowed exactly {width}"
            )
        for j, ch in enumerate(row):
            if ch not in symbols:
                raise ValueError(
                    f"{source}: line {i}, column {j + 1}: unknown symbol {ch!r}; "
                    f"{_MOVINGAI_SYMBOLS}"
                )
    grid = np.array([list(row) for row in reversed(rows)])  # row 0 = y 0 (the file's last)
    return np.isin(grid, list(MOVINGAI_BLOCKED))


def format_movingai_map(obstacles) -> str:
    """MovingAI ``.map`` text of ``obstacles`` (``bool[H, W]``, indexed ``[y, x]``): ``.`` free,
    ``@`` blocked, the top row (highest y) first. ``parse_movingai_map`` reads it back
    unchanged; the benchmark's other symbols (``G``, ``S``, ``O``, ``T``, ``W``) are not kept."""
    obs = np.asarray(obstacles, dtype=bool)
    if obs.ndim != 2:
        raise ValueError(f"obstacles: got an array of shape {obs.shape}, allowed a 2-D [H, W]")
    h, w = obs.shape
    rows = ["".join("@" if b else "." for b in row) for row in obs[::-1]]
    return f"type octile\nheight {h}\nwidth {w}\nmap\n" + "\n".join(rows) + "\n"


def read_movingai_map(path) -> np.ndarray:
    """The obstacles ``bool[H, W]`` of the MovingAI ``.map`` file ``path`` (see
    :func:`parse_movingai_map`); every problem is a ``ValueError`` naming the file."""
    path = _as_path(path)
    return parse_movingai_map(read_text(path, "MovingAI map"), source=str(path))


def _scen_int(source: str, n: int, field_name: str, token: str) -> int:
    if not (token.isascii() and token.isdecimal()) or len(token) > 9:
        raise ValueError(
            f"{source}: line {n}: {field_name}: got {token!r}, allowed an integer >= 0"
        )
    return int(token)


def _scen_cell(source, n, label, x, y, width, height, obstacles) -> tuple[int, int]:
    """The gridnav cell of the scenario cell ``(x, y)`` (from the top-left), checked."""
    if not (x < width and y < height):
        raise ValueError(
            f"{source}: line {n}: {label}: got ({x}, {y}), allowed a cell of the {width}x{height} "
            f"map (0 <= x < {width}, 0 <= y < {height}, y counted down from the top)"
        )
    cell = (x, height - 1 - y)
    if obstacles is not None and obstacles[cell[1], cell[0]]:
        raise ValueError(
            f"{source}: line {n}: {label}: got ({x}, {y}) (gridnav cell {cell}), which is "
            "blocked; allowed a passable cell"
        )
    return cell


def _scen_line(source: str, n: int, line: str, obstacles) -> MovingAIScenario:
    """The scenario of line ``n`` (1-based) of a ``.scen`` file, checked."""
    fields = line.split()
    if len(fields) != len(SCEN_FIELDS):
        raise ValueError(
            f"{source}: line {n}: got {len(fields)} fields, allowed {len(SCEN_FIELDS)} "
            f"({', '.join(SCEN_FIELDS)})"
        )
    bucket, w, h, sx, sy, gx, gy = (
        _scen_int(source, n, SCEN_FIELDS[i], fields[i]) for i in (0, 2, 3, 4, 5, 6, 7)
    )
    try:
        length = float(fields[8])
    except ValueError:
        length = math.nan
    if not (math.isfinite(length) and length >= 0):
        raise ValueError(
            f"{source}: line {n}: optimal length: got {fields[8]!r}, allowed a finite number >= 0"
        )
    if obstacles is not None and (w, h) != (obstacles.shape[1], obstacles.shape[0]):
        raise ValueError(
            f"{source}: line {n}: map size: got {w}x{h}, the map is "
            f"{obstacles.shape[1]}x{obstacles.shape[0]}; allowed the map's width and height"
        )
    start = _scen_cell(source, n, "start", sx, sy, w, h, obstacles)
    goal = _scen_cell(source, n, "goal", gx, gy, w, h, obstacles)
    return MovingAIScenario(bucket, fields[1], w, h, start, goal, length, n)


def parse_movingai_scen(
    text: str, source: str = "scen", obstacles=None
) -> tuple[MovingAIScenario, ...]:
    """The scenarios of MovingAI ``.scen`` text: the line ``version 1`` (or ``version 1.0``),
    then one scenario a line, nine fields separated by tabs or spaces (``SCEN_FIELDS``):
    bucket, map file, map width, map height, start x, start y, goal x, goal y, optimal length.

    The file's coordinates count x right and y DOWN from the top-left cell; each
    :class:`MovingAIScenario` holds gridnav cells ``(x, height - 1 - y)``. Blank lines are
    skipped. With ``obstacles`` (``bool[H, W]``, the map the scenarios are for) the width and
    height must be the map's and start and goal must be passable; without it, only that they lie
    inside the width and height the line states. Each problem (version line, field count, a
    field that is not a number, a size that disagrees with the map, a cell off the map or
    blocked) is a ``ValueError`` naming ``source`` and the line. The map name is not checked.
    """
    if not isinstance(text, str):
        raise ValueError(f"{source}: got {type(text).__name__}, allowed .scen text (a str)")
    if obstacles is not None:
        obstacles = np.asarray(obstacles, dtype=bool)
    lines = [line.rstrip("\r") for line in text.split("\n")]
    if lines[0].split() not in (["version", "1"], ["version", "1.0"]):
        raise ValueError(
            f"{source}: line 1: got {lines[0]!r}, allowed 'version 1' or 'version 1.0'"
        )
    return tuple(
        _scen_line(source, n, line, obstacles)
        for n, line in enumerate(lines[1:], start=2)
        if line.strip()
    )


def read_movingai_scen(path, obstacles=None) -> tuple[MovingAIScenario, ...]:
    """The scenarios of the MovingAI ``.scen`` file ``path`` (see :func:`parse_movingai_scen`);
    every problem is a ``ValueError`` naming the file (and the line)."""
    path = _as_path(path)
    text = read_text(path, "MovingAI scenario file")
    return parse_movingai_scen(text, source=str(path), obstacles=obstacles)


def movingai_scen_path(map_path) -> Path | None:
    """The ``.scen`` file beside the map ``map_path``, or None: ``NAME.map.scen`` (the
    benchmark's own naming) or ``NAME.scen``. Both present is a ``ValueError``."""
    map_path = _as_path(map_path)
    found = [
        p
        for p in (map_path.with_name(map_path.name + ".scen"), map_path.with_suffix(".scen"))
        if p.exists()
    ]
    if len(found) > 1:
        raise ValueError(
            f"{map_path}: two scenario files beside it, {found[0]} and {found[1]}; allowed one"
        )
    return found[0] if found else None


def read_movingai(
    map_path, scenario: int | None = None, connectivity: int = 8, scen_path=None
) -> GridMap:
    """A ``GridMap`` of the MovingAI ``.map`` file ``map_path``, named after its stem.

    Start and goal come from scenario line ``scenario`` (0-based among the scenario lines) of
    ``scen_path``, by default the ``.scen`` beside the map (:func:`movingai_scen_path`); the map
    is then named ``STEM#N``. With ``scenario`` None the first scenario line is used if there is
    a ``.scen``; with none, start is the free cell nearest the lower-left corner and goal the
    one nearest the upper-right corner, as :func:`read_ros_map` chooses them.

    ``connectivity`` is 8 by default, the benchmark's octile moves (diagonals never cut a blocked
    corner); 4 allows only straight moves. Since a diagonal needs both cells beside it free,
    every diagonal can be replaced by two straight moves, so 4 never makes a goal unreachable;
    it changes the moves (``GridMap.optimal_length``), and the scenario's octile length no
    longer applies. Free and blocked symbols are those of :func:`parse_movingai_map` (swamp ``S``
    free). An unreachable goal, like every other problem, is a ``ValueError`` naming the file.
    """
    map_path = _as_path(map_path)
    if isinstance(connectivity, bool) or connectivity not in (4, 8):
        raise ValueError(f"connectivity: got {connectivity!r}, allowed 4 or 8")
    if scenario is not None and (
        isinstance(scenario, bool) or not isinstance(scenario, int | np.integer) or scenario < 0
    ):
        raise ValueError(f"{map_path}: scenario: got {scenario!r}, allowed an integer >= 0 or None")
    obstacles = read_movingai_map(map_path)
    if scen_path is None:
        scen_path = movingai_scen_path(map_path)
    elif not isinstance(scen_path, str | os.PathLike):
        raise ValueError(f"scen_path: got {scen_path!r}, allowed a str, os.PathLike or None")
    if scen_path is None and scenario is not None:
        raise ValueError(
            f"{map_path}: scenario #{scenario}: no {map_path.name}.scen or "
            f"{map_path.with_suffix('.scen').name} beside it; allowed a map with a .scen file"
        )
    if scen_path is None:
        return _movingai_corners(map_path, obstacles, connectivity)
    scen_path = Path(scen_path)
    scenarios = read_movingai_scen(scen_path, obstacles)
    index = 0 if scenario is None else int(scenario)
    if index >= len(scenarios):
        raise ValueError(
            f"{scen_path}: scenario #{index}: the file has {len(scenarios)} scenario lines; "
            f"allowed 0 to {len(scenarios) - 1}"
            if scenarios
            else f"{scen_path}: scenario #{index}: the file has no scenario lines; allowed one"
        )
    chosen = scenarios[index]
    try:
        return GridMap(
            obstacles, chosen.start, chosen.goal, connectivity, name=f"{map_path.stem}#{index}"
        )
    except ValueError as err:
        raise ValueError(f"{scen_path}: line {chosen.line}: {err}") from None


def _movingai_corners(map_path: Path, obstacles: np.ndarray, connectivity: int) -> GridMap:
    """The map with start and goal the free cells nearest the lower-left and upper-right."""
    h, w = obstacles.shape
    start = _nearest_free(~obstacles, (0, 0))
    goal = _nearest_free(~obstacles, (w - 1, h - 1))
    if start is None:
        raise ValueError(f"{map_path}: no passable cell in the {w}x{h} map; allowed free space")
    try:
        return GridMap(obstacles, start, goal, connectivity, name=map_path.stem)
    except ValueError as err:
        raise ValueError(f"{map_path}: {err}") from None
