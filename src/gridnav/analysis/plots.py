"""The paper's figures, drawn from a run folder (matplotlib, Agg; imported inside functions).

Every figure is written twice, ``NAME.png`` (150 dpi) and ``NAME.svg``, with one style, the
Okabe-Ito colour-blind-safe palette (a fixed colour per method) and no date or version in the
file, so drawing the same run twice gives byte-identical files. Maps are drawn with y up and the
origin at the lower-left cell, as everywhere in gridnav.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from pathlib import Path

import numpy as np

from gridnav import runfolder
from gridnav.analysis.stats import (
    TURN_AWARE_SUFFIX,
    Run,
    load_run,
    method_label,
    metric_values,
    normal_band,
    summarise,
    turn_aware_view,
)

# Okabe & Ito (2008) palette, with its grey for the random baseline.
OKABE_ITO = {
    "black": "#000000",
    "orange": "#E69F00",
    "sky_blue": "#56B4E9",
    "bluish_green": "#009E73",
    "yellow": "#F0E442",
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "reddish_purple": "#CC79A7",
    "grey": "#999999",
}
METHOD_COLORS = {
    "dqn": OKABE_ITO["vermillion"],
    "ppo": OKABE_ITO["blue"],
    "qlearning": OKABE_ITO["bluish_green"],
    "random": OKABE_ITO["grey"],
    "astar": OKABE_ITO["black"],
    "fewest_turns": OKABE_ITO["reddish_purple"],
    "dqn_safe": OKABE_ITO["orange"],
    "ppo_safe": OKABE_ITO["sky_blue"],
    "sensing": "#5A5A5A",
}
_SPARE_COLORS = (OKABE_ITO["orange"], OKABE_ITO["sky_blue"], OKABE_ITO["yellow"])
OBSTACLE_COLOR = "#4D4D4D"
MARKER_COLOR = OKABE_ITO["yellow"]

STYLE = {
    "font.family": "DejaVu Sans",
    "font.size": 9,
    "axes.titlesize": 9.5,
    "axes.labelsize": 9,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "legend.fontsize": 8,
    "legend.frameon": False,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.color": "#DDDDDD",
    "grid.linewidth": 0.6,
    "axes.axisbelow": True,
    "lines.linewidth": 1.6,
    "figure.dpi": 150,
    "savefig.dpi": 150,
    "svg.hashsalt": "gridnav",
    "svg.fonttype": "path",
    "path.simplify": True,
}
DPI = 150

FIGURES = (
    "fig1_environment",
    "fig2_paths",
    "fig2b_visitation",
    "fig3_collisions",
    "fig3b_learning_curve",
    "fig4_smoothness",
    "fig5_success_length",
    "fig6_returns",
)
"""The figure names, in report order; each is written as NAME.png and NAME.svg."""


def _count(x: float) -> str:
    """A mean count for a legend: 187.5, 749.9, 16,054 (no exponent for big counts)."""
    return f"{x:,.0f}" if abs(x) >= 1000 else f"{x:.4g}"


def method_color(method: str) -> str:
    """The fixed colour of a method (unknown methods get a spare palette colour, stably)."""
    if method in METHOD_COLORS:
        return METHOD_COLORS[method]
    if method.endswith(TURN_AWARE_SUFFIX):  # the plain learner's hue, darker
        base = method_color(method[: -len(TURN_AWARE_SUFFIX)]).lstrip("#")
        return "#" + "".join(f"{int(int(base[i : i + 2], 16) * 0.6):02x}" for i in (0, 2, 4))
    return _SPARE_COLORS[sum(method.encode()) % len(_SPARE_COLORS)]


# ---------------------------------------------------------------------------------------------
# Plumbing
# ---------------------------------------------------------------------------------------------


def _figure(width: float, height: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def _save(fig, out_dir: Path, name: str, run: Run | None = None) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    if run is not None and run.learners:  # every learner figure says what its reward knew
        oracle = run.reward_note.startswith("ORACLE")
        engine = fig.get_layout_engine()
        if hasattr(engine, "set") and "rect" in engine.get():  # keep the note off tick labels
            engine.set(rect=(0, 0.025, 1, 0.975))
        fig.text(
            0.995,
            0.002,
            run.reward_note,
            ha="right",
            va="bottom",
            fontsize=7,
            color="#b00020" if oracle else "#555555",
            fontweight="bold" if oracle else "normal",
        )
    png, svg = out_dir / f"{name}.png", out_dir / f"{name}.svg"
    fig.savefig(png, dpi=DPI, metadata={"Software": None})
    fig.set_layout_engine("none")  # keep the layout just computed: the SVG reuses it
    fig.savefig(svg, metadata={"Date": None, "Creator": None})
    _number_clip_paths(svg)
    return [png, svg]


def _number_clip_paths(svg: Path) -> None:
    """Rename the SVG's clip paths ``clip0``, ``clip1``, ... in the order they are defined.

    matplotlib names each one by a hash of its rectangle's floats, and their last bits can
    differ from one process to another (measured: the same training figure drawn here and in
    the figure worker had equal rectangles to six decimals but other names), so the name would
    make the file's bytes depend on which process drew it."""
    text = svg.read_text(encoding="utf-8")
    names = {old: f"clip{i}" for i, old in enumerate(re.findall(r'<clipPath id="([^"]+)">', text))}
    pattern = r'(?<=<clipPath id=")[^"]+(?=">)|(?<=url\(#)[^)]+(?=\))'
    svg.write_text(re.sub(pattern, lambda m: names.get(m[0], m[0]), text), encoding="utf-8")


