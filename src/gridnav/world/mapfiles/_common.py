"""The checks every map reader shares: a path argument, a file's bytes and text (refused when
missing, a directory, not a regular file, over ``MAX_MAP_FILE_BYTES`` or, for text, not UTF-8),
and the free cell nearest a corner (the default start and goal of ROS and MovingAI maps)."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np


def _a(noun: str) -> str:
    """``noun`` with its indefinite article."""
    return ("an " if noun[:1].lower() in "aeiou" else "a ") + noun


MAX_MAP_FILE_BYTES = 4 * 1024 * 1024
"""The largest map file (ASCII text, ROS YAML or PGM image) gridnav reads: 4 MiB. A 256x256 map,
the largest gridnav allows, needs at most about 400 KiB in any of these formats."""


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
