"""Building a run's report: ``build_report`` writes the tables, figures, ``report.md`` and
``report.html`` into the run folder, all at once; ``format_summary_table`` is the terminal's
compact table; ``main`` is ``python -m gridnav.analysis.report RUN_DIR``."""

from __future__ import annotations

import os
import shutil
import sys
from datetime import UTC, datetime
from pathlib import Path

from gridnav import __version__, runfolder
from gridnav.analysis.report.blocks import Heading
from gridnav.analysis.report.document import _document
from gridnav.analysis.report.finetune import finetuned_run
from gridnav.analysis.report.formatting import HEADLINE_METRICS, SHORT_LABELS, fmt_ci
from gridnav.analysis.report.html import render_html
from gridnav.analysis.report.markdown import render_markdown
from gridnav.analysis.stats import (
    COMPARISON_COLUMNS,
    SUMMARY_COLUMNS,
    compare_learners,
    load_run,
    method_label,
    read_summary_csv,
    summarise,
    turn_aware_view,
    write_csv,
)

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
        tuned = finetuned_run(run)  # the fine-tuned navigator (--init-from), or None
        drawn = renderer.finish(summary, aware)
        blocks = _document(
            run, summary, comparisons, stamp, "fig7_training" in drawn, aware, tuned=tuned
        )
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