def _lookup(summary) -> dict:
    return {(r["method"], r["metric"]): r for r in summary}


def most_common_path(paths) -> tuple[list, int]:
    """The path that occurs most often in ``paths`` and its count (ties: the earliest)."""
    keys = [tuple(map(tuple, p)) for p in paths]
    counts = Counter(keys)
    best = max(counts, key=lambda k: (counts[k], -keys.index(k)))
    return [list(c) for c in best], counts[best]


def _draw_map(ax, grid_map, *, markers: bool = True, ticks: bool = True) -> None:
    """Obstacles, cell grid, start and goal on ``ax`` in (x, y) coordinates, y up."""
    from matplotlib.colors import ListedColormap

    w, h = grid_map.width, grid_map.height
    ax.imshow(
        grid_map.obstacles.astype(np.uint8),
        origin="lower",
        cmap=ListedColormap(["white", OBSTACLE_COLOR]),
        vmin=0,
        vmax=1,
        extent=(-0.5, w - 0.5, -0.5, h - 0.5),
        interpolation="nearest",
        zorder=0,
    )
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(-0.5, h - 0.5)
    ax.set_aspect("equal")
    step = max(1, int(np.ceil(max(w, h) / 10)))
    ax.set_xticks(np.arange(0, w, step))
    ax.set_yticks(np.arange(0, h, step))
    ax.grid(False)
    # Cell borders as two line collections (far cheaper than a minor tick per border).
    ax.vlines(np.arange(0.5, w - 1, 1.0), -0.5, h - 0.5, color="#BBBBBB", lw=0.5, zorder=0.5)
    ax.hlines(np.arange(0.5, h - 1, 1.0), -0.5, w - 0.5, color="#BBBBBB", lw=0.5, zorder=0.5)
    if not ticks:
        ax.tick_params(labelbottom=False, labelleft=False)
    for side in ("top", "right"):
        ax.spines[side].set_visible(True)
    if markers:
        sx, sy = grid_map.start
        gx, gy = grid_map.goal
        ax.plot([sx], [sy], "o", ms=11, mfc=MARKER_COLOR, mec="black", mew=1, zorder=5)
        ax.plot([gx], [gy], "*", ms=16, mfc=MARKER_COLOR, mec="black", mew=1, zorder=5)
        for (x, y), t in (((sx, sy), "S"), ((gx, gy), "G")):
            ax.text(x, y, t, ha="center", va="center", fontsize=6.5, fontweight="bold", zorder=6)


def _category_axis(ax, methods) -> None:
    ax.set_xticks(range(len(methods)))
    ax.set_xticklabels([method_label(m) for m in methods])
    ax.set_xlim(-0.6, len(methods) - 0.4)
    ax.grid(False, axis="x")


