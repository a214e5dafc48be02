"""What several test files share: the Hypothesis profiles, tiny ASCII maps, the command line
run in-process, the check that a bad input got exactly one error line, a pytree's bits, and the
order the files run in.

Test files import these names (``from conftest import run_cli``): pytest puts ``tests/`` on
``sys.path``, as it does for ``fake_run``.
"""

from __future__ import annotations

import io
import os
from contextlib import redirect_stderr, redirect_stdout
from typing import NamedTuple

from hypothesis import settings

# --- Hypothesis ---------------------------------------------------------------------------------

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
"""The default: every property test draws the same examples in every run (derandomized, so no
database either), in CI and in ``make test`` alike; no deadline, since a first call compiles."""
settings.register_profile("dev", derandomize=False, deadline=None)
"""``HYPOTHESIS_PROFILE=dev pytest ...``: fresh random examples each run, to explore by hand."""
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

# --- tiny maps (top text line = highest y) ------------------------------------------------------

LAYOUT_4X3 = """\
..#G
.#..
S...
"""
"""4 x 3: start (0, 0), goal (3, 2), obstacles (1, 1) and (2, 2). test_env, test_gym_env."""

TINY_5X5 = """\
....G
.#...
.#.#.
.....
S....
"""
"""5 x 5: start (0, 0), goal (4, 4), 3 obstacles, shortest path 8 moves. test_cli, test_study."""

CENTRE_3X3 = "..G\n.#.\nS..\n"
"""3 x 3 with one obstacle in the centre (1, 1). test_env, test_contracts."""

WALL_4X4 = "...G\n.#..\n....\nS...\n"
"""4 x 4 with one obstacle at (1, 2). test_faults, test_resume, test_sweep."""


# --- the command line ---------------------------------------------------------------------------


class CliResult(NamedTuple):
    """Exit status and everything ``gridnav.cli.main`` printed."""

    code: int
    out: str
    err: str


def run_cli(*args) -> CliResult:
    """Run ``gridnav.cli.main(args)`` in this process (every argument as ``str``), capturing
    stdout and stderr. An exception ``main`` lets through (``--debug``) propagates."""
    from gridnav.cli import main  # imported here: files that never run the CLI do not load it

    out, err = io.StringIO(), io.StringIO()
    with redirect_stderr(err), redirect_stdout(out):
        code = main([str(a) for a in args])
    return CliResult(code, out.getvalue(), err.getvalue())


def assert_one_error_line(result: CliResult, *needles: str) -> str:
    """Assert ``result`` is a clean refusal: exit status 2, exactly one line on stderr, starting
    ``gridnav: error: `` and containing every needle, and no traceback. Returns that line."""
    assert result.code == 2, f"exit status {result.code}, stderr {result.err!r}"
    assert "Traceback" not in result.err, result.err
    lines = result.err.splitlines()
    assert len(lines) == 1, f"expected one stderr line, got {lines}"
    line = lines[0]
    assert line.startswith("gridnav: error: "), line
    for needle in needles:
        assert needle in line, f"{needle!r} not in {line!r}"
    return line


# --- bits ---------------------------------------------------------------------------------------


def bits(tree) -> list:
    """Every leaf of ``tree`` as a host NumPy array, PRNG keys as their key data (bit-for-bit
    comparisons; imported here, not at the top, to keep JAX out of the files that need none)."""
    import jax
    import numpy as np

    leaves = jax.tree.leaves(tree)
    is_key = [jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) for x in leaves]
    return [
        np.asarray(jax.random.key_data(x) if k else x) for x, k in zip(leaves, is_key, strict=True)
    ]


# --- the order of the files -----------------------------------------------------------------------

SLOWEST_FILES = (
    "test_resume.py",
    "test_determinism.py",
    "test_sweep.py",
    "test_suite.py",
    "test_benchmarks.py",
    "test_scenarios.py",
    "test_report_kill.py",
    "test_turn_aware.py",
    "test_report.py",
    "test_safe.py",
    "test_heading.py",
    "test_chunk_level.py",
    "test_programs.py",
)
"""The files whose tests took longest (``pytest --durations``, summed per file), slowest first.
``make test`` hands whole files to its worker processes (pytest-xdist, ``--dist loadfile``) in
collection order; started first, the long files no longer leave one worker running alone at
the end. A stale entry costs only wall time."""


def pytest_collection_modifyitems(config, items):
    """The files of :data:`SLOWEST_FILES` first, in that order; the rest as collected."""
    rank = {name: i for i, name in enumerate(SLOWEST_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: keeps the rest
