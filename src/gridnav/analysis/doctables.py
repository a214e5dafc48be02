"""Tables of measured numbers in the docs, rendered from the saved output of a command.

No number is typed into a page: each measured table of the README or of a page under ``docs/``
sits between two markers::

    <!-- table: docs/measured/ablation/sweep_cells.csv -->
    | ... the table ... |
    <!-- end table -->

and is exactly :func:`render` of the named file, a copy of what a command wrote (the page
names the command above the table). A source is a path from the project's root (the nearest
folder above the page that holds ``pyproject.toml``; the page's own folder outside a project).

``python -m gridnav.analysis.doctables`` checks every page of the project (:func:`pages`): each
table against its file, and that no measured number stands outside a generated region
(:func:`loose_numbers`: a number with a unit of time, size, rate or share, or a ``±``); ``--write``
rewrites stale tables from their files. Every problem is one line naming the page and the line.
CI runs the check.

Five kinds of file are understood: a navigator evaluation's ``eval.csv``, a sweep's
``sweep_cells.csv`` (one row per cell and method), a run's ``summary.csv`` (one row per method
and metric), a run's ``manifest.json`` (its timings) and a suite's ``suite_summary.csv`` (one
row per map, method and metric). A
source may name a view of its file after ``#``: ``sweep_cells.csv#turn-goal`` checks a sweep
over turn costs against issue 17's goal (:func:`render_turn_goal`), and
``suite_summary.csv#collisions`` gives a suite's training collisions per map and learner
(:func:`render_suite_collisions`).
"""

from __future__ import annotations

import csv
import math
import re
import sys
from pathlib import Path

MARKER = re.compile(r"<!-- table: (?P<source>\S+) -->\n(?P<table>.*?)<!-- end table -->", re.S)


