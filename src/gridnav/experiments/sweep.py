"""Parameter sweeps: one full study per cell of a grid (and an optional seeded random sample).

A sweep file (TOML) holds::

    base = "study.toml"                 # a config file, or a [base] table shaped like config.json
    metric = "train_collisions"         # optional: the metric of the report
    [axes]                              # dotted field names -> lists of values (grid product)
    "world.collision_penalty" = [0.1, 0.5]
    map = ["paper", "random:3"]
    [sample]                            # optional: n seeded random points (one per cell group)
    "algos.dqn.lr" = {low = 1e-4, high = 1e-2, n = 4, log = true, seed = 0}

The cells are the grid product of the axes times the sample points. Every cell's ``StudyConfig``
is built (and so validated) before anything runs. Each cell is a full run folder
``<out>/cells/<cell_id>/`` written by :func:`gridnav.experiments.study.run_study` (``cell_id`` is a
short
hash of the cell's overrides); ``<out>/cells.json`` indexes them with their status (done, failed
or pending) and error. A finished cell is skipped when the sweep runs again, a failed one does not
stop the others. ``sweep.parquet`` merges every cell's evaluation with one column per swept
field; ``sweep_summary.csv`` and ``sweep_<field>.png`` show the metric's mean (95 % bootstrap
interval) against each swept field, per method.

With ``executor="ray"`` every cell is a Ray task that writes its run folder itself, so the sweep
folder must be on a filesystem that every Ray node sees at the same path (a shared or network
filesystem; on a single machine any folder works). Recent Ray releases turn token
authentication on by default: a driver joining a cluster started with ``ray start --head`` then
needs the cluster's token (or ``RAY_AUTH_MODE=disabled`` set for both), else joining fails after
a timeout.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

from gridnav import runfolder
from gridnav.experiments.config import StudyConfig, flatten, read_config_file
from gridnav.validation import suggest

MAX_CELLS = 64
"""Sweeps with more cells are refused unless ``yes=True``."""
SWEEP_KEYS = ("base", "axes", "sample", "metric")
SAMPLE_KEYS = ("low", "high", "n", "log", "seed")
DEFAULT_METRIC = "train_collisions"
METRICS = runfolder.EVALUATION_METRICS
"""The metrics a sweep summarises: the metric columns of every cell's ``evaluation.parquet``."""
CONNECT_TIMEOUT_S = 3.0


@dataclass(frozen=True)
class Cell:
    """One cell of a sweep: its overrides of the base config and the resolved config."""

    cell_id: str
    """Short stable hash of ``overrides``."""
    overrides: dict
    """Dotted field name -> value, in axis order."""
    config: StudyConfig
    """The base config with the overrides applied (validated)."""


