"""Files of a run folder, written so that a crash never leaves a half-written one.

Each file is written to a temporary name in the same folder, flushed, fsynced and moved into
place with ``os.replace`` (atomic on POSIX), then the folder itself is fsynced.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

# The one schema of a run folder. Every table is (name, Arrow type); the writer (study), the
# reader (analysis.stats), the sweep's merge and the tests' fake run all derive from these.
RUN_FILES = (
    "config.json",
    "map.txt",
    "episodes.parquet",
    "evaluation.parquet",
    "paths.json",
    "manifest.json",
)
"""The files every finished run folder holds (plus ``policies/<learner>.npz``)."""

EPISODE_SCHEMA = (
    ("algorithm", "string"),
    ("experiment", "int32"),
    ("episode", "int32"),
    ("return", "float32"),
    ("length", "int32"),
    ("collisions", "int32"),
    ("success", "bool"),
)
"""``episodes.parquet``: one row per algorithm x experiment x training episode; ``collisions``
are that episode's blocked moves."""
EVALUATION_SCHEMA = (
    ("algorithm", "string"),
    ("experiment", "int32"),
    ("success", "bool"),
    ("path_length", "int32"),
    ("optimal_length", "int32"),
    ("length_ratio", "float64"),
    ("spl", "float64"),
    ("turns", "int32"),
    ("reversals", "int32"),
    ("heading_change", "float64"),
    ("eval_collisions", "int32"),
    ("train_collisions", "int64"),
    ("first_success_episode", "int32"),
)
"""``evaluation.parquet``: one row per method x experiment: the final greedy path's metrics,
its blocked moves (``eval_collisions``) and the experiment's training collisions."""
TRAINING_SCHEMA = (
    ("algorithm", "string"),
    ("experiment", "int32"),
    ("env_step", "int64"),
    ("name", "string"),
    ("value", "float64"),
)
"""``training.parquet`` (learners with diagnostics: DQN, PPO): one row per learner x experiment
x chunk x diagnostic, the mean over the chunk's updates, at the env step the experiment had
reached at the chunk's end. Absent from folders whose learners have none."""
EPISODE_COLUMNS = tuple(name for name, _ in EPISODE_SCHEMA)
EVALUATION_COLUMNS = tuple(name for name, _ in EVALUATION_SCHEMA)

SUITE_FILES = ("suite.json", "maps.json", "evaluation.parquet", "manifest.json")
"""The files every finished suite folder holds (plus one run folder per map in ``maps/``)."""
SUITE_EVALUATION_SCHEMA = (
    ("map", "string"),
    ("family", "string"),
    ("size", "string"),
    ("method", "string"),
    *(column for column in EVALUATION_SCHEMA if column[0] != "algorithm"),
)
"""A suite's ``evaluation.parquet``: the tidy table of every map's ``evaluation.parquet``, one
row per map x method x experiment (``method`` is a run folder's ``algorithm``)."""
SUITE_EVALUATION_COLUMNS = tuple(name for name, _ in SUITE_EVALUATION_SCHEMA)


def arrow_schema(spec):
    """The ``pyarrow.Schema`` of a ``(name, type)`` spec such as ``EVALUATION_SCHEMA``."""
    import pyarrow as pa

    types = {"string": pa.string(), "bool": pa.bool_()}
    return pa.schema([(name, types.get(t) or getattr(pa, t)()) for name, t in spec])


@dataclass(frozen=True)
class Metric:
    """One summary metric: what it measures, how it is named and which direction is better."""

    name: str
    """Key in ``summary.csv`` (its ``metric`` column) and, for path metrics, the column of
    ``evaluation.parquet`` it summarises."""
    label: str
    """Axis or table label, with units."""
    short: str
    """Column name in the compact tables."""
    phrase: str
    """What the best method did, for the generated reading ("collided least in training")."""
    unit: str
    """What follows the numbers in a sentence."""
    better: str
    """"lower" or "higher": the direction in which a method is better."""
    training: bool
    """True if it describes training (learners only); False for the final greedy path."""
    success_only: bool
    """True if only experiments whose greedy path reached the goal count."""
    doc: str
    """One line saying exactly what one value (one experiment) is."""


