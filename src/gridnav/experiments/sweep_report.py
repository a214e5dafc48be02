"""A sweep's tables and figures, from the run folders of its finished cells.

``sweep.parquet`` merges every finished cell's evaluation with one column per swept field;
``sweep_summary.csv`` and ``sweep_<field>.png`` show the metric's mean (95 % bootstrap
interval) against each swept field, per method; ``sweep_cells.csv`` has one row per cell and
method.
"""

from __future__ import annotations

import json
from pathlib import Path

from gridnav import runfolder
from gridnav.experiments.sweep_grid import DEFAULT_METRIC, METRICS, Sweep


def _cells_dir(out: Path) -> Path:
    return Path(out) / "cells"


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
