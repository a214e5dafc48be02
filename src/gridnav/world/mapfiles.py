"""Map files: the ASCII format (read and write), ROS ``map_server`` maps (YAML + PGM), MovingAI
benchmark maps and scenarios (``.map`` + ``.scen``), and :func:`load_map`, which turns a
command-line map spec into a :class:`~gridnav.world.maps.GridMap`.

ASCII: one text line per row, ``#`` obstacle, ``.`` free, ``S`` start, ``G`` goal; the top text
line is the highest y (as the map is drawn), so line ``i`` of ``H`` holds ``y = H - 1 - i``.

ROS: the YAML of ``map_server`` (``image``, ``resolution``, ``origin``, ``negate``,
``occupied_thresh``, ``free_thresh``, optional ``mode``) and the PGM image it names; the image's
top row is the map's highest y. See :func:`read_ros_map` for how pixels become obstacles.

MovingAI (Sturtevant 2012): a ``.map`` is a short header and rows of symbols, the first row the
top of the map; a ``.scen`` lists start/goal pairs counted from the top-left with their optimal
octile lengths. See :func:`parse_movingai_map`, :func:`parse_movingai_scen` and
:func:`read_movingai`.

Every file is checked before it is parsed (see :func:`read_bytes`); every problem is a
``ValueError`` that names the file.
"""

from __future__ import annotations

import math
import os
import re
import stat
import tempfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from gridnav.validation import suggest
from gridnav.world.maps import MAX_SIZE, MIN_SIZE, GridMap, generate_map, paper_map

ASCII_CHARS = "#.SG"


def _a(noun: str) -> str:
    """``noun`` with its indefinite article."""
    return ("an " if noun[:1].lower() in "aeiou" else "a ") + noun


MAX_MAP_FILE_BYTES = 4 * 1024 * 1024
"""The largest map file (ASCII text, ROS YAML or PGM image) gridnav reads: 4 MiB. A 256x256 map,
the largest gridnav allows, needs at most about 400 KiB in any of these formats."""

ROS_MODES = ("trinary", "scale", "raw")
ROS_REQUIRED_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")

_ALLOWED_CHARS = "allowed '#' (obstacle), '.' (free), 'S' (start), 'G' (goal)"


# ---------------------------------------------------------------------------------------------
# ASCII
# ---------------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------------
# Files: the checks every reader shares
# ---------------------------------------------------------------------------------------------


def _as_path(path) -> Path:
    if not isinstance(path, str | os.PathLike):
        raise ValueError(f"path: got {path!r}, allowed a str or os.PathLike")
    return Path(path)


def read_bytes(path, what: str = "map file") -> bytes:
    """The bytes of ``path``, refusing (with a ``ValueError`` naming the path) a missing file, a
    directory, anything that is not a regular file, and files over ``MAX_MAP_FILE_BYTES``."""
    path = _as_path(path)
    try:
        info = path.stat()
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file; allowed an existing {what}") from None
    except ValueError as err:  # e.g. an embedded NUL character
        raise ValueError(f"{path!r}: invalid path ({err}); allowed a file path") from None
    except OSError as err:
        raise ValueError(
            f"{path}: cannot read ({err.strerror}); allowed a readable {what}"
        ) from err
    if stat.S_ISDIR(info.st_mode):
        raise ValueError(f"{path}: is a directory; allowed {_a(what)} file")
    if not stat.S_ISREG(info.st_mode):
        raise ValueError(f"{path}: is not a regular file; allowed {_a(what)} file")
    too_big = (
        f"{path}: is larger than MAX_MAP_FILE_BYTES = {MAX_MAP_FILE_BYTES} bytes (4 MiB); "
        f"allowed {_a(what)} of at most that size"
    )
    if info.st_size > MAX_MAP_FILE_BYTES:
        raise ValueError(too_big)
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_MAP_FILE_BYTES + 1)
    except OSError as err:
        raise ValueError(
            f"{path}: cannot read ({err.strerror}); allowed a readable {what}"
        ) from err
    if len(data) > MAX_MAP_FILE_BYTES:  # the file grew after stat
        raise ValueError(too_big)
    return data


