"""The report page in a real headless browser: ``python -m gridnav.analysis.browser RUN_DIR``.

Chromium loads a copy of ``report.html`` with a small script added that, once the page has
loaded, counts the images and those that did not load, and lists the elements wider than the
window (1280 px by default); the report itself stays script-free. A screenshot of the report as
it is goes to ``RUN_DIR/report-screenshot.png``. Needs a Chromium (Debian's ``chromium``);
``find_chromium`` says where it is.
"""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "chrome")
WIDTH = 1280

_PROBE = """<script>
window.addEventListener("load", function () {
  var width = document.documentElement.clientWidth;
  var images = Array.prototype.slice.call(document.images);
  var broken = images.filter(function (i) { return !(i.complete && i.naturalWidth > 0); });
  var wide = Array.prototype.slice.call(document.querySelectorAll("body *")).filter(
    function (e) { var r = e.getBoundingClientRect(); return r.width > 0 && r.right > width + 1; }
  ).map(function (e) { return e.tagName.toLowerCase() + (e.id ? "#" + e.id : ""); });
  document.body.setAttribute("data-gridnav-check", JSON.stringify({
    images: images.length, broken: broken.length, width: width,
    scroll_width: document.documentElement.scrollWidth, too_wide: wide.slice(0, 10)
  }));
});
</script>"""


def find_chromium() -> str | None:
    """The path of a Chromium-like browser on this machine, or None."""
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


def _chromium(browser: str, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars"]
    return subprocess.run(
        [browser, *flags, *args], capture_output=True, text=True, timeout=timeout, check=False
    )


def check_page(run_dir, width: int = WIDTH, browser: str | None = None) -> dict:
    """Load ``RUN_DIR/report.html`` in headless Chromium at ``width`` px; returns
    ``{"images", "broken", "width", "scroll_width", "too_wide", "screenshot"}``."""
    run_dir = Path(run_dir).resolve()  # file URIs need absolute paths
    page = run_dir / "report.html"
    if not page.is_file():
        raise ValueError(f"run_dir: {page} is missing; build the report first (gridnav report)")
    browser = browser or find_chromium()
    if browser is None:
        raise ValueError("browser: no Chromium found (Debian: apt-get install chromium)")
    text = page.read_text(encoding="utf-8")
    with tempfile.TemporaryDirectory() as tmp:
        probe = Path(tmp) / "probe.html"
        probe.write_text(text.replace("</body>", _PROBE + "</body>", 1), encoding="utf-8")
        done = _chromium(
            browser,
            f"--window-size={width},900",
            "--virtual-time-budget=10000",
            "--dump-dom",
            probe.as_uri(),
        )
    found = re.search(r'data-gridnav-check="([^"]*)"', done.stdout)
    if found is None:
        raise RuntimeError(f"browser: the page did not report back ({done.stderr[-300:]})")
    result = json.loads(html.unescape(found.group(1)))
    shot = run_dir / "report-screenshot.png"
    _chromium(browser, f"--window-size={width},2400", f"--screenshot={shot}", page.as_uri())
    result["screenshot"] = str(shot) if shot.is_file() else None
    return result


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m gridnav.analysis.browser RUN_DIR", file=sys.stderr)
        return 2
    try:
        result = check_page(argv[0])
    except (ValueError, RuntimeError, OSError) as e:
        print(f"gridnav: error: {e}", file=sys.stderr)
        return 2
    ok = result["broken"] == 0 and result["scroll_width"] <= result["width"]
    print(
        f"{result['images']} images, {result['broken']} not loaded; page {result['scroll_width']}"
        f" px wide in a {result['width']} px window"
        + (f"; too wide: {', '.join(result['too_wide'])}" if result["too_wide"] else "")
    )
    print(f"screenshot: {result['screenshot']}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
