"""What a fresh process pays to import JAX and gridnav's training modules, before any work.

    python benchmarks/import_time.py [--repeats 5] [--compare DIR] [--write]

Every ``gridnav`` command that trains, every test worker and every fresh process a test starts
imports JAX first; JAX imports ``ml_dtypes``. Each row is the median wall of ``--repeats`` fresh
interpreters importing one module (``-c "import M"``, timed inside the interpreter, so the
interpreter's own start is left out). ``--compare DIR`` times the same imports with ``DIR`` put
first on ``PYTHONPATH``, alternated with the installed packages: install another version of a
dependency there (``pip install --no-deps --target DIR ml_dtypes==0.7.0``) to see what it costs.
With ``--write`` the table goes into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

from common import (  # noqa: E402
    checkout_env,
    machine_line,
    md_table,
    require_positive,
    run_fresh,
    update_section,
    versions_line,
)

MODULES = ("ml_dtypes", "jax", "gridnav.world.env", "gridnav.agents.ppo")
"""From the bottom up: JAX's dtype library, JAX, the env, and a learner (optax too): what a
process imports before it trains."""

_PROBE = """
import json, sys, time
start = time.perf_counter()
__import__(sys.argv[1])
seconds = time.perf_counter() - start
import ml_dtypes
print(json.dumps({"s": seconds, "ml_dtypes": ml_dtypes.__version__}))
"""


def import_seconds(module: str, first: str | None = None) -> dict:
    """``{"s", "ml_dtypes"}`` of one fresh interpreter importing ``module`` (``first`` ahead
    on its ``PYTHONPATH``; this checkout's ``src`` next)."""
    command = [sys.executable, "-c", _PROBE, module]
    done = run_fresh(command, checkout_env(first), f"import {module}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--compare", default=None, metavar="DIR")
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args(argv)
    require_positive(parser, args, ("repeats",))
    if args.compare is not None and not Path(args.compare).is_dir():
        parser.error(f"--compare: got {args.compare!r}, allowed a folder of packages")
    sources = {"installed": None}
    if args.compare is not None:
        sources[f"with {args.compare} first"] = str(Path(args.compare).resolve())

    rows = []
    for module in MODULES:
        runs = {name: [] for name in sources}
        for _ in range(args.repeats):  # the sources alternated, so drift hits both alike
            for name, first in sources.items():
                runs[name].append(import_seconds(module, first))
        for name, got in runs.items():
            rows.append(
                {
                    "module": module,
                    "source": name,
                    "ml_dtypes": got[0]["ml_dtypes"],
                    "median_s": statistics.median(r["s"] for r in got),
                    "walls": [r["s"] for r in got],
                }
            )

    base = {r["module"]: r["median_s"] for r in rows if r["source"] == "installed"}
    table = [
        [
            f"`{r['module']}`",
            r["source"],
            r["ml_dtypes"],
            f"{r['median_s']:.3f}",
            ", ".join(f"{s:.3f}" for s in r["walls"]),
            f"{r['median_s'] / base[r['module']]:.2f}x",
        ]
        for r in rows
    ]
    headers = ["import", "packages", "ml_dtypes", "median s", "walls s", "of installed"]
    text = md_table(headers, table)
    print(text)
    if args.write:
        command = f"python benchmarks/import_time.py --repeats {args.repeats}"
        if args.compare is not None:
            command += f" --compare {args.compare}"
        body = (
            "## Import time: what a fresh process pays before any work\n\n"
            f"`{command} --write`: the median wall of {args.repeats} fresh interpreters "
            "importing each module (timed inside the interpreter); with `--compare` the "
            "same with that folder first on `PYTHONPATH`, alternated with the installed "
            "packages (a folder made by `pip install --no-deps --target DIR "
            "ml_dtypes==VERSION`; the `ml_dtypes` column says which version each row "
            "imported).\n\n"
            f"{text}\n\n{machine_line()}.\n{versions_line(('ml_dtypes',))}\n"
        )
        print("wrote", update_section(_HERE.parent / "BENCHMARKS.md", "import-time", body))
    return rows


if __name__ == "__main__":
    main()