def read_text(path, what: str = "map file") -> str:
    """The text of ``path`` (UTF-8, an optional byte-order mark), with the checks of
    :func:`read_bytes`; binary or non-UTF-8 content is a ``ValueError`` naming the path."""
    data = read_bytes(path, what)
    if b"\x00" in data:
        raise ValueError(f"{path}: looks binary (contains NUL bytes); allowed a UTF-8 {what}")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise ValueError(
            f"{path}: is not UTF-8 text (byte 0x{data[err.start]:02x} at offset {err.start}); "
            f"allowed a UTF-8 {what}"
        ) from None


# ---------------------------------------------------------------------------------------------
# PGM (Netpbm grayscale): P5 binary and P2 plain, maxval 1..65535
# ---------------------------------------------------------------------------------------------

_PGM_SPACE = b" \t\n\r\x0b\x0c"
_PGM_DIGITS = b"0123456789"


def _pgm_header(data: bytes, source: str) -> tuple[bytes, int, int, int, int]:
    """(magic, width, height, maxval, offset of the first raster byte)."""
    magic = data[:2]
    if magic not in (b"P5", b"P2"):
        raise ValueError(
            f"{source}: not a PGM image (starts with {data[:2]!r}); allowed a PGM, binary 'P5' "
            "or plain 'P2' (convert PNG and others to PGM first)"
        )
    pos, fields, n = 2, [], len(data)
    for label in ("width", "height", "maxval"):
        if pos < n and data[pos] not in _PGM_SPACE and data[pos] != ord("#"):
            raise ValueError(f"{source}: malformed PGM header at byte {pos}; allowed whitespace")
        while pos < n and (data[pos] in _PGM_SPACE or data[pos] == ord("#")):
            if data[pos] == ord("#"):  # a comment runs to the end of its line
                while pos < n and data[pos] not in b"\r\n":
                    pos += 1
            else:
                pos += 1
        begin = pos
        while pos < n and data[pos] in _PGM_DIGITS:
            pos += 1
        if pos == begin:
            what = "ends" if pos >= n else f"has {data[pos : pos + 1]!r} at byte {pos}"
            raise ValueError(
                f"{source}: truncated or malformed PGM header ({label} missing: the header "
                f"{what}); allowed a decimal {label}"
            )
        if pos - begin > 9:
            raise ValueError(f"{source}: PGM {label} has {pos - begin} digits; allowed at most 9")
        fields.append(int(data[begin:pos]))
    width, height, maxval = fields
    if pos >= n or data[pos] not in _PGM_SPACE:
        raise ValueError(
            f"{source}: truncated or malformed PGM header (no whitespace after maxval at byte "
            f"{pos}); allowed one whitespace character before the pixels"
        )
    if width < 1 or height < 1:
        raise ValueError(f"{source}: PGM size {width}x{height}; allowed at least 1x1")
    if width > MAX_SIZE or height > MAX_SIZE:
        raise ValueError(
            f"{source}: map is {width}x{height} pixels, bigger than {MAX_SIZE}x{MAX_SIZE}; "
            f"allowed at most {MAX_SIZE} pixels on each side"
        )
    if not 1 <= maxval <= 65535:
        raise ValueError(f"{source}: PGM maxval {maxval}; allowed 1 to 65535")
    return magic, width, height, maxval, pos + 1


