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


def _package_of(path: Path) -> list[str]:
    """The package a module file sits in, as parts: ``.../gridnav/world/mapfiles/ros.py`` ->
    ``["gridnav", "world", "mapfiles"]`` (a package's ``__init__.py`` sits in itself)."""
    return list(path.resolve().parent.relative_to(PACKAGE.resolve().parent).parts)


def _relative(path: Path, node: ast.ImportFrom):
    """The absolute names of a relative import (``from . import x``, ``from ..maps import y``)
    in ``path``, so that a split into packages cannot hide an upward import behind dots."""
    parts = _package_of(path)
    base = parts[: len(parts) - (node.level - 1)]  # each dot past the first climbs one
    if node.module:
        yield ".".join([*base, node.module])
    else:
        for alias in node.names:
            yield ".".join([*base, alias.name])


def _imports(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom) and node.level > 0:
            for target in _relative(path, node):
                yield node.lineno, target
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


def test_the_check_resolves_relative_imports(tmp_path, monkeypatch):
    pkg = tmp_path / "gridnav" / "world" / "mapfiles"
    pkg.mkdir(parents=True)
    bad = pkg / "ros.py"
    bad.write_text(
        "from . import pgm\nfrom .._common import x\n"
        "def f():\n    from ...experiments.study import run_study\n"
    )
    monkeypatch.setitem(globals(), "PACKAGE", tmp_path / "gridnav")
    targets = [t for _, t in _imports(bad)]
    assert targets == [
        "gridnav.world.mapfiles.pgm",
        "gridnav.world._common",
        "gridnav.experiments.study",
    ]
    assert _rank(_layer(targets[2])) > _rank("world")


def test_multimap_env_is_a_world():
    """``MultiMapEnv`` lives in the world layer; the experiments re-export the same class."""
    from gridnav.experiments import scenarios
    from gridnav.world.multimap import MultiMapEnv

    assert MultiMapEnv.__module__ == "gridnav.world.multimap"
    assert scenarios.MultiMapEnv is MultiMapEnv