# name, label, short, phrase, unit, better, training, success_only, doc
# fmt: off
_METRIC_TABLE = (
    ("train_collisions", "training collisions per experiment", "train collisions",
     "collided least in training", "collisions per experiment", "lower", True, False,
     "collisions summed over the experiment's training episodes"),
    ("mean_return", "mean return per episode", "mean return",
     "earned the highest mean return", "per episode", "higher", True, False,
     "return averaged over the experiment's training episodes"),
    ("first_success_episode", "first successful episode (0-based)", "first success ep.",
     "first reached the goal earliest", "(first successful episode)", "lower", True, False,
     "first training episode that reached the goal; experiments that never did are left out"),
    ("success", "greedy success rate", "success",
     "succeeded most often", "of greedy paths reached the goal", "higher", False, False,
     "1 if the final greedy path reached the goal, else 0"),
    ("spl", "SPL", "SPL", "scored the highest SPL", "SPL", "higher", False, False,
     "success x optimal length / max(path length, optimal length); 0 on failure"),
    ("length_ratio", "path length / optimal length", "length ratio",
     "took the shortest successful paths", "× the shortest length", "lower", False, True,
     "greedy path length over the shortest path length (successful paths)"),
    ("path_length", "path length (moves)", "path length",
     "took the shortest successful paths", "moves", "lower", False, True,
     "moves on the greedy path (successful paths)"),
    ("turns", "turns per path", "turns",
     "made the fewest turns", "turns per successful path", "lower", False, True,
     "heading changes on the greedy path (successful paths)"),
    ("reversals", "reversals per path", "reversals",
     "reversed least", "reversals per successful path", "lower", False, True,
     "180-degree heading changes on the greedy path (successful paths)"),
    ("heading_change", "total heading change (rad)", "heading change (rad)",
     "turned least", "rad of heading change per successful path", "lower", False, True,
     "sum of absolute heading changes, a reversal counting pi (successful paths)"),
    ("eval_collisions", "collisions on the greedy path", "greedy collisions",
     "collided least on its greedy path", "collisions", "lower", False, False,
     "blocked moves during the final greedy evaluation"),
)
# fmt: on
METRICS = tuple(Metric(*row) for row in _METRIC_TABLE)
"""The metric registry: every metric of ``summary.csv``, in table order."""
METRIC_BY_NAME = {m.name: m for m in METRICS}
EVALUATION_METRICS = tuple(m.name for m in METRICS if m.name in EVALUATION_COLUMNS)
"""The metrics that are columns of ``evaluation.parquet`` (what a sweep can summarise)."""

CELL_COLUMNS = (
    "algorithm",
    "n",
    "greedy_optimal",
    "success",
    "train_collisions",
    "train_collisions_lo",
    "train_collisions_hi",
    "length_ratio",
    "turns",
    "turns_lo",
    "turns_hi",
)
"""Columns of ``sweep_cells.csv`` after the swept fields: per cell and method, the experiments,
how many greedy paths were optimal (success at length ratio 1), the success rate, the mean
training collisions with its 95 % bootstrap interval, the mean length ratio of successful
paths, and their mean turns with its interval."""


HOLD_ENV = "GRIDNAV_TEST_HOLD"
"""Test hook (never set in normal use): a folder. At a named moment (the runner's first chunk
boundary, a study's results written, a report's figures in place) the program writes a file
there and waits until a second one appears, so a test can send a signal at that moment
whatever the machine's load."""


def mark(name: str) -> None:
    """Write ``$GRIDNAV_TEST_HOLD/<name>`` (if set): tells a test a moment has passed."""
    folder = os.environ.get(HOLD_ENV)
    if folder:
        Path(folder, name).touch()


def hold(name: str, go: str) -> None:
    """Write ``$GRIDNAV_TEST_HOLD/<name>`` and wait for ``$GRIDNAV_TEST_HOLD/<go>`` (if set)."""
    import time

    folder = os.environ.get(HOLD_ENV)
    if not folder:
        return
    mark(name)
    while not Path(folder, go).exists():
        time.sleep(0.01)


def publish(built: Path, dest: Path, files, folder: str = "figures") -> None:
    """Move a report built in ``built`` into ``dest`` so that a kill at any moment leaves every
    file whole and every figure the Markdown names present.

    Swapping the whole ``folder`` takes two renames (old out, new in) with a moment between
    them when it does not exist; instead each figure is moved into place on its own (atomic),
    then ``files`` (the report last), and only then are figures the new report no longer
    names removed. A kill part-way leaves the previous report with figures old and new, each
    whole; rerunning the build completes it.
    """
    src, target = built / folder, dest / folder
    target.mkdir(exist_ok=True)
    new = sorted(p.name for p in src.iterdir())
    for name in new:
        os.replace(src / name, target / name)
    _fsync_dir(target)
    hold("figures-published", "go-publish")
    for name in files:
        os.replace(built / name, dest / name)
    _fsync_dir(dest)
    for stale in sorted(set(p.name for p in target.iterdir()) - set(new)):
        (target / stale).unlink(missing_ok=True)


