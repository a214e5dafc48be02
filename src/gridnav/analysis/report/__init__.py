"""The report of a run folder: summary tables, figures, ``report.md`` and one offline HTML file.

``build_report(run_dir)`` writes, into the run folder, ``summary.csv``, ``comparisons.csv``,
``figures/`` (PNG + SVG), ``report.md`` and ``report.html`` (figures embedded as base64 PNG, no
external URL, no script). Everything is first written into a temporary folder inside the run
folder and moved into place at the end, so a failure leaves no partial report. Building twice
from the same folder gives the same bytes except the one line that says when it was generated.

Run it from a shell with ``python -m gridnav.analysis.report RUN_DIR``.

The package assembles what a report says apart from how it is written down:

- ``formatting``: numbers as text (``fmt_value``, ``fmt_ci``, ``fmt_p``), the headline metrics;
- ``findings``: the sentences computed from the numbers (verdicts, pair reading, captions);
- ``blocks``: the data model, a document as a list of blocks (headings, tables, figures...);
- ``document``: a run's document assembled from its run folder, section by section;
- ``markdown`` and ``html``: the blocks rendered as ``report.md`` and ``report.html``;
- ``build``: ``build_report``, the terminal's ``format_summary_table`` and ``main``;
- ``scenario``: the report of a scenario's headline numbers.
"""

from __future__ import annotations

from gridnav.analysis.report.blocks import (
    FIGURE_TITLES,
    Animation,
    Block,
    BulletList,
    Details,
    Figure,
    Heading,
    Paragraph,
    Preformatted,
    Stamp,
    Table,
    figure_number,
)
from gridnav.analysis.report.build import (
    REPORT_FILES,
    build_report,
    format_summary_table,
    main,
    preload,
)
from gridnav.analysis.report.document import PLANNER_KNOWLEDGE, revision_text
from gridnav.analysis.report.findings import captions
from gridnav.analysis.report.formatting import (
    HEADLINE_METRICS,
    SHORT_LABELS,
    fmt_ci,
    fmt_p,
    fmt_value,
)
from gridnav.analysis.report.html import CSS, render_html
from gridnav.analysis.report.markdown import render_markdown
from gridnav.analysis.report.scenario import write_scenario_report

__all__ = [
    "CSS",
    "FIGURE_TITLES",
    "HEADLINE_METRICS",
    "PLANNER_KNOWLEDGE",
    "REPORT_FILES",
    "SHORT_LABELS",
    "Animation",
    "Block",
    "BulletList",
    "Details",
    "Figure",
    "Heading",
    "Paragraph",
    "Preformatted",
    "Stamp",
    "Table",
    "build_report",
    "captions",
    "figure_number",
    "fmt_ci",
    "fmt_p",
    "fmt_value",
    "format_summary_table",
    "main",
    "preload",
    "render_html",
    "render_markdown",
    "revision_text",
    "write_scenario_report",
]
