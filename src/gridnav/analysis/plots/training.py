"""What happened while the learners trained: collisions per experiment (Figure 3, the
paper's), collisions and returns per episode (Figures 3b and 6) and the learners' own
diagnostics per chunk of training (Figure 7, from ``training.parquet``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from gridnav import runfolder
from gridnav.analysis.plots.canvas import _figure, _save
from gridnav.analysis.plots.style import method_color
from gridnav.analysis.stats import Run, method_label, metric_values, normal_band


def _count(x: float) -> str:
    """A mean count for a legend: 187.5, 749.9, 16,054 (no exponent for big counts)."""
    return f"{x:,.0f}" if abs(x) >= 1000 else f"{x:.4g}"


def _log_helps(curves) -> bool:
    vals = np.concatenate([np.ravel(c) for c in curves]) if curves else np.zeros(0)
    vals = vals[np.isfinite(vals)]
    return bool(vals.size and vals.min() > 0 and vals.max() / vals.min() > 30)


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
