"""The report of a run folder: summary tables, figures, ``report.md`` and one offline HTML file.

``build_report(run_dir)`` writes, into the run folder, ``summary.csv``, ``comparisons.csv``,
``figures/`` (PNG + SVG), ``report.md`` and ``report.html`` (figures embedded as base64 PNG, no
external URL, no script). Everything is first written into a temporary folder inside the run
folder and moved into place at the end, so a failure leaves no partial report. Building twice
from the same folder gives the same bytes except the one line that says when it was generated.

Run it from a shell with ``python -m gridnav.analysis.report RUN_DIR``.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import re
import shutil
import sys
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from gridnav import __version__, runfolder
from gridnav.analysis.stats import (
    COMPARISON_COLUMNS,
    CONFIDENCE,
    DEFAULT_RESAMPLES,
    METRIC_BY_NAME,
    METRICS,
    SUMMARY_COLUMNS,
    TURN_AWARE,
    TURN_AWARE_SUFFIX,
    Run,
    compare_learners,
    describe,
    load_run,
    method_label,
    read_summary_csv,
    summarise,
    turn_aware_view,
    write_csv,
)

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
_PHRASES = {m.name: (m.phrase, m.unit) for m in METRICS}
"""metric -> (verb phrase for the best method, unit after the numbers)."""

# ---------------------------------------------------------------------------------------------
# Number formatting
# ---------------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------------
# Findings: sentences computed from the numbers
# ---------------------------------------------------------------------------------------------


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


PLANNER_KNOWLEDGE = {
    "astar": "A* plans on the whole map (the optimal length: ratio 1 by construction)",
    "fewest_turns": "the fewest-turns planner plans on the whole map (the smoothest shortest path)",
    "sensing": "Sensing A* knows only the cells its range sensors have reported and replans "
    "as it discovers obstacles",
}
"""What each planner knows of the map, in words (the reading says it beside the numbers)."""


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


# ---------------------------------------------------------------------------------------------
# The document: a list of blocks rendered to Markdown and to HTML
# ---------------------------------------------------------------------------------------------

FIGURE_TITLES = {
    "fig1_environment": "The environment",
    "fig2_paths": "Greedy paths",
    "fig2b_visitation": "Where the greedy paths go",
    "fig3_collisions": "Training collisions per experiment (the paper's figure)",
    "fig3b_learning_curve": "Collisions per episode",
    "fig4_smoothness": "Path smoothness",
    "fig5_success_length": "Success and path length",
    "fig6_returns": "Returns",
    "fig7_training": "Training diagnostics",
}


def figure_number(name: str) -> str:
    """The paper-style number of a figure file: ``fig2b_visitation`` -> ``2b``."""
    return name.split("_", 1)[0].removeprefix("fig")


def _md_escape_cell(text: str) -> str:
    return text.replace("|", "\\|")


_NUMBER = re.compile(r"(n/a|-|[<>=]? ?-?\d[\d.]*%?( \[-?[\d.]+, -?[\d.]+\])?)")


def _is_number(text: str) -> bool:
    """True for a table cell that is a number, ``n/a``, ``-`` or ``point [lo, hi]``."""
    return _NUMBER.fullmatch(text.strip()) is not None


class Block:
    """One piece of the report; each kind renders itself to Markdown and to HTML."""

    def to_markdown(self) -> str:
        raise NotImplementedError

    def to_html(self, figure_dir: Path) -> str:
        """``figure_dir`` holds the PNG files that figures embed (other blocks ignore it)."""
        raise NotImplementedError


@dataclass(frozen=True)
class Heading(Block):
    """A heading; ``level`` 1 is the page title."""

    level: int
    text: str

    def __post_init__(self):
        if self.level not in range(1, 7):
            raise ValueError(f"heading level: got {self.level!r}, allowed 1 to 6")

    def to_markdown(self) -> str:
        return "#" * self.level + " " + self.text

    def to_html(self, figure_dir: Path) -> str:
        return f"<h{self.level}>{html.escape(self.text)}</h{self.level}>"


@dataclass(frozen=True)
class Paragraph(Block):
    text: str

    def to_markdown(self) -> str:
        return self.text

    def to_html(self, figure_dir: Path) -> str:
        return f"<p>{html.escape(self.text)}</p>"


@dataclass(frozen=True)
class Stamp(Block):
    """The line that says when and from what the report was generated."""

    text: str

    def to_markdown(self) -> str:
        return f"_{self.text}_"

    def to_html(self, figure_dir: Path) -> str:
        return f'<p class="stamp">{html.escape(self.text)}</p>'


@dataclass(frozen=True)
class BulletList(Block):
    items: tuple[str, ...]

    def __post_init__(self):
        object.__setattr__(self, "items", tuple(self.items))

    def to_markdown(self) -> str:
        return "\n".join(f"- {t}" for t in self.items)

    def to_html(self, figure_dir: Path) -> str:
        return "<ul>" + "".join(f"<li>{html.escape(t)}</li>" for t in self.items) + "</ul>"


@dataclass(frozen=True)
class Table(Block):
    """A table of text cells; in HTML, number cells after the first column align right."""

    headers: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]

    def __post_init__(self):
        object.__setattr__(self, "headers", tuple(self.headers))
        object.__setattr__(self, "rows", tuple(tuple(r) for r in self.rows))

    def to_markdown(self) -> str:
        lines = [
            "| " + " | ".join(_md_escape_cell(h) for h in self.headers) + " |",
            "|" + "|".join(" --- " for _ in self.headers) + "|",
        ]
        lines += ["| " + " | ".join(_md_escape_cell(c) for c in r) + " |" for r in self.rows]
        return "\n".join(lines)

    def to_html(self, figure_dir: Path) -> str:
        e = html.escape
        head = "".join(f"<th>{e(h)}</th>" for h in self.headers)
        body = []
        for r in self.rows:
            cells = "".join(
                f'<td class="num">{e(c)}</td>' if i and _is_number(c) else f"<td>{e(c)}</td>"
                for i, c in enumerate(r)
            )
            body.append(f"<tr>{cells}</tr>")
        return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


@dataclass(frozen=True)
class Preformatted(Block):
    text: str

    def to_markdown(self) -> str:
        return "```\n" + self.text + "\n```"

    def to_html(self, figure_dir: Path) -> str:
        return f"<pre>{html.escape(self.text)}</pre>"


@dataclass(frozen=True)
class Details(Block):
    """Preformatted text folded under a summary line."""

    summary: str
    text: str

    def to_markdown(self) -> str:
        return (
            f"<details><summary>{html.escape(self.summary)}</summary>\n\n```\n{self.text}\n```"
            "\n\n</details>"
        )

    def to_html(self, figure_dir: Path) -> str:
        e = html.escape
        return f"<details><summary>{e(self.summary)}</summary><pre>{e(self.text)}</pre></details>"


@dataclass(frozen=True)
class Figure(Block):
    """Figure ``figures/NAME.png``: linked in Markdown, embedded as base64 PNG in HTML."""

    name: str
    number: str
    caption: str

    @property
    def alt(self) -> str:
        return f"Figure {self.number}: {FIGURE_TITLES.get(self.name, self.name)}"

    def to_markdown(self) -> str:
        return f"![{self.alt}](figures/{self.name}.png)\n\n**Figure {self.number}.** {self.caption}"

    def to_html(self, figure_dir: Path) -> str:
        e = html.escape
        data = base64.b64encode((figure_dir / f"{self.name}.png").read_bytes()).decode("ascii")
        return (
            f'<figure id="{e(self.name)}"><img alt="{e(self.alt)}" '
            f'src="data:image/png;base64,{data}">'
            f"<figcaption><strong>Figure {self.number}.</strong> {e(self.caption)}</figcaption>"
            "</figure>"
        )


@dataclass(frozen=True)
class Animation(Block):
    """An animated GIF of the run folder: linked in Markdown, embedded as base64 in HTML."""

    link: str
    path: str
    caption: str

    def to_markdown(self) -> str:
        return f"![{self.caption}]({self.link})\n\n{self.caption}"

    def to_html(self, figure_dir: Path) -> str:
        e = html.escape
        data = base64.b64encode(Path(self.path).read_bytes()).decode("ascii")
        return (
            f'<figure><img alt="{e(self.caption)}" src="data:image/gif;base64,{data}">'
            f"<figcaption>{e(self.caption)}</figcaption></figure>"
        )


def _seeds_text(seeds) -> str:
    seeds = [int(s) for s in seeds] if isinstance(seeds, list) else seeds
    if not isinstance(seeds, list) or not seeds:
        return str(seeds)
    if seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}..{seeds[-1]} ({len(seeds)} seeds)"
    if len(seeds) <= 6:
        return ", ".join(map(str, seeds))
    return f"{seeds[0]}, {seeds[1]}, {seeds[2]}, ..., {seeds[-1]} ({len(seeds)} seeds)"


def _protocol(run: Run) -> tuple[dict, int, int]:
    """(the config's protocol section, experiments, episodes per experiment)."""
    cfg = run.config
    protocol = cfg.get("protocol", {}) if isinstance(cfg.get("protocol"), dict) else {}
    n_exp = protocol.get("experiments", _experiments(run))
    n_ep = protocol.get("episodes", _episodes(run))
    return protocol, n_exp, n_ep


def _learner_names(run: Run) -> str:
    return ", ".join(method_label(m) for m in run.learners)


def _planner_names(run: Run) -> str:
    return ", ".join(method_label(m) for m in run.methods if m not in run.learners)


def _figure_blocks(names, caps: dict[str, str]) -> list[Block]:
    return [Figure(name, figure_number(name), caps[name]) for name in names]


def _intro_blocks(run: Run, stamp: str) -> list[Block]:
    """Title, timestamp and what was done, in one paragraph."""
    _, n_exp, n_ep = _protocol(run)
    learners, planners = _learner_names(run), _planner_names(run)
    return [
        Heading(1, f"gridnav report: {run.grid_map.name} map, {learners}"),
        Stamp(stamp),
        Paragraph(
            f"{n_exp} independent experiments of {n_ep} training episodes for each learner "
            f"({learners}), then one greedy evaluation per experiment; classic planners "
            f"({planners or 'none'}) as references. Every interval is a {CONFIDENCE:.0%} "
            f"percentile bootstrap over experiments ({DEFAULT_RESAMPLES} resamples, seed 0)."
        ),
    ]


def _reward_blocks(run: Run) -> list[Block]:
    """The reward in full (formula, potential, information used, values), stated first: what a
    learner was told shapes every number below."""
    from gridnav.world.env import oracles_of

    world = run.world
    text = world.describe(run.grid_map.connectivity)
    rows = [[k, text[k]] for k in ("formula", "potential", "information", "values")]
    aids = [
        f"{method_label(name)}: count bonus {algo['count_bonus']:g} / sqrt(visits of the cell), "
        "from the robot's own odometry (map-free)"
        for name, algo in (run.config.get("algos") or {}).items()
        if name in run.learners and isinstance(algo, dict) and algo.get("count_bonus")
    ]
    if aids:
        rows.append(["exploration aid", "; ".join(aids)])
    blocks = [Heading(2, "The reward"), Table(["", "the learners' reward"], rows)]
    oracles = oracles_of(world, str(run.config.get("observation", "local")))
    if oracles:
        blocks.append(
            Paragraph(
                "ORACLE: " + "; ".join(oracles) + ". A robot does not have this information, so "
                "the learners' numbers below measure learning with that help, not navigation of "
                "an unknown map."
            )
        )
    return blocks


def _run_table(run: Run) -> Table:
    """Map, observation, protocol and the manifest's provenance, one row each."""
    man, cfg, m = run.manifest, run.config, run.grid_map
    protocol, n_exp, n_ep = _protocol(run)
    info = [
        (
            "map",
            f"{m.name}, {m.width}×{m.height}, {m.num_obstacles} obstacles, "
            f"{m.connectivity}-connected",
        ),
        (
            "observation",
            str(cfg.get("observation") or (cfg.get("env") or {}).get("observation", "n/a")),
        ),
        ("protocol", f"{n_exp} experiments × {n_ep} episodes, seed {protocol.get('seed', 'n/a')}"),
        ("gridnav", str(man.get("gridnav_version", "n/a"))),
        ("git revision", revision_text(man)),
        ("run created", str(man.get("created", "n/a"))),
        ("python", str(man.get("python", "n/a"))),
        ("wall time", f"{fmt_value(float(man['wall_s']))} s" if "wall_s" in man else "n/a"),
    ]
    return Table(["item", "value"], info)


def revision_text(man: dict) -> str:
    """The code a run was made with, as its manifest records it (``study.source_state``): the
    git revision, whether the package had local changes (and the digest of them), and whether
    the code changed while the run went on."""
    text = str(man.get("git_revision", "n/a"))
    if man.get("git_dirty"):
        digest = man.get("git_diff_sha256") or "?"
        text += f" with local changes to the package (diff sha256 {digest[:12]})"
    if man.get("source_changed_during_run"):
        end = man.get("source_at_end") or {}
        text += f"; the code changed during the run (at its end: {revision_text(end)})"
    return text


def _manifest_blocks(man: dict) -> list[Block]:
    """Timings, seeds, package versions and machine, each only where the manifest has it."""
    blocks = []
    if timings := man.get("timings") or {}:
        rows = [
            [
                method_label(a),
                fmt_value(float(t.get("compile_s", math.nan)), decimals=2),
                fmt_value(float(t.get("run_s", math.nan)), decimals=2),
            ]
            for a, t in timings.items()
        ]
        blocks += [Heading(3, "Timings"), Table(["method", "compile (s)", "run (s)"], rows)]
    if seeds := man.get("seeds") or {}:
        blocks += [
            Heading(3, "Seeds"),
            Table(
                ["method", "seeds"], [[method_label(a), _seeds_text(s)] for a, s in seeds.items()]
            ),
            Details("All seeds", "\n".join(f"{a}: {json.dumps(s)}" for a, s in seeds.items())),
        ]
    if packages := man.get("packages") or {}:
        blocks += [
            Heading(3, "Versions"),
            Table(["package", "version"], [[k, str(v)] for k, v in packages.items()]),
        ]
    if man.get("machine"):
        blocks.append(Details("Machine", json.dumps(man["machine"], indent=2)))
    return blocks


def _provenance_blocks(run: Run, caps: dict[str, str]) -> list[Block]:
    """What was run: the run table, the manifest and the resolved config (the report's end)."""
    return [
        Heading(2, "What was run"),
        _run_table(run),
        *_manifest_blocks(run.manifest),
        Details("Resolved config (config.json)", json.dumps(run.config, indent=2)),
    ]


def _results_blocks(run: Run, facts: _Facts) -> list[Block]:
    """The headline table: method x headline metric, mean [95% CI]."""
    headers = ["method"] + [METRIC_BY_NAME[m].label for m in HEADLINE_METRICS]
    rows = [
        [method_label(method)]
        + [
            fmt_ci(facts.summary[(method, m)]) if (method, m) in facts.summary else "-"
            for m in HEADLINE_METRICS
        ]
        for method in run.methods
    ]
    return [
        Heading(2, "Results"),
        Paragraph(
            "Mean with 95% CI per method; path metrics count successful greedy paths only, "
            "training metrics learners only. Fewer is better except success."
        ),
        Table(headers, rows),
    ]


def _reading_blocks(run: Run, facts: _Facts, comparisons) -> list[Block]:
    """The honest reading: one verdict per metric, the main pair, what the tests are."""
    reading = (*HEADLINE_METRICS, "mean_return")
    items = [facts.verdict(k) for k in reading]
    pair = ("dqn", "ppo") if {"dqn", "ppo"} <= set(run.learners) else tuple(run.learners[:2])
    if len(pair) == 2:
        items.insert(0, facts.pair_reading(*pair, reading))
    n_tests = sum(1 for r in comparisons if math.isfinite(r["p_value"]))
    if n_tests:
        items.append(
            f"The p-values are two-sided Mann-Whitney U tests between experiments, {n_tests} in "
            "all and not corrected for multiple comparisons; P(A better than B) counts ties as "
            "half."
        )
    planners = [m for m in run.methods if m not in run.learners]
    if planners:
        known = [
            PLANNER_KNOWLEDGE.get(m, f"{method_label(m)} is a classic planner") for m in planners
        ]
        items.append("The planners are references, not competitors: " + "; ".join(known) + ".")
    return [Heading(2, "Reading the results"), BulletList(items)]


def _statistics_blocks(summary) -> list[Block]:
    """Every summary row: n, mean, median and IQM with their CIs."""
    rows = [
        [
            method_label(r["method"]),
            r["metric"],
            str(r["n"]),
            fmt_ci(r, "mean"),
            fmt_ci(r, "median"),
            fmt_ci(r, "iqm"),
        ]
        for r in summary
    ]
    return [
        Heading(2, "All statistics"),
        Paragraph("Also in summary.csv (one row per method × metric) and comparisons.csv."),
        Table(
            ["method", "metric", "n", "mean [95% CI]", "median [95% CI]", "IQM [95% CI]"],
            rows,
        ),
    ]


def _comparison_blocks(comparisons) -> list[Block]:
    """The pairwise tests of the headline metrics (nothing when there are none)."""
    rows = [
        [
            r["metric"],
            f"{method_label(r['a'])} vs {method_label(r['b'])}",
            fmt_value(r["mean_a"], r["metric"]),
            fmt_value(r["mean_b"], r["metric"]),
            fmt_p(r["p_value"]).removeprefix("p ").removeprefix("= "),
            fmt_value(r["prob_improvement"], decimals=2),
        ]
        for r in comparisons
        if r["metric"] in HEADLINE_METRICS
    ]
    if not rows:
        return []
    return [
        Heading(3, "Pairwise comparisons"),
        Table(["metric", "A vs B", "mean A", "mean B", "p (Mann-Whitney)", "P(A better)"], rows),
    ]


_IQM_NOTE = Paragraph(
    "IQM: interquartile mean, scipy.stats.trim_mean(x, 0.25) (the mean after "
    "cutting floor(n/4) values from each end). Figures are also in figures/ "
    "as SVG."
)


def _document(
    run: Run, summary, comparisons, stamp: str, training: bool = False, aware=None
) -> list[Block]:
    """The whole report, in reading order (``training``: the diagnostics figure was drawn;
    ``aware``: :func:`turn_aware_view`'s, looked up when not given)."""
    from gridnav.analysis.plots import FIGURES

    facts = _Facts(run, summary, comparisons)
    caps = captions(run, facts)
    aware = aware or turn_aware_view(run)
    if aware is not None:
        companion = aware[0]
        caps["fig4_smoothness"] += (
            f" Beside each learner: the same learner in the turn-aware world (heading observed, "
            f"turn cost {companion.world.turn_cost:g}{_warmup_words(companion.world)}; "
            f"{TURN_AWARE}/, see Smooth paths, learned)."
        )
    first = ("fig3_collisions", "fig2_paths")  # the paper's two figures open the report
    rest = [name for name in FIGURES if name not in first]
    if training:
        rest.append("fig7_training")
        caps["fig7_training"] = (
            "What the learners' updates did, per chunk of training: DQN's TD loss, mean max Q, "
            "epsilon and step size; PPO's policy and value losses, entropy, approximate KL, "
            "clip fraction and explained variance (training.parquet)."
        )
    return [
        *_intro_blocks(run, stamp),
        *_results_blocks(run, facts),
        *_figure_blocks(first, caps),
        *_reading_blocks(run, facts, comparisons),
        *_animation_blocks(run),
        *_reward_blocks(run),
        Heading(2, "More figures"),
        *_figure_blocks(rest, caps),
        *_turn_aware_blocks(run, aware),
        *_statistics_blocks(summary),
        *_comparison_blocks(comparisons),
        _IQM_NOTE,
        *_provenance_blocks(run, caps),
    ]


def _warmup_words(world) -> str:
    """How the turn cost came in, where it was ramped (``WorldConfig.turn_warmup``)."""
    if not world.turn_warmup:
        return ""
    return f", ramped in linearly over the first {world.turn_warmup} episodes"


def _turn_aware_blocks(run: Run, aware) -> list[Block]:
    """What the turn-aware companion (``gridnav reproduce --turn-aware C``) bought and cost:
    greedy turns, optimal-length paths, training collisions and the first successful episode
    of each of its learners against the same learner in the plain world (``aware``:
    :func:`turn_aware_view`'s)."""
    if aware is None:
        return []
    companion, merged, merged_summary = aware
    facts = _Facts(merged, merged_summary, [])
    cost = companion.world.turn_cost
    rows, sentences = [], []
    for m in (x for x in companion.learners if x in run.learners):
        t = m + TURN_AWARE_SUFFIX

        def optimal(method):
            ratio = merged.eval_column(method, "length_ratio")
            ok = merged.eval_column(method, "success").astype(bool)
            return f"{int((ok & (ratio == 1.0)).sum())}/{ok.size}"

        plain, turned = facts.row(m, "train_collisions"), facts.row(t, "train_collisions")
        ratio = turned["mean"] / plain["mean"] if plain and turned and plain["mean"] > 0 else None
        change = "n/a" if ratio is None else f"{100 * (ratio - 1):+.0f} %"
        rows.append(
            (
                method_label(m),
                f"{facts.ci(m, 'turns')} → {facts.ci(t, 'turns')}",
                f"{optimal(m)} → {optimal(t)}",
                f"{facts.ci(m, 'train_collisions')} → {facts.ci(t, 'train_collisions')}",
                change,
                f"{facts.ci(m, 'first_success_episode')} → {facts.ci(t, 'first_success_episode')}",
            )
        )
        more = (
            "has no training collisions to compare"
            if ratio is None
            else f"collides {abs(ratio - 1):.0%} {'more' if ratio > 1 else 'less'} often while "
            "training"
        )
        sentences.append(
            f"{method_label(m)} turns {facts.ci(t, 'turns')} times on its greedy paths with the "
            f"turn cost against {facts.ci(m, 'turns')} without, {more}, and first reaches the "
            f"goal in training at episode {facts.ci(t, 'first_success_episode')} against "
            f"{facts.ci(m, 'first_success_episode')}"
        )
    ref = facts.row("fewest_turns", "turns")
    optimum = f" (the fewest-turns optimum: {ref['mean']:.0f})" if ref else ""
    return [
        Heading(2, "Smooth paths, learned"),
        Paragraph(
            f"The same protocol and seeds in the turn-aware world ({TURN_AWARE}/, its own run "
            f"folder): the heading observed and a turn cost of {cost:g} per right angle turned "
            f"(a reversal pays twice){_warmup_words(companion.world)}. "
            + "; ".join(sentences)
            + f"{optimum}. Figure 4 shows "
            "both beside each other."
        ),
        Table(
            (
                "learner",
                "greedy turns (plain → turn-aware)",
                "optimal-length paths",
                "training collisions",
                "change",
                "first successful episode",
            ),
            rows,
        ),
    ]


def _animation_blocks(run: Run) -> list[Block]:
    """One animated greedy episode per learner, where the run folder has one
    (``animations/<learner>-0.gif``, written by ``gridnav report`` and ``reproduce``)."""
    found = [
        (m, run.path / "animations" / f"{m}-0.gif")
        for m in run.learners
        if (run.path / "animations" / f"{m}-0.gif").is_file()
    ]
    if not found:
        return []
    return [
        Heading(2, "Watching the learners"),
        *(
            Animation(
                f"animations/{path.name}",
                str(path),
                f"{method_label(m)}, experiment 0: its final greedy episode (trail filled, "
                "cells its sensors report framed in blue, a blocked move ringed in orange).",
            )
            for m, path in found
        ),
    ]


def render_markdown(blocks) -> str:
    """The blocks as Markdown (figures referenced as ``figures/NAME.png``)."""
    return "\n\n".join(b.to_markdown() for b in blocks) + "\n"


CSS = """
:root { color-scheme: light; }
body { margin: 0; background: #fafafa; color: #1a1a1a;
  font: 15px/1.5 -apple-system, "Segoe UI", "DejaVu Sans", Helvetica, Arial, sans-serif; }
main { max-width: 62rem; margin: 0 auto; padding: 1.5rem 2rem 3rem; background: #fff; }
h1 { font-size: 1.6rem; margin: 0.5rem 0 0.2rem; }
h2 { font-size: 1.25rem; margin-top: 2.2rem; border-bottom: 1px solid #ddd; padding-bottom: .2rem; }
h3 { font-size: 1.05rem; margin-top: 1.4rem; }
.stamp { color: #666; font-size: 0.85rem; margin-top: 0; }
table { border-collapse: collapse; margin: 0.8rem 0; font-size: 0.85rem; }
th, td { border-bottom: 1px solid #e3e3e3; padding: 0.3rem 0.6rem; text-align: left;
  vertical-align: top; }
th { background: #f2f2f2; font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
tr:hover td { background: #f7f9fc; }
figure { margin: 1.6rem 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: 0.9rem; color: #333; margin-top: 0.4rem; }
details { margin: 0.6rem 0; }
summary { cursor: pointer; color: #0072B2; }
pre { background: #f5f5f5; padding: 0.7rem; overflow-x: auto; font-size: 0.8rem;
  white-space: pre-wrap; overflow-wrap: anywhere; }
li { margin: 0.35rem 0; }
"""


def render_html(blocks, figure_dir: Path, title: str) -> str:
    """The blocks as one self-contained HTML page (figures as base64 PNG, no URL, no script)."""
    head = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{html.escape(title)}</title>",
        f"<style>{CSS}</style>",
        "</head>",
        "<body>",
        "<main>",
    ]
    body = [b.to_html(figure_dir) for b in blocks]
    return "\n".join([*head, *body, "</main>", "</body>", "</html>", ""])