@dataclass(frozen=True)
class Sweep:
    """A parsed and validated sweep file."""

    base: dict
    """The base config as a dict (``StudyConfig.to_dict`` shape)."""
    fields: tuple[str, ...]
    """The swept dotted field names: the axes, then the sampled fields."""
    cells: tuple[Cell, ...]
    """Every cell, in grid order (first axis slowest), the sample innermost."""
    metric: str
    """The metric of the report."""


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` did."""

    out: Path
    """The sweep folder."""
    done: int
    """Cells with a finished run folder."""
    failed: int
    """Cells whose run raised (their errors are in ``cells.json``)."""
    skipped: int
    """Cells that were already finished before this call."""
    wall_s: float
    """Seconds this call took."""


def valid_fields() -> dict:
    """Every dotted field name a sweep may vary -> its default value."""
    return flatten(StudyConfig().to_dict())


def _check_field(where: str, name, fields: dict) -> str:
    if not isinstance(name, str) or name not in fields:
        hint = suggest(name, list(fields))
        raise ValueError(
            f"{where}: unknown field {name!r}{hint}; allowed a dotted field of the study config "
            "such as map, world.collision_penalty, protocol.experiments or algos.dqn.lr"
        )
    return name


def _set(d: dict, dotted: str, value) -> None:
    keys = dotted.split(".")
    for k in keys[:-1]:
        if not isinstance(d.get(k), dict):
            d[k] = {}
        d = d[k]
    d[keys[-1]] = value


def cell_id(overrides: dict) -> str:
    """A short stable hash of a cell's overrides (order of the keys does not matter)."""
    text = json.dumps(overrides, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:10]


def _absolute_map(value, here: Path):
    """A relative map file that exists beside the sweep file becomes an absolute path."""
    if isinstance(value, str) and not Path(value).is_absolute() and (here / value).is_file():
        return str((here / value).resolve())
    return value


def _sample_values(name: str, spec, default) -> list:
    where = f"sample.{name}"
    if not isinstance(spec, dict):
        raise ValueError(
            f"{where}: got {spec!r}, allowed a table {{low, high, n, log = false, seed = 0}}"
        )
    for key in spec:
        if key not in SAMPLE_KEYS:
            hint = suggest(key, SAMPLE_KEYS)
            raise ValueError(
                f"{where}.{key}: unknown setting{hint}; allowed {', '.join(SAMPLE_KEYS)}"
            )
    for key in ("low", "high", "n"):
        if key not in spec:
            raise ValueError(f"{where}.{key}: missing; allowed {', '.join(SAMPLE_KEYS)}")
    low, high, n = spec["low"], spec["high"], spec["n"]
    log, seed = spec.get("log", False), spec.get("seed", 0)
    for key, val in (("low", low), ("high", high)):
        if isinstance(val, bool) or not isinstance(val, int | float) or not math.isfinite(val):
            raise ValueError(f"{where}.{key}: got {val!r}, allowed a finite number")
    if not low < high:
        raise ValueError(f"{where}: got low = {low!r}, high = {high!r}, allowed low < high")
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_CELLS * 16:
        raise ValueError(f"{where}.n: got {n!r}, allowed an integer in [1, {MAX_CELLS * 16}]")
    if not isinstance(log, bool):
        raise ValueError(f"{where}.log: got {log!r}, allowed true or false")
    if log and low <= 0:
        raise ValueError(f"{where}.low: got {low!r}, allowed a number > 0 when log = true")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"{where}.seed: got {seed!r}, allowed an integer >= 0")
    if isinstance(default, bool) or not isinstance(default, int | float | None):
        raise ValueError(f"{where}: {name} is not a number; allowed a numeric field")
    import numpy as np

    rng = np.random.default_rng(seed)
    u = rng.uniform(size=n)
    xs = np.exp(np.log(low) + u * np.log(high / low)) if log else low + u * (high - low)
    if default is None or isinstance(default, int):  # an integer field (max_steps: int | None)
        return [int(round(x)) for x in xs]
    return [float(f"{x:.6g}") for x in xs]


def load_sweep(sweep_file) -> Sweep:
    """Read and validate a sweep file; every cell's config is built (nothing runs)."""
    path = Path(sweep_file)
    data = read_config_file(path)
    return parse_sweep(data, here=path.resolve().parent)


def parse_sweep(data: dict, here: Path | None = None) -> Sweep:
    """Validate a sweep given as a dict (parsed TOML); relative paths start at ``here``."""
    here = Path(here) if here is not None else Path.cwd()
    for key in data:
        if key not in SWEEP_KEYS:
            hint = suggest(key, SWEEP_KEYS)
            raise ValueError(f"sweep.{key}: unknown setting{hint}; allowed {', '.join(SWEEP_KEYS)}")
    base_config = _parse_base(data.get("base", {}), here)
    metric = data.get("metric", DEFAULT_METRIC)
    if metric not in METRICS:
        hint = suggest(metric, METRICS)
        raise ValueError(f"metric: got {metric!r}{hint}, allowed one of {', '.join(METRICS)}")
    fields = valid_fields()
    axes, sample = data.get("axes", {}), data.get("sample", {})
    for name, table in (("axes", axes), ("sample", sample)):
        if not isinstance(table, dict):
            raise ValueError(f"{name}: got {table!r}, allowed a table of dotted field names")
    if not axes and not sample:
        raise ValueError("axes: got none, allowed one or more dotted fields with lists of values")
    grid = [_axis(name, values, fields, here) for name, values in axes.items()]
    sampled_names, points = _parse_sample(sample, grid, fields)
    n_cells = math.prod(len(v) for _, v in grid) * len(points)
    if n_cells > MAX_CELLS * 1000:
        raise ValueError(
            f"cells: the sweep has {n_cells} cells, allowed at most {MAX_CELLS * 1000}"
        )
    names = tuple(n for group, _ in grid for n in group) + tuple(sampled_names)
    base_dict = base_config.to_dict()
    cells = _build_cells(base_dict, grid, names, points, sampled_names)
    return Sweep(base_dict, names, cells, metric)


def _parse_base(base, here: Path) -> StudyConfig:
    """The base study: a config file (relative to ``here``) or a table shaped like config.json."""
    if isinstance(base, str):
        base_path = Path(base) if Path(base).is_absolute() else here / base
        try:
            base = read_config_file(base_path)
        except ValueError as e:
            raise ValueError(f"base: {e}") from None
        base_here = base_path.resolve().parent
    elif isinstance(base, dict):
        base_here = here
    else:
        raise ValueError(f"base: got {base!r}, allowed a config file path or a table of settings")
    base = copy.deepcopy(base)
    if "map" in base:
        base["map"] = _absolute_map(base["map"], base_here)
    try:
        return StudyConfig.from_dict(base)
    except ValueError as e:
        raise ValueError(f"base: {e}") from None


def _parse_sample(sample: dict, grid, fields: dict) -> tuple[list[str], list[tuple]]:
    """The sampled field names and the sample points (one tuple of values per point)."""
    if not sample:
        return [], [()]
    names, columns, sizes = [], [], set()
    for name, spec in sample.items():
        _check_field("sample", name, fields)
        if any(name in group for group, _ in grid):
            raise ValueError(f"sample.{name}: also an axis; allowed in one of axes or sample")
        vals = _sample_values(name, spec, fields[name])
        names.append(name)
        columns.append(vals)
        sizes.add(len(vals))
    if len(sizes) > 1:
        raise ValueError(
            f"sample: got n = {sorted(sizes)}, allowed the same n for every sampled field "
            "(each point sets all of them)"
        )
    return names, list(zip(*columns, strict=True))


def _build_cells(base_dict: dict, grid, names, points, sampled_names) -> tuple[Cell, ...]:
    """Every cell of the grid x sample, each with its validated config (duplicates dropped)."""
    cells, seen = [], set()
    for combo in itertools.product(*(v for _, v in grid), points):
        values = [v for group in combo[:-1] for v in group] + list(combo[-1])
        overrides = dict(zip(names, values, strict=True))
        d = copy.deepcopy(base_dict)
        for name, value in overrides.items():
            _set(d, name, value)
        try:
            config = StudyConfig.from_dict(d)
        except (ValueError, TypeError) as e:
            name = _culprit(overrides, base_dict)
            where = "axes" if name not in sampled_names else "sample"
            raise ValueError(
                f"{where}.{name}: value {overrides.get(name)!r} is refused ({e})"
            ) from None
        cid = cell_id(overrides)
        if cid in seen:  # two samples rounded to the same point
            continue
        seen.add(cid)
        cells.append(Cell(cid, overrides, config))
    return tuple(cells)


def _axis(name: str, values, fields: dict, here: Path) -> tuple[tuple[str, ...], list[tuple]]:
    """One axis of the grid: its field names and its values, each a tuple with one value per
    field. A key ``"a+b"`` ties fields: its values are lists ``[a_value, b_value]`` that change
    together (e.g. one exploration bonus per learner), not a product."""
    group = tuple(name.split("+"))
    for field in group:
        _check_field("axes", field, fields)
    if not isinstance(values, list):
        raise ValueError(f"axes.{name}: got {values!r}, allowed a list of values")
    if not values:
        raise ValueError(f"axes.{name}: got an empty list, allowed one or more values")
    raw = values
    if len(group) > 1:
        for val in values:
            if not isinstance(val, list) or len(val) != len(group):
                raise ValueError(
                    f"axes.{name}: got {val!r}, allowed a list of {len(group)} values "
                    f"(one per tied field)"
                )
        values = [tuple(val) for val in values]
    else:
        values = [(val,) for val in values]
    if "map" in group:
        i = group.index("map")
        values = [(*v[:i], _absolute_map(v[i], here), *v[i + 1 :]) for v in values]
    keys = [json.dumps(val, sort_keys=True) for val in values]
    if len(set(keys)) != len(keys):
        raise ValueError(f"axes.{name}: got {raw!r}, allowed each value at most once")
    return group, values


def _culprit(overrides: dict, base_dict: dict) -> str:
    """The first override that alone makes the base config invalid (else the first one)."""
    for name, value in overrides.items():
        d = copy.deepcopy(base_dict)
        _set(d, name, value)
        try:
            StudyConfig.from_dict(d)
        except (ValueError, TypeError):
            return name
    return next(iter(overrides))


# --- running ---------------------------------------------------------------------------------


def _cells_dir(out: Path) -> Path:
    return Path(out) / "cells"


def _is_finished(run: Path, config: StudyConfig) -> bool:
    from gridnav.experiments.study import check_output

    try:
        return run.is_dir() and check_output(run, config) == "finished"
    except ValueError:
        return False


def run_cell(config_dict: dict, out: str) -> dict:
    """Run one cell's study into ``out``; ``{"status": "done" | "failed", "error", "wall_s"}``.

    Never raises on a failing study (the error is returned), so one bad cell does not stop the
    sweep; this is also the body of the Ray task.
    """
    from gridnav.experiments.study import StudyInterrupted, run_study

    t0 = time.perf_counter()
    try:
        config = StudyConfig.from_dict(config_dict)
        run_study(config, Path(out), progress=False, log=lambda *a, **k: None)
    except StudyInterrupted:  # Ctrl-C stops the sweep (the cell's checkpoints are kept)
        raise
    except Exception as e:  # noqa: BLE001 - reported in cells.json, the sweep goes on
        return {"status": "failed", "error": f"{type(e).__name__}: {e}", "wall_s": _since(t0)}
    return {"status": "done", "error": None, "wall_s": _since(t0)}


def _since(t0: float) -> float:
    return round(time.perf_counter() - t0, 3)


def _write_index(out: Path, sweep: Sweep, records: dict) -> None:
    cells = []
    for c in sweep.cells:
        rec = records.get(c.cell_id, {})
        cells.append(
            {
                "cell_id": c.cell_id,
                "path": f"cells/{c.cell_id}",
                "overrides": c.overrides,
                "fingerprint": c.config.fingerprint(),
                "status": rec.get("status", "pending"),
                "error": rec.get("error"),
                "wall_s": rec.get("wall_s"),
            }
        )
    index = {
        "base": sweep.base,
        "base_fingerprint": StudyConfig.from_dict(sweep.base).fingerprint(),
        "fields": list(sweep.fields),
        "metric": sweep.metric,
        "cells": cells,
    }
    runfolder.write_json(out / "cells.json", index)


def _check_sweep_folder(out: Path, sweep: Sweep) -> dict:
    """Create ``out`` or check it holds a sweep of the same base; the old records by cell id."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"out: {out} exists and is not a folder; allowed a new or sweep folder")
    index = out / "cells.json"
    if out.exists() and any(out.iterdir()) and not index.exists():
        raise ValueError(
            f"out: {out} is not empty and holds no sweep; allowed a new or empty folder, or the "
            "folder of the same sweep"
        )
    if not index.exists():
        _cells_dir(out).mkdir(parents=True, exist_ok=True)
        return {}
    try:
        old = json.loads(index.read_text())
        old_base = StudyConfig.from_dict(old["base"])
    except (OSError, ValueError, KeyError, TypeError, json.JSONDecodeError) as e:
        raise ValueError(f"out: {index} cannot be read ({e}); delete it to start again") from None
    differing = old_base.diff(StudyConfig.from_dict(sweep.base))
    if differing:
        raise ValueError(
            f"out: {out} holds a sweep of a different base config (differs in "
            f"{', '.join(differing)}); allowed a new folder"
        )
    _cells_dir(out).mkdir(parents=True, exist_ok=True)
    return {c["cell_id"]: c for c in old.get("cells", []) if isinstance(c, dict)}


def run_sweep(
    sweep_file,
    out_dir,
    executor: str = "local",
    address: str | None = None,
    yes: bool = False,
    progress: bool = True,
    log=print,
) -> SweepResult:
    """Run every cell of ``sweep_file`` into ``out_dir``, then merge and report.

    ``executor="local"`` runs the cells one after another in this process; ``"ray"`` runs each
    cell as a Ray task (``num_cpus=1``) on the cluster at ``address`` (``"auto"`` or
    ``HOST:PORT``), or on a local two-CPU Ray when ``address`` is None; ``out_dir`` must then be
    on a filesystem that every Ray node sees. Finished cells are skipped; a failed cell is
    recorded in ``cells.json`` and the others go on. More than :data:`MAX_CELLS` cells need
    ``yes=True``.
    """
    from gridnav.experiments.study import source_state

    t0, source = time.perf_counter(), source_state()
    if executor not in ("local", "ray"):
        raise ValueError(f"executor: got {executor!r}, allowed one of local, ray")
    if address is not None and executor != "ray":
        raise ValueError(f"address: got {address!r}, allowed only with executor ray")
    sweep = load_sweep(sweep_file) if not isinstance(sweep_file, Sweep) else sweep_file
    if len(sweep.cells) > MAX_CELLS and not yes:
        raise ValueError(
            f"cells: the sweep has {len(sweep.cells)} cells, allowed at most {MAX_CELLS} "
            "without yes=True (--yes)"
        )
    out = Path(out_dir).resolve()
    ray, started = _ray_init(address) if executor == "ray" else (None, False)
    try:
        records, skipped = _run_cells(sweep, out, ray, progress, log)
    finally:
        if started:
            ray.shutdown()
    merge_sweep(out, sweep)
    report_sweep(out, sweep.metric)
    _write_manifest(out, sweep, records, t0, source)
    failed = sum(r["status"] == "failed" for r in records.values())
    done = sum(r["status"] == "done" for r in records.values())
    return SweepResult(out, done, failed, skipped, _since(t0))


def _write_manifest(
    out: Path, sweep: Sweep, records: dict, t0: float, source: dict | None = None
) -> None:
    """``manifest.json`` of the sweep: a study's provenance (versions, git revision as the sweep
    started, ``source``; machine; seeds of the base config) plus every cell's overrides and
    status."""
    from gridnav import runfolder
    from gridnav.experiments.study import manifest

    base = StudyConfig.from_dict(sweep.base)
    provenance = manifest(base, {}, t0, source)
    provenance["config"] = sweep.base
    provenance["cells"] = {
        c.cell_id: {"overrides": c.overrides, "status": records.get(c.cell_id, {}).get("status")}
        for c in sweep.cells
    }
    runfolder.write_json(out / "manifest.json", provenance)


def _run_cells(sweep: Sweep, out: Path, ray, progress: bool, log) -> tuple[dict, int]:
    """Run the unfinished cells (on Ray when ``ray`` is given); the records and the skipped."""
    old = _check_sweep_folder(out, sweep)
    records, todo = {}, []
    for c in sweep.cells:
        if _is_finished(_cells_dir(out) / c.cell_id, c.config):
            prev = old.get(c.cell_id, {})
            records[c.cell_id] = {"status": "done", "error": None, "wall_s": prev.get("wall_s")}
        else:
            todo.append(c)
    skipped = len(sweep.cells) - len(todo)
    _write_index(out, sweep, records)
    log(f"sweep: {len(sweep.cells)} cells, {skipped} already finished, {len(todo)} to run")

    def finished(c: Cell, rec: dict) -> None:
        records[c.cell_id] = rec
        _write_index(out, sweep, records)
        if rec["status"] == "failed":
            log(f"cell {c.cell_id} {c.overrides} failed: {rec['error']}")

    if todo and ray is None:
        _run_local(todo, out, finished, progress)
    elif todo:
        _run_ray(ray, todo, out, finished, progress)
    return records, skipped


def _bar(total: int, enabled: bool):
    if not enabled:
        return None
    import sys

    from tqdm.auto import tqdm

    return tqdm(total=total, desc="    cells", unit="cell", file=sys.stderr, dynamic_ncols=True)


def _run_local(todo, out: Path, finished, progress: bool) -> None:
    bar = _bar(len(todo), progress)
    try:
        for c in todo:
            finished(c, run_cell(c.config.to_dict(), str(_cells_dir(out) / c.cell_id)))
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()


def check_ray_address(address: str) -> None:
    """Refuse, within seconds, a ``HOST:PORT`` (or ``ray://HOST:PORT``) nobody listens on."""
    import socket

    hostport = address.split("://", 1)[1] if "://" in address else address
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"address: got {address!r}, allowed auto or HOST:PORT of a Ray head")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as e:
        raise ValueError(
            f"address: got {address!r}, but nothing answers there ({e}); allowed auto or "
            "HOST:PORT of a running Ray head (start one with `ray start --head`)"
        ) from None


def _ray_init(address: str | None):
    """Connect to (or start) Ray; True when this call started it (so it shuts it down)."""
    try:
        import ray
    except ImportError:
        raise ValueError(
            "executor: got 'ray', but Ray is not installed; allowed local, or install the "
            "ray extra (pip install 'gridnav[ray]')"
        ) from None
    if ray.is_initialized():
        return ray, False
    if address is None:
        import os

        cpus = os.cpu_count() or 1  # a local Ray gets every core
        ray.init(address="local", num_cpus=cpus, include_dashboard=False, log_to_driver=False)
        return ray, True
    if address != "auto":
        check_ray_address(address)
    try:
        ray.init(address=address, log_to_driver=False)
    except (ConnectionError, RuntimeError, ValueError) as e:
        raise ValueError(
            f"address: got {address!r}, but no Ray cluster could be joined ({e}); allowed auto "
            "(a cluster started on this machine) or HOST:PORT of a running Ray head"
        ) from None
    return ray, True


def _run_ray(ray, todo, out: Path, finished, progress: bool) -> None:
    task = ray.remote(num_cpus=1, max_retries=0)(run_cell)
    pending = {task.remote(c.config.to_dict(), str(_cells_dir(out) / c.cell_id)): c for c in todo}
    bar = _bar(len(todo), progress)
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                c = pending.pop(ref)
                try:
                    rec = ray.get(ref)
                except Exception as e:  # noqa: BLE001 - the worker died; record it
                    rec = {"status": "failed", "error": f"{type(e).__name__}: {e}"}
                    rec["wall_s"] = None
                finished(c, rec)
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()


# --- status, merge and report ----------------------------------------------------------------


def sweep_status(out_dir) -> dict:
    """Counts of the cells of the sweep in ``out_dir``: total, done, running, failed, pending.

    A cell is done when its run folder is finished, running when its ``.partial`` work folder
    exists (see :func:`gridnav.experiments.study.work_dir`) and it is not recorded as failed.
    """
    from gridnav.experiments.study import work_dir

    out = Path(out_dir)
    index = out / "cells.json"
    if not index.is_file():
        raise ValueError(f"out: {out} holds no sweep (no cells.json)")
    try:
        cells = json.loads(index.read_text())["cells"]
    except (OSError, KeyError, TypeError, json.JSONDecodeError) as e:
        raise ValueError(f"out: {index} cannot be read ({e})") from None
    counts = {"total": len(cells), "done": 0, "running": 0, "failed": 0, "pending": 0}
    for c in cells:
        run = _cells_dir(out) / c["cell_id"]
        if (run / "manifest.json").is_file():
            counts["done"] += 1
        elif c.get("status") == "failed":
            counts["failed"] += 1
        elif work_dir(run).exists():
            counts["running"] += 1
        else:
            counts["pending"] += 1
    return counts


def _column_values(values: list) -> list:
    if any(isinstance(v, list | dict) for v in values):
        return [json.dumps(v, sort_keys=True) for v in values]
    return values


def merge_sweep(out_dir, sweep: Sweep | None = None):
    """Write ``sweep.parquet`` (one row per finished cell x method x experiment); the table."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out_dir)
    index = json.loads((out / "cells.json").read_text())
    fields = list(index["fields"])
    columns: dict[str, list] = {"cell_id": []}
    for f in fields:
        columns[f] = []
    eval_columns: dict[str, list] = {}
    for c in index["cells"]:
        run = _cells_dir(out) / c["cell_id"]
        if not (run / "manifest.json").is_file():
            continue
        rows = runfolder.read_parquet(run / "evaluation.parquet").to_pylist()
        for row in rows:
            columns["cell_id"].append(c["cell_id"])
            for f in fields:
                columns[f].append(c["overrides"].get(f))
            for k, val in row.items():
                eval_columns.setdefault(k, []).append(val)
    data = {k: pa.array(_column_values(v)) for k, v in columns.items()}
    if not eval_columns:  # no finished cell yet: an empty table with the evaluation columns
        eval_columns = {"algorithm": [], "experiment": []}
    for k, v in eval_columns.items():
        data[k] = pa.array(v)
    table = pa.table(data)

    def write(f):
        pq.write_table(table, f, compression="zstd")

    runfolder.atomic_write(out / "sweep.parquet", write)
    return table


def summarize(table, fields, metric: str = DEFAULT_METRIC) -> list[dict]:
    """Per swept field, value and method: the metric's n, mean and 95 % interval."""
    import numpy as np

    from gridnav.analysis.stats import describe

    if metric not in table.column_names:
        raise ValueError(f"metric: got {metric!r}, allowed one of {', '.join(METRICS)}")
    metric_values = np.asarray(table.column(metric).to_pylist(), dtype=float)
    algos = table.column("algorithm").to_pylist() if table.num_rows else []
    out = []
    for f in fields:
        col = table.column(f).to_pylist()
        values = list(dict.fromkeys(col))
        for algo in dict.fromkeys(algos):
            for val in values:
                sel = [i for i in range(len(col)) if col[i] == val and algos[i] == algo]
                d = describe(metric_values[sel])
                out.append(
                    {
                        "field": f,
                        "value": val,
                        "algorithm": algo,
                        "metric": metric,
                        "n": d.n,
                        "mean": d.mean,
                        "mean_lo": d.mean_lo,
                        "mean_hi": d.mean_hi,
                    }
                )
    return out


def cell_rows(table, fields) -> list[dict]:
    """One row per cell and method (in table order): the swept values and CELL_COLUMNS."""
    import numpy as np

    from gridnav.analysis.stats import describe

    col = {name: table.column(name).to_pylist() for name in table.column_names}
    keys = list(dict.fromkeys(zip(col["cell_id"], col["algorithm"], strict=True)))
    out = []
    for cell, algo in keys:
        sel = [
            i
            for i, (c, a) in enumerate(zip(col["cell_id"], col["algorithm"], strict=True))
            if c == cell and a == algo
        ]
        success = np.array([bool(col["success"][i]) for i in sel])
        ratio = np.array([float(col["length_ratio"][i]) for i in sel])
        optimal = success & np.isclose(ratio, 1.0, rtol=0, atol=1e-9)
        collisions = describe(np.array([float(col["train_collisions"][i]) for i in sel]))
        turns = describe(np.array([float(col["turns"][i]) for i in sel])[success])
        row = {f: col[f][sel[0]] for f in fields}
        row.update(
            algorithm=algo,
            n=len(sel),
            greedy_optimal=int(optimal.sum()),
            success=float(success.mean()),
            train_collisions=collisions.mean,
            train_collisions_lo=collisions.mean_lo,
            train_collisions_hi=collisions.mean_hi,
            length_ratio=float(ratio[success].mean()) if success.any() else float("nan"),
            turns=turns.mean,
            turns_lo=turns.mean_lo,
            turns_hi=turns.mean_hi,
        )
        out.append(row)
    return out


def cells_csv(rows: list[dict], fields) -> str:
    """``rows`` of :func:`cell_rows` as CSV text (floats with 6 significant digits)."""
    import csv
    import io

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow([*fields, *runfolder.CELL_COLUMNS])
    for r in rows:
        writer.writerow(
            [
                r[k] if not isinstance(r[k], float) else f"{r[k]:.6g}"
                for k in (*fields, *runfolder.CELL_COLUMNS)
            ]
        )
    return buf.getvalue()


def report_sweep(out_dir, metric: str | None = None) -> list[Path]:
    """``sweep_summary.csv`` and one ``sweep_<field>.png`` per swept field; the files written."""
    import csv
    import io

    out = Path(out_dir)
    index = json.loads((out / "cells.json").read_text())
    metric = metric or index.get("metric", DEFAULT_METRIC)
    table = runfolder.read_parquet(out / "sweep.parquet")
    rows = summarize(table, index["fields"], metric) if table.num_rows else []
    buf = io.StringIO()
    names = ["field", "value", "algorithm", "metric", "n", "mean", "mean_lo", "mean_hi"]
    writer = csv.DictWriter(buf, fieldnames=names, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    written = [runfolder.write_text(out / "sweep_summary.csv", buf.getvalue())]
    cells = cell_rows(table, index["fields"]) if table.num_rows else []
    written.append(runfolder.write_text(out / "sweep_cells.csv", cells_csv(cells, index["fields"])))
    for f in index["fields"]:
        sel = [r for r in rows if r["field"] == f]
        if sel:
            written.append(_plot_field(out / f"sweep_{_safe(f)}.png", f, metric, sel))
    return written


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in name)


def _plot_field(path: Path, field: str, metric: str, rows: list[dict]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = list(dict.fromkeys(r["value"] for r in rows))
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
    if numeric:
        order = sorted(values)
        xs = {v: v for v in order}
    else:
        order = values
        xs = {v: i for i, v in enumerate(order)}
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    algos = list(dict.fromkeys(r["algorithm"] for r in rows))
    for k, algo in enumerate(algos):
        pts = sorted((xs[r["value"]], r) for r in rows if r["algorithm"] == algo)
        x = [p[0] for p in pts]
        if not numeric:
            x = [xi + (k - (len(algos) - 1) / 2) * 0.08 for xi in x]
        y = [p[1]["mean"] for p in pts]
        lo = [max(0.0, p[1]["mean"] - p[1]["mean_lo"]) for p in pts]
        hi = [max(0.0, p[1]["mean_hi"] - p[1]["mean"]) for p in pts]
        ax.errorbar(x, y, yerr=[lo, hi], marker="o", capsize=3, label=algo)
    if numeric and min(order) > 0 and max(order) / min(order) >= 20:
        ax.set_xscale("log")
    if not numeric:
        ax.set_xticks(range(len(order)), [str(v) for v in order])
    ax.set_xlabel(field)
    ax.set_ylabel(f"{metric} (mean, 95% CI)")
    ax.set_title(f"{metric} against {field}", fontsize="medium")
    ax.legend(fontsize="small")
    fig.tight_layout()
    try:
        runfolder.atomic_write(path, lambda f: fig.savefig(f, format="png"))
    finally:
        plt.close(fig)
    return path