def _strip_box(ax, run: Run, methods, metric: str, summary: dict, scale: float = 1.0) -> None:
    """Box plot + jittered points + mean with 95 % CI for each method, on category positions."""
    rng = np.random.default_rng(0)
    for i, m in enumerate(methods):
        v = metric_values(run, m, metric) * scale
        color = method_color(m)
        if v.size == 0:
            ax.text(
                i,
                0.5,
                "no successful\npath",
                transform=ax.get_xaxis_transform(),
                ha="center",
                va="center",
                fontsize=7,
                color="#666666",
            )
            continue
        if v.size > 1:
            ax.boxplot(
                [v],
                positions=[i],
                widths=0.5,
                showfliers=False,
                patch_artist=True,
                boxprops={"facecolor": color, "alpha": 0.18, "edgecolor": color},
                medianprops={"color": color, "linewidth": 1.4},
                whiskerprops={"color": color},
                capprops={"color": color},
            )
        jitter = rng.uniform(-0.17, 0.17, v.size) if v.size > 1 else np.zeros(1)
        size, alpha = (9, 0.55) if v.size > 1 else (28, 0.9)
        ax.scatter(i + jitter, v, s=size, color=color, alpha=alpha, linewidths=0, zorder=3)
        r = summary.get((m, metric))
        if r is not None and r["n"] > 0:
            mean, lo, hi = r["mean"] * scale, r["mean_lo"] * scale, r["mean_hi"] * scale
            ax.errorbar(
                [i + 0.32],
                [mean],
                yerr=[[mean - lo], [hi - mean]],
                fmt="D",
                ms=4,
                color="black",
                capsize=2.5,
                lw=1,
                zorder=4,
            )
    _category_axis(ax, methods)


def _pi_ticks(ax) -> None:
    """Y ticks at whole multiples of pi (labelled 0, π, 2π, ...), about 8 at most."""
    from matplotlib.ticker import FuncFormatter, MultipleLocator

    top = max(ax.get_ylim()[1], np.pi)
    base = np.pi * max(1, int(np.ceil(top / np.pi / 8)))
    ax.yaxis.set_major_locator(MultipleLocator(base))
    ax.yaxis.set_major_formatter(FuncFormatter(_pi_label))


def _pi_label(value, _pos=None) -> str:
    k = round(value / np.pi)
    return {0: "0", 1: "π"}.get(k, f"{k}π")


def _log_helps(curves) -> bool:
    vals = np.concatenate([np.ravel(c) for c in curves]) if curves else np.zeros(0)
    vals = vals[np.isfinite(vals)]
    return bool(vals.size and vals.min() > 0 and vals.max() / vals.min() > 30)


# ---------------------------------------------------------------------------------------------
# The figures
# ---------------------------------------------------------------------------------------------


