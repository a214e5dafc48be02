"""Files of a run folder, written so that a crash never leaves a half-written one.

Each file is written to a temporary name in the same folder, flushed, fsynced and moved into
place with ``os.replace`` (atomic on POSIX), then the folder itself is fsynced.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

EPISODE_COLUMNS = (
    "algorithm",
    "experiment",
    "episode",
    "return",
    "length",
    "collisions",
    "success",
)
"""Columns of ``episodes.parquet``: one row per algorithm x experiment x episode."""
EVALUATION_COLUMNS = (
    "algorithm",
    "experiment",
    "success",
    "path_length",
    "optimal_length",
    "length_ratio",
    "spl",
    "turns",
    "reversals",
    "heading_change",
    "collisions",
    "train_collisions",
    "first_success_episode",
)
"""Columns of ``evaluation.parquet``: one row per method x experiment."""

CELL_COLUMNS = (
    "algorithm",
    "n",
    "greedy_optimal",
    "success",
    "train_collisions",
    "train_collisions_lo",
    "train_collisions_hi",
    "length_ratio",
)
"""Columns of ``sweep_cells.csv`` after the swept fields: per cell and method, the experiments,
how many greedy paths were optimal (success at length ratio 1), the success rate, the mean
training collisions with its 95 % bootstrap interval, and the mean length ratio of successful
paths."""


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: Path, write) -> Path:
    """Call ``write(file_object)`` on a temporary file, then move it to ``path`` atomically."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return path


def write_json(path: Path, data) -> Path:
    """Pretty, key-sorted JSON (byte-stable for equal data)."""
    text = json.dumps(data, indent=2, sort_keys=True) + "\n"
    return atomic_write(path, lambda f: f.write(text.encode()))


def write_text(path: Path, text: str) -> Path:
    """UTF-8 text."""
    return atomic_write(path, lambda f: f.write(text.encode()))


def write_parquet(path: Path, columns: dict) -> Path:
    """A parquet table from ``{name: array}``, without timestamps (byte-stable)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table(columns)

    def write(f):
        pq.write_table(table, f, compression="zstd")

    return atomic_write(path, write)


def write_npz(path: Path, arrays: dict) -> Path:
    """Plain arrays in an ``.npz`` (loaded with ``allow_pickle=False``: it can run no code)."""
    import numpy as np

    return atomic_write(path, lambda f: np.savez(f, **arrays))
