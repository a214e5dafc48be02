"""The numbers of the report as text: about 3 significant digits, ``point [lo, hi]``, p-values.

Also the headline metrics and their short column names, which the compact tables (the
terminal's and the report's first) show.
"""

from __future__ import annotations

import math

from gridnav.analysis.stats import METRICS

HEADLINE_METRICS = (
    "train_collisions",
    "success",
    "length_ratio",
    "turns",
    "heading_change",
    "first_success_episode",
)
"""The metrics of the compact tables (terminal and the report's first table)."""

SHORT_LABELS = {m.name: m.short for m in METRICS}
"""Column names of the compact tables (from the metric registry, ``gridnav.runfolder``)."""


def _decimals(x: float, metric: str | None = None) -> int:
    if metric in ("length_ratio", "spl"):
        return 3
    if not math.isfinite(x) or x == 0:
        return 0 if metric in ("turns", "reversals", "train_collisions") else 2
    return max(0, 2 - math.floor(math.log10(abs(x))))


def fmt_value(x: float, metric: str | None = None, decimals: int | None = None) -> str:
    """A number for tables and captions: about 3 significant digits, ``n/a`` for NaN."""
    if x is None or not math.isfinite(x):
        return "n/a"
    if metric == "success":
        return f"{100 * x:.0f}%"
    d = _decimals(x, metric) if decimals is None else decimals
    return f"{x:.{d}f}"


def fmt_ci(row: dict, stat: str = "mean", metric: str | None = None) -> str:
    """``"point [lo, hi]"`` of a summary row for ``stat`` (mean, median or iqm)."""
    metric = metric or row.get("metric")
    point, lo, hi = row[stat], row[f"{stat}_lo"], row[f"{stat}_hi"]
    if row.get("n", 1) == 0 or not math.isfinite(point):
        return "n/a"
    if metric == "success":
        return f"{100 * point:.0f}% [{100 * lo:.0f}, {100 * hi:.0f}]"
    d = _decimals(point if point else max(abs(lo), abs(hi)), metric)
    return f"{point:.{d}f} [{lo:.{d}f}, {hi:.{d}f}]"


def fmt_p(p: float) -> str:
    """``p < 0.001`` or ``p = 0.034``."""
    if p is None or not math.isfinite(p):
        return "p n/a"
    return "p < 0.001" if p < 0.001 else f"p = {p:.3f}"
