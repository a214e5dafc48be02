"""ROS ``map_server`` maps: the YAML (``image``, ``resolution``, ``origin``, ``negate``,
``occupied_thresh``, ``free_thresh``, optional ``mode``) and the PGM image it names; the image's
top row is the map's highest y. See :func:`read_ros_map` for how pixels become obstacles."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gridnav.world.mapfiles._common import _as_path, _nearest_free, read_bytes, read_text
from gridnav.world.mapfiles.pgm import parse_pgm
from gridnav.world.maps import GridMap

ROS_MODES = ("trinary", "scale", "raw")
ROS_REQUIRED_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")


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