# ---------------------------------------------------------------------------------------------
# Building
# ---------------------------------------------------------------------------------------------

REPORT_FILES = ("summary.csv", "comparisons.csv", "report.md", "report.html")
"""Files ``build_report`` writes into the run folder (besides ``figures/``)."""


def preload() -> None:
    """Import the libraries the report and its figures use (SciPy's statistics, matplotlib's
    renderers) ahead of time: the CLI calls it while a study trains, where the import costs
    the main thread nothing (it only waits for the learners), not the report's time."""
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.backends.backend_svg  # noqa: F401
    import matplotlib.figure  # noqa: F401
    import scipy.stats  # noqa: F401

    from gridnav.analysis.stats import preload_arrow

    preload_arrow()


def build_report(run_dir, *, now: datetime | None = None, meanwhile=None, worker=None) -> Path:
    """Write the report of ``run_dir`` into it and return the path of ``report.html``.

    Writes ``summary.csv``, ``comparisons.csv``, ``figures/`` (PNG and SVG), ``report.md`` and
    ``report.html``, replacing earlier ones only once everything has been built. A missing
    folder, a folder without results or a missing or corrupt file is a ``ValueError`` naming the
    file, and leaves the folder as it was. ``now`` fixes the timestamp line (the only line that
    differs between two builds of the same folder). ``meanwhile()``, if given, runs in this
    process while the figures draw in worker processes, before the report is written (the
    CLI's animations, which the report embeds). ``worker`` is a figure worker started earlier
    (``gridnav.analysis.plots.spawn_worker``), which the report then uses and stops.
    """
    from gridnav.analysis.plots import Renderer

    run = load_run(run_dir)
    stamp_time = (now or datetime.now(UTC)).isoformat(timespec="seconds")
    stamp = f"Report generated {stamp_time} by gridnav {__version__} from {run.path.name}/"
    try:
        tmp = runfolder.build_folder(run.path)
    except OSError as err:
        raise ValueError(f"{run.path}: cannot write the report here ({err.strerror})") from None
    renderer = None
    try:
        renderer = Renderer(run, tmp / "figures", worker=worker).start()
        if meanwhile is not None:
            meanwhile()
        summary = summarise(run)
        comparisons = compare_learners(run)
        write_csv(summary, tmp / "summary.csv", SUMMARY_COLUMNS)
        write_csv(comparisons, tmp / "comparisons.csv", COMPARISON_COLUMNS)
        aware = turn_aware_view(run)  # the companion, read and summarised once
        drawn = renderer.finish(summary, aware)
        blocks = _document(run, summary, comparisons, stamp, "fig7_training" in drawn, aware)
        (tmp / "report.md").write_text(render_markdown(blocks), encoding="utf-8")
        title = next(b.text for b in blocks if isinstance(b, Heading) and b.level == 1)
        (tmp / "report.html").write_text(
            render_html(blocks, tmp / "figures", title), encoding="utf-8"
        )
        runfolder.publish(tmp, run.path, REPORT_FILES)  # figures first, report.html last
    finally:
        if renderer is not None:
            renderer.close()
        shutil.rmtree(tmp, ignore_errors=True)
    return run.path / "report.html"


