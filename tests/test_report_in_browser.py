"""Report pages in a real browser (tools/check_report_in_browser.py, headless Chromium): a small
report draws every figure offline, a page copied alone into an empty folder still draws (plotly.js
is inline in every page), and a page without plotly.js says so in each figure's place.

Skipped only where Chromium or playwright is missing outside CI; in CI (.ci/run installs both) it
runs. The tool waits for the figures to draw (minutes at most), it does not sleep a fixed time.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from workbench.report import run_report

TOOL = Path(__file__).resolve().parent.parent / "tools" / "check_report_in_browser.py"


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    chromium = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    try:
        import playwright  # noqa: F401
    except ImportError:
        chromium = chromium if os.environ.get("CI") else None
        if os.environ.get("CI"):
            pytest.fail("CI: the Python package playwright is missing (it is in the 'test' extra)")
    if chromium is None:
        if os.environ.get("CI"):
            pytest.fail("CI: no Chromium found (.ci/run installs Debian's 'chromium'); this test must run in CI")
        pytest.skip("no Chromium or no playwright on this machine (apt-get install chromium; pip install -e '.[test]')")
    out = tmp_path_factory.mktemp("report")
    (status,) = run_report({"T_END": 120}, {}, ["01_required_torques"], out, progress=lambda line: None)
    assert status["ok"], status["error"]
    return out, out / status["run"]


def _check(target: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(TOOL), str(target), "--timeout", "600"], capture_output=True, text=True,
                          timeout=1800)


def test_a_small_report_draws_every_figure_offline_in_chromium(report):
    out = _check(report[0])
    assert out.returncode == 0, out.stdout + out.stderr
    assert "2 of 2 pages ok" in out.stdout and re.search(r"01_required_torques\.html: [1-9]\d* figures drawn [1-9]", out.stdout)


def test_a_page_copied_alone_into_an_empty_folder_draws_its_figures(report, tmp_path):
    page = tmp_path / "01_required_torques.html"
    shutil.copy(report[1] / "01_required_torques.html", page)
    assert sorted(p.name for p in tmp_path.iterdir()) == [page.name]  # nothing beside it
    out = _check(page)
    assert out.returncode == 0, out.stdout + out.stderr
    figures, drawn = map(int, re.search(r"(\d+) figures drawn (\d+)", out.stdout).groups())
    assert figures >= 3 and drawn == figures
    # plotly.js is in the page itself, once; the cost: about 4.8 MB a page with figures
    text = page.read_text()
    assert text.count("* plotly.js v") == 1 and page.stat().st_size > 4_000_000


def test_a_page_without_its_plotly_js_says_so_in_every_figures_place(report, tmp_path):
    text = (report[1] / "01_required_torques.html").read_text()
    start = text.index('<script type="text/javascript">/**\n* plotly.js v')
    end = text.index("</script>", start) + len("</script>")
    page = tmp_path / "stripped.html"
    page.write_text(text[:start] + text[end:])
    out = _check(page)
    assert out.returncode == 1
    figures = int(re.search(r"(\d+) figures drawn 0", out.stdout).group(1))
    assert f"{figures} figures say that the page has no plotly.js" in out.stdout
    assert "console error" not in out.stdout and "uncaught exception" not in out.stdout  # a message, not a script error
