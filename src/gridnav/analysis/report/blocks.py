"""The report as data: a document is a list of blocks, each saying what one piece of it says.

A block holds only its content (a heading's text, a table's cells, a figure's name and
caption); :mod:`gridnav.analysis.report.markdown` and :mod:`gridnav.analysis.report.html`
render it, and ``block.to_markdown()`` and ``block.to_html(figure_dir)`` ask them to.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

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


class Block:
    """One piece of the report; it renders to Markdown and to HTML through the renderers."""

    def to_markdown(self) -> str:
        from gridnav.analysis.report.markdown import block_markdown

        return block_markdown(self)

    def to_html(self, figure_dir: Path) -> str:
        """``figure_dir`` holds the PNG files that figures embed (other blocks ignore it)."""
        from gridnav.analysis.report.html import block_html

        return block_html(self, figure_dir)


@dataclass(frozen=True)
class Heading(Block):
    """A heading; ``level`` 1 is the page title."""

    level: int
    text: str

    def __post_init__(self):
        if self.level not in range(1, 7):
            raise ValueError(f"heading level: got {self.level!r}, allowed 1 to 6")


@dataclass(frozen=True)
class Paragraph(Block):
    text: str


@dataclass(frozen=True)
class Stamp(Block):
    """The line that says when and from what the report was generated."""

    text: str


@dataclass(frozen=True)
class BulletList(Block):
    items: tuple[str, ...]

    def __post_init__(self):
        object.__setattr__(self, "items", tuple(self.items))


@dataclass(frozen=True)
class Table(Block):
    """A table of text cells; in HTML, number cells after the first column align right."""

    headers: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]

    def __post_init__(self):
        object.__setattr__(self, "headers", tuple(self.headers))
        object.__setattr__(self, "rows", tuple(tuple(r) for r in self.rows))


@dataclass(frozen=True)
class Preformatted(Block):
    text: str


@dataclass(frozen=True)
class Details(Block):
    """Preformatted text folded under a summary line."""

    summary: str
    text: str


@dataclass(frozen=True)
class Figure(Block):
    """Figure ``figures/NAME.png``: linked in Markdown, embedded as base64 PNG in HTML."""

    name: str
    number: str
    caption: str

    @property
    def alt(self) -> str:
        return f"Figure {self.number}: {FIGURE_TITLES.get(self.name, self.name)}"


@dataclass(frozen=True)
class Animation(Block):
    """An animated GIF of the run folder: linked in Markdown, embedded as base64 in HTML."""

    link: str
    path: str
    caption: str