def remove_stale_builds(folder: Path, prefix: str = ".report-") -> None:
    """Remove build folders ``<prefix><pid>-*`` left by a killed process (its PID is gone)."""
    import shutil

    for path in Path(folder).glob(f"{prefix}*"):
        pid = path.name[len(prefix) :].split("-", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid), None):
            shutil.rmtree(path, ignore_errors=True)


def build_folder(folder: Path, prefix: str = ".report-") -> Path:
    """A fresh hidden folder in ``folder`` named for this process (so a later build can tell a
    killed build's leftovers from a live one's)."""
    remove_stale_builds(folder, prefix)
    return Path(tempfile.mkdtemp(prefix=f"{prefix}{os.getpid()}-", dir=folder))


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


def write_parquet(path: Path, columns: dict, spec=None) -> Path:
    """A parquet table from ``{name: array}``, without timestamps (byte-stable); with a schema
    ``spec`` (e.g. ``EVALUATION_SCHEMA``) the columns are exactly those, in that order and type."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if spec is None:
        table = pa.table(columns)
    else:
        names = [name for name, _ in spec]
        if set(columns) != set(names):
            raise ValueError(
                f"{Path(path).name}: got columns {sorted(columns)}, allowed exactly {names}"
            )
        table = pa.table({n: columns[n] for n in names}, schema=arrow_schema(spec))

    def write(f):
        pq.write_table(table, f, compression="zstd")

    return atomic_write(path, write)


def read_parquet(path: Path):
    """The whole parquet file at ``path`` as a ``pyarrow.Table``.

    Read through ``ParquetFile`` rather than ``pyarrow.parquet.read_table``, whose first call
    imports pyarrow's dataset layer (and pandas with it, where installed): import time every
    process that reads a run folder paid, for no feature a run folder's single files need.
    """
    import pyarrow.parquet as pq

    with pq.ParquetFile(path) as f:
        return f.read()


def write_npz(path: Path, arrays: dict) -> Path:
    """Plain arrays in an ``.npz`` (loaded with ``allow_pickle=False``: it can run no code)."""
    import numpy as np

    return atomic_write(path, lambda f: np.savez(f, **arrays))


def read_npz(path: Path, what: str, hint: str = "") -> dict:
    """Every array of the ``.npz`` file ``path`` (``allow_pickle=False``), as ``{name: array}``;
    a file that cannot be opened or unpacked is a ``ValueError``: ``WHAT: PATH cannot be read
    (WHY)`` followed by ``hint``."""
    import zipfile

    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise ValueError(f"{what}: {path} cannot be read ({e}){hint}") from None


# ---------------------------------------------------------------------------------------------
# One writer per run folder
# ---------------------------------------------------------------------------------------------


def _process_start(pid: int) -> str | None:
    """The kernel's start time of process ``pid`` (Linux ``/proc``), or None where unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[19]  # field 22, after the command name


def _alive(pid: int, started: str | None) -> bool:
    """True if ``pid`` runs and (where the OS says) is the same process that took the lock."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process with that PID: alive
    now = _process_start(pid)
    return started is None or now is None or now == started


class RunLock:
    """``.<name>.lock`` beside a run folder while a run writes it: its PID, its process start
    time and when it began. A second run into the same folder while the first lives is refused
    with one line naming that PID; a lock whose process is gone (killed) is taken over. "Gone"
    means no process has that PID, or (on Linux) the process with that PID started at another
    time than the one recorded, so a reused PID does not keep a dead run's lock."""

    def __init__(self, out: Path, log=None):
        out = Path(out)
        self.path = out.parent / f".{out.name}.lock"
        self.log = log or (lambda _: None)

    def __enter__(self):
        from datetime import UTC, datetime

        pid = os.getpid()
        record = {
            "pid": pid,
            "process_start": _process_start(pid),
            "started": datetime.now(UTC).isoformat(timespec="seconds"),
        }
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                self._take_over_if_stale()
                continue
            with os.fdopen(fd, "w") as f:
                json.dump(record, f)
            return self
        raise ValueError(f"out: {self.path} could not be taken; delete it if no run is writing")

    def _take_over_if_stale(self) -> None:
        try:
            held = json.loads(self.path.read_text())
            pid = int(held["pid"])
        except (OSError, ValueError, KeyError, TypeError):
            held, pid = {}, None  # unreadable: a write killed midway, stale
        if pid is not None and pid != os.getpid() and _alive(pid, held.get("process_start")):
            raise ValueError(
                f"out: {self.path.name[1:-5]} is being written by gridnav PID {pid} (started "
                f"{held.get('started', '?')}); wait for it or stop it"
            )
        self.log(f"taking over the lock of PID {pid}, which no longer runs")
        self.path.unlink(missing_ok=True)

    def __exit__(self, *exc):
        self.path.unlink(missing_ok=True)
        return False
