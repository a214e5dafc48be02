"""The package stays readable: no module over 600 lines and no function over 80 (issue 42).

A module that grows past the limit splits along a seam a reader would name (a package with one
module per format, per figure family, per stage); a function that grows past it gives its
parts names. The limits are checked on the source, so they hold for every later change.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "gridnav"
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80


def _modules():
    return sorted(PACKAGE.rglob("*.py"))


def _long_functions(source: str, limit: int):
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            lines = node.end_lineno - node.lineno + 1
            if lines > limit:
                yield node.name, node.lineno, lines


def test_no_module_is_over_600_lines():
    long = {
        str(p.relative_to(PACKAGE)): n
        for p in _modules()
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_MODULE_LINES
    }
    assert not long, f"modules over {MAX_MODULE_LINES} lines: {long}"


def test_no_function_is_over_80_lines():
    long = [
        f"{p.relative_to(PACKAGE)}:{line} {name} ({n} lines)"
        for p in _modules()
        for name, line, n in _long_functions(p.read_text(encoding="utf-8"), MAX_FUNCTION_LINES)
    ]
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines: {long}"


def test_the_checks_can_fail():
    """The function check sees a long function, nested ones included, and counts its lines."""
    body = "\n".join(f"    x{i} = {i}" for i in range(85))
    source = f"def outer():\n    def inner():\n{body.replace('    ', '        ')}\n    return 1\n"
    found = list(_long_functions(source, MAX_FUNCTION_LINES))
    assert [(name, line) for name, line, _ in found] == [("outer", 1), ("inner", 2)]
    assert found[1][2] == 86 and found[0][2] == 88
    assert list(_long_functions("def f():\n    return 1\n", MAX_FUNCTION_LINES)) == []