def parse_pgm(data: bytes, source: str = "PGM") -> tuple[np.ndarray, int]:
    """``(pixels, maxval)`` of a PGM image: ``pixels`` is ``u16[H, W]`` as stored, top row first;
    ``maxval`` the header's white value. P5 (binary; 2 bytes big-endian per pixel when maxval
    > 255) and P2 (plain decimal), ``#`` comments in the header (and in a P2 raster). A P5 file
    may hold more after the first image (Netpbm allows several); only the first is read. Any
    problem is a ``ValueError`` naming ``source``; sides over ``MAX_SIZE`` are refused."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise ValueError(f"{source}: got {type(data).__name__}, allowed PGM bytes")
    data = bytes(data)
    magic, width, height, maxval, pos = _pgm_header(data, source)
    count = width * height
    if magic == b"P5":
        itemsize = 1 if maxval < 256 else 2
        need = count * itemsize
        if len(data) - pos < need:
            raise ValueError(
                f"{source}: truncated PGM raster: {len(data) - pos} bytes for a {width}x{height} "
                f"image, allowed exactly {need}"
            )
        dtype = np.uint8 if itemsize == 1 else np.dtype(">u2")
        pixels = np.frombuffer(data, dtype=dtype, count=count, offset=pos).astype(np.uint16)
    else:
        body = re.sub(rb"#[^\r\n]*", b" ", data[pos:])
        tokens = body.split()
        if len(tokens) != count:
            problem = "truncated PGM raster" if len(tokens) < count else "extra PGM samples"
            raise ValueError(
                f"{source}: {problem}: {len(tokens)} samples for a {width}x{height} image, "
                f"allowed exactly {count}"
            )
        for tok in tokens:
            if len(tok) > 5 or not tok.isdigit():
                raise ValueError(
                    f"{source}: PGM sample {tok[:12]!r} is not a number in [0, {maxval}]"
                )
        pixels = np.array([int(tok) for tok in tokens], dtype=np.int64)
    if pixels.max() > maxval:
        bad = int(np.argmax(pixels > maxval))
        raise ValueError(
            f"{source}: PGM sample {int(pixels[bad])} at row {bad // width + 1}, column "
            f"{bad % width + 1} exceeds maxval {maxval}; allowed 0 to {maxval}"
        )
    return pixels.astype(np.uint16).reshape(height, width), maxval


# ---------------------------------------------------------------------------------------------
# ROS map_server maps
# ---------------------------------------------------------------------------------------------


def _ros_number(source, key, value, low=None, high=None, positive=False) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    value_f = float(value) if ok else float("nan")
    if positive:
        allowed = "a number > 0"
        ok = ok and np.isfinite(value_f) and value_f > 0
    else:
        allowed = f"a number in [{low}, {high}]"
        ok = ok and low <= value_f <= high  # NaN fails
    if not ok:
        raise ValueError(f"{source}: {key}: got {value!r}, allowed {allowed}")
    return value_f


def _nearest_free(free: np.ndarray, corner: tuple[int, int]) -> tuple[int, int] | None:
    """The free cell (x, y) nearest ``corner`` (Euclidean); ties go to the cell nearer the
    corner's row, then nearer its column."""
    ys, xs = np.nonzero(free)
    if len(xs) == 0:
        return None
    cx, cy = corner
    dx, dy = np.abs(xs - cx), np.abs(ys - cy)
    best = np.lexsort((dx, dy, dx * dx + dy * dy))[0]
    return int(xs[best]), int(ys[best])


def _ros_settings(path: Path):
    """``(image, negate, occupied_thresh, free_thresh, mode)`` of a map_server YAML, checked."""
    import yaml  # PyYAML: only map loading needs it

    text = read_text(path, "ROS map YAML")
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as err:
        detail = " ".join(str(err).split())[:200]
        raise ValueError(f"{path}: malformed YAML ({detail}); allowed a map_server YAML") from None
    if not isinstance(doc, dict):
        raise ValueError(
            f"{path}: YAML holds a {type(doc).__name__}, allowed a mapping with keys "
            f"{', '.join(ROS_REQUIRED_KEYS)}"
        )
    missing = [key for key in ROS_REQUIRED_KEYS if key not in doc]
    if missing:
        raise ValueError(
            f"{path}: missing key(s) {', '.join(missing)}; a map_server YAML needs "
            f"{', '.join(ROS_REQUIRED_KEYS)} (mode optional)"
        )
    image = doc["image"]
    if not isinstance(image, str) or not image.strip():
        raise ValueError(f"{path}: image: got {image!r}, allowed the path of a PGM image")
    _ros_number(path, "resolution", doc["resolution"], positive=True)
    origin = doc["origin"]
    if not (
        isinstance(origin, list)
        and len(origin) == 3
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in origin)
        and all(np.isfinite(float(v)) for v in origin)
    ):
        raise ValueError(f"{path}: origin: got {origin!r}, allowed [x, y, yaw] of three numbers")
    negate = doc["negate"]
    if negate not in (0, 1) or isinstance(negate, float):
        raise ValueError(f"{path}: negate: got {negate!r}, allowed 0 or 1")
    occupied = _ros_number(path, "occupied_thresh", doc["occupied_thresh"], 0, 1)
    free_t = _ros_number(path, "free_thresh", doc["free_thresh"], 0, 1)
    if free_t >= occupied:
        raise ValueError(
            f"{path}: free_thresh: got {free_t}, not below occupied_thresh {occupied}; "
            "allowed free_thresh < occupied_thresh"
        )
    mode = doc.get("mode", "trinary")
    if mode not in ROS_MODES:
        raise ValueError(f"{path}: mode: got {mode!r}, allowed one of {', '.join(ROS_MODES)}")

    return image, negate, occupied, free_t, mode