def fig1_environment(run: Run, out_dir: Path, summary=None) -> list[Path]:
    """The map: obstacles, start, goal and cell coordinates (y up)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    m = run.grid_map
    fig = _figure(4.6, 4.9)
    ax = fig.add_subplot()
    _draw_map(ax, m)
    ax.set_xlabel("x (cell)")
    ax.set_ylabel("y (cell)")
    ax.set_title(
        f"Environment '{m.name}': {m.width}×{m.height} grid, {m.num_obstacles} obstacles,\n"
        f"shortest start–goal path {m.optimal_length} moves ({m.connectivity}-connected)"
    )
    handles = [
        Patch(facecolor=OBSTACLE_COLOR, label="obstacle"),
        Line2D(
            [], [], ls="", marker="o", ms=8, mfc=MARKER_COLOR, mec="black", label=f"start {m.start}"
        ),
        Line2D(
            [], [], ls="", marker="*", ms=11, mfc=MARKER_COLOR, mec="black", label=f"goal {m.goal}"
        ),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=3)
    return _save(fig, out_dir, "fig1_environment", run)


def fig2_paths(run: Run, out_dir: Path, summary=None) -> list[Path]:
    """One panel per method: its most common greedy path on the map, with how many made it."""
    methods = [m for m in run.methods if run.paths.get(m)]
    cols = min(3, max(1, len(methods)))
    rows = -(-len(methods) // cols)
    fig = _figure(2.9 * cols + 0.3, 2.95 * rows + 0.45)
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True, sharey=True)
    for ax in axes.ravel()[len(methods) :]:
        ax.set_visible(False)
    goal = tuple(run.grid_map.goal)
    for ax, method in zip(axes.ravel(), methods, strict=False):
        path, count = most_common_path(run.paths[method])
        _draw_map(ax, run.grid_map)
        xy = np.array(path, dtype=float).reshape(-1, 2)
        color = method_color(method)
        ax.plot(
            xy[:, 0],
            xy[:, 1],
            "-",
            color=color,
            lw=2.6,
            alpha=0.9,
            zorder=3,
            solid_capstyle="round",
            solid_joinstyle="round",
        )
        ax.plot(xy[:, 0], xy[:, 1], "o", color=color, ms=3, zorder=4)
        n = len(run.paths[method])
        reached = tuple(path[-1]) == goal
        what = f"{len(path) - 1} moves" if reached else "goal not reached"
        turns = run.eval_column(method, "turns")
        first = [list(map(list, p)) for p in run.paths[method]].index(path)
        if reached and first < turns.size:
            what += f", {int(turns[first])} turns"
        noun = "experiment" if n == 1 else "experiments"
        ax.set_title(
            f"{method_label(method)}: {what}\n{count}/{n} {noun} produced this path", fontsize=8.5
        )
    fig.get_layout_engine().set(h_pad=0.08)
    fig.supxlabel("x (cell)", fontsize=9)
    fig.supylabel("y (cell)", fontsize=9)
    fig.suptitle("Most common final greedy path of each method", fontsize=10.5)
    return _save(fig, out_dir, "fig2_paths", run)


def visitation(paths, width: int, height: int) -> np.ndarray:
    """f64[H, W]: the share of ``paths`` that visit each cell (each path counts a cell once)."""
    out = np.zeros((height, width))
    for p in paths:
        cells = {(int(x), int(y)) for x, y in p}
        for x, y in cells:
            out[y, x] += 1
    return out / max(1, len(paths))


def fig2b_visitation(run: Run, out_dir: Path, summary=None) -> list[Path]:
    """Per learner: the share of its N final greedy paths that pass through each cell."""
    from matplotlib.colors import ListedColormap

    m = run.grid_map
    learners = [a for a in run.learners if run.paths.get(a)] or [None]
    cols = min(4, len(learners))
    rows = -(-len(learners) // cols)
    fig = _figure(2.55 * cols + 0.9, 2.75 * rows + 0.5)
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True, sharey=True)
    for ax in axes.ravel()[len(learners) :]:
        ax.set_visible(False)
    image = None
    for ax, method in zip(axes.ravel(), learners, strict=False):
        paths = run.paths.get(method, []) if method else []
        share = visitation(paths, m.width, m.height)
        shown = np.ma.masked_where(m.obstacles | (share == 0), share)
        _draw_map(ax, m, markers=False)
        image = ax.imshow(
            shown,
            origin="lower",
            cmap="cividis",
            vmin=0,
            vmax=1,
            zorder=1,
            extent=(-0.5, m.width - 0.5, -0.5, m.height - 0.5),
            interpolation="nearest",
        )
        ax.imshow(
            m.obstacles.astype(np.uint8),
            origin="lower",
            zorder=1.5,
            cmap=ListedColormap([(0, 0, 0, 0), OBSTACLE_COLOR]),
            vmin=0,
            vmax=1,
            extent=(-0.5, m.width - 0.5, -0.5, m.height - 0.5),
        )
        for (x, y), t in ((m.start, "S"), (m.goal, "G")):
            ax.text(
                x,
                y,
                t,
                ha="center",
                va="center",
                fontsize=7,
                fontweight="bold",
                color="white" if share[y, x] > 0.6 else "black",
                zorder=6,
            )
        distinct = len({tuple(map(tuple, p)) for p in paths})
        name = method_label(method) if method else "no learner"
        ax.set_title(f"{name}: {len(paths)} paths, {distinct} distinct")
    cb = fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.85, pad=0.02)
    cb.set_label("share of experiments whose path visits the cell")
    fig.supxlabel("x (cell)", fontsize=9)
    fig.supylabel("y (cell)", fontsize=9)
    fig.suptitle("Where the final greedy paths of all experiments go", fontsize=10.5)
    return _save(fig, out_dir, "fig2b_visitation", run)


def fig3_collisions(run: Run, out_dir: Path, summary=None) -> list[Path]:
    """The paper's figure: training collisions of each experiment, one line per learner."""
    fig = _figure(6.4, 3.6)
    ax = fig.add_subplot()
    curves = []
    episodes = 0
    for method in run.learners:
        v = metric_values(run, method, "train_collisions")
        if v.size == 0:
            continue
        episodes = max(episodes, run.episode_matrix(method, "collisions").shape[1])
        curves.append(v)
        x = np.arange(1, v.size + 1)
        ax.plot(
            x,
            v,
            "-o",
            ms=2.2,
            lw=1.1,
            color=method_color(method),
            label=f"{method_label(method)} (mean {_count(np.mean(v))})",
        )
    if _log_helps(curves):
        ax.set_yscale("log")
    ax.set_xlabel("experiment")
    ax.set_ylabel(f"collisions in {episodes} training episodes")
    ax.set_title("Training collisions per experiment, one line per learner")
    n = max((c.size for c in curves), default=1)
    ax.set_xlim(0.5, n + 0.5)
    ax.figure.legend(loc="outside right upper")
    return _save(fig, out_dir, "fig3_collisions", run)


