"""The plumbing every figure shares: a new figure, the map drawn on an axis (y up), and
saving as PNG and SVG with the reward's note and byte-stable files."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from gridnav.analysis.plots.style import DPI, MARKER_COLOR, OBSTACLE_COLOR
from gridnav.analysis.stats import Run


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
