"""The report's blocks as Markdown (``report.md``): figures linked as ``figures/NAME.png``."""

from __future__ import annotations

import html
from functools import singledispatch

from gridnav.analysis.report.blocks import (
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
)


def render_markdown(blocks) -> str:
    """The blocks as Markdown (figures referenced as ``figures/NAME.png``)."""
    return "\n\n".join(b.to_markdown() for b in blocks) + "\n"


@singledispatch
def block_markdown(block: Block) -> str:
    """One block as Markdown."""
    raise NotImplementedError(f"no Markdown for {type(block).__name__}")


def _md_escape_cell(text: str) -> str:
    return text.replace("|", "\\|")


@block_markdown.register(Heading)
def _heading(block: Heading) -> str:
    return "#" * block.level + " " + block.text


@block_markdown.register(Paragraph)
def _paragraph(block: Paragraph) -> str:
    return block.text


@block_markdown.register(Stamp)
def _stamp(block: Stamp) -> str:
    return f"_{block.text}_"


@block_markdown.register(BulletList)
def _bullets(block: BulletList) -> str:
    return "\n".join(f"- {t}" for t in block.items)


@block_markdown.register(Table)
def _table(block: Table) -> str:
    lines = [
        "| " + " | ".join(_md_escape_cell(h) for h in block.headers) + " |",
        "|" + "|".join(" --- " for _ in block.headers) + "|",
    ]
    lines += ["| " + " | ".join(_md_escape_cell(c) for c in r) + " |" for r in block.rows]
    return "\n".join(lines)


@block_markdown.register(Preformatted)
def _preformatted(block: Preformatted) -> str:
    return "```\n" + block.text + "\n```"


@block_markdown.register(Details)
def _details(block: Details) -> str:
    return (
        f"<details><summary>{html.escape(block.summary)}</summary>\n\n```\n{block.text}\n```"
        "\n\n</details>"
    )


@block_markdown.register(Figure)
def _figure(block: Figure) -> str:
    return f"![{block.alt}](figures/{block.name}.png)\n\n**Figure {block.number}.** {block.caption}"


@block_markdown.register(Animation)
def _animation(block: Animation) -> str:
    return f"![{block.caption}]({block.link})\n\n{block.caption}"
