"""The docs as a product: the README's shape, the CLI reference generated from the parser (never
typed), the pages the site's hooks fill, and the examples the docs list."""

from __future__ import annotations

import argparse
import importlib.util
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _hooks():
    spec = importlib.util.spec_from_file_location(
        "mkdocs_hooks", ROOT / "tools" / "mkdocs_hooks.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


hooks = _hooks()


def _walk(parser: argparse.ArgumentParser, prefix=()):
    """``(command path, option strings)`` of the parser and of every subcommand under it."""
    options = [s for a in parser._actions for s in a.option_strings]
    yield prefix, options
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _walk(sub, (*prefix, name))


def test_every_subcommand_and_option_is_in_the_generated_reference():
    from gridnav.cli import build_parser

    parser = build_parser()
    reference = hooks.cli_reference(parser)
    walked = list(_walk(parser))
    assert len(walked) > 5  # the subcommands were found
    for path, options in walked:
        if path:
            assert f"## gridnav {' '.join(path)}\n" in reference, path
        section = reference.split(f"## gridnav {' '.join(path)}\n")[-1].split("\n## ")[0]
        for option in options:
            assert f"`{option}`" in section, f"{path}: {option} missing from the reference"


def test_a_subcommand_added_later_appears_without_an_edit():
    from gridnav.cli import build_parser

    parser = build_parser()
    subparsers = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    new = subparsers.add_parser("teleport", help="a command the docs were never told of")
    new.add_argument("--goal-cell", metavar="X,Y", help="where <it> goes | somewhere")
    reference = hooks.cli_reference(parser)
    assert "## gridnav teleport\n" in reference
    assert (
        "| [`gridnav teleport`](#gridnav-teleport) | a command the docs were never told of |"
        in (reference)
    )
    assert "| `--goal-cell` `X,Y` |  | where &lt;it&gt; goes \\| somewhere |" in reference


def test_the_reference_page_is_generated_not_typed():
    page = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    assert page.count(hooks.CLI_MARKER) == 1
    # no command section or option table typed by hand: they come from the parser at build time
    assert "## gridnav" not in page and "| option |" not in page
    assert not [line for line in page.splitlines() if line.startswith("|")]
    assert len(page.splitlines()) < 20  # an introduction and the marker, nothing more
    filled = hooks.on_page_markdown(page, None, None, None)
    assert hooks.CLI_MARKER not in filled and hooks.cli_reference() in filled


def test_the_speed_page_includes_benchmarks_md():
    page = (ROOT / "docs" / "speed.md").read_text(encoding="utf-8")
    assert "<!-- include: BENCHMARKS.md -->" in page
    filled = hooks.on_page_markdown(page, None, None, None)
    benchmarks = (ROOT / "BENCHMARKS.md").read_text(encoding="utf-8")
    assert benchmarks.split("\n", 1)[1] in filled  # all but its title
    assert "\n# gridnav benchmarks\n" not in filled


def test_the_readme_is_a_front_door():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 300
    assert "make reproduce" in text and "make test" in text
    for extra in ("sb3", "ray", "bench", "test", "cuda"):
        assert f"`{extra}`" in text, extra
    assert "pip install -e" in text and "cite" in text.lower()
    # every relative link of the README points at a file of the checkout
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
        if "://" not in target:
            assert (ROOT / target).exists(), target


def test_the_project_files_a_newcomer_looks_for():
    license_text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert license_text.startswith("MIT License")
    assert 'license = "MIT"' in (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    citation = (ROOT / "CITATION.cff").read_text(encoding="utf-8")
    assert "cff-version:" in citation and "2407.02539" in citation
    assert (ROOT / "CHANGELOG.md").is_file()


def test_every_example_is_listed_in_the_docs_and_exercised_by_a_test():
    listed = (ROOT / "docs" / "examples.md").read_text(encoding="utf-8")
    examples = sorted(p for p in (ROOT / "examples").iterdir() if p.is_file())
    assert 0 < len(examples) <= 12
    tests = "".join(p.read_text(encoding="utf-8") for p in (ROOT / "tests").glob("test_*.py"))
    for path in examples:
        assert f"`examples/{path.name}`" in listed, f"{path.name}: not listed in docs/examples.md"
        named = path.stem if path.suffix == ".py" else path.name
        assert named in tests or path.stem in ("sweep", "suite"), f"{path.name}: no test"


def _pages_text() -> str:
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    return "\n".join(p.read_text(encoding="utf-8") for p in pages if "measured" not in p.parts)


def test_the_docs_and_the_cli_agree():
    """The places where the docs and the CLI disagreed (issue 41), kept in step."""
    from gridnav.cli import build_parser
    from gridnav.experiments import sweep

    docs = _pages_text()
    subparsers = next(
        a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)
    )
    commands = subparsers.choices
    # a sweep's folder is runs/sweep-<name> (cli._cmd_sweep), never runs/<name>
    assert "runs/smoothness-" not in docs.replace("runs/sweep-smoothness-", "")
    assert "runs/sweep-<name>" in docs
    # the sweep's table, its cell limit and the option that lifts it
    yes = next(a for a in commands["sweep"]._actions if "--yes" in a.option_strings)
    assert f"more than {sweep.MAX_CELLS} cells" in yes.help
    assert "sweep_cells.csv" in docs and f"more than {sweep.MAX_CELLS} cells" in docs
    assert "Ray 2.60" not in docs and "Ray 2.5x" not in (sweep.__doc__ or "")
    # the --map summary names every form load_map takes
    map_help = next(a for a in commands["reproduce"]._actions if "--map" in a.option_strings)
    for form in ("random:SEED", "family:NAME", "movingai:PATH.map", "PATH.map", ".txt", ".yaml"):
        assert form in map_help.help, form
    # the command summary of getting started and the README name the commands
    start = (ROOT / "docs" / "getting-started.md").read_text(encoding="utf-8")
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for name in commands:  # every subcommand of the parser, those added later included
        assert f"gridnav {name}" in start, name
        assert f"gridnav {name}" in readme or f"`{name}`" in readme, name
    assert "MovingAI" in readme and "MovingAI" in (ROOT / "docs" / "world.md").read_text()
