"""Open every page of a report in headless Chromium, as a reader would, and check it.

    python tools/check_report_in_browser.py reports [--screenshots DIR]
    python tools/check_report_in_browser.py some/folder/04_optimal_operation.html

The report folder (or the folder of the one page given) is served on localhost; each page is
loaded with the network otherwise closed. A page fails if the browser logs a console error or an
uncaught exception, if any request fails or goes to another host (the reports must work offline),
if a plotly figure is not drawn (within ``--timeout`` seconds: the check waits for the figures,
it does not guess how long they take) or says that its page has no plotly.js, or if the page is
wider than the window (a table that runs off the page). Screenshots of the top of every page
(JPEG) go to ``--screenshots``. Exits 1 naming every failure.

Needs the Python package playwright (``pip install playwright``; no browser download: it drives
the system's Chromium, ``/usr/bin/chromium`` or ``$CHROMIUM``). tests/test_report_in_browser.py runs
it on a small report and on a page copied alone (CI installs Chromium); run it on a full report
before a release and after changing the report's HTML.
"""

from __future__ import annotations

import argparse
import functools
import http.server
import os
import shutil
import sys
import threading
from pathlib import Path

WIDTH, HEIGHT = 1280, 900


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


def serve(folder: Path):
    handler = functools.partial(_QuietHandler, directory=str(folder))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


# every figure drawn (plotly's SVG in it) or given up on (the page has no plotly.js: the figure's
# own script says so in its place, workbench.viz.plots.figure_html)
SETTLED = """() => Array.from(document.querySelectorAll('.plotly-graph-div'))
    .every(d => d.querySelector('.main-svg') || d.classList.contains('workbench-no-plotly'))"""


def check_page(page, url: str, host: str, timeout_s: float = 300) -> tuple[list[str], dict]:
    problems: list[str] = []
    page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
    page.on("pageerror", lambda e: problems.append(f"uncaught exception: {e}"))
    page.on("requestfailed", lambda r: problems.append(f"request failed: {r.url} ({r.failure})"))
    page.on("request", lambda r: None if r.url.startswith(("data:", "blob:", "about:")) or f"//{host}/" in r.url
            else problems.append(f"request to another host: {r.url}"))
    page.goto(url, wait_until="load", timeout=timeout_s * 1000)
    try:  # plotly draws after load: wait for it, however long this machine takes
        page.wait_for_function(SETTLED, timeout=timeout_s * 1000, polling=250)
    except Exception:  # noqa: BLE001 - a figure that never draws is reported below
        pass
    facts = page.evaluate("""() => ({
        figures: document.querySelectorAll('.plotly-graph-div').length,
        drawn: Array.from(document.querySelectorAll('.plotly-graph-div')).filter(d => d.querySelector('.main-svg')).length,
        no_plotly: document.querySelectorAll('.workbench-no-plotly').length,
        width: document.documentElement.scrollWidth,
        title: document.title,
        tracebacks: document.querySelectorAll('.output_error, .jp-RenderedText[data-mime-type="application/vnd.jupyter.stderr"]').length,
        wide: Array.from(document.querySelectorAll('table, pre, .plotly-graph-div'))
                   .filter(e => e.getBoundingClientRect().right > window.innerWidth + 1)
                   .map(e => e.tagName + ' ' + Math.round(e.getBoundingClientRect().width) + ' px').slice(0, 3),
    })""")
    if facts["figures"] and facts["drawn"] < facts["figures"]:
        problems.append(f"{facts['figures'] - facts['drawn']} of {facts['figures']} plotly figures not drawn")
    if facts["no_plotly"]:
        problems.append(f"{facts['no_plotly']} figures say that the page has no plotly.js")
    if facts["width"] > WIDTH + 1 or facts["wide"]:
        problems.append(f"wider than the {WIDTH} px window (page {facts['width']} px): {facts['wide']}")
    return problems, facts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("report", type=Path, help="a report folder (with index.html), or one page of it")
    ap.add_argument("--screenshots", type=Path, help="write a screenshot of every page here")
    ap.add_argument("--figures", type=int, default=0, help="with --screenshots: also the first N figures of every page")
    ap.add_argument("--timeout", type=float, default=300, help="seconds a page may take to draw its figures (default 300)")
    a = ap.parse_args(argv)
    if a.report.is_file():
        pages, a.report = [a.report.name], a.report.parent
    elif not (a.report / "index.html").is_file():
        print(f"{a.report}: no index.html (run 'workbench report --out {a.report}' first)", file=sys.stderr)
        return 2
    else:
        pages = ["index.html"] + sorted(str(p.relative_to(a.report)) for p in a.report.glob("*/*.html"))
    chromium = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    if not chromium:
        print("no Chromium found: install Debian's 'chromium' or set CHROMIUM", file=sys.stderr)
        return 2
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("needs the Python package playwright: pip install playwright", file=sys.stderr)
        return 2
    server = serve(a.report.resolve())
    host = f"127.0.0.1:{server.server_address[1]}"
    if a.screenshots:
        a.screenshots.mkdir(parents=True, exist_ok=True)
    failures = 0
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=[
            "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
            "--disable-component-update", "--disable-sync"])
        for rel in pages:
            context = browser.new_context(viewport={"width": WIDTH, "height": HEIGHT})
            page = context.new_page()
            problems, facts = check_page(page, f"http://{host}/{rel}", host, a.timeout)
            if a.screenshots:
                stem = rel.replace("/", "__").removesuffix(".html")
                page.screenshot(path=str(a.screenshots / f"{stem}.jpg"), type="jpeg", quality=80)
                for k, figure in enumerate(page.query_selector_all(".plotly-graph-div")[: a.figures], start=1):
                    figure.scroll_into_view_if_needed()
                    figure.screenshot(path=str(a.screenshots / f"{stem}__figure{k}.jpg"), type="jpeg", quality=80)
            size_kb = (a.report / rel).stat().st_size / 1024
            state = "ok" if not problems else "FAILED"
            print(f"{state:6s} {rel}: {facts['figures']} figures drawn {facts['drawn']}, {size_kb:,.0f} kB, "
                  f"width {facts['width']} px")
            for p in problems:
                print(f"       {p}")
            failures += bool(problems)
            context.close()
        browser.close()
    server.shutdown()
    print(f"{len(pages) - failures} of {len(pages)} pages ok")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
