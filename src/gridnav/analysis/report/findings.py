"""What the numbers of a run say, in sentences: the verdicts, the pair reading and the captions.

:class:`_Facts` looks a run's summary and comparison rows up and words them (who is best on a
metric, against whom, with the test and the overlap of the intervals); :func:`captions` gives
each figure one sentence that states what its data show.
"""

from __future__ import annotations

import math

import numpy as np

from gridnav.analysis.report.formatting import SHORT_LABELS, fmt_ci, fmt_p, fmt_value
from gridnav.analysis.stats import METRIC_BY_NAME, METRICS, Run, describe, method_label

_PHRASES = {m.name: (m.phrase, m.unit) for m in METRICS}
"""metric -> (verb phrase for the best method, unit after the numbers)."""


class _Facts:
    """Lookups over the summary and comparison rows of one run."""

    def __init__(self, run: Run, summary: list[dict], comparisons: list[dict]):
        self.run = run
        self.summary = {(r["method"], r["metric"]): r for r in summary}
        self.comparisons = {(r["metric"], r["a"], r["b"]): r for r in comparisons}

    def row(self, method, metric):
        r = self.summary.get((method, metric))
        return r if r is not None and r["n"] > 0 else None

    def ranked(self, metric, methods=None) -> list[str]:
        """Methods with values for ``metric``, best mean first (ties keep house order)."""
        methods = self.run.learners if methods is None else methods
        have = [m for m in methods if self.row(m, metric) is not None]
        sign = 1 if METRIC_BY_NAME[metric].better == "lower" else -1
        return sorted(have, key=lambda m: sign * self.row(m, metric)["mean"])

    def comparison(self, metric, a, b):
        """(p, P(a better than b)) or (nan, nan)."""
        r = self.comparisons.get((metric, a, b))
        if r is not None:
            return r["p_value"], r["prob_improvement"]
        r = self.comparisons.get((metric, b, a))
        if r is not None:
            return r["p_value"], 1 - r["prob_improvement"]
        return math.nan, math.nan

    def overlap(self, metric, a, b) -> bool:
        ra, rb = self.row(metric=metric, method=a), self.row(metric=metric, method=b)
        return ra["mean_lo"] <= rb["mean_hi"] and rb["mean_lo"] <= ra["mean_hi"]

    def ci(self, method, metric) -> str:
        r = self.row(method, metric)
        return "n/a" if r is None else fmt_ci(r, "mean", metric)

    def verdict(self, metric, methods=None, unit=None) -> str:
        """One sentence: who is best on ``metric``, against the runner-up, with p and overlap."""
        verb, default_unit = _PHRASES[metric]
        unit = unit or default_unit
        ranked = self.ranked(metric, methods)
        if not ranked:
            return f"No method has values for {metric}."
        best = ranked[0]
        if len(ranked) == 1:
            return (
                f"{method_label(best)}, {METRIC_BY_NAME[metric].label}: "
                f"{self.ci(best, metric)} {unit} (no other learner to compare with)."
            )
        label = METRIC_BY_NAME[metric].label
        tied = [m for m in ranked if self.row(m, metric)["mean"] == self.row(best, metric)["mean"]]
        if len(tied) > 1:  # a tie names no winner
            names = _and([method_label(m) for m in tied])
            values = ", ".join(f"{method_label(m)} {self.ci(m, metric)}" for m in tied)
            rest = "".join(f", {method_label(m)} {self.ci(m, metric)}" for m in ranked[len(tied) :])
            return f"{names} tie on {label}: {values} {unit}{rest}; neither is better."
        second = ranked[1]
        p, prob = self.comparison(metric, best, second)
        rest = "".join(f", {method_label(m)} {self.ci(m, metric)}" for m in ranked[2:])
        tests = (
            f"({fmt_p(p)}, P({method_label(best)} better than {method_label(second)}) = "
            f"{fmt_value(prob, decimals=2)})"
        )
        overlap = self.overlap(metric, best, second)
        differs = math.isfinite(p) and p < 0.05
        if overlap and not differs:  # nothing supports a lead: say so first
            return (
                f"No clear difference in {label} between {method_label(best)} and "
                f"{method_label(second)}: {method_label(best)} {self.ci(best, metric)} {unit}, "
                f"{method_label(second)} {self.ci(second, metric)}{rest} {tests}; the 95% CIs "
                "overlap and the rank test finds no difference."
            )
        text = (
            f"{method_label(best)} {verb}: {self.ci(best, metric)} {unit}, against "
            f"{method_label(second)} {self.ci(second, metric)}{rest} {tests}"
        )
        if overlap:
            text += (
                "; the 95% CIs of the two means overlap, though the rank test finds a difference"
            )
        elif not differs:
            text += "; the CIs do not overlap but the rank test finds no difference"
        return text + "."

    def pair_reading(self, a, b, metrics, alpha: float = 0.05) -> str:
        """One sentence: on which metrics ``a`` or ``b`` is better (p < alpha) and where not."""
        wins = {a: [], b: []}
        unclear = []
        for metric in metrics:
            p, prob = self.comparison(metric, a, b)
            if not math.isfinite(p):
                continue
            label = SHORT_LABELS.get(metric, metric)
            if p < alpha and prob != 0.5:
                wins[a if prob > 0.5 else b].append(label)
            else:
                unclear.append(f"{label} ({fmt_p(p)})")
        la, lb = method_label(a), method_label(b)
        parts = [f"{method_label(m)} is better on {', '.join(w)}" for m, w in wins.items() if w]
        if unclear:
            parts.append("no clear difference on " + ", ".join(unclear))
        body = "; ".join(parts) if parts else "no metric could be compared"
        return f"{la} vs {lb} (p < {alpha} counted as a difference): {body}."