def _learning_curve(run: Run, column: str, ax, *, log: bool) -> None:
    means = []
    for method in run.learners:
        mat = run.episode_matrix(method, column)
        mean, lo, hi = normal_band(mat)
        if log:  # counts: the band never goes below zero
            lo = np.maximum(lo, 0.0)
        x = np.arange(1, mean.size + 1)
        color = method_color(method)
        ax.fill_between(x, lo, hi, color=color, alpha=0.2, linewidth=0)
        ax.plot(x, mean, color=color, lw=1.3, label=method_label(method))
        means.append(mean)
    if log and _log_helps(means):
        ax.set_yscale("log")
        ax.set_ylim(bottom=0.5 * min(float(np.nanmin(m)) for m in means))
    ax.set_xlabel("training episode")
    ax.figure.legend(loc="outside right upper")


def fig3b_learning_curve(run: Run, out_dir: Path, summary=None) -> list[Path]:
    """Collisions per episode: mean over experiments with a mean ± 1.96 SEM band."""
    fig = _figure(6.4, 3.6)
    ax = fig.add_subplot()
    _learning_curve(run, "collisions", ax, log=True)
    ax.set_ylabel("collisions per episode")
    ax.set_title("Collisions per training episode: mean over experiments, 95% band")
    return _save(fig, out_dir, "fig3b_learning_curve", run)


def _strip_legend(ax, reference=None) -> None:
    """Key to the strip/box symbols (and a reference line) to the right of ``ax``."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [] if reference is None else [reference]
    handles += [
        Line2D([], [], ls="", marker="o", ms=3.5, color="#777777", label="one experiment"),
        Patch(
            facecolor="#DDDDDD", edgecolor="#777777", label="quartiles, median\n(whiskers 1.5 IQR)"
        ),
        Line2D([], [], ls="-", marker="D", ms=4, color="black", lw=1, label="mean, 95% CI"),
    ]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0))


def fig4_smoothness(run: Run, out_dir: Path, summary=None) -> list[Path]:
    """Turns and total heading change of each method's successful greedy paths."""
    summary = _lookup(summary if summary is not None else summarise(run))
    methods = run.methods
    fig = _figure(max(5.6, 0.85 * len(methods) + 2.4), 5.8)
    axes = fig.subplots(2, 1, sharex=True)
    for ax, metric, label in (
        (axes[0], "turns", "turns per path"),
        (axes[1], "heading_change", "heading change (rad)"),
    ):
        _strip_box(ax, run, methods, metric, summary)
        ax.set_ylabel(label)
        ref = summary.get(("fewest_turns", metric))
        line = None
        if ref is not None and ref["n"] > 0:
            line = ax.axhline(
                ref["mean"],
                color=method_color("fewest_turns"),
                ls="--",
                lw=1,
                zorder=1,
                label=f"fewest-turns\noptimum ({ref['mean']:.3g})",
            )
        ax.set_ylim(bottom=0)
        top = ax.dataLim.ymax
        if ref is not None and ref["n"] > 0 and top > 20 * max(ref["mean"], 1.0):
            # A random walk's hundred turns would flatten every learner onto the axis: linear
            # up to 10, logarithmic above.
            ax.set_yscale("symlog", linthresh=10, linscale=1.5)
            ax.set_ylim(0, top * 1.3)
            ax.set_ylabel(f"{label}\n(linear to 10, log above)")
        elif metric == "heading_change":
            _pi_ticks(ax)
        _strip_legend(ax, line)
    axes[0].set_title("Turns on successful greedy paths")
    axes[1].set_title("Total absolute heading change on successful paths (a reversal counts π)")
    fig.suptitle("Path smoothness per method (fewer is smoother)", fontsize=10.5)
    return _save(fig, out_dir, "fig4_smoothness", run)


