"""Mutation smoke test: break one line of the code that matters most and check the tests fail.

For each mutation below, ``src/`` is copied to a temporary folder, one line of the copy is
replaced (the old text must occur exactly once in all of ``src/gridnav``, so a file moved or a
line reworded makes the script fail loudly instead of testing nothing), and the test files
that guard that line run against the copy (``PYTHONPATH`` first, so ``import gridnav`` and
every ``python -m gridnav`` a test starts load the mutant). First the same tests run against
an unmutated copy: a mutant only counts as caught when the tests pass without it.

    python benchmarks/mutation_smoke.py            # every mutation, a table at the end
    python benchmarks/mutation_smoke.py --only shaping --no-baseline

Exits 1 if a mutant survives (or a baseline fails, or a mutation's line is not found).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
TIMEOUT_S = 1800


@dataclass(frozen=True)
class Mutation:
    name: str
    old: str  # the exact text of the line's code, found once in src/gridnav
    new: str
    tests: tuple[str, ...]  # pytest arguments: files, then options such as -k


MUTATIONS = (
    Mutation(
        "the env step's collision count",
        'info = {"collided": blocked, "reached_goal": reached, "position": pos}',
        'info = {"collided": blocked & (t > 1), "reached_goal": reached, "position": pos}',
        ("tests/test_env.py",),
    ),
    Mutation(
        "the shaping term",
        "return params.shaping * (params.gamma * phi_new - phi_old)",
        "return params.shaping * (phi_new - phi_old)",
        ("tests/test_exact.py", "-k", "hand_solved or shortest_path_optimal"),
    ),
    Mutation(
        "the checkpoint resume offset",
        "state, iterations = load_state(checkpoint, state, meta)",
        "state, iterations = load_state(checkpoint, state, meta)[0], 0",
        ("tests/test_determinism.py", "-k", "resumes"),
    ),
    Mutation(
        "the report's collision total",
        "train = result.collisions.sum(1)",
        "train = result.collisions[:, 1:].sum(1)",
        # (not the whole file: its provenance tests need the package inside this checkout)
        ("tests/test_study.py", "-k", "episodes_sum or evaluation_parquet"),
    ),
    Mutation(
        "the bootstrap CI",
        "confidence_level=CONFIDENCE,",
        "confidence_level=0.9,",
        ("tests/test_stats.py",),
    ),
    Mutation(
        "the map parser",
        "rows = np.array([list(line) for line in reversed(lines)])  # row 0 = y 0",
        "rows = np.array([list(line) for line in lines])  # row 0 = y 0",
        ("tests/test_maps.py",),
    ),
)


def copy_src(dest: Path) -> Path:
    """``src/`` copied into ``dest``, without bytecode; returns the copy's ``src``."""
    target = dest / "src"
    shutil.copytree(SRC, target, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    return target


def apply(mutation: Mutation, src: Path) -> Path:
    """Replace ``mutation.old`` by ``mutation.new`` in the one file of ``src/gridnav`` holding it;
    that file, relative to ``src``. A ValueError unless the text occurs exactly once."""
    hits = []
    for path in sorted((src / "gridnav").rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        hits += [path] * text.count(mutation.old)
    if len(hits) != 1:
        where = ", ".join(str(p.relative_to(src)) for p in hits) or "no file"
        raise ValueError(
            f"{mutation.name}: {mutation.old!r} occurs {len(hits)} times in src/gridnav "
            f"({where}); allowed exactly once (update the mutation to the code's new text)"
        )
    path = hits[0]
    path.write_text(path.read_text(encoding="utf-8").replace(mutation.old, mutation.new))
    return path.relative_to(src)


def run_tests(tests: tuple[str, ...], src: Path) -> tuple[bool, str, float]:
    """``(passed, pytest's summary line, seconds)`` of ``tests`` run against ``src``."""
    env = {**os.environ, "PYTHONPATH": str(src)}
    probe = subprocess.run(
        [sys.executable, "-c", "import gridnav; print(gridnav.__file__)"],
        env=env,
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    if not probe.stdout.strip().startswith(str(src)):
        raise RuntimeError(f"gridnav loads from {probe.stdout.strip()!r}, not the copy {src}")
    command = [sys.executable, "-m", "pytest", "-x", "-p", "no:cacheprovider", *tests]
    t0 = time.perf_counter()
    try:
        done = subprocess.run(
            command, env=env, cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT_S
        )
    except subprocess.TimeoutExpired:
        return False, f"timed out after {TIMEOUT_S} s", time.perf_counter() - t0
    lines = [line for line in done.stdout.splitlines() if line.strip()]
    counts = next((s for s in reversed(lines) if re.search(r"\d+ (passed|failed|error)", s)), "")
    first = next((s.split(" - ")[0] for s in lines if s.startswith(("FAILED ", "ERROR "))), "")
    summary = "; ".join(x.strip("= ") for x in (counts, first) if x)
    return done.returncode == 0, summary or done.stderr.strip()[-200:], time.perf_counter() - t0


def table(rows: list[tuple[str, ...]]) -> str:
    head = ("mutation", "file", "tests run", "caught")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    out = [" | ".join(h.ljust(w) for h, w in zip(head, widths, strict=True))]
    out.append("-|-".join("-" * w for w in widths))
    out += [" | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", action="append", help="run the mutations whose name has this")
    parser.add_argument(
        "--no-baseline", action="store_true", help="skip the unmutated run of each test set"
    )
    args = parser.parse_args(argv)
    chosen = [m for m in MUTATIONS if not args.only or any(s in m.name for s in args.only)]
    if not chosen:
        parser.error(f"--only: no mutation matches {args.only}")
    rows, bad = [], 0
    with tempfile.TemporaryDirectory(prefix="gridnav-mutation-") as tmp:
        clean = copy_src(Path(tmp) / "clean")
        baseline = {}
        for m in chosen:
            if args.no_baseline or m.tests in baseline:
                continue
            baseline[m.tests] = run_tests(m.tests, clean)
            ok, summary, s = baseline[m.tests]
            print(f"baseline {' '.join(m.tests)}: {summary} ({s:.0f} s)", flush=True)
        for i, m in enumerate(chosen):
            tests = " ".join(m.tests)
            src = copy_src(Path(tmp) / f"mutant-{i}")
            try:
                where = str(apply(m, src))
            except ValueError as e:
                print(f"error: {e}", file=sys.stderr)
                rows.append((m.name, "(line not found)", tests, "no"))
                bad += 1
                continue
            if not args.no_baseline and not baseline[m.tests][0]:
                failed = baseline[m.tests][1]
                rows.append((m.name, where, tests, f"no (the tests fail unmutated: {failed})"))
                bad += 1
                continue
            passed, summary, s = run_tests(m.tests, src)
            print(f"{m.name}: {summary} ({s:.0f} s)", flush=True)
            caught = "no" if passed else "yes"
            bad += passed
            rows.append((m.name, where, f"{tests} ({summary})", caught))
            shutil.rmtree(src.parent)
    print()
    print(table(rows))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
