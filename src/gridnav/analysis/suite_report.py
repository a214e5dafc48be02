"""The report of a suite folder (``gridnav suite``): every map, every method, with intervals.

``build_suite_report(suite_dir)`` writes ``suite_summary.csv`` (map x method x metric with
intervals), ``figures/suite_families.png`` (success, path-length ratio and training
collisions by family and size), ``figures/suite_maps.png`` (the map thumbnails),
``report.md`` and a self-contained ``report.html`` into the suite folder, through a temporary
folder moved into place at the end.

Intervals: success is a Wilson score interval over experiments (it stays honest at 100/100,
where a bootstrap collapses to a point); means are 95 % percentile bootstraps over experiments
(:func:`gridnav.analysis.stats.describe`).
"""

from __future__ import annotations

import json
import math
import shutil
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from gridnav import __version__, runfolder
from gridnav.analysis.stats import describe, load_run, method_label

GOAL_SUCCESS = 0.95
"""Success the better learner should reach on every 10x10 map (the suite issue's goal)."""
GOAL_LENGTH_RATIO = 1.1
SUITE_REPORT_FILES = ("suite_summary.csv", "report.md", "report.html")
SUITE_FIGURES = ("suite_families", "suite_maps")
SUMMARY_COLUMNS = ("map", "family", "size", "method", "metric", "n", "value", "lo", "hi")
Z95 = 1.959963984540054


def wilson(successes: int, n: int) -> tuple[float, float]:
    """The 95 % Wilson score interval of a success rate (``(nan, nan)`` when n = 0)."""
    if n <= 0:
        return math.nan, math.nan
    p, z2 = successes / n, Z95 * Z95
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = Z95 * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return max(0.0, centre - half), min(1.0, centre + half)


class Suite:
    """A finished suite folder, read and checked (a ``ValueError`` names a missing file)."""

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.is_dir():
            raise ValueError(f"suite_dir: {self.path} is not a folder")
        missing = [f for f in runfolder.SUITE_FILES if not (self.path / f).exists()]
        if missing:
            raise ValueError(f"suite_dir: {self.path} is not a suite folder (no {missing[0]})")
        self.config = json.loads((self.path / "suite.json").read_text())
        self.maps = json.loads((self.path / "maps.json").read_text())
        self.manifest = json.loads((self.path / "manifest.json").read_text())
        table = runfolder.read_parquet(self.path / "evaluation.parquet")
        self.table = {c: table.column(c).to_numpy(zero_copy_only=False) for c in table.schema.names}
        methods = list(dict.fromkeys(self.table["method"].tolist()))
        learners = set(self.config.get("methods", [])) & _learner_names()
        self.learners = [m for m in methods if m in learners]
        self.methods = self.learners + [m for m in methods if m not in learners]

    @property
    def shaped(self) -> bool:
        """The reward has a distance potential (the maps' potential traits then matter)."""
        from gridnav.validation import from_dict
        from gridnav.world.env import WorldConfig

        return from_dict(WorldConfig, dict(self.config.get("world") or {}), "world").shaped

    def rows(self, map_folder: str, method: str) -> np.ndarray:
        return (self.table["map"] == map_folder) & (self.table["method"] == method)

    def column(self, map_folder: str, method: str, column: str) -> np.ndarray:
        return self.table[column][self.rows(map_folder, method)]

    def first_run(self):
        return load_run(self.path / "maps" / self.maps[0]["folder"])


def _learner_names() -> set:
    from gridnav.agents.registry import learner_names

    return set(learner_names())


# ---------------------------------------------------------------------------------------------
# Numbers
# ---------------------------------------------------------------------------------------------


def cell_stats(suite: Suite, map_folder: str, method: str) -> dict:
    """Success (k, n, Wilson interval), length ratio of successful paths and training
    collisions (means with bootstrap intervals) of one map and method."""
    ok = suite.column(map_folder, method, "success").astype(bool)
    k, n = int(ok.sum()), int(ok.size)
    lo, hi = wilson(k, n)
    ratio = describe(suite.column(map_folder, method, "length_ratio")[ok])
    collisions = describe(suite.column(map_folder, method, "train_collisions").astype(float))
    return {
        "k": k,
        "n": n,
        "success": (k / n if n else math.nan, lo, hi),
        "length_ratio": (ratio.mean, ratio.mean_lo, ratio.mean_hi),
        "train_collisions": (collisions.mean, collisions.mean_lo, collisions.mean_hi),
    }


