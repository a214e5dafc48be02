"""The whole `gridnav reproduce`, end to end: a first run with an empty XLA cache, then warm.

    python benchmarks/reproduce_time.py [--baseline REV] [--baseline-packages DIR] [--rounds 3]
        [--experiments 100] [--episodes 500] [--algos A,B] [--write]

Times ``gridnav reproduce`` as a fresh process, figures and report included: first with an
empty XLA cache (``cold``), then again with the cache that run filled (``warm``). With
``--baseline REV`` the source of that git revision (``git archive``) runs too, alternated with
this checkout's round by round, so a change of load hits both alike. ``--baseline-packages
DIR`` puts ``DIR`` first on the baseline's ``PYTHONPATH`` (the baseline is then this checkout
unless ``--baseline`` names another revision): another version of a dependency, installed
there by ``pip install --no-deps --target DIR``, against the installed one. Every run of a source
must write the same results byte for byte; across the sources the table says whether they did
(a change that reorders a learner's arithmetic moves its bits). Prints, per source and mode,
the median of ``--rounds`` walls, the study's own wall (``manifest.json``: training,
evaluation and the result files) and the rest (start-up, animations, summary, figures and
report), and the CPU seconds of the whole process tree (the figure worker included; user plus
system) with the floor they set: no schedule on this machine's cores can finish that work in
less than CPU seconds over cores. With ``--write`` the table goes into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

from common import (  # noqa: E402
    machine_line,
    md_table,
    require_positive,
    run_fresh,
    update_section,
    versions_line,
)

RESULTS = (
    "episodes.parquet",
    "evaluation.parquet",
    "training.parquet",
    "paths.json",
    "summary.csv",
    "comparisons.csv",
)
"""The files two sources must write alike (the report's own files carry a timestamp)."""


def _source(rev: str, into: Path) -> Path:
    """The ``src`` folder of git revision ``rev``, unpacked under ``into``."""
    root = _HERE.parent
    archive = subprocess.run(
        ["git", "archive", rev, "src"], cwd=root, capture_output=True, check=False
    )
    if archive.returncode != 0:
        message = archive.stderr.decode(errors="replace").strip().splitlines()[-1:] or [""]
        raise SystemExit(f"--baseline: git cannot archive {rev!r} ({message[0]})")
    into.mkdir(parents=True)
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive.stdout, check=True)
    return into / "src"


def _reproduce(src: Path, out: Path, cache: Path, protocol: list[str], first=None) -> dict:
    """One ``gridnav reproduce`` from ``src`` (``first`` ahead of it on the path) into ``out``
    with the XLA cache at ``cache``: its wall, the study's own (from the manifest) and the CPU
    seconds of the process and every descendant it waited for."""
    path = os.pathsep.join(str(p) for p in (first, src) if p)
    env = {**os.environ, "GRIDNAV_CACHE_DIR": str(cache), "PYTHONPATH": path}
    command = [sys.executable, "-m", "gridnav.cli", "reproduce", "--out", str(out)]
    before, start = _children_cpu(), time.perf_counter()
    run_fresh([*command, "--no-progress", *protocol], env, f"gridnav reproduce from {src}")
    wall, cpu = time.perf_counter() - start, _children_cpu() - before
    study = json.loads((out / "manifest.json").read_text())["wall_s"]
    return {"wall": wall, "study": float(study), "cpu": cpu}


