"""The explorers of notebooks 04 and 07 draw and redraw their figures in JupyterLab 4 (and in
Notebook 7, the notebook package's page on the same server, where it is installed), in a
real browser: JupyterLab from this environment on a free local port, headless Chromium driven by
Playwright (Debian's chromium, no browser download), Run All, one control moved.

Every wait is for a condition in the page (a kernel idle, every cell run, a figure with traces,
its data changed), with timeouts of minutes: nothing depends on the machine's speed. Skipped only
where Chromium or playwright is missing outside CI; in CI (.ci/run installs both) it runs.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import nbformat
import pytest

from workbench.report import NOTEBOOK_DIR

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]
MINUTES = 60_000  # Playwright's timeouts are in milliseconds
START_S = 300     # JupyterLab's start-up, on a busy machine
# small parameters: the explorers themselves are what is tested (papermill's parameter injection,
# as `workbench report` and plain papermill do it)
PARAMETERS = {
    "04_optimal_operation": {"INTERACTIVE": True, "T_START": 780, "T_END": 1180},
    "07_preview": {"INTERACTIVE": True, "T_START": 780, "T_END": 1180, "HORIZONS": [0, 10], "HORIZONS_M": [1000],
                   "COMPARE_HORIZON_S": 10.0},
}


def _chromium() -> str | None:
    return os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def browser():
    chromium = _chromium()
    in_ci = bool(os.environ.get("CI"))
    if chromium is None:
        if in_ci:
            pytest.fail("CI: no Chromium found (.ci/run installs Debian's 'chromium'); this test must run in CI")
        pytest.skip("no Chromium on this machine (apt-get install chromium, or set CHROMIUM); CI runs this test")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        if in_ci:
            pytest.fail("CI: the Python package playwright is missing (it is in the 'test' extra)")
        pytest.skip("the Python package playwright is missing (pip install -e '.[test]')")
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_FLAGS)
        yield b
        b.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """JupyterLab on a copy of the two notebooks, with INTERACTIVE on; its own settings, workspaces
    and runtime folders (nothing of the user's is read or written); yields (base URL, token, folder)."""
    from papermill.iorw import load_notebook_node
    from papermill.parameterize import parameterize_notebook

    root = tmp_path_factory.mktemp("lab")
    work = root / "notebooks"
    work.mkdir()
    for name, params in PARAMETERS.items():
        nb = load_notebook_node(str(NOTEBOOK_DIR / f"{name}.ipynb"))
        nbformat.write(parameterize_notebook(nb, params), str(work / f"{name}.ipynb"))
    plain = nbformat.v4.new_notebook(metadata={"kernelspec": {"name": "python3", "display_name": "Python 3",
                                                              "language": "python"}})
    plain.cells = [nbformat.v4.new_code_cell("1 + 1")]
    nbformat.write(plain, str(work / f"{PLAIN}.ipynb"))
    for sub in ("settings", "workspaces", "runtime", "config"):
        (root / sub).mkdir()
    port, token = _free_port(), "workbench-browser-test"
    env = dict(os.environ, JUPYTER_RUNTIME_DIR=str(root / "runtime"), JUPYTER_CONFIG_DIR=str(root / "config"),
               NUMBA_NUM_THREADS="1", WORKBENCH_PROGRESS="0")
    args = [sys.executable, "-m", "jupyterlab", "--no-browser", "--ServerApp.ip=127.0.0.1", f"--ServerApp.port={port}",
            "--ServerApp.port_retries=0", f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={work}",
            "--LabApp.expose_app_in_browser=True", "--JupyterNotebookApp.expose_app_in_browser=True",
            f"--LabApp.user_settings_dir={root / 'settings'}",
            f"--LabApp.workspaces_dir={root / 'workspaces'}", "--LabApp.news_url=None"]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        args.append("--allow-root")
    log = open(root / "lab.log", "w")
    proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=work)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + START_S
        while True:  # the event waited for: the server answers its status API
            if proc.poll() is not None:
                pytest.fail(f"JupyterLab exited with {proc.returncode}:\n{(root / 'lab.log').read_text()[-3000:]}")
            try:
                with urllib.request.urlopen(f"{base}/api/status?token={token}", timeout=10) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"JupyterLab did not answer within {START_S} s:\n{(root / 'lab.log').read_text()[-3000:]}")
            time.sleep(0.5)  # a poll interval, not a pass condition
        yield base, token, work
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()