def summary_rows(suite: Suite) -> list[dict]:
    """``suite_summary.csv``: one row per map x method x metric."""
    rows = []
    for m in suite.maps:
        for method in suite.methods:
            stats = cell_stats(suite, m["folder"], method)
            for metric in ("success", "length_ratio", "train_collisions"):
                value, lo, hi = stats[metric]
                rows.append(
                    {
                        "map": m["folder"],
                        "family": m["family"],
                        "size": m["size"],
                        "method": method,
                        "metric": metric,
                        "n": stats["n"] if metric != "length_ratio" else stats["k"],
                        "value": value,
                        "lo": lo,
                        "hi": hi,
                    }
                )
    return rows


def family_stats(suite: Suite, family: str, size: str, method: str) -> dict:
    """The same numbers pooled over every experiment on the maps of one family and size."""
    folders = [m["folder"] for m in suite.maps if (m["family"], m["size"]) == (family, size)]
    rows = np.isin(suite.table["map"], folders) & (suite.table["method"] == method)
    ok = suite.table["success"][rows].astype(bool)
    k, n = int(ok.sum()), int(ok.size)
    lo, hi = wilson(k, n)
    ratio = describe(suite.table["length_ratio"][rows][ok])
    coll = describe(suite.table["train_collisions"][rows].astype(float))
    return {
        "success": (k / n if n else math.nan, lo, hi),
        "length_ratio": (ratio.mean, ratio.mean_lo, ratio.mean_hi),
        "train_collisions": (coll.mean, coll.mean_lo, coll.mean_hi),
    }


def _fmt(value: float, digits: int = 3) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:,.0f}" if abs(value) >= 1000 else f"{value:.{digits}g}"


def _fmt_ci(triple) -> str:
    value, lo, hi = triple
    if not math.isfinite(value):
        return "-"
    if lo == hi == value:
        return _fmt(value)
    return f"{_fmt(value)} [{_fmt(lo)}, {_fmt(hi)}]"


def _fmt_success(stats: dict) -> str:
    _, lo, hi = stats["success"]
    if not stats["n"]:
        return "-"
    if stats["n"] == 1:  # a deterministic planner: one path
        return "yes" if stats["k"] else "no"
    return f"{stats['k']}/{stats['n']} [{lo:.2f}, {hi:.2f}]"


# ---------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------


def _family_keys(suite: Suite) -> list[tuple[str, str]]:
    keys = []
    for m in suite.maps:
        if (m["family"], m["size"]) not in keys:
            keys.append((m["family"], m["size"]))
    return keys


def draw_families(suite: Suite, out_dir: Path) -> Path:
    """Three panels, one point per method and family x size, with 95 % intervals."""
    import matplotlib

    from gridnav.analysis.plots import STYLE, method_color
    from gridnav.analysis.plots.canvas import _figure

    keys = _family_keys(suite)
    panels = (
        ("success", "greedy success rate", suite.methods),
        ("length_ratio", "path length / optimal (successful)", suite.methods),
        ("train_collisions", "training collisions per experiment", suite.learners),
    )
    with matplotlib.rc_context(STYLE):
        fig = _figure(max(7.5, 0.55 * len(keys) + 2.5), 7.2)
        axes = fig.subplots(3, 1, sharex=True)
        x = np.arange(len(keys))
        for ax, (metric, label, methods) in zip(axes, panels, strict=True):
            width = 0.8 / max(len(methods), 1)
            for j, method in enumerate(methods):
                stats = [family_stats(suite, f, s, method)[metric] for f, s in keys]
                value = np.array([t[0] for t in stats])
                err = np.array([[t[0] - t[1] for t in stats], [t[2] - t[0] for t in stats]])
                err = np.nan_to_num(np.maximum(err, 0))
                learner = method in suite.learners
                ax.errorbar(
                    x - 0.4 + width * (j + 0.5),
                    value,
                    # a planner is deterministic: one path per map, no interval over experiments
                    yerr=err if learner else None,
                    fmt="o" if learner else "D",
                    ms=4 if learner else 3.5,
                    mfc=method_color(method) if learner else "white",
                    capsize=2,
                    color=method_color(method),
                    label=method_label(method),
                )
            ax.set_ylabel(label)
            if metric == "train_collisions":
                from matplotlib.ticker import LogLocator, NullFormatter, ScalarFormatter

                ax.set_yscale("log")
                ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
                ax.yaxis.set_major_formatter(ScalarFormatter())
                ax.yaxis.set_minor_formatter(NullFormatter())
            if metric == "success":
                ax.set_ylim(-0.03, 1.03)
        axes[-1].set_xticks(x, [f"{f}\n{s}" for f, s in keys])
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside upper center", ncol=len(labels), fontsize=8)
        out_dir.mkdir(parents=True, exist_ok=True)
        path = out_dir / "suite_families.png"
        fig.savefig(path, dpi=150, metadata={"Software": None})
    return path