def format_summary_table(source, metrics=HEADLINE_METRICS) -> str:
    """A compact plain-text table, method x headline metrics, ``mean [95% CI]`` per cell.

    ``source`` is a run folder (its ``summary.csv`` if present, else computed) or summary rows.
    """
    if isinstance(source, str | os.PathLike):
        path = Path(source)
        rows = (
            read_summary_csv(path / "summary.csv")
            if (path / "summary.csv").is_file()
            else (summarise(path))
        )
    else:
        rows = list(source)
    lookup = {(r["method"], r["metric"]): r for r in rows}
    methods = []
    for r in rows:
        if r["method"] not in methods:
            methods.append(r["method"])
    headers = ["method"] + [SHORT_LABELS.get(m, m) for m in metrics]
    table = [headers] + [
        [method_label(m)] + [fmt_ci(lookup[(m, k)]) if (m, k) in lookup else "-" for k in metrics]
        for m in methods
    ]
    widths = [max(len(r[i]) for r in table) for i in range(len(headers))]
    lines = []
    for j, r in enumerate(table):
        lines.append(
            "  ".join(
                c.ljust(w) if i == 0 else c.rjust(w)
                for i, (c, w) in enumerate(zip(r, widths, strict=True))
            ).rstrip()
        )
        if j == 0:
            lines.append("  ".join("-" * w for w in widths))
    lines.append("mean [95% bootstrap CI over experiments]; path metrics: successful paths only")
    return "\n".join(lines)


