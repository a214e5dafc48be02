"""SIGKILL while a report is written leaves the previous report whole (issue 15, item 6).

"Whole" is checked file by file: each report file is one build's complete file (the old or the
new one, told apart by the timestamp line), every figure the Markdown names exists and is a
complete PNG, and the summary table parses. One kill lands at the one moment that matters most
(figures moved, report not yet), held there by the test hook; five more land at seeded random
moments of an uninterrupted build's duration.
"""

from __future__ import annotations

import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import pytest
from fake_run import write_fake_run

from gridnav.analysis import report, stats

T_OLD = datetime(2024, 1, 2, 3, 4, 5, tzinfo=UTC)
PNG_END = b"IEND\xaeB`\x82"


@pytest.fixture(scope="module")
def old_run(tmp_path_factory):
    run_dir = write_fake_run(tmp_path_factory.mktemp("run") / "run", experiments=3, episodes=20)
    report.build_report(run_dir, now=T_OLD)
    figures = run_dir / "figures"
    (figures / "retired.png").write_bytes(next(figures.glob("*.png")).read_bytes())
    return run_dir


def _command(run_dir: Path) -> list[str]:
    return [sys.executable, "-m", "gridnav.cli", "report", str(run_dir)]


def _env(**extra) -> dict:
    src = str(Path(report.__file__).resolve().parents[3])  # the src above report/__init__.py
    env = {**os.environ, "PYTHONPATH": src, "JAX_PLATFORMS": "cpu", **extra}
    return env


def _whole(run_dir: Path) -> str:
    """Assert the report folder is whole; return which build its report.md came from."""
    md = (run_dir / "report.md").read_text(encoding="utf-8")
    stamp = re.search(r"Report generated (\S+) by gridnav", md)
    assert stamp, "report.md has no timestamp line: cut short"
    html = (run_dir / "report.html").read_text(encoding="utf-8")
    assert html.rstrip().endswith("</html>"), "report.html cut short"
    for name in re.findall(r"\(figures/([^)\s]+\.png)\)", md):
        data = (run_dir / "figures" / name).read_bytes()
        assert data.startswith(b"\x89PNG") and data.endswith(PNG_END), f"figures/{name} not whole"
    rows = stats.read_summary_csv(run_dir / "summary.csv")
    assert rows, "summary.csv is empty"
    for name in ("summary.csv", "comparisons.csv"):
        assert (run_dir / name).read_text(encoding="utf-8").endswith("\n"), f"{name} cut short"
    return stamp.group(1)


def _copy(old_run: Path, tmp_path: Path) -> Path:
    run_dir = tmp_path / "run"
    shutil.copytree(old_run, run_dir)
    return run_dir


@pytest.mark.slow
def test_kill_between_figures_and_report_leaves_the_old_report_whole(old_run, tmp_path):
    run_dir = _copy(old_run, tmp_path)
    hold = tmp_path / "hold"
    hold.mkdir()
    proc = subprocess.Popen(
        _command(run_dir),
        env=_env(GRIDNAV_TEST_HOLD=str(hold)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 120
    while not (hold / "figures-published").exists():
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "the build never reached its figures"
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    proc.stderr.close()
    assert _whole(run_dir) == T_OLD.isoformat(timespec="seconds")  # the report is the old one
    assert (run_dir / "figures" / "retired.png").exists()  # nothing removed before the report
    assert list(run_dir.glob(".report-*")), "the killed build's folder should be left behind"

    # The next build completes the change: new report, retired figure gone, leftovers removed.
    report.build_report(run_dir)
    assert _whole(run_dir) != T_OLD.isoformat(timespec="seconds")
    assert not (run_dir / "figures" / "retired.png").exists()
    assert not list(run_dir.glob(".report-*"))


@pytest.mark.slow
def test_kills_at_random_moments_never_leave_a_broken_report(old_run, tmp_path):
    run_dir = _copy(old_run, tmp_path)
    t0 = time.monotonic()
    subprocess.run(_command(run_dir), env=_env(), check=True, capture_output=True)
    duration = time.monotonic() - t0
    rng = random.Random(15)
    outcomes = []
    for _ in range(5):
        proc = subprocess.Popen(
            _command(run_dir), env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        time.sleep(rng.uniform(0.2, 1.0) * duration)
        proc.send_signal(signal.SIGKILL)
        outcomes.append(proc.wait())
        _whole(run_dir)
    assert -signal.SIGKILL in outcomes, "no kill landed while the build ran"
    report.build_report(run_dir)
    _whole(run_dir)
    assert not list(run_dir.glob(".report-*"))