def draw_maps(suite: Suite, out_dir: Path) -> Path:
    """Every map of the suite, its name and shortest length under it."""
    import matplotlib

    from gridnav.analysis.plots import STYLE
    from gridnav.analysis.plots.canvas import _draw_map, _figure
    from gridnav.world.mapfiles import read_ascii

    count = len(suite.maps)
    cols = min(count, 6)
    rows = math.ceil(count / cols)
    with matplotlib.rc_context(STYLE):
        fig = _figure(1.6 * cols, 1.85 * rows)
        axes = np.atleast_1d(fig.subplots(rows, cols)).reshape(-1)
        for ax, m in zip(axes, suite.maps, strict=False):
            grid_map = read_ascii(suite.path / "maps" / m["folder"] / "map.txt")
            _draw_map(ax, grid_map, markers=True, ticks=False)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{m['folder']}\nshortest {m['optimal_length']}", fontsize=6.5)
        for ax in axes[count:]:
            ax.axis("off")
        out_dir.mkdir(parents=True, exist_ok=True)
        path = out_dir / "suite_maps.png"
        fig.savefig(path, dpi=150, metadata={"Software": None})
    return path


# ---------------------------------------------------------------------------------------------
# The document
# ---------------------------------------------------------------------------------------------


def _map_table(suite: Suite):
    from gridnav.analysis.report import Table

    rows = [
        [
            m["folder"],
            m["family"],
            m["size"],
            f"{tuple(m['start'])} → {tuple(m['goal'])}",
            str(m["obstacles"]),
            str(m["optimal_length"]),
            f"{m['detour']:.2f}",
            str(m["potential_minima"]),
            f"{m['misleading']:.2f}" if "misleading" in m else "n/a",  # made before the rule
        ]
        for m in suite.maps
    ]
    headers = [
        "map",
        "family",
        "size",
        "start → goal",
        "obstacles",
        "shortest",
        "detour",
        "potential minima",
        "misleading",
    ]
    return Table(headers, rows)


def _results_table(suite: Suite, stats: dict):
    from gridnav.analysis.report import Table

    rows = []
    for m in suite.maps:
        for method in suite.methods:
            s = stats[(m["folder"], method)]
            learner = method in suite.learners
            rows.append(
                [
                    m["folder"],
                    method_label(method),
                    _fmt_success(s),
                    _fmt_ci(s["length_ratio"]),
                    _fmt_ci(s["train_collisions"]) if learner else "-",
                ]
            )
    headers = ["map", "method", "greedy success", "length ratio", "training collisions"]
    return Table(headers, rows)


def _success_matrix(suite: Suite, stats: dict):
    from gridnav.analysis.report import Table

    rows = [
        [m["folder"]]
        + [f"{stats[(m['folder'], x)]['k']}/{stats[(m['folder'], x)]['n']}" for x in suite.methods]
        for m in suite.maps
    ]
    return Table(["map", *(method_label(x) for x in suite.methods)], rows)


def _why(m: dict, never: int, n: int, shaped: bool = True) -> str:
    """Why a map was hard for a learner, from the numbers: how many experiments never reached
    the goal while training (exploration failed; none: the greedy policy failed) and the map's
    traits (``maps.json``; those of the potential only where the reward is ``shaped`` by it)."""
    reasons = [f"{never} of {n} experiments never reached the goal while training"]
    if never == 0:
        reasons = ["every experiment reached the goal while training: the greedy policy failed"]
    if shaped and m["family"] == "trap":
        reasons.append("a concave trap: the potential leads into the U facing the start")
    if shaped and m["potential_minima"]:
        reasons.append(f"{m['potential_minima']} potential dead ends")
    if m["detour"] >= 1.2:
        reasons.append(f"shortest path {m['detour']:.1f}x the free distance")
    return "; ".join(reasons)


