"""The report's blocks as one self-contained HTML page (``report.html``).

Figures and animations are embedded as base64 PNG and GIF: the page has no external URL and
no script, so it opens offline and can be mailed as one file.
"""

from __future__ import annotations

import base64
import html
import re
from functools import singledispatch
from pathlib import Path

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


@singledispatch
def block_html(block: Block, figure_dir: Path) -> str:
    """One block as HTML; ``figure_dir`` holds the PNG files that figures embed."""
    raise NotImplementedError(f"no HTML for {type(block).__name__}")


_NUMBER = re.compile(r"(n/a|-|[<>=]? ?-?\d[\d.]*%?( \[-?[\d.]+, -?[\d.]+\])?)")


def _is_number(text: str) -> bool:
    """True for a table cell that is a number, ``n/a``, ``-`` or ``point [lo, hi]``."""
    return _NUMBER.fullmatch(text.strip()) is not None


@block_html.register(Heading)
def _heading(block: Heading, figure_dir: Path) -> str:
    return f"<h{block.level}>{html.escape(block.text)}</h{block.level}>"


@block_html.register(Paragraph)
def _paragraph(block: Paragraph, figure_dir: Path) -> str:
    return f"<p>{html.escape(block.text)}</p>"


@block_html.register(Stamp)
def _stamp(block: Stamp, figure_dir: Path) -> str:
    return f'<p class="stamp">{html.escape(block.text)}</p>'


@block_html.register(BulletList)
def _bullets(block: BulletList, figure_dir: Path) -> str:
    return "<ul>" + "".join(f"<li>{html.escape(t)}</li>" for t in block.items) + "</ul>"


@block_html.register(Table)
def _table(block: Table, figure_dir: Path) -> str:
    e = html.escape
    head = "".join(f"<th>{e(h)}</th>" for h in block.headers)
    body = []
    for r in block.rows:
        cells = "".join(
            f'<td class="num">{e(c)}</td>' if i and _is_number(c) else f"<td>{e(c)}</td>"
            for i, c in enumerate(r)
        )
        body.append(f"<tr>{cells}</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


@block_html.register(Preformatted)
def _preformatted(block: Preformatted, figure_dir: Path) -> str:
    return f"<pre>{html.escape(block.text)}</pre>"


@block_html.register(Details)
def _details(block: Details, figure_dir: Path) -> str:
    e = html.escape
    return f"<details><summary>{e(block.summary)}</summary><pre>{e(block.text)}</pre></details>"


@block_html.register(Figure)
def _figure(block: Figure, figure_dir: Path) -> str:
    e = html.escape
    data = base64.b64encode((figure_dir / f"{block.name}.png").read_bytes()).decode("ascii")
    return (
        f'<figure id="{e(block.name)}"><img alt="{e(block.alt)}" '
        f'src="data:image/png;base64,{data}">'
        f"<figcaption><strong>Figure {block.number}.</strong> {e(block.caption)}</figcaption>"
        "</figure>"
    )


@block_html.register(Animation)
def _animation(block: Animation, figure_dir: Path) -> str:
    e = html.escape
    data = base64.b64encode(Path(block.path).read_bytes()).decode("ascii")
    return (
        f'<figure><img alt="{e(block.caption)}" src="data:image/gif;base64,{data}">'
        f"<figcaption>{e(block.caption)}</figcaption></figure>"
    )
