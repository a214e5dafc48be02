"""The report phase of a run: figures in a second process beside the animations and summary.

    python benchmarks/report_time.py [--run runs/paper] [--repeats 3] [--write]

Times ``gridnav report RUN`` (the CLI's whole post-study phase: animations, summary, figures,
report) as a fresh process on a fresh copy of the run folder, alternating the default (a second
process draws half the figures while this one writes the animations and the summary, where
there are two cores) with ``GRIDNAV_WORKERS=1`` (everything in turn, in one process). Prints
the median of ``--repeats`` walls of each and their ratio, measured in the same run, and checks
that the two wrote the same PNGs byte for byte. ``--run`` defaults to ``runs/paper``, which
``gridnav reproduce`` writes. With ``--write`` the table goes into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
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

MODES = {
    "figures beside (default)": {},
    "all in turn (GRIDNAV_WORKERS=1)": {"GRIDNAV_WORKERS": "1"},
}


def _report(run: Path, folder: Path, extra: dict) -> float:
    """Seconds of one ``gridnav report`` on a fresh copy of ``run`` at ``folder``."""
    shutil.copytree(run, folder)
    env = checkout_env(**extra)
    command = [sys.executable, "-m", "gridnav.cli", "report", str(folder)]
    start = time.perf_counter()
    run_fresh(command, env, f"gridnav report {folder}")
    return time.perf_counter() - start


def _pngs(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((folder / "figures").glob("*.png"))}


def main(argv=None) -> list[list[str]]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", default="runs/paper", help="a finished run folder")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--write", action="store_true", help="update BENCHMARKS.md")
    args = parser.parse_args(argv)
    require_positive(parser, args, ["repeats"])
    run = Path(args.run)
    if not (run / "manifest.json").is_file():
        parser.error(f"--run: {run} is not a finished run folder (run `gridnav reproduce`)")
    walls = {mode: [] for mode in MODES}
    pngs = {}
    with tempfile.TemporaryDirectory(prefix="gridnav-report-time-") as tmp:
        for r in range(args.repeats):  # alternated, so a change of load hits both alike
            for i, (mode, extra) in enumerate(MODES.items()):
                folder = Path(tmp) / f"{r}-{i}"
                walls[mode].append(_report(run, folder, extra))
                pngs[mode] = _pngs(folder)
                shutil.rmtree(folder)
                print(f"{mode}: {walls[mode][-1]:.2f} s", flush=True)
    first, second = (pngs[m] for m in MODES)
    if first != second:
        differ = sorted(n for n in first.keys() | second.keys() if first.get(n) != second.get(n))
        raise SystemExit(f"the two modes drew different figures: {', '.join(differ)}")
    medians = {mode: statistics.median(w) for mode, w in walls.items()}
    base = medians["all in turn (GRIDNAV_WORKERS=1)"]
    rows = [
        [
            mode,
            f"{medians[mode]:.2f}",
            ", ".join(f"{w:.2f}" for w in walls[mode]),
            f"{base / medians[mode]:.2f}x",
        ]
        for mode in MODES
    ]
    table = md_table(["report phase", "median wall (s)", "walls (s)", "speed-up"], rows)
    print()
    print(table)
    print(f"\nPNG figures equal in both modes: {len(first)} of {len(first)}")
    if args.write:
        body = "\n".join(
            [
                "## The report phase: figures drawn beside the animations and the summary",
                "",
                f"`python benchmarks/report_time.py --run {args.run} --repeats {args.repeats} "
                "--write`: wall of `gridnav report` (animations, summary, figures and report, "
                "the XLA cache warm) as a fresh process on a fresh copy of the run folder, the "
                f"two modes alternated, median of {args.repeats}. Both wrote the same "
                f"{len(first)} PNGs byte for byte.",
                "",
                table,
                "",
                f"{machine_line()}. {versions_line()}.",
            ]
        )
        update_section(_HERE.parent / "BENCHMARKS.md", "report-time", body)
    return rows


if __name__ == "__main__":
    main()