def reading(suite: Suite, stats: dict) -> list[str]:
    """The honest reading, one item per finding, from the numbers alone."""
    items = [
        "Where a learner falls short, the reading says in how many experiments it never reached "
        "the goal while training (then exploration failed, not the greedy policy) and what the "
        "map has: potential dead ends (cells where no move lowers the map-free potential, so "
        "the shaping stops pulling there) and the detour (shortest length over the "
        "obstacle-free distance: how far the potential points across walls)."
    ]
    by_folder = {m["folder"]: m for m in suite.maps}
    for method in suite.learners:
        failing = [
            f for f in by_folder if stats[(f, method)]["k"] < GOAL_SUCCESS * stats[(f, method)]["n"]
        ]
        good = len(by_folder) - len(failing)
        text = (
            f"{method_label(method)} reached the goal greedily in at least "
            f"{GOAL_SUCCESS:.0%} of the experiments on {good} of {len(by_folder)} maps"
        )
        if failing:
            shown = []
            for f in sorted(failing, key=lambda f: stats[(f, method)]["k"]):
                first = suite.column(f, method, "first_success_episode")
                s = stats[(f, method)]
                why = _why(by_folder[f], int((first < 0).sum()), s["n"], suite.shaped)
                shown.append(f"{f} ({s['k']}/{s['n']}: {why})")
            text += ". It falls short on " + "; ".join(shown)
        items.append(text + ".")
    for planner in ("sensing", "astar"):
        if planner in suite.methods:
            ok = sum(stats[(f, planner)]["k"] == stats[(f, planner)]["n"] for f in by_folder)
            ratios = [stats[(f, planner)]["length_ratio"][0] for f in by_folder]
            items.append(
                f"{method_label(planner)} reached the goal on {ok} of {len(by_folder)} maps, "
                f"with path-length ratios from {_fmt(np.nanmin(ratios))} to "
                f"{_fmt(np.nanmax(ratios))}"
                + (
                    " (it sees only its 8 neighbours and replans, so it pays for what it "
                    "discovers late)."
                    if planner == "sensing"
                    else " (it knows the map: the reference)."
                )
            )
    items.append(_goal_line(suite, stats))
    return items


def _goal_line(suite: Suite, stats: dict) -> str:
    small = [m for m in suite.maps if m["size"] == "10x10"]
    if not small or not suite.learners:
        return "No 10x10 map in this suite: the 10x10 goal does not apply."
    misses = []
    for m in small:
        best = max(suite.learners, key=lambda x: stats[(m["folder"], x)]["k"])
        s = stats[(m["folder"], best)]
        ratio = s["length_ratio"][0]
        if s["k"] < GOAL_SUCCESS * s["n"] or not (ratio <= GOAL_LENGTH_RATIO):
            misses.append(f"{m['folder']} (best {method_label(best)}: {s['k']}/{s['n']})")
    head = (
        f"Goal on every 10x10 map (the better learner succeeds in >= {GOAL_SUCCESS:.0%} of the "
        f"experiments with a mean length ratio <= {GOAL_LENGTH_RATIO}): "
    )
    return head + ("met on all." if not misses else "missed on " + "; ".join(misses) + ".")


def _batch_table(suite: Suite):
    from gridnav.analysis.report import Table

    batches = (suite.manifest.get("timings") or {}).get("batches") or {}
    rows = [
        [
            label,
            str(len(t.get("maps", []))),
            _fmt(float(t.get("compile_s", math.nan))),
            _fmt(float(t.get("run_s", math.nan))),
            f"{int(t.get('env_steps_max', 0)):,}",
        ]
        for label, t in batches.items()
    ]
    return Table(["batch", "maps", "compile (s)", "run (s)", "max env steps"], rows)


