"""Map files: the ASCII format (read and write), ROS ``map_server`` maps (YAML + PGM), and
:func:`load_map`, which turns a command-line map spec into a :class:`~gridnav.world.maps.GridMap`.

ASCII: one text line per row, ``#`` obstacle, ``.`` free, ``S`` start, ``G`` goal; the top text
line is the highest y (as the map is drawn), so line ``i`` of ``H`` holds ``y = H - 1 - i``.

ROS: the YAML of ``map_server`` (``image``, ``resolution``, ``origin``, ``negate``,
``occupied_thresh``, ``free_thresh``, optional ``mode``) and the PGM image it names; the image's
top row is the map's highest y. See :func:`read_ros_map` for how pixels become obstacles.

Every file is checked before it is parsed (see :func:`read_bytes`); every problem is a
``ValueError`` that names the file.
"""

from __future__ import annotations

import os
import re
import stat
import tempfile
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
# Map specs
# ---------------------------------------------------------------------------------------------

_RANDOM = re.compile(r"random:([0-9]{1,19})(?::([0-9]{1,4})x([0-9]{1,4}))?")
_SPEC_FORMS = "'paper', 'random:SEED', 'random:SEED:WxH', a bundled map name, a .txt or .yaml path"


def bundled_maps() -> tuple[str, ...]:
    """Names of the example maps in ``gridnav/world/maps_data`` (ASCII), for :func:`load_map`."""
    folder = resources.files("gridnav.world") / "maps_data"
    if not folder.is_dir():
        return ()
    return tuple(sorted(p.name[:-4] for p in folder.iterdir() if p.name.endswith(".txt")))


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


def load_map(spec, connectivity: int = 4) -> GridMap:
    """The map a spec names (the ``--map`` of the CLI):

    - ``"paper"``: :func:`~gridnav.world.maps.paper_map`;
    - ``"random:SEED"`` / ``"random:SEED:WxH"``: :func:`~gridnav.world.maps.generate_map` of that
      seed,
      10x10 or W wide and H high;
    - a bundled example's name (:func:`bundled_maps`);
    - a path to an ASCII ``.txt`` file (:func:`read_ascii`) or a ROS ``.yaml``
      (:func:`read_ros_map`, default start and goal).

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
    if path.exists():
        raise ValueError(
            f"{path}: unknown map file type {suffix or '(none)'!r}; allowed .txt (ASCII) or "
            ".yaml/.yml (ROS map_server; give the YAML, not the image)"
        )
    if os.sep in spec or (os.altsep and os.altsep in spec) or suffix:
        raise ValueError(f"{path}: no such file; allowed {_SPEC_FORMS}")
    known = ("paper", "random", *names)
    hint = suggest(
        spec.split(":")[0], known, cutoff=0.5, show=lambda n: "random:SEED" if n == "random" else n
    )
    raise ValueError(f"map: unknown map {spec!r}{hint}; allowed {_SPEC_FORMS}")