def read_ros_map(yaml_path, start=None, goal=None, connectivity: int = 4) -> GridMap:
    """The map of a ROS ``map_server`` YAML file and the PGM image it names.

    The YAML needs ``image`` (a path, relative ones resolved against the YAML's folder),
    ``resolution`` (> 0), ``origin`` ([x, y, yaw]), ``negate`` (0 or 1), ``occupied_thresh`` and
    ``free_thresh`` (in [0, 1], free below occupied); ``mode`` is optional: ``trinary``
    (default), ``scale`` or ``raw``. ``resolution`` and ``origin`` are checked but not used: cells
    are pixels. The image is a PGM (P5 or P2, maxval up to 65535); its top row is the map's
    highest y.

    Each pixel ``v`` (of ``maxval``) gives an occupancy ``p`` as in ``map_server``:
    ``p = (maxval - v) / maxval`` if ``negate`` is 0 (dark = occupied), else ``p = v / maxval``.
    The cell is occupied if ``p > occupied_thresh``, free if ``p < free_thresh``, and unknown
    otherwise. **Unknown cells are obstacles** (a planner must not route through what nobody
    has seen), and so are the in-between cells of ``scale`` mode. In ``raw`` mode the pixel,
    scaled to 0..255, is the occupancy value itself: 0..100 a percentage ``p * 100`` (negate
    ignored, as in nav2), anything above 100 unknown; the thresholds then apply to ``p``.

    ``start`` and ``goal`` default to None, meaning: start is the free cell nearest the
    lower-left corner (0, 0) and goal the free cell nearest the upper-right corner
    (W - 1, H - 1), by Euclidean distance (ties go to the cell nearer the corner's row, then
    column). The map must be solvable between them. Every problem (YAML missing or malformed,
    image missing, PGM malformed or truncated, thresholds out of range, a map bigger than
    256x256, no path) is a ``ValueError`` naming the file.
    """
    path = _as_path(yaml_path)
    image, negate, occupied, free_t, mode = _ros_settings(path)
    image_path = Path(image)
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    try:
        data = read_bytes(image_path, "PGM image")
    except ValueError as err:
        raise ValueError(f"{path}: image: {err}") from None
    pixels, maxval = parse_pgm(data, source=f"{path}: image {image_path}")

    values = pixels.astype(np.float64)
    if mode == "raw":
        # Values above 100 (unknown) give p > 1 >= free_thresh: never free.
        p = np.rint(values * 255 / maxval) / 100
    else:
        p = values / maxval if negate else (maxval - values) / maxval
    free = p < free_t
    free = free[::-1]  # image top row = highest y; grid row 0 = y 0
    h, w = free.shape
    if start is None:
        start = _nearest_free(free, (0, 0))
    if goal is None:
        goal = _nearest_free(free, (w - 1, h - 1))
    if start is None or goal is None:
        raise ValueError(
            f"{path}: no free cell in the {w}x{h} image (free means p < free_thresh = "
            f"{free_t}); allowed a map with free space"
        )
    try:
        return GridMap(~free, start, goal, connectivity, name=path.stem)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None


# ---------------------------------------------------------------------------------------------
# MovingAI benchmark maps and scenarios (Sturtevant 2012)
# ---------------------------------------------------------------------------------------------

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


# ---------------------------------------------------------------------------------------------
# Map specs
# ---------------------------------------------------------------------------------------------

_RANDOM = re.compile(r"random:([0-9]{1,19})(?::([0-9]{1,4})x([0-9]{1,4}))?")
_SPEC_FORMS = (
    "'paper', 'random:SEED', 'random:SEED:WxH', 'family:NAME:WxH:SEED[:k=v,...]', a bundled "
    "map name, a .txt or .yaml path, a MovingAI .map path (read by its header), "
    "'movingai:PATH.map' or 'movingai:PATH.map#N'"
)
_FAMILY_SPEC = re.compile(r"family:([a-z]+):(\d+)x(\d+):(\d+)(?::(.+))?")
_FAMILY_FORM = (
    "allowed 'family:NAME:WxH:SEED' or 'family:NAME:WxH:SEED:k=v,...' (e.g. "
    "'family:maze:10x10:3' or 'family:random:20x20:1:density=0.3')"
)
_MOVINGAI_SPEC = "allowed 'movingai:PATH.map' or 'movingai:PATH.map#N' with N an integer >= 0"


