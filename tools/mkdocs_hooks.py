"""MkDocs hooks of the docs site (``hooks:`` in mkdocs.yml): pages filled at build time.

- ``docs/cli.md`` holds the marker ``<!-- cli-reference -->``; the build replaces it with
  :func:`cli_reference` of ``gridnav.cli.build_parser()``, so the reference lists exactly the
  commands and options the parser has, a subcommand added later included, and none is typed.
- ``docs/speed.md`` holds ``<!-- include: BENCHMARKS.md -->``; the build puts the file's text
  there (the benchmark scripts write their sections into BENCHMARKS.md with ``--write``), and
  the images it names join the site.

``python tools/mkdocs_hooks.py`` prints the CLI reference.
"""

from __future__ import annotations

import argparse
import html
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLI_MARKER = "<!-- cli-reference -->"
INCLUDE = re.compile(r"<!-- include: (?P<path>[\w./-]+) -->")
_IMAGE = re.compile(r"\]\((?P<path>benchmarks/[\w./-]+\.(?:png|svg))\)")


def _cell(text: str) -> str:
    """Text for a Markdown table cell: HTML escaped (``<name>`` is not a tag), pipes escaped."""
    return html.escape(" ".join(str(text).split()), quote=False).replace("|", "\\|")


def _option_name(action: argparse.Action) -> str:
    if not action.option_strings:
        return f"`{action.metavar or action.dest}`"
    names = ", ".join(f"`{s}`" for s in action.option_strings)
    if action.nargs == 0:
        return names
    metavar = action.metavar or action.dest.upper()
    return f"{names} `{metavar}`"


def _default(action: argparse.Action) -> str:
    if action.required:
        return "required"
    if action.nargs == 0 or action.default in (None, argparse.SUPPRESS):
        return ""
    return f"`{action.default}`"


def _table(actions) -> list[str]:
    rows = ["| option | default | what it does |", "| --- | --- | --- |"]
    for a in actions:
        rows.append(f"| {_option_name(a)} | {_default(a)} | {_cell(a.help or '')} |")
    return rows


def _subcommands(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {c.dest: c.help for c in action._choices_actions}
            for name, sub in action.choices.items():
                yield name, helps.get(name, ""), sub


def _commands(parser: argparse.ArgumentParser, path: tuple = ()):
    """``(path, summary, parser)`` of every subcommand, nested ones (``navigator train``) after
    their parent, in the parser's order."""
    for name, summary, sub in _subcommands(parser):
        yield (*path, name), summary, sub
        yield from _commands(sub, (*path, name))


def _command(name: str, summary: str, sub: argparse.ArgumentParser, prog: str) -> list[str]:
    usage = sub.format_usage().removeprefix("usage: ").strip()
    # the continuation lines were indented under "usage: PROG NAME"; keep them under "PROG NAME"
    usage = usage.replace("\n" + " " * len("usage: "), "\n")
    lines = [f"## {prog} {name}", "", _cell(summary or sub.description or ""), ""]
    lines += ["```text", usage, "```", ""]
    for group in sub._action_groups:
        actions = list(group._group_actions)
        if not actions:
            continue
        title = group.title or "options"
        if title.endswith(" settings"):  # a config dataclass's fields: folded, they are many
            lines.append(f'??? note "{title} ({len(actions)} options)"')
            lines.append("")
            lines += ["    " + row for row in _table(actions)]
        else:
            lines += [f"**{title}**", ""]
            lines += _table(actions)
        lines.append("")
    return lines


def cli_reference(parser: argparse.ArgumentParser | None = None) -> str:
    """The Markdown reference of every subcommand and option of ``parser`` (by default
    ``gridnav.cli.build_parser()``), in the parser's own order."""
    if parser is None:
        from gridnav.cli import build_parser

        parser = build_parser()
    prog = parser.prog
    lines = [f"`{prog}` {_cell(parser.description or '')}", ""]
    lines += ["**global options**", ""]
    lines += _table(a for a in parser._actions if not isinstance(a, argparse._SubParsersAction))
    lines.append("")
    commands = [(" ".join(path), h, sub) for path, h, sub in _commands(parser)]
    lines += ["| command | what it does |", "| --- | --- |"]
    lines += [
        f"| [`{prog} {n}`](#{prog}-{n.replace(' ', '-')}) | {_cell(h)} |" for n, h, _ in commands
    ]
    lines.append("")
    for name, summary, sub in commands:
        lines += _command(name, summary, sub, prog)
    return "\n".join(lines).rstrip() + "\n"


def include(markdown: str, root: Path = ROOT) -> str:
    """``markdown`` with each ``<!-- include: FILE -->`` replaced by FILE's text (from
    ``root``), less its first-level title."""

    def fill(m):
        text = (root / m["path"]).read_text(encoding="utf-8")
        return re.sub(r"\A# .*\n", "", text)

    return INCLUDE.sub(fill, markdown)


# --- MkDocs events ------------------------------------------------------------------------------


def on_files(files, config):
    """The images BENCHMARKS.md names join the site at the same relative paths."""
    from mkdocs.structure.files import File

    text = (ROOT / "BENCHMARKS.md").read_text(encoding="utf-8")
    for path in sorted({m["path"] for m in _IMAGE.finditer(text)}):
        if files.get_file_from_path(path) is None and (ROOT / path).is_file():
            files.append(File.generated(config, path, abs_src_path=str(ROOT / path)))
    return files


def on_page_markdown(markdown, page, config, files):
    if CLI_MARKER in markdown:
        markdown = markdown.replace(CLI_MARKER, cli_reference())
    return include(markdown)


if __name__ == "__main__":
    print(cli_reference(), end="")