KERNEL_IDLE = """() => {
    const w = window.jupyterapp && window.jupyterapp.shell.currentWidget;
    const k = w && w.sessionContext && w.sessionContext.session && w.sessionContext.session.kernel;
    return !!(k && k.status === 'idle' && w.content && w.content.widgets.length);
}"""
# every code cell run (an execution count, no cell queued or running) and the kernel idle
ALL_RUN = """() => {
    const w = window.jupyterapp.shell.currentWidget;
    const k = w.sessionContext.session && w.sessionContext.session.kernel;
    const code = w.content.widgets.filter(c => c.model.type === 'code');
    return k && k.status === 'idle' && code.every(c => c.model.executionCount !== null
        && !c.node.querySelector('.jp-InputPrompt').textContent.includes('*'));
}"""
CELL_ERRORS = """() => {
    const w = window.jupyterapp.shell.currentWidget;
    const out = [];
    w.content.widgets.forEach((c, i) => {
        if (c.model.type !== 'code') return;
        for (const o of c.model.outputs.toJSON())
            if (o.output_type === 'error') out.push(`cell ${i}: ${o.ename}: ${o.evalue}`);
    });
    return out;
}"""
# the explorer's cell: the one that starts 'if INTERACTIVE:' (found by its source, so that the
# test does not depend on how the explorer is built)
EXPLORER_CELL = """() => {
    const w = window.jupyterapp.shell.currentWidget;
    const cell = w.content.widgets.find(c => c.model.type === 'code'
        && c.model.sharedModel.getSource().startsWith('if INTERACTIVE:'));
    return cell ? cell.node : null;
}"""
# the explorer's figure as drawn: its traces (plotly's gd.data and the SVG traces) and their data
FIGURE = f"""() => {{
    const cell = ({EXPLORER_CELL})();
    const gd = cell && cell.querySelector('.jp-OutputArea .js-plotly-plot');
    if (!gd || !gd.data) return null;
    // plotly keeps the arrays as it received them: lists, or numpy's base64 typed arrays
    return {{traces: gd.data.length, drawn: gd.querySelectorAll('.scatterlayer .trace').length,
            data: JSON.stringify(gd.data.map(t => [t.x === undefined ? null : t.x, t.y === undefined ? null : t.y]))}};
}}"""


def _arrays(figure) -> list[list]:
    """[[x, y], ...] of a FIGURE's traces as lists (plotly's base64 typed arrays decoded)."""
    import base64

    import numpy as np

    def decode(v):
        if isinstance(v, dict) and "bdata" in v:
            return np.frombuffer(base64.b64decode(v["bdata"]), dtype=v["dtype"]).tolist()
        return v

    return [[decode(x), decode(y)] for x, y in json.loads(figure["data"])]


def _console_error(message) -> str:
    """A console error as text, with the address it came from (a failed resource names none in its text)."""
    url = (message.location or {}).get("url", "")
    return f"console {message.type}: {message.text[:500]}" + (f" ({url.split('?')[0]})" if url else "")


#: the page of a notebook in each interface the explorers are used in. Notebook 7 (the classic
#: interface's successor, the ``notebook`` package) is not a dependency: with Notebook 7.7.0 beside
#: JupyterLab 4.7.0 every page, an empty notebook's too, throws "Cannot read properties of undefined
#: (reading 'schema')" and the server answers 403 for the interfaces' own icon fonts ("not in root
#: static directory"); installed, it is tested here (measured 2026-12-20: both explorers draw and
#: redraw in it), its own errors left out (a plain notebook's, and failed font loads).
FRONTENDS = {"jupyterlab": "/lab/workspaces/test-{name}/tree/{name}.ipynb", "notebook7": "/notebooks/{name}.ipynb"}
FRONTEND_PARAMS = [pytest.param("jupyterlab"),
                   pytest.param("notebook7", marks=pytest.mark.skipif(
                       importlib.util.find_spec("notebook") is None, reason="the notebook package (Notebook 7) is not installed"))]


def _interface_font(problem: str) -> bool:
    """A failed load of one of the interface's own static fonts (see FRONTENDS)."""
    return "Failed to load resource" in problem and "/static/" in problem and problem.rstrip(")").endswith((".woff2", ".woff"))
PLAIN = "plain"  # a notebook of one cell, '1 + 1': what the interface itself logs, without the workbench
_OWN_ERRORS: dict[str, list[str]] = {}


def _interface_errors(browser, lab, frontend) -> list[str]:
    """The console errors and uncaught exceptions that ``frontend`` gives on a plain notebook run
    whole (Notebook 7.7 with JupyterLab 4.7 throws "Cannot read properties of undefined (reading
    'schema')" on every page): not the explorers', so not counted against them."""
    if frontend not in _OWN_ERRORS:
        base, token, _ = lab
        context = browser.new_context()
        page = context.new_page()
        seen: list[str] = []
        page.on("console", lambda m: seen.append(_console_error(m)) if m.type == "error" else None)
        page.on("pageerror", lambda e: seen.append(f"uncaught exception: {e}"))
        try:
            page.goto(base + FRONTENDS[frontend].format(name=PLAIN) + f"?token={token}", timeout=5 * MINUTES)
            page.wait_for_function(KERNEL_IDLE, timeout=10 * MINUTES, polling=500)
            page.evaluate("() => window.jupyterapp.commands.execute('notebook:run-all-cells')")
            page.wait_for_function(ALL_RUN, timeout=10 * MINUTES, polling=1000)
        finally:
            context.close()
        _OWN_ERRORS[frontend] = seen
    return _OWN_ERRORS[frontend]