def bundled_maps() -> tuple[str, ...]:
    """Names of the example maps in ``gridnav/world/maps_data`` (ASCII), for :func:`load_map`."""
    folder = resources.files("gridnav.world") / "maps_data"
    if not folder.is_dir():
        return ()
    return tuple(sorted(p.name[:-4] for p in folder.iterdir() if p.name.endswith(".txt")))


def _family_spec(spec: str, connectivity: int) -> GridMap:
    """The map of ``family:NAME:WxH:SEED[:k=v,...]`` (:func:`gridnav.world.families.make_family`;
    numbers in ``k=v`` are read as numbers, ``rooms=3x2`` as a pair)."""
    from gridnav.world.families import make_family

    match = _FAMILY_SPEC.fullmatch(spec)
    if not match:
        raise ValueError(f"map: got {spec!r}, {_FAMILY_FORM}")
    params = {}
    for item in (match[5] or "").split(","):
        if not item:
            continue
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"map: got {spec!r}: parameter {item!r} is not k=v; {_FAMILY_FORM}")
        params[key] = _spec_number(value)
    size = (int(match[2]), int(match[3]))
    try:
        return make_family(match[1], size, int(match[4]), connectivity=connectivity, **params)
    except (ValueError, TypeError) as err:
        raise ValueError(f"map {spec!r}: {err}") from None


def _spec_number(text: str):
    """``"0.3"`` -> 0.3, ``"2"`` -> 2, ``"3x2"`` -> (3, 2); anything else stays text."""
    if re.fullmatch(r"\d+x\d+", text):
        a, b = text.split("x")
        return (int(a), int(b))
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _random_map(spec: str, connectivity: int) -> GridMap:
    """The map of ``random:SEED`` or ``random:SEED:WxH``."""
    match = _RANDOM.fullmatch(spec)
    if not match:
        raise ValueError(
            f"map: got {spec!r}, allowed 'random:SEED' or 'random:SEED:WxH' with SEED an "
            "integer >= 0 and W, H integers (e.g. 'random:7' or 'random:7:20x15')"
        )
    seed = int(match[1])
    try:
        if match[2] is None:
            return generate_map(seed, connectivity=connectivity)
        width, height = int(match[2]), int(match[3])
        label = f"random-{seed}-{width}x{height}"
        return generate_map(seed, width, height, connectivity=connectivity, name=label)
    except ValueError as err:
        raise ValueError(f"map {spec!r}: {err}") from None


def _movingai_spec(spec: str, connectivity: int) -> GridMap:
    """The map of ``movingai:PATH.map`` or ``movingai:PATH.map#N``."""
    rest = spec[len("movingai:") :]
    head, hash_sign, tail = rest.rpartition("#")
    scenario = None
    if hash_sign and head.lower().endswith(".map"):
        if not (tail.isascii() and tail.isdecimal()) or len(tail) > 9:
            raise ValueError(f"map: got {spec!r}, {_MOVINGAI_SPEC}")
        rest, scenario = head, int(tail)
    if not rest.lower().endswith(".map") or len(rest) <= len(".map"):
        raise ValueError(f"map: got {spec!r}, {_MOVINGAI_SPEC}")
    return read_movingai(rest, scenario, connectivity)


_HEADER_FORMATS = (
    "allowed a MovingAI map (first line 'type octile'), an ASCII .txt ('#' obstacle, '.' free, "
    "'S' start, 'G' goal), a ROS map_server .yaml (give the YAML, not the image), or an "
    "explicit 'movingai:PATH.map[#N]'"
)


def _map_by_header(spec: str, connectivity: int) -> GridMap | None:
    """The map of a file whose name says nothing of its format, read by its first line:
    ``PATH`` or ``PATH#N`` (scenario N) whose file opens with ``type`` is a MovingAI map (as
    ``movingai:PATH[#N]``). None if no such file exists; a file with no known header is a
    ``ValueError`` listing the formats."""
    candidates = [(spec, None)]
    head, hash_sign, tail = spec.rpartition("#")
    if hash_sign and head and tail.isascii() and tail.isdecimal() and len(tail) <= 9:
        candidates.append((head, int(tail)))
    for name, scenario in candidates:
        path = Path(name)
        if not path.is_file():
            continue
        with open(path, "rb") as f:
            first = f.read(256).split(b"\n", 1)[0]
        first = first.decode("utf-8-sig", "replace").strip()
        if first.split(" ", 1)[0].lower() == "type":
            return read_movingai(path, scenario, connectivity)
        suffix = path.suffix.lower() or "(none)"
        raise ValueError(
            f"{path}: unknown map file type {suffix!r} and no known header (line 1 "
            f"{first[:40]!r}); {_HEADER_FORMATS}"
        )
    return None


