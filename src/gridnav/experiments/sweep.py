"""Parameter sweeps: one full study per cell of a grid (and an optional seeded random sample).

The sweep file and its cells are :mod:`gridnav.experiments.sweep_grid`'s (its names can be
imported from here too); this module runs them. Each cell is a full run folder
``<out>/cells/<cell_id>/`` written by :func:`gridnav.experiments.study.run_study`;
``<out>/cells.json`` indexes them with their status (done, failed or pending) and error. A
finished cell is skipped when the sweep runs again, a failed one does not stop the others. Once
the cells have run, :mod:`gridnav.experiments.sweep_report` merges their evaluations into
``sweep.parquet`` and shows the metric against each swept field.

With ``executor="ray"`` every cell is a Ray task that writes its run folder itself, so the sweep
folder must be on a filesystem that every Ray node sees at the same path (a shared or network
filesystem; on a single machine any folder works). Joining a cluster is
:mod:`gridnav.experiments.raycluster`'s.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

from gridnav import runfolder
from gridnav.experiments.config import StudyConfig
from gridnav.experiments.raycluster import (  # noqa: F401  (re-exported: used to live here)
    CONNECT_TIMEOUT_S,
    check_executor,
    check_ray_address,
    ray_init,
    stream,
)
from gridnav.experiments.sweep_grid import (  # noqa: F401  (re-exported: the sweep's API)
    DEFAULT_METRIC,
    MAX_CELLS,
    METRICS,
    SAMPLE_KEYS,
    SWEEP_KEYS,
    Cell,
    Sweep,
    cell_id,
    load_sweep,
    parse_sweep,
    valid_fields,
)
from gridnav.experiments.sweep_report import (  # noqa: F401  (re-exported: the sweep's API)
    _cells_dir,
    cell_rows,
    cells_csv,
    merge_sweep,
    report_sweep,
    summarize,
)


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


# --- running ---------------------------------------------------------------------------------


def _is_finished(run: Path, config: StudyConfig) -> bool:
    from gridnav.experiments.workfolder import check_output

    try:
        return run.is_dir() and check_output(run, config) == "finished"
    except ValueError:
        return False


def run_cell(config_dict: dict, out: str, given=None) -> dict:
    """Run one cell's study into ``out``; ``{"status": "done" | "failed", "error", "wall_s"}``.

    ``given``: the settings the user named (``StudyConfig.given``), which a dict of every
    setting cannot tell apart from the rest; the map's scaled defaults apply to the others.
    Never raises on a failing study (the error is returned), so one bad cell does not stop the
    sweep; this is also the body of the Ray task.
    """
    from gridnav.experiments.interrupts import StudyInterrupted
    from gridnav.experiments.study import run_study

    t0 = time.perf_counter()
    try:
        config = StudyConfig.from_dict(config_dict)
        if given is not None:
            config = dataclasses.replace(config, given=frozenset(given))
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
    from gridnav.experiments.provenance import source_state

    t0, source = time.perf_counter(), source_state()
    check_executor(executor, address)
    sweep = load_sweep(sweep_file) if not isinstance(sweep_file, Sweep) else sweep_file
    if len(sweep.cells) > MAX_CELLS and not yes:
        raise ValueError(
            f"cells: the sweep has {len(sweep.cells)} cells, allowed at most {MAX_CELLS} "
            "without yes=True (--yes)"
        )
    out = Path(out_dir).resolve()
    ray, started = ray_init(address) if executor == "ray" else (None, False)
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
    from gridnav.experiments.provenance import manifest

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


@contextlib.contextmanager
def _counted(finished, total: int, progress: bool):
    """``finished``, also counting each cell on a progress bar of ``total`` cells (when
    ``progress``); the bar is closed on the way out, whatever happened."""
    bar = _bar(total, progress)

    def done(c, rec) -> None:
        finished(c, rec)
        if bar is not None:
            bar.update(1)

    try:
        yield done
    finally:
        if bar is not None:
            bar.close()


def _cell_args(out: Path, c: Cell) -> tuple:
    return c.config.to_dict(), str(_cells_dir(out) / c.cell_id), sorted(c.config.given)


def _run_local(todo, out: Path, finished, progress: bool) -> None:
    with _counted(finished, len(todo), progress) as done:
        for c in todo:
            done(c, run_cell(*_cell_args(out, c)))


def _run_ray(ray, todo, out: Path, finished, progress: bool) -> None:
    cells = {c.cell_id: c for c in todo}
    calls = {c.cell_id: _cell_args(out, c) for c in todo}
    with _counted(finished, len(todo), progress) as done:

        def lost(cell_id, e) -> None:  # its worker died more often than Ray reruns it
            rec = {"status": "failed", "error": f"{type(e).__name__}: {e}", "wall_s": None}
            done(cells[cell_id], rec)

        stream(ray, run_cell, calls, lambda cell_id, rec: done(cells[cell_id], rec), 3, lost)


# --- status ---------------------------------------------------------------------------------


def sweep_status(out_dir) -> dict:
    """Counts of the cells of the sweep in ``out_dir``: total, done, running, failed, pending.

    A cell is done when its run folder is finished, running when its ``.partial`` work folder
    exists (see :func:`gridnav.experiments.workfolder.work_dir`) and it is not recorded as failed.
    """
    from gridnav.experiments.workfolder import work_dir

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