def _run_explorer(browser, lab, name, move, frontend="jupyterlab"):
    """Open ``name`` in ``frontend`` (FRONTENDS), Run All, wait for the explorer's figure;
    ``move(page)`` moves a control; returns the figure before and after, the cells' errors and the
    console's errors (those the interface gives on a plain notebook too left out)."""
    own = _interface_errors(browser, lab, frontend)
    base, token, _ = lab
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    page = context.new_page()
    problems: list[str] = []
    page.on("console", lambda m: problems.append(_console_error(m)) if m.type == "error" else None)
    page.on("pageerror", lambda e: problems.append(f"uncaught exception: {e}"))
    step = "opening the notebook"
    try:
        page.goto(base + FRONTENDS[frontend].format(name=name) + f"?token={token}", timeout=5 * MINUTES)
        step = "waiting for the notebook's kernel"
        page.wait_for_function(KERNEL_IDLE, timeout=10 * MINUTES, polling=500)
        step = "running all cells"
        page.evaluate("() => window.jupyterapp.commands.execute('notebook:run-all-cells')")
        page.wait_for_function(ALL_RUN, timeout=20 * MINUTES, polling=1000)
        errors = page.evaluate(CELL_ERRORS)
        assert not errors, f"{name}: cells failed: {errors}"
        step = "waiting for the explorer's figure"
        handle = page.wait_for_function(f"() => {{ const f = ({FIGURE})(); return f && f.traces > 0 && f.drawn > 0 && f; }}",
                                        timeout=10 * MINUTES, polling=500)
        before = handle.json_value()
        step = "moving a control and waiting for the figure to change"
        move(page)
        handle = page.wait_for_function(
            f"(old) => {{ const f = ({FIGURE})(); return f && f.traces > 0 && f.drawn > 0 && f.data !== old && f; }}",
            arg=before["data"], timeout=10 * MINUTES, polling=500)
        after = handle.json_value()
        page.wait_for_function(KERNEL_IDLE, timeout=10 * MINUTES, polling=500)
        errors = page.evaluate(CELL_ERRORS)
        return before, after, errors, [p for p in problems if p not in own and not _interface_font(p)]
    except Exception as e:
        shot = Path(lab[2]).parent / f"{name}-{frontend}-failed.png"
        page.screenshot(path=str(shot), full_page=True)
        raise AssertionError(f"{name} in {frontend}: {step}: {type(e).__name__}: {str(e).splitlines()[0]} (screenshot {shot}; "
                             f"console: {problems[:5]})") from None
    finally:
        context.close()


def _explorer(page):
    return page.locator(".jp-Notebook .jp-CodeCell", has_text="if INTERACTIVE:").last


def _choose_cycle(page):
    _explorer(page).locator(".jp-OutputArea select").first.select_option("UDDS")


def _choose_noisy_preview(page):
    _explorer(page).locator(".jp-OutputArea .widget-toggle-button", has_text="noisy").click()


@pytest.mark.parametrize("frontend", FRONTEND_PARAMS)
def test_the_optimum_explorer_draws_and_redraws_its_figure(browser, lab, frontend):
    before, after, errors, problems = _run_explorer(browser, lab, "04_optimal_operation", _choose_cycle, frontend)
    # the figure of Fig. 6-1: speed, torques, gear, SoC, modes, drawn before the control moves ...
    assert before["traces"] >= 5 and before["drawn"] >= 5
    # ... and the optimum of the other cycle drawn after it (another speed trace, other data)
    assert after["traces"] >= 5 and after["data"] != before["data"]
    speed_before, speed_after = (_arrays(f)[0][1] for f in (before, after))
    assert len(speed_after) != len(speed_before)  # UDDS (1369 s) against the NEDC (1180 s)
    assert not errors and not problems, errors + problems


@pytest.mark.parametrize("frontend", FRONTEND_PARAMS)
def test_the_preview_explorer_draws_and_redraws_its_figure(browser, lab, frontend):
    before, after, errors, problems = _run_explorer(browser, lab, "07_preview", _choose_noisy_preview, frontend)
    # the DP's SoC and the predictive controller's; with a noisy preview the controller's changes
    assert before["traces"] == 2 and after["traces"] == 2
    dp_before, ctrl_before = _arrays(before)
    dp_after, ctrl_after = _arrays(after)
    assert dp_after == dp_before and ctrl_after != ctrl_before
    assert not errors and not problems, errors + problems