def load_map(spec, connectivity: int | None = None) -> GridMap:
    """The map a spec names (the ``--map`` of the CLI), with ``connectivity`` moves:

    - ``"paper"``: :func:`~gridnav.world.maps.paper_map`;
    - ``"random:SEED"`` / ``"random:SEED:WxH"``: :func:`~gridnav.world.maps.generate_map` of that
      seed,
      10x10 or W wide and H high;
    - a bundled example's name (:func:`bundled_maps`);
    - a path to an ASCII ``.txt`` file (:func:`read_ascii`) or a ROS ``.yaml``
      (:func:`read_ros_map`, default start and goal);
    - a path to any other file (``PATH.map``, say) is read by its first line: a MovingAI
      header (``type octile``) makes it ``"movingai:PATH"``, and ``PATH#N`` picks scenario
      ``N`` as below; a file with no known header is refused with the formats listed;
    - ``"movingai:PATH.map"``: a MovingAI benchmark map (:func:`read_movingai`), start and goal
      from the first scenario line of the ``.scen`` beside it (``PATH.map.scen`` or
      ``PATH.scen``), else the free cells nearest the lower-left and upper-right corners;
      ``"movingai:PATH.map#N"``: start and goal from scenario line ``N`` (0-based among the
      scenario lines).

    ``connectivity`` None (the default) means each format's own: 8 (octile, the benchmark's
    moves) for MovingAI maps (``movingai:`` or found by header), 4 for everything else. An
    explicit 4 or 8 is used for every spec, MovingAI maps included (4 keeps every goal
    reachable: see :func:`read_movingai`). Callers that always pass a number (the CLI's
    ``--connectivity`` defaults to 4) therefore get 4-connected MovingAI maps unless they ask
    for 8.

    Names win over files of the same name. Files are refused when missing, directories, larger
    than ``MAX_MAP_FILE_BYTES`` or (ASCII) not UTF-8 text; an unknown name gets the nearest
    known one suggested. Every problem is a ``ValueError``.
    """
    if isinstance(spec, os.PathLike):
        spec = os.fspath(spec)
    if not isinstance(spec, str):
        raise ValueError(f"map: got {spec!r}, allowed {_SPEC_FORMS}")
    if not spec.strip():
        raise ValueError(f"map: got an empty spec {spec!r}, allowed {_SPEC_FORMS}")
    if spec.startswith("movingai:"):
        return _movingai_spec(spec, 8 if connectivity is None else connectivity)
    if spec.startswith("family:"):
        return _family_spec(spec, 4 if connectivity is None else connectivity)
    given, connectivity = connectivity, 4 if connectivity is None else connectivity
    if spec == "paper":
        return paper_map(connectivity)
    if spec.startswith("random:"):
        return _random_map(spec, connectivity)
    names = bundled_maps()
    if spec in names:
        text = (resources.files("gridnav.world") / "maps_data" / f"{spec}.txt").read_text("utf-8")
        return parse_ascii(text, connectivity, name=spec)
    path = Path(spec)
    suffix = path.suffix.lower()
    if suffix == ".txt":
        return read_ascii(path, connectivity)
    if suffix in (".yaml", ".yml"):
        return read_ros_map(path, connectivity=connectivity)
    if path.is_dir():
        raise ValueError(f"{path}: is a directory; allowed {_SPEC_FORMS}")
    by_header = _map_by_header(spec, 8 if given is None else given)
    if by_header is not None:
        return by_header
    if os.sep in spec or (os.altsep and os.altsep in spec) or suffix:
        raise ValueError(f"{path}: no such file; allowed {_SPEC_FORMS}")
    known = ("paper", "random", "movingai", *names)
    shown = {"random": "random:SEED", "movingai": "movingai:PATH.map"}
    hint = suggest(spec.split(":")[0], known, cutoff=0.5, show=lambda n: shown.get(n, n))
    raise ValueError(f"map: unknown map {spec!r}{hint}; allowed {_SPEC_FORMS}")
