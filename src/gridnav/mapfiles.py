"""Map files: the ASCII format (read and write) and ROS ``map_server`` maps (YAML + PGM).

ASCII: one text line per row, ``#`` obstacle, ``.`` free, ``S`` start, ``G`` goal; the top text
line is the highest y (as the map is drawn), so line ``i`` of ``H`` holds ``y = H - 1 - i``.
"""

from __future__ import annotations

import numpy as np

from gridnav.maps import GridMap

ASCII_CHARS = "#.SG"


def parse_ascii(text: str, connectivity: int = 4, name: str = "ascii") -> GridMap:
    """A ``GridMap`` from ASCII text (see the module docstring). Blank lines at either end are
    ignored; everything else must be a rectangle of the four characters."""
    lines = [line.rstrip("\r") for line in text.strip("\n").split("\n")]
    lines = [line.rstrip() for line in lines]
    if not lines or not any(lines):
        raise ValueError("map: got an empty ASCII map, allowed rows of '#', '.', 'S', 'G'")
    width = len(lines[0])
    for i, line in enumerate(lines):
        if len(line) != width:
            raise ValueError(
                f"map: row {i + 1} has {len(line)} characters, row 1 has {width}; "
                "allowed only rectangular maps"
            )
        for j, ch in enumerate(line):
            if ch not in ASCII_CHARS:
                raise ValueError(
                    f"map: unknown character {ch!r} at row {i + 1}, column {j + 1}; "
                    "allowed '#' (obstacle), '.' (free), 'S' (start), 'G' (goal)"
                )
    rows = np.array([list(line) for line in reversed(lines)])  # row 0 = y 0
    found = {}
    for ch, label in (("S", "start"), ("G", "goal")):
        ys, xs = np.nonzero(rows == ch)
        if len(xs) != 1:
            raise ValueError(f"{label}: got {len(xs)} '{ch}' cells, allowed exactly one")
        found[label] = (int(xs[0]), int(ys[0]))
    return GridMap(rows == "#", found["start"], found["goal"], connectivity, name)


def format_ascii(grid_map: GridMap) -> str:
    """ASCII text of ``grid_map``; ``parse_ascii(format_ascii(m)) == m``."""
    rows = np.where(grid_map.obstacles, "#", ".").astype("<U1")
    sx, sy = grid_map.start
    gx, gy = grid_map.goal
    rows[sy, sx] = "S"
    rows[gy, gx] = "G"
    return "\n".join("".join(row) for row in rows[::-1]) + "\n"