def _and(names: list[str]) -> str:
    """'A', 'A and B', 'A, B and C'."""
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def _experiments(run: Run) -> int:
    return max((len(v) for k, v in run.paths.items() if k in run.learners), default=0)


def _episodes(run: Run) -> int:
    return int(run.episodes["episode"].max()) + 1


def _path_stats(run: Run, method: str):
    from gridnav.analysis.plots import most_common_path

    path, count = most_common_path(run.paths[method])
    reached = tuple(path[-1]) == tuple(run.grid_map.goal)
    return path, count, len(run.paths[method]), reached


def _window_means(run: Run, column: str, frac: float = 0.1):
    """Per learner: (k, mean over the first k episodes, mean over the last k) per experiment."""
    out = {}
    for m in run.learners:
        mat = run.episode_matrix(m, column)
        k = max(1, int(round(frac * mat.shape[1])))
        out[m] = (k, np.nanmean(mat[:, :k], axis=1), np.nanmean(mat[:, -k:], axis=1))
    return out


def _environment_caption(run: Run, facts: _Facts) -> str:
    m = run.grid_map
    cells = m.width * m.height
    ft = facts.row("fewest_turns", "turns")
    ft_text = f", and the smoothest shortest path makes {ft['mean']:.0f} turns" if ft else ""
    return (
        f"The {m.width}×{m.height} map '{m.name}' has {m.num_obstacles} obstacles "
        f"({100 * m.num_obstacles / cells:.0f}% of the cells); its shortest path from start "
        f"{m.start} to goal {m.goal} takes {m.optimal_length} moves{ft_text}."
    )


def _paths_caption(run: Run) -> str:
    parts = []
    for method in [x for x in run.methods if run.paths.get(x)]:
        path, count, n, reached = _path_stats(run, method)
        shape = f"{len(path) - 1} moves" if reached else "goal not reached"
        parts.append(f"{method_label(method)} {count}/{n} ({shape})")
    return (
        "How many experiments produced each method's most common final greedy path: "
        + ", ".join(parts)
        + "."
    )


def _visitation_caption(run: Run) -> str:
    parts = []
    for method in [x for x in run.learners if run.paths.get(x)]:
        distinct = len({tuple(map(tuple, p)) for p in run.paths[method]})
        parts.append(f"{method_label(method)} {distinct}")
    return (
        f"Distinct final greedy paths across {_experiments(run)} experiments: "
        + ", ".join(parts)
        + " (fewer means the learner converges to the same route more reliably)."
    )


def _collisions_caption(run: Run, facts: _Facts) -> str:
    return facts.verdict(
        "train_collisions", unit=f"collisions per experiment (sum over {_episodes(run)} episodes)"
    )


def _window(run: Run) -> int:
    """The number of episodes in the first and last windows of the captions (10%, at least 1)."""
    return max(1, int(round(0.1 * _episodes(run))))


def _learning_curve_caption(run: Run) -> str:
    parts = []
    for method, (_k, first, last) in _window_means(run, "collisions").items():
        parts.append(
            f"{method_label(method)} {fmt_value(float(np.mean(first)))} → "
            f"{fmt_value(float(np.mean(last)))}"
        )
    k = _window(run)
    return (
        f"Mean collisions per episode, first {k} → last {k} episodes: "
        + ", ".join(parts)
        + "; the band is mean ± 1.96 SEM over experiments (normal approximation, no bootstrap)."
    )


def _smoothness_caption(facts: _Facts) -> str:
    ref = facts.row("fewest_turns", "turns")
    return facts.verdict("turns")[:-1] + (
        f"; the fewest-turns optimum is {ref['mean']:.0f} turns." if ref else "."
    )


def _success_caption(facts: _Facts) -> str:
    succ = ", ".join(f"{method_label(x)} {facts.ci(x, 'success')}" for x in facts.ranked("success"))
    ratio = facts.ranked("length_ratio")
    ratio_text = (
        "; successful paths were "
        + ", ".join(f"{method_label(x)} {facts.ci(x, 'length_ratio')}" for x in ratio)
        + " × the shortest length"
        if ratio
        else "; no learner reached the goal"
    )
    return f"Greedy success rate: {succ}{ratio_text}."


def _returns_caption(run: Run) -> str:
    parts = []
    for method, (_k, _first, last) in _window_means(run, "return").items():
        d = describe(last)
        row = {"metric": "mean_return", **d.as_dict()}
        parts.append((d.mean, f"{method_label(method)} {fmt_ci(row)}"))
    parts.sort(key=lambda t: -t[0])
    return (
        f"Mean return over the last {_window(run)} episodes (95% bootstrap CI over experiments): "
        + ", ".join(p for _, p in parts)
        + "; the band is mean ± 1.96 SEM over experiments."
    )


def captions(run: Run, facts: _Facts) -> dict[str, str]:
    """One sentence per figure that states what the data show."""
    return {
        "fig1_environment": _environment_caption(run, facts),
        "fig2_paths": _paths_caption(run),
        "fig2b_visitation": _visitation_caption(run),
        "fig3_collisions": _collisions_caption(run, facts),
        "fig3b_learning_curve": _learning_curve_caption(run),
        "fig4_smoothness": _smoothness_caption(facts),
        "fig5_success_length": _success_caption(facts),
        "fig6_returns": _returns_caption(run),
    }
