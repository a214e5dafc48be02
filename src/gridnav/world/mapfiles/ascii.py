"""The ASCII map format (read and write): one text line per row, ``#`` obstacle, ``.`` free,
``S`` start, ``G`` goal; the top text line is the highest y (as the map is drawn), so line ``i``
of ``H`` holds ``y = H - 1 - i``."""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

import numpy as np

from gridnav.world.mapfiles._common import _as_path, read_text
from gridnav.world.maps import MAX_SIZE, MIN_SIZE, GridMap

ASCII_CHARS = "#.SG"

_ALLOWED_CHARS = "allowed '#' (obstacle), '.' (free), 'S' (start), 'G' (goal)"


def parse_ascii(text: str, connectivity: int = 4, name: str = "ascii") -> GridMap:
    """A ``GridMap`` from ASCII text (see the module docstring). Blank lines at either end and
    trailing spaces are ignored; everything else must be a rectangle of the four characters with
    exactly one ``S`` and one ``G``. Any problem is a ``ValueError``."""
    if not isinstance(text, str):
        raise ValueError(f"map: got {type(text).__name__}, allowed ASCII map text (a str)")
    lines = [line.rstrip("\r").rstrip(" \t") for line in text.strip("\r\n").split("\n")]
    if not any(lines):
        raise ValueError("map: got an empty ASCII map, allowed rows of '#', '.', 'S', 'G'")
    if len(lines) > MAX_SIZE:
        raise ValueError(
            f"map: got {len(lines)} rows, allowed {MIN_SIZE} to {MAX_SIZE} rows (the grid height)"
        )
    width = len(lines[0])
    for i, line in enumerate(lines):
        if len(line) != width:
            raise ValueError(
                f"map: line {i + 1} has {len(line)} characters, line 1 has {width}; "
                "allowed only rectangular maps"
            )
        for j, ch in enumerate(line):
            if ch not in ASCII_CHARS:
                raise ValueError(
                    f"map: unknown character {ch!r} at line {i + 1}, column {j + 1}; "
                    f"{_ALLOWED_CHARS}"
                )
    if width > MAX_SIZE:
        raise ValueError(
            f"map: got {width} columns, allowed {MIN_SIZE} to {MAX_SIZE} columns (the grid width)"
        )
    rows = np.array([list(line) for line in reversed(lines)])  # row 0 = y 0
    found = {}
    for ch, label in (("S", "start"), ("G", "goal")):
        ys, xs = np.nonzero(rows == ch)
        if len(xs) != 1:
            where = ", ".join(f"({x}, {y})" for x, y in zip(xs[:5], ys[:5], strict=True))
            raise ValueError(
                f"{label}: got {len(xs)} '{ch}' cells{' at ' + where if where else ''}, "
                "allowed exactly one"
            )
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


def read_ascii(path, connectivity: int = 4) -> GridMap:
    """The map in the ASCII file ``path`` (UTF-8, an optional byte-order mark and CRLF line ends
    allowed), named after the file's stem. Problems are a ``ValueError`` naming the file."""
    path = _as_path(path)
    text = read_text(path, "ASCII map")
    try:
        return parse_ascii(text, connectivity, name=path.stem)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None


def write_ascii(grid_map: GridMap, path) -> Path:
    """Write ``grid_map`` to ``path`` as ASCII, atomically: the text goes to a temporary file in
    the same folder, which then replaces ``path`` in one step (``os.replace``), so a reader never
    sees half a map. Returns the path written."""
    if not isinstance(grid_map, GridMap):
        raise ValueError(f"grid_map: got {type(grid_map).__name__}, allowed a GridMap")
    path = _as_path(path)
    folder = path.parent
    if not folder.is_dir():
        raise ValueError(f"{path}: folder {folder} does not exist; allowed a path in a folder")
    if path.is_dir():
        raise ValueError(f"{path}: is a directory; allowed a file path")
    text = format_ascii(grid_map)
    mode = stat.S_IMODE(path.stat().st_mode) if path.is_file() else 0o644
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