def fig5_success_length(run: Run, out_dir: Path, summary=None) -> list[Path]:
    """Greedy success rate and path length / optimal length, per method, with 95 % CIs."""
    from matplotlib.lines import Line2D

    summary = _lookup(summary if summary is not None else summarise(run))
    methods = run.methods
    fig = _figure(max(5.6, 0.85 * len(methods) + 2.4), 5.8)
    ax_s, ax_l = fig.subplots(2, 1, sharex=True)
    for i, m in enumerate(methods):
        r = summary.get((m, "success"))
        if r is None:
            continue
        mean, lo, hi = 100 * r["mean"], 100 * r["mean_lo"], 100 * r["mean_hi"]
        ax_s.bar([i], [mean], width=0.6, color=method_color(m), alpha=0.85)
        ax_s.errorbar(
            [i], [mean], yerr=[[mean - lo], [hi - mean]], fmt="none", color="black", capsize=3, lw=1
        )
        ax_s.text(i, hi + 2.5, f"{mean:.0f}%", ha="center", va="bottom", fontsize=7.5)
    _category_axis(ax_s, methods)
    ax_s.set_ylim(0, 118)
    ax_s.set_yticks(range(0, 101, 20))
    ax_s.set_ylabel("success rate (%)")
    ax_s.set_title("Final greedy path reaches the goal (% of experiments)")
    ax_s.legend(
        handles=[Line2D([], [], color="black", lw=1, marker="_", ms=6, label="95% bootstrap CI")],
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
    )
    _strip_box(ax_l, run, methods, "length_ratio", summary)
    line = ax_l.axhline(
        1.0, color="black", ls="--", lw=1, zorder=1, label="optimal\n(shortest path)"
    )
    _strip_legend(ax_l, line)
    ax_l.set_ylabel("length / shortest (ratio)")
    ax_l.set_title("Length of successful greedy paths relative to the shortest path")
    fig.suptitle("Success and path length per method", fontsize=10.5)
    return _save(fig, out_dir, "fig5_success_length", run)


def fig6_returns(run: Run, out_dir: Path, summary=None) -> list[Path]:
    """Return per training episode: mean over experiments with a mean ± 1.96 SEM band."""
    fig = _figure(6.4, 3.6)
    ax = fig.add_subplot()
    _learning_curve(run, "return", ax, log=False)
    ax.set_ylabel("return per episode (sum of rewards)")
    ax.set_title("Return per training episode: mean over experiments, 95% band")
    return _save(fig, out_dir, "fig6_returns", run)


def read_training(run_dir) -> dict | None:
    """``training.parquet`` as ``{learner: {name: (env steps f[T], values f[N, T])}}``, or None.

    Column k is every experiment's k-th recorded chunk (NaN where it had finished); its env
    step is the median over experiments (all advance in lockstep, so they differ only in the
    chunk where an experiment finished)."""
    path = Path(run_dir) / "training.parquet"
    if not path.is_file():
        return None
    t = runfolder.read_parquet(path).to_pydict()
    algo, name = np.asarray(t["algorithm"]), np.asarray(t["name"])
    exp, step, value = (np.asarray(t[c]) for c in ("experiment", "env_step", "value"))
    out: dict = {}
    for a in dict.fromkeys(algo.tolist()):
        out[a] = {}
        for n in dict.fromkeys(name[algo == a].tolist()):
            sel = np.flatnonzero((algo == a) & (name == n))
            sel = sel[np.lexsort((step[sel], exp[sel]))]
            e = exp[sel]
            k = np.arange(len(sel)) - np.searchsorted(e, e)  # rank within the experiment
            grid = np.full((int(e.max()) + 1, int(k.max()) + 1), np.nan)
            steps = np.full_like(grid, np.nan)
            grid[e, k], steps[e, k] = value[sel], step[sel]
            out[a][n] = (np.nanmedian(steps, axis=0), grid)
    return out