def _num(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return math.nan


def _count(x: float) -> str:
    """A count with a thin space every three digits: 16 054."""
    return f"{round(x):,}".replace(",", "\u202f")


def _label(method: str) -> str:
    from gridnav.analysis.stats import method_label

    return method_label(method)


def _field_label(field: str) -> str:
    """``world.potential`` -> "potential", ``algos.dqn.count_bonus`` -> "DQN count bonus"."""
    parts = field.split(".")
    name = parts[-1].replace("_", " ")
    if parts[0] == "algos" and len(parts) == 3:
        return f"{_label(parts[1])} {name}"
    return name


def _markdown(headers: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "| " + " | ".join("---" for _ in headers) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def render_cells(path: Path) -> str:
    """A sweep's ``sweep_cells.csv``: one line per cell and method."""
    from gridnav.runfolder import CELL_COLUMNS

    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    fields = [k for k in (rows[0] if rows else {}) if k not in CELL_COLUMNS]
    with_turns = bool(rows) and "turns" in rows[0]  # files written before turns were added
    headers = [
        *(_field_label(f) for f in fields),
        "learner",
        "greedy optimal",
        "train collisions / experiment [95% CI]",
        *(["greedy turns [95% CI]"] if with_turns else []),
    ]
    out = []
    for r in rows:
        ci = (
            f"{_count(_num(r['train_collisions']))} "
            f"[{_count(_num(r['train_collisions_lo']))}, {_count(_num(r['train_collisions_hi']))}]"
        )
        line = [*(r[f] for f in fields), _label(r["algorithm"]), f"{r['greedy_optimal']}/{r['n']}"]
        line.append(ci)
        if with_turns:
            t = [_num(r[k]) for k in ("turns", "turns_lo", "turns_hi")]
            line.append("–" if math.isnan(t[0]) else f"{t[0]:.2f} [{t[1]:.2f}, {t[2]:.2f}]")
        out.append(line)
    return _markdown(headers, out)


TURN_GOAL_OPTIMAL = 0.99
"""Issue 17's goal, on the paper map with the heading and a turn cost: greedy paths of optimal
length in at least this share of the experiments, ..."""
TURN_GOAL_TURNS = 3.0
"""... a mean of at most this many greedy turns (the map's fewest-turns optimum is 2), ..."""
TURN_GOAL_COLLISIONS = 0.10
"""... and training collisions at most this share above the same learner's with the heading
and no turn cost (its reference: the cell that differs only in the world's turn cost)."""

_TURN_FIELDS = ("world.heading", "world.turn_cost", "world.turn_warmup")


def _signed_percent(x: float) -> str:
    return f"{100 * x:+.0f} %".replace("-", "\u2212")


def render_turn_goal(path: Path) -> str:
    """A sweep over turn costs checked against issue 17's goal: one line per turn-aware cell and
    method, beside its reference (the same cell and method with the heading and a turn cost of
    0), saying which parts of the goal it misses."""
    from gridnav.runfolder import CELL_COLUMNS

    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    if not rows or "world.turn_cost" not in rows[0]:
        raise ValueError(
            f"table: {path.name}#turn-goal: the sweep has no world.turn_cost axis; allowed only "
            "for a sweep over turn costs"
        )
    fields = [k for k in rows[0] if k not in CELL_COLUMNS and k not in _TURN_FIELDS]
    warmup = "world.turn_warmup" in rows[0]

    def key(r):
        return (*(r[f] for f in fields), r["algorithm"])

    def sees_heading(r):  # a sweep without a heading axis has it in its base (costs need it)
        return r.get("world.heading", "True") == "True"

    refs = {key(r): r for r in rows if _num(r["world.turn_cost"]) == 0 and sees_heading(r)}
    headers = [
        *(_field_label(f) for f in fields),
        "learner",
        "turn cost",
        *(["turn warmup"] if warmup else []),
        "train collisions: heading alone \u2192 turn cost",
        "change",
        "greedy turns [95% CI]",
        "greedy optimal",
        "issue 17's goal",
    ]
    out = []
    for r in rows:
        if _num(r["world.turn_cost"]) == 0:
            continue
        ref = refs.get(key(r))
        if ref is None:
            cell = ", ".join(f"{f}={r[f]}" for f in fields) or "the cell"
            raise ValueError(
                f"table: {path.name}#turn-goal: {cell}, {r['algorithm']} with turn cost "
                f"{r['world.turn_cost']} has no reference (the same cell with turn cost 0)"
            )
        collisions, reference = _num(r["train_collisions"]), _num(ref["train_collisions"])
        change = collisions / reference - 1
        turns = [_num(r[k]) for k in ("turns", "turns_lo", "turns_hi")]
        n, optimal = int(r["n"]), int(r["greedy_optimal"])
        missed = [
            part
            for part, ok in (
                ("length", optimal >= TURN_GOAL_OPTIMAL * n),
                ("turns", turns[0] <= TURN_GOAL_TURNS),
                # as a product: 110 / 100 - 1 lies above 0.1 in floating point
                ("collisions", collisions <= (1 + TURN_GOAL_COLLISIONS) * reference),
            )
            if not ok
        ]
        out.append(
            [
                *(r[f] for f in fields),
                _label(r["algorithm"]),
                r["world.turn_cost"],
                *([r["world.turn_warmup"]] if warmup else []),
                f"{_count(_num(ref['train_collisions']))} \u2192 "
                f"{_count(_num(r['train_collisions']))}",
                _signed_percent(change),
                "\u2013"
                if math.isnan(turns[0])
                else f"{turns[0]:.2f} [{turns[1]:.2f}, {turns[2]:.2f}]",
                f"{optimal}/{n}",
                "met" if not missed else "missed: " + ", ".join(missed),
            ]
        )
    return _markdown(headers, out)


VIEWS = {"turn-goal": render_turn_goal}
"""Views of a ``sweep_cells.csv``, named after ``#`` in a table's source."""


SUMMARY_COLUMNS = (
    ("train_collisions", "train collisions / experiment", "count"),
    ("success", "greedy success", "percent"),
    ("length_ratio", "length ratio", 3),
    ("turns", "turns", 2),
    ("heading_change", "heading change (rad)", 1),
)


def _stat(row: dict | None, kind) -> str:
    if row is None or math.isnan(_num(row["mean"])):
        return "–"
    mean, lo, hi = _num(row["mean"]), _num(row["mean_lo"]), _num(row["mean_hi"])
    if kind == "count" and abs(mean) < 10 and not all(v == round(v) for v in (mean, lo, hi)):
        text = [f"{v:.2f}" for v in (mean, lo, hi)]  # a few counts: rounding would hide them
    elif kind == "count":
        text = [_count(v) for v in (mean, lo, hi)]
    elif kind == "percent":
        text = [f"{100 * v:.0f} %" for v in (mean, lo, hi)]
    else:
        text = [f"{v:.{kind}f}" for v in (mean, lo, hi)]
    if lo == hi:
        return text[0]
    return f"{text[0]} [{text[1].rstrip(' %')}, {text[2]}]"


def render_summary(path: Path) -> str:
    """A run's ``summary.csv``: one line per method, the headline metrics with their CIs."""
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    by = {(r["method"], r["metric"]): r for r in rows}
    methods = list(dict.fromkeys(r["method"] for r in rows))
    headers = ["method", *(label for _, label, _ in SUMMARY_COLUMNS)]
    out = [
        [_label(m), *(_stat(by.get((m, metric)), kind) for metric, _, kind in SUMMARY_COLUMNS)]
        for m in methods
    ]
    return _markdown(headers, out)


def render_timings(path: Path) -> str:
    """A run's ``manifest.json``: compile and training seconds and the slowest experiment's env
    steps per learner, then the study's wall time."""
    import json

    manifest = json.loads(path.read_text(encoding="utf-8"))
    if "batches" in manifest.get("timings", {}):
        return _suite_timings(manifest)
    headers = ["learner", "compile (s)", "training (s)", "env steps of the slowest experiment"]
    rows = [
        [
            _label(name),
            f"{t['compile_s']:.1f}",
            f"{t['run_s']:.1f}",
            _count(t["env_steps_max"]),
        ]
        for name, t in manifest.get("timings", {}).items()
    ]
    rows.append(["whole study (training, evaluation, files)", "", f"{manifest['wall_s']:.1f}", ""])
    return _markdown(headers, rows)


def _suite_table(path: Path, column: str, keep, cell) -> str:
    """A ``suite_summary.csv`` as one line per map and one column per method: ``keep(row)``
    picks the rows read, ``cell(by, map, method)`` writes a cell from them (``by`` keyed by
    map, method and metric), ``column`` follows each method's label in its header."""
    with open(path, newline="", encoding="utf-8") as f:
        rows = [r for r in csv.DictReader(f) if keep(r)]
    by = {(r["map"], r["method"], r["metric"]): r for r in rows}
    maps = list(dict.fromkeys(r["map"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    headers = ["map", *(f"{_label(m)}: {column}" for m in methods)]
    return _markdown(headers, [[name, *(cell(by, name, m) for m in methods)] for name in maps])


def render_suite(path: Path) -> str:
    """A suite's ``suite_summary.csv``: one line per map; per method the greedy successes out
    of the experiments and the mean length ratio of the successful paths."""

    def cell(by, name, m):
        success, ratio = by[(name, m, "success")], by[(name, m, "length_ratio")]
        n, rate = int(success["n"]), _num(success["value"])
        text = f"{round(rate * n)}/{n}"
        if not math.isnan(_num(ratio["value"])):
            text += f" ({_num(ratio['value']):.2f})"
        return text

    return _suite_table(path, "successes (length ratio)", lambda r: True, cell)


def render_suite_collisions(path: Path) -> str:
    """A suite's ``suite_summary.csv`` (its ``#collisions`` view): one line per map; per
    learner the training collisions per experiment, mean [95 % interval] (planners train
    nothing)."""
    from gridnav.agents.registry import learner_names

    learners = learner_names()

    def cell(by, name, m):
        r = by.get((name, m, "train_collisions"))
        v, lo, hi = (_num(r[k]) for k in ("value", "lo", "hi")) if r else (math.nan,) * 3
        return "–" if math.isnan(v) else f"{_count(v)} [{_count(lo)}, {_count(hi)}]"

    def keep(r):
        return r["metric"] == "train_collisions" and r["method"] in learners

    return _suite_table(path, "train collisions / experiment", keep, cell)


SUITE_VIEWS = {"collisions": render_suite_collisions}


def _suite_timings(manifest: dict) -> str:
    """A suite's manifest: per compiled batch (learner x map shape) its maps, compile and
    training seconds and the slowest experiment's env steps, then the suite's wall time."""
    headers = [
        "batch",
        "maps",
        "compile (s)",
        "training (s)",
        "env steps of the slowest experiment",
    ]
    rows = [
        [
            label,
            str(len(t["maps"])),
            f"{t['compile_s']:.1f}",
            f"{t['run_s']:.1f}",
            _count(t["env_steps_max"]),
        ]
        for label, t in manifest["timings"]["batches"].items()
    ]
    last = (
        "this run, resumed from batches trained before (evaluation, files)"
        if manifest.get("resumed")
        else "whole suite (training, evaluation, files)"
    )
    rows.append([last, "", "", f"{manifest['wall_s']:.1f}", ""])
    return _markdown(headers, rows)


NAVIGATOR_METRICS = ("success", "spl", "collisions", "steps")


def render_navigator_eval(path: Path) -> str:
    """A ``gridnav navigator eval`` table (``eval.csv``): per cell and method the maps, then
    success, SPL, collisions and steps per episode, each a mean with its 95 % interval."""
    with Path(path).open(newline="") as f:
        records = list(csv.DictReader(f))
    headers = [
        "cell",
        "method",
        "maps",
        "success",
        "SPL",
        "collisions / episode",
        "steps / episode",
    ]
    rows = []
    for r in records:
        cells = []
        for m in NAVIGATOR_METRICS:
            digits = 1 if m == "steps" else 3
            v, lo, hi = (_num(r[m + s]) for s in ("", "_lo", "_hi"))
            cells.append(f"{v:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]")
        rows.append([r["cell"], r["method"].replace("_", " "), r["maps"], *cells])
    return _markdown(headers, rows)


def render(source, root: Path | None = None) -> str:
    """The Markdown table of a saved output file (path relative to ``root``)."""
    source, _, view = str(source).partition("#")
    path = (root or Path.cwd()) / source
    if not path.is_file():
        raise ValueError(f"table: {source} does not exist")
    if view and path.name == "suite_summary.csv":
        if view not in SUITE_VIEWS:
            raise ValueError(
                f"table: {source}#{view}: allowed views of a suite_summary.csv: "
                + ", ".join(SUITE_VIEWS)
            )
        return SUITE_VIEWS[view](path)
    if view:
        if path.name != "sweep_cells.csv" or view not in VIEWS:
            raise ValueError(
                f"table: {source}#{view}: allowed views of a sweep_cells.csv: {', '.join(VIEWS)}"
            )
        return VIEWS[view](path)
    if path.name == "sweep_cells.csv":
        return render_cells(path)
    if path.name == "summary.csv":
        return render_summary(path)
    if path.name == "manifest.json":
        return render_timings(path)
    if path.name == "suite_summary.csv":
        return render_suite(path)
    if path.name == "eval.csv":
        return render_navigator_eval(path)
    raise ValueError(
        f"table: {source}: allowed a sweep_cells.csv, a run's summary.csv or manifest.json, a "
        "suite's suite_summary.csv, or a navigator eval's eval.csv"
    )


def tables(text: str) -> list[tuple[str, str]]:
    """``(source, table)`` of every marked table in a document's text."""
    return [(m["source"], m["table"]) for m in MARKER.finditer(text)]


def project_root(doc) -> Path:
    """The folder a page's table sources are relative to: the nearest folder above ``doc``
    that holds ``pyproject.toml``, else the page's own folder."""
    folder = Path(doc).resolve().parent
    for candidate in (folder, *folder.parents):
        if (candidate / "pyproject.toml").is_file():
            return candidate
    return folder


def pages(root) -> list[Path]:
    """Every page of the project at ``root`` that doctables checks: ``README.md``,
    ``BENCHMARKS.md`` and every Markdown file under ``docs/`` but the saved outputs in
    ``docs/measured/`` (a run's own ``report.md``)."""
    root = Path(root)
    found = [root / name for name in ("README.md", "BENCHMARKS.md") if (root / name).is_file()]
    docs = root / "docs"
    if docs.is_dir():
        found += sorted(
            p for p in docs.rglob("*.md") if "measured" not in p.relative_to(docs).parts[:1]
        )
    return found


_GENERATED = re.compile(
    r"<!-- table: \S+ -->\n.*?<!-- end table -->"  # a doctables table
    r"|<!-- begin (?P<name>[\w-]+) -->.*?<!-- end (?P=name) -->"  # a benchmark script's section
    r"|^(?P<fence>```|~~~).*?^(?P=fence)[ \t]*$"  # a fenced block: commands, code, output
    r"|<!--.*?-->"  # a comment
    r"|(?P<ticks>`+).+?(?P=ticks)",  # inline code: a command line, an option, a setting
    re.S | re.M,
)
_NUMBER = r"(?<![\w.\-/])\d+(?:[.,\u202f]\d+)*"
_LOOSE = re.compile(
    _NUMBER
    + r"(?:"
    + r"\s?(?:%|ms|µs|μs|us|ns|s|sec|seconds?|min|minutes?|h|hours?|[KMGT]i?B|bytes)(?![\w/])"
    + r"|[x×](?![\w])"  # a factor (3x, 3×), not a size (10x10)
    + r"|\s?(?:[kMG]\s)?[A-Za-z ]{0,16}/s\b"  # a rate (12 k env steps/s)
    + r")"
    + r"|±"
)
_SETTING_SHARE = re.compile(
    r"\s?%\s(?:bootstrap|confidence|CIs?\b|intervals?|Wilson|percentile|density)"
)
"""A share that names an interval's level (95 % CI) is a setting, not a measurement."""


def _blank(m: re.Match) -> str:
    return re.sub(r"[^\n]", " ", m.group(0))


def loose_numbers(text: str) -> list[tuple[int, str]]:
    """``(line, number)`` of every measured-looking number outside a generated region: a
    number with a unit (``%``, seconds and their kin, bytes, a factor such as ``3x``, a rate
    per second) or a ``±``, anywhere but in a doctables table, a benchmark script's
    ``<!-- begin NAME -->`` section, a fenced block, a comment or inline code. Settings go in
    inline code (``--checkpoint-every 15``) or without a unit."""
    plain = _GENERATED.sub(_blank, text)
    found = []
    for n, line in enumerate(plain.split("\n"), start=1):
        for m in _LOOSE.finditer(line):
            if m.group(0).endswith("%") and _SETTING_SHARE.match(line, m.end() - 1):
                continue
            found.append((n, m.group(0).strip()))
    return found


def _line_of(text: str, index: int) -> int:
    return text.count("\n", 0, index) + 1


def check(doc, write: bool = False, root=None) -> list[str]:
    """One line per problem of the page ``doc``, ``PAGE:LINE: ...``: a table that differs from
    its file (rewritten when ``write``) or a measured number outside a generated region."""
    doc = Path(doc)
    root = project_root(doc) if root is None else Path(root)
    text = doc.read_text(encoding="utf-8")
    problems, stale = [], []
    for m in MARKER.finditer(text):
        try:
            table = render(m["source"], root)
        except ValueError as err:
            raise ValueError(f"{doc}:{_line_of(text, m.start())}: {err}") from None
        if table != m["table"]:
            stale.append(m["source"])
            verb = "rewrote" if write else "stale table"
            problems.append(f"{doc}:{_line_of(text, m.start())}: {verb} {m['source']}")
    if write and stale:

        def fill(m):
            return f"<!-- table: {m['source']} -->\n{render(m['source'], root)}<!-- end table -->"

        text = MARKER.sub(fill, text)
        doc.write_text(text, encoding="utf-8")
    for line, number in loose_numbers(text):
        problems.append(
            f"{doc}:{line}: measured number {number!r} outside a marked table; allowed in a "
            "<!-- table: SOURCE --> table, a benchmark section, code or a code span"
        )
    return problems


def sync(doc, write: bool = False) -> list[str]:
    """The sources whose table in ``doc`` differs from its file (rewritten when ``write``)."""
    doc = Path(doc)
    root = project_root(doc)
    text = doc.read_text(encoding="utf-8")
    stale = [src for src, table in tables(text) if render(src, root) != table]
    if write and stale:
        check(doc, write=True, root=root)
    return stale


def main(argv=None) -> int:
    """``python -m gridnav.analysis.doctables [DOC ...] [--write]``: exit 1 if a table is stale
    or a measured number stands outside a marked table (DOC: every page of the project in the
    current folder, :func:`pages`), 2 on an error."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m gridnav.analysis.doctables",
        description="Check (or, with --write, rewrite) the tables the pages draw from saved "
        "results (the `<!-- table: ... -->` markers), and that no measured number is typed "
        "outside them.",
    )
    parser.add_argument(
        "docs",
        nargs="*",
        metavar="DOC",
        help="pages to check (default: README.md, BENCHMARKS.md and docs/**/*.md here)",
    )
    parser.add_argument("--write", action="store_true", help="rewrite stale tables in place")
    args = parser.parse_args(argv)
    here = Path.cwd()
    docs = args.docs or [p.relative_to(here) for p in pages(here)]
    if not docs:
        print("doctables: error: no pages: no README.md or docs/ here", file=sys.stderr)
        return 2
    try:
        problems = [line for d in docs for line in check(d, args.write)]
    except (ValueError, OSError) as err:
        print(f"doctables: error: {err}", file=sys.stderr)
        return 2
    for line in problems:
        print(line)
    failed = [p for p in problems if " rewrote " not in p]
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
