"""The report page in a real headless browser (Chromium): every image loads, nothing is wider
than a 1280 px window, and a screenshot lands in the run folder. Skipped, saying so, where no
Chromium is installed (``.ci/run`` installs Debian's when it can)."""

from __future__ import annotations

import pytest
from fake_run import write_fake_run

from gridnav.analysis import report
from gridnav.analysis.browser import check_page, find_chromium

pytestmark = pytest.mark.skipif(find_chromium() is None, reason="no Chromium on this machine")


def test_every_image_loads_and_nothing_overflows_at_1280_px(tmp_path):
    run_dir = write_fake_run(tmp_path / "run", experiments=3, episodes=20)
    report.build_report(run_dir)
    result = check_page(run_dir, width=1280)
    assert result["images"] >= 8 and result["broken"] == 0, result
    assert result["scroll_width"] <= 1280 and not result["too_wide"], result
    shot = run_dir / "report-screenshot.png"
    assert result["screenshot"] == str(shot)
    assert shot.read_bytes().startswith(b"\x89PNG")


def test_a_relative_run_folder_works(tmp_path, monkeypatch):
    run_dir = write_fake_run(tmp_path / "run", experiments=2, episodes=5)
    report.build_report(run_dir)
    monkeypatch.chdir(tmp_path)
    assert check_page("run")["broken"] == 0


def test_a_broken_image_is_reported(tmp_path):
    run_dir = write_fake_run(tmp_path / "run", experiments=2, episodes=5)
    report.build_report(run_dir)
    page = run_dir / "report.html"
    text = page.read_text()
    start = text.index('src="data:image/png;base64,') + len('src="data:image/png;base64,')
    page.write_text(text[:start] + "bm90IGEgcG5n" + text[text.index('"', start) :])
    assert check_page(run_dir)["broken"] == 1