def _children_cpu() -> float:
    """User plus system seconds of this process's finished children (and theirs, waited for)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def _results(out: Path) -> dict[str, bytes]:
    return {name: (out / name).read_bytes() for name in RESULTS if (out / name).is_file()}


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default=None, help="a git revision to run alongside")
    parser.add_argument(
        "--baseline-packages", default=None, metavar="DIR", help="first on the baseline's path"
    )
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--experiments", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--algos", default=None, help="the methods (default: the study's)")
    parser.add_argument("--write", action="store_true", help="update BENCHMARKS.md")
    args = parser.parse_args(argv)
    require_positive(parser, args, ["rounds", "experiments", "episodes"])
    packages = args.baseline_packages
    if packages is not None and not Path(packages).is_dir():
        parser.error(f"--baseline-packages: got {packages!r}, allowed a folder of packages")
    protocol = ["--experiments", str(args.experiments), "--episodes", str(args.episodes)]
    if args.algos is not None:
        protocol += ["--algos", args.algos]
    with tempfile.TemporaryDirectory(prefix="gridnav-reproduce-time-") as tmp:
        tmp = Path(tmp)
        sources = {}  # name: (src, a folder first on its path or None)
        here = _HERE.parent / "src"
        first = None if packages is None else Path(packages).resolve()
        if args.baseline is not None or packages is not None:
            rev = "this checkout" if args.baseline is None else f"baseline {args.baseline}"
            src = here if args.baseline is None else _source(args.baseline, tmp / "base")
            sources[rev + ("" if packages is None else f", {packages} first")] = (src, first)
        sources["this checkout"] = (here, None)
        times = {(name, mode): [] for name in sources for mode in ("cold", "warm")}
        results = {}
        for r in range(args.rounds):
            for i, (name, (src, ahead)) in enumerate(sources.items()):
                cache = tmp / f"cache-{r}-{i}"  # empty: the cold run fills it for the warm one
                for mode in ("cold", "warm"):
                    out = tmp / f"out-{r}-{i}-{mode}"
                    times[(name, mode)].append(_reproduce(src, out, cache, protocol, ahead))
                    results.setdefault(name, []).append(_results(out))
                    shutil.rmtree(out)
                    t = times[(name, mode)][-1]
                    print(f"{name}, {mode}: {t['wall']:.1f} s (study {t['study']:.1f} s)")
                shutil.rmtree(cache)
    for name, runs in results.items():  # every run of a source: cold, warm, each round
        for files in runs[1:]:
            if files != runs[0]:
                differ = sorted(n for n in files | runs[0] if files.get(n) != runs[0].get(n))
                raise SystemExit(f"{name} wrote other results from run to run: {', '.join(differ)}")
    first = next(iter(results.values()))[0]
    across = sorted(  # the files on which the sources differ (a change that moved the bits)
        {n for runs in results.values() for n in runs[0] | first if runs[0].get(n) != first.get(n)}
    )
    rows = []
    for (name, mode), runs in times.items():
        wall = statistics.median(t["wall"] for t in runs)
        study = statistics.median(t["study"] for t in runs)
        rest = statistics.median(t["wall"] - t["study"] for t in runs)
        cpu = statistics.median(t["cpu"] for t in runs)
        walls = ", ".join(f"{t['wall']:.1f}" for t in runs)
        rows.append(
            {
                "source": name,
                "mode": mode,
                "wall": wall,
                "study": study,
                "rest": rest,
                "cpu": cpu,
                "walls": walls,
            }
        )
    n = cores()
    headers = [
        "source",
        "XLA cache",
        "median wall s",
        "study s",
        "rest s",
        "CPU s",
        f"CPU s / {n} cores",
        "walls s",
    ]
    table = md_table(
        headers,
        [
            [
                r["source"],
                r["mode"],
                f"{r['wall']:.1f}",
                f"{r['study']:.1f}",
                f"{r['rest']:.1f}",
                f"{r['cpu']:.1f}",
                f"{r['cpu'] / n:.1f}",
                r["walls"],
            ]
            for r in rows
        ],
    )
    print()
    print(table)
    same = ", ".join(sorted(first))
    if across:
        agree = (
            f"Each source wrote the same {same} in every run; the sources' {', '.join(across)} "
            "differ (the compared change moved some results' bits)."
        )
    else:
        agree = f"The sources wrote the same {same} byte for byte."
    print(f"\n{agree}")
    if args.write:
        command = (
            "python benchmarks/reproduce_time.py"
            + (f" --baseline {args.baseline}" if args.baseline else "")
            + (f" --baseline-packages {packages}" if packages else "")
            + f" --rounds {args.rounds} --experiments {args.experiments} "
            f"--episodes {args.episodes}"
            + (f" --algos {args.algos}" if args.algos else "")
            + " --write"
        )
        body = "\n".join(
            [
                "## The whole reproduce: a first run with an empty XLA cache, then warm",
                "",
                f"`{command}`: `gridnav reproduce` (the paper's study, figures and report) as "
                "a fresh process, first with an empty XLA cache, then with the cache it filled; "
                f"median of {args.rounds} rounds, the sources alternated. `study s` is the "
                "study's own wall (training, evaluation, result files; `manifest.json`), `rest "
                "s` the remainder (start-up, animations, summary, figures, report), `CPU s` "
                "the user and system seconds of the whole process tree (the figure worker "
                f"included), and `CPU s / {n} cores` the shortest wall any schedule of that "
                "work could reach on this machine. " + agree,
                "",
                table,
                "",
                f"{machine_line()}. {versions_line()}.",
            ]
        )
        update_section(_HERE.parent / "BENCHMARKS.md", "reproduce-time", body)
    return rows


if __name__ == "__main__":
    main()
