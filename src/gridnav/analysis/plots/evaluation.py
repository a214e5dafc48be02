"""The greedy evaluation per method, one strip and box per method with the mean's 95 % CI:
path smoothness (Figure 4: turns and heading change) and success with path length
(Figure 5)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gridnav.analysis.plots.canvas import _figure, _save
from gridnav.analysis.plots.style import method_color
from gridnav.analysis.stats import Run, method_label, metric_values, summarise


def _lookup(summary) -> dict:
    return {(r["method"], r["metric"]): r for r in summary}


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