def main(argv=None) -> int:
    """``python -m gridnav.analysis.report RUN_DIR``: build the report, print the summary."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1 or argv[0] in ("-h", "--help"):
        print("usage: python -m gridnav.analysis.report RUN_DIR", file=sys.stderr)
        return 2
    try:
        path = build_report(argv[0])
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(format_summary_table(path.parent))
    print(f"report: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


# ---------------------------------------------------------------------------------------------
# Scenario reports (gridnav scenario dynamic | generalise)
# ---------------------------------------------------------------------------------------------


def _interval(value) -> str | None:
    if isinstance(value, dict) and {"mean", "lo", "hi"} <= value.keys():
        n = value.get("n")
        return f"{value['mean']:.3g} [{value['lo']:.3g}, {value['hi']:.3g}]" + (
            f" (n = {n})" if n is not None else ""
        )
    return None


def _scenario_rows(headline: dict, prefix: str = "") -> list[tuple[str, str]]:
    rows = []
    for key, value in headline.items():
        label = f"{prefix}{key}"
        shown = _interval(value)
        if shown is not None:
            rows.append((label, shown))
        elif isinstance(value, dict):
            rows += _scenario_rows(value, f"{label} / ")
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for item in value:
                tag = item.get("train_maps", "")
                rest = {k: v for k, v in item.items() if k != "train_maps"}
                rows += _scenario_rows(rest, f"{label} (K = {tag}) / ")
        elif key != "figure":
            rows.append((label, str(value)))
    return rows


def write_scenario_report(out_dir, headline: dict) -> Path:
    """``report.md`` and a self-contained ``report.html`` of one scenario's headline numbers
    (mean [95 % bootstrap CI over experiments]) and its figure; returns the HTML path."""
    import base64
    import html as _html

    from gridnav import runfolder

    out = Path(out_dir)
    name = headline.get("scenario", "scenario")
    rows = _scenario_rows(headline)
    figure = headline.get("figure")
    md = [
        f"# gridnav scenario: {name}",
        "",
        "Mean [95 % bootstrap CI over experiments] unless a single value is shown.",
        "",
        "| quantity | value |",
        "| --- | --- |",
    ]
    md += [f"| {k} | {v} |" for k, v in rows]
    if figure:
        md += ["", f"![{name}]({figure})"]
    provenance = ""
    if (out / "manifest.json").exists():  # written by run_scenario: versions, revision, config
        man = json.loads((out / "manifest.json").read_text())
        facts = [
            ("gridnav", man.get("gridnav_version")),
            ("git revision", revision_text(man)),
            ("created", man.get("created")),
            ("config fingerprint", man.get("config_fingerprint")),
        ]
        md += ["", "## Provenance", "", "| item | value |", "| --- | --- |"]
        md += [f"| {k} | {v} |" for k, v in facts]
        md += ["", "```", json.dumps(man, indent=2), "```"]
        provenance = (
            "<h2>Provenance</h2><table>"
            + "".join(
                f"<tr><td>{_html.escape(k)}</td><td>{_html.escape(str(v))}</td></tr>"
                for k, v in facts
            )
            + "</table><details><summary>manifest.json</summary><pre>"
            + _html.escape(json.dumps(man, indent=2))
            + "</pre></details>"
        )
    runfolder.write_text(out / "report.md", "\n".join(md) + "\n")
    body = "".join(
        f"<tr><td>{_html.escape(k)}</td><td>{_html.escape(v)}</td></tr>" for k, v in rows
    )
    img = ""
    if figure and (out / figure).exists():
        data = base64.b64encode((out / figure).read_bytes()).decode()
        img = f'<p><img alt="{_html.escape(name)}" src="data:image/png;base64,{data}"></p>'
    page = (
        "<!doctype html><html><head><meta charset='utf-8'>"
        f"<title>gridnav scenario: {_html.escape(name)}</title>"
        "<style>body{font-family:sans-serif;max-width:60em;margin:2em auto;}"
        "td{padding:.2em .8em;border-bottom:1px solid #ddd;}img{max-width:100%;}</style>"
        f"</head><body><h1>gridnav scenario: {_html.escape(name)}</h1>"
        "<p>Mean [95 % bootstrap CI over experiments] unless a single value is shown.</p>"
        f"<table>{body}</table>{img}{provenance}</body></html>\n"
    )
    return runfolder.write_text(out / "report.html", page)