def fig7_training(run: Run, out_dir: Path, summary=None) -> list[Path] | None:
    """Training diagnostics over env steps, one panel per value and learner: the mean over
    experiments with a mean ± 1.96 SEM band (None when the run has no ``training.parquet``)."""
    from gridnav.analysis.stats import method_label, normal_band

    data = read_training(run.path)
    if not data:
        return None
    rows = [(a, n) for a in data for n in data[a]]
    cols = 3
    fig = _figure(3.1 * cols, 2.1 * math.ceil(len(rows) / cols) + 0.4)
    axes = np.atleast_1d(fig.subplots(math.ceil(len(rows) / cols), cols)).reshape(-1)
    for ax, (a, n) in zip(axes, rows, strict=False):
        steps, grid = data[a][n]
        mean, lo, hi = normal_band(grid)
        color = method_color(a)
        ax.plot(steps, mean, color=color, lw=1.4)
        ax.fill_between(steps, lo, hi, color=color, alpha=0.2, lw=0)
        ax.set_title(f"{method_label(a)}: {n.replace('_', ' ')}", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_xlabel("env steps", fontsize=7)
    for ax in axes[len(rows) :]:
        ax.axis("off")
    fig.suptitle("Training diagnostics per chunk: mean over experiments, 95% band", fontsize=9)
    return _save(fig, out_dir, "fig7_training", run)


_DRAWERS = {
    "fig1_environment": fig1_environment,
    "fig2_paths": fig2_paths,
    "fig2b_visitation": fig2b_visitation,
    "fig3_collisions": fig3_collisions,
    "fig3b_learning_curve": fig3b_learning_curve,
    "fig4_smoothness": fig4_smoothness,
    "fig5_success_length": fig5_success_length,
    "fig6_returns": fig6_returns,
}


_WORKER_FIGURES = (
    "fig7_training",
    "fig2b_visitation",
    "fig2_paths",
)
"""The figures :class:`Renderer`'s second process draws: they read no summary, and take about
as long as the others plus the summary and the CLI's animations, which run here meanwhile
(with the worker started ahead by :func:`spawn_worker`, Figures 1 and 3b draw here too)."""


def _draw(name: str, out_dir: Path, summary, run: Run):
    """One figure (``name`` of ``FIGURES`` or ``fig7_training``) in the house style."""
    import matplotlib

    drawer = fig7_training if name == "fig7_training" else _DRAWERS[name]
    with matplotlib.rc_context(STYLE):
        return drawer(run, out_dir, summary)


class Renderer:
    """Draws a run's figures, some of the summary-free ones in a second process where there is a
    core for it (``gridnav.parallel.workers``).

    The files are those drawn here: PNGs byte for byte, SVGs to their last printed digit.
    (matplotlib's transforms can round a coordinate's last bit one way or the other depending
    on where the process's arrays lie in memory, so two processes, whichever draws, may write
    ``283.641062`` and ``283.641063``; seen drawing Figure 2 in fresh processes, and gone with
    address randomisation off.)

    :meth:`start` sends the run to that process (``gridnav.analysis.figure_worker``, a fresh
    interpreter that reads the run folder itself, so nothing of this process, XLA's threads
    included, is copied into it; ``worker`` is one :func:`spawn_worker` started earlier, else
    :meth:`start` starts it), so its figures draw while the caller computes the summary;
    :meth:`finish` draws the rest here and collects them. With one worker every figure draws
    here, in :meth:`finish`."""

    def __init__(self, run_dir, out_dir, jobs: int | None = None, worker=None):
        from gridnav.parallel import workers

        self.run, self.out_dir = load_run(run_dir), Path(out_dir)
        self.split = workers(2 if jobs is None else jobs) > 1
        self.spare = worker  # a process from spawn_worker, already past its imports
        self.worker = None

    def start(self) -> Renderer:
        import json

        spare, self.spare = self.spare, None
        if not self.split:
            close_worker(spare)  # every figure draws here
            return self
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.worker = spare if spare is not None and spare.poll() is None else spawn_worker(2)
        job = {"run": str(self.run.path), "out": str(self.out_dir), "names": _WORKER_FIGURES}
        try:
            self.worker.stdin.write(json.dumps(job) + "\n")
            self.worker.stdin.flush()  # it reads one line; communicate() closes the pipe
        except BrokenPipeError:
            pass  # it has died: finish() raises its exit status and last words
        return self

    def finish(self, summary=None, aware=None) -> dict[str, list[Path]]:
        """Every figure of ``FIGURES`` (and the training one where the run recorded it) drawn
        into ``out_dir``: name -> [png, svg]. ``aware`` is :func:`turn_aware_view`'s (looked up
        when not given): Figure 4 then shows the turn-aware learners beside the plain ones."""
        try:
            if summary is None:
                summary = summarise(self.run)
            aware = aware or turn_aware_view(self.run)
            runs = {name: (self.run, summary) for name in (*FIGURES, "fig7_training")}
            if aware is not None:
                runs["fig4_smoothness"] = (aware[1], aware[2])
            theirs = _WORKER_FIGURES if self.worker is not None else ()
            drawn = {
                n: _draw(n, self.out_dir, s, r) for n, (r, s) in runs.items() if n not in theirs
            }
            if self.worker is not None:
                drawn.update(self._collect())
        finally:
            self.close()
        return {name: drawn[name] for name in runs if drawn[name] is not None}

    def _collect(self) -> dict:
        import json

        out, err = self.worker.communicate()
        status, self.worker = self.worker.returncode, None
        if status == 2:  # a problem with the run folder, said in one line
            raise ValueError(err.strip())
        if status != 0:
            last = err.strip().splitlines()[-1] if err.strip() else "no message"
            raise RuntimeError(f"figure worker: exited with status {status} ({last})")
        return {n: None if p is None else [Path(x) for x in p] for n, p in json.loads(out).items()}

    def close(self) -> None:
        """Stop the second process if it still runs (its figures are then not collected)."""
        close_worker(self.worker)
        close_worker(self.spare)
        self.worker = self.spare = None


def spawn_worker(jobs: int | None = None):
    """The figure worker (``gridnav.analysis.figure_worker``) started ahead of its job, or None
    where one worker runs (``gridnav.parallel.workers`` of ``jobs``, default 2): it imports
    matplotlib and the analysis modules (not JAX), then waits for :class:`Renderer` to send the run.
    Started while a study trains, its imports use the core that the study's single-threaded
    start leaves free, not the report's time. :func:`close_worker` stops one that got no job."""
    import os
    import subprocess
    import sys

    import gridnav
    from gridnav.parallel import workers

    if workers(2 if jobs is None else jobs) < 2:
        return None
    env = dict(os.environ)  # the same gridnav, however this process found it
    root = Path(gridnav.__file__).resolve().parents[1]
    if root not in _site_folders():  # ahead of the standard library it could shadow it
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(root), env.get("PYTHONPATH")) if p)
    return subprocess.Popen(
        [sys.executable, "-m", "gridnav.analysis.figure_worker"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,  # kept from the terminal: errors come back as one line
        text=True,
        env=env,
    )


def close_worker(worker) -> None:
    """Stop a figure worker (one of :func:`spawn_worker`, or None) unless it has exited."""
    if worker is None:
        return
    if worker.poll() is None:
        worker.kill()
    worker.communicate()


def _site_folders() -> set[Path]:
    """The folders installed packages live in (``site``), which a fresh interpreter searches."""
    import site

    folders = [*site.getsitepackages(), site.getusersitepackages()]
    return {Path(f).resolve() for f in folders}


def render_all(run_dir, out_dir, summary=None, aware=None, jobs=None) -> dict[str, list[Path]]:
    """Draw every figure of ``FIGURES`` into ``out_dir``; returns name -> [png, svg].
    ``aware`` is :func:`turn_aware_view`'s (looked up when not given); ``jobs`` caps the worker
    processes (:class:`Renderer`)."""
    return Renderer(run_dir, out_dir, jobs).start().finish(summary, aware)


__all__ = [
    "FIGURES",
    "METHOD_COLORS",
    "fig1_environment",
    "fig2_paths",
    "fig2b_visitation",
    "fig3_collisions",
    "fig3b_learning_curve",
    "fig4_smoothness",
    "fig5_success_length",
    "fig6_returns",
    "method_color",
    "most_common_path",
    "Renderer",
    "close_worker",
    "render_all",
    "spawn_worker",
    "visitation",
]