def document(suite: Suite, stats: dict, stamp: str) -> list:
    from gridnav.analysis.report import (
        BulletList,
        Details,
        Figure,
        Heading,
        Paragraph,
        Stamp,
    )
    from gridnav.analysis.report.document import _reward_blocks

    cfg = suite.config
    protocol = cfg.get("protocol", {})
    n, episodes = protocol.get("experiments"), protocol.get("episodes")
    learners = ", ".join(method_label(m) for m in suite.learners) or "none"
    wall = suite.manifest.get("wall_s")
    return [
        Heading(1, f"gridnav suite: {cfg.get('name', 'suite')}, {len(suite.maps)} maps"),
        Stamp(stamp),
        Paragraph(
            f"The paper's protocol on every map: {n} independent experiments of {episodes} "
            f"training episodes for each learner ({learners}) on each map, then one greedy "
            "evaluation per experiment; Sensing A* (it knows only what it sensed) and A* (it "
            "knows the map) as references. Success intervals are 95% Wilson intervals over "
            "experiments, means 95% percentile bootstraps. "
            + (f"Wall time of the suite: {_fmt(float(wall))} s." if wall is not None else "")
        ),
        *_reward_blocks(suite.first_run()),
        Heading(2, "Reading"),
        BulletList(reading(suite, stats)),
        Heading(2, "Results by family"),
        Figure(
            "suite_families",
            "A",
            "Success rate, path-length ratio of successful greedy paths and training "
            "collisions (log scale above 10), pooled over the experiments on the maps of each "
            "family and size, with 95% intervals.",
        ),
        Heading(2, "Greedy success per map"),
        _success_matrix(suite, stats),
        Heading(2, "The maps"),
        Figure(
            "suite_maps",
            "B",
            "Every map of the suite (start S, goal G). Detour: shortest length over the "
            "obstacle-free distance. Potential minima: cells where no move lowers the map-free "
            "potential (computed from the whole map, for this report only).",
        ),
        _map_table(suite),
        Heading(2, "Per-map results"),
        _results_table(suite, stats),
        Heading(2, "What was run"),
        Paragraph(
            "Each map has a complete run folder in maps/ (gridnav report works on it). Maps of "
            "one shape trained together in one compiled program per learner:"
        ),
        _batch_table(suite),
        Details("Resolved suite config (suite.json)", json.dumps(cfg, indent=2)),
        Details("Manifest (manifest.json)", json.dumps(suite.manifest, indent=2)),
    ]


def build_suite_report(suite_dir, *, now: datetime | None = None) -> Path:
    """Write the suite's report into ``suite_dir``; returns the path of ``report.html``."""
    from gridnav.analysis.report import render_html, render_markdown
    from gridnav.analysis.stats import write_csv

    suite = Suite(suite_dir)
    stats = {
        (m["folder"], method): cell_stats(suite, m["folder"], method)
        for m in suite.maps
        for method in suite.methods
    }
    stamp_time = (now or datetime.now(UTC)).isoformat(timespec="seconds")
    stamp = f"Report generated {stamp_time} by gridnav {__version__} from {suite.path.name}/"
    tmp = runfolder.build_folder(suite.path)
    try:
        write_csv(summary_rows(suite), tmp / "suite_summary.csv", SUMMARY_COLUMNS)
        draw_families(suite, tmp / "figures")
        draw_maps(suite, tmp / "figures")
        blocks = document(suite, stats, stamp)
        (tmp / "report.md").write_text(render_markdown(blocks), encoding="utf-8")
        title = blocks[0].text
        (tmp / "report.html").write_text(
            render_html(blocks, tmp / "figures", title), encoding="utf-8"
        )
        runfolder.publish(tmp, suite.path, SUITE_REPORT_FILES)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return suite.path / "report.html"


def format_suite_table(suite_dir) -> str:
    """A plain-text table: map x method greedy successes (k/N)."""
    suite = Suite(suite_dir)
    header = ["map", *(method_label(m) for m in suite.methods)]
    table = [header]
    for m in suite.maps:
        row = [m["folder"]]
        for method in suite.methods:
            ok = suite.column(m["folder"], method, "success")
            row.append(f"{int(ok.sum())}/{ok.size}")
        table.append(row)
    widths = [max(len(r[i]) for r in table) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in table]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.append("greedy successes out of experiments, per map and method")
    return "\n".join(lines)
