"""The package's layers: a module imports only its own layer or the layers below it.

    validation  <  parallel  <  world  <  agents  <  runfolder  <  analysis  <  experiments  <  cli

``world`` is the pure environment and its planners; ``agents`` the learners on it;
``runfolder`` the one schema of a run folder; ``analysis`` turns run folders into numbers,
figures and reports; ``experiments`` runs learners and writes run folders (and summarises them
with ``analysis``); the CLI sits on top. Imports inside functions count too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "gridnav"
LAYERS = (
    "validation",
    "parallel",
    "world",
    "agents",
    "runfolder",
    "analysis",
    "experiments",
    "cli",
)


def _layer(module: str) -> str:
    """``gridnav.world.env`` -> ``world``; the package root is below everything."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _rank(layer: str) -> int:
    return LAYERS.index(layer) if layer else -1


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        name = ".".join(p for p in rel.parts if p != "__init__")
        yield name, path


def _imports(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "gridnav":  # from gridnav import world, __version__, ...
                for alias in node.names:
                    yield node.lineno, f"gridnav.{alias.name}"
            else:
                yield node.lineno, node.module


def test_every_module_belongs_to_a_layer():
    for name, _ in _modules():
        layer = _layer(name)
        assert layer == "" or layer in LAYERS, f"{name}: not in a layer of {LAYERS}"


def _top_level_imports(path: Path):
    """Imports that run when the module is imported (not inside a function body)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    inside = {
        id(node)
        for fn in ast.walk(tree)
        if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef)
        for node in ast.walk(fn)
    }
    for line, target in _imports(path):
        node = next(
            n
            for n in ast.walk(tree)
            if isinstance(n, ast.Import | ast.ImportFrom) and n.lineno == line
        )
        if id(node) not in inside:
            yield line, target


@pytest.mark.parametrize("name,path", list(_modules()), ids=lambda x: str(x))
def test_imports_run_downward(name, path):
    own = _rank(_layer(name))
    # The package root is the facade (gridnav.make, gridnav.load): its functions may reach any
    # layer when called, but importing gridnav itself must load nothing above it.
    imports = _top_level_imports(path) if name == "gridnav" else _imports(path)
    for line, target in imports:
        if not target.startswith("gridnav.") or target == "gridnav.__version__":
            continue
        assert _rank(_layer(target)) <= own, (
            f"{path.name}:{line}: {name} ({_layer(name)}) imports {target} "
            f"({_layer(target)}), a layer above it"
        )


def test_the_check_catches_an_upward_import(tmp_path):
    bad = tmp_path / "env.py"
    bad.write_text("def f():\n    from gridnav.experiments.study import run_study\n")
    targets = [t for _, t in _imports(bad)]
    assert targets == ["gridnav.experiments.study"]
    assert _rank(_layer(targets[0])) > _rank("world")
