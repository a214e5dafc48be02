"""The map and the greedy paths on it: the environment (Figure 1), each method's most common
greedy path (Figure 2) and where all the final greedy paths go (Figure 2b)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from gridnav.analysis.plots.canvas import _draw_map, _figure, _save
from gridnav.analysis.plots.style import MARKER_COLOR, OBSTACLE_COLOR, method_color
from gridnav.analysis.stats import Run, method_label


def most_common_path(paths) -> tuple[list, int]:
    """The path that occurs most often in ``paths`` and its count (ties: the earliest)."""
    keys = [tuple(map(tuple, p)) for p in paths]
    counts = Counter(keys)
    best = max(counts, key=lambda k: (counts[k], -keys.index(k)))
    return [list(c) for c in best], counts[best]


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
