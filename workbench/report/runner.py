"""Batch reports: the notebooks executed by papermill into ``reports/<run>/``.

Each run gets the executed notebooks, a self-contained HTML rendering of each (plotly.js inline
in every page with figures, so that a page works offline and alone), ``parameters.json``,
``results.json`` (what every notebook recorded in its last cell) and ``status.json``;
``reports/index.html`` lists the runs with their headline numbers and their notebooks by title.
A grid of parameters expands into one run per combination. A failing notebook stops its own run,
with a message naming the notebook and the cell; the other runs go on (on Dask every notebook is
a task of its own, run in parallel: a failure marks its run failed, the run's other notebooks
finish). Plain papermill checks a shipped notebook's parameters as the report does, in the cell
after them (``check_parameters``).
"""

from __future__ import annotations

import glob
import html
import itertools
import json
import math
import os
import re
import time
from pathlib import Path

from ..files import write_atomically, write_text_atomically
from ..progress import bar, say as say_line
from ..shipped import NOTEBOOK_DIR
NOTEBOOKS = ["01_required_torques", "02_component_maps", "03_dynamic_programming", "04_optimal_operation", "05_sensitivity",
             "06_strategies", "07_preview", "08_design_study", "09_topologies", "10_plugin", "11_learning"]
RESULTS_PARAMETER = "RESULTS_PATH"


def record(results: dict, path: str | None = None):
    """The last cell of every notebook: save the results (JSON) in a batch run and show the
    scalar ones as a short table, rounded; lists and tables stay in the JSON file."""
    from IPython.display import HTML, display

    clean = _clean(results)
    text = json.dumps(clean, indent=1, default=_default, allow_nan=False)
    if path:
        write_text_atomically(path, text)  # never a half-written results file
    display(HTML(summary_table(clean)))   # returns nothing: no dump of the dict under the table


def _fmt(v) -> str:
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return html.escape(str(v))
    if isinstance(v, int):
        return f"{v:,}"
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e5 else f"{v:,.0f}"
    return ""


def summary_table(results: dict) -> str:
    """The scalar entries of a results dict as an HTML table (numbers to four significant digits)."""
    rows = [(k, _fmt(v)) for k, v in results.items() if v is None or isinstance(v, (bool, int, float, str))]
    more = [k for k, v in results.items() if isinstance(v, (dict, list))]
    body = "".join(f"<tr><th style='text-align:left'>{html.escape(k)}</th><td>{v}</td></tr>" for k, v in rows)
    note = f"<p>and in the results file: {html.escape(', '.join(more))}</p>" if more else ""
    return f"<table>{body}</table>{note}"


def _clean(o):
    """NaN (pandas' missing value) becomes null; containers are walked."""
    import math

    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if hasattr(o, "item") and getattr(o, "ndim", 1) == 0:
        return _clean(o.item())
    return o


def _default(o):
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


MAX_RUNS = 1000  # runs of one report: a grid larger than this is a mistake or a job for a cluster


def expand_grid(base: dict, grid: dict, max_runs: int = MAX_RUNS) -> list[dict]:
    """One parameter dict per combination of the grid's values, on top of ``base``."""
    if not grid:
        return [dict(base)]
    for key, values in grid.items():
        if not isinstance(values, (list, tuple)) or not values:
            raise ValueError(f"grid: {key}: {values!r} is not a non-empty list of values (write {key}: [{values!r}] "
                             f"for one value, or put it under 'parameters')")
    keys = list(grid)
    count = math.prod(len(grid[k]) for k in keys)
    if count > max_runs:
        raise ValueError(f"grid: {count:,} combinations of {keys} are more than {max_runs:,} runs")
    return [{**base, **dict(zip(keys, combo))} for combo in itertools.product(*(grid[k] for k in keys))]


def run_name(params: dict, varied: list[str]) -> str:
    if not varied:
        return "default"
    parts = [f"{k}={params[k]}" for k in varied]
    return re.sub(r"[^A-Za-z0-9=._-]+", "_", "__".join(parts))[:120]


def notebook_parameters(path: Path) -> dict:
    import papermill as pm

    return {name: info for name, info in pm.inspect_notebook(str(path)).items()}


class NotebookFailed(Exception):
    pass


_KINDS = {"float": (float, int), "int": (int,), "str": (str,), "bool": (bool,), "list": (list, tuple), "dict": (dict,)}


def check_parameter(notebook: str, name: str, value, declared: str):
    """A parameter's value against the type its notebook declares (``STEP_S: float``,
    ``LEVELS: Optional[int]``): a wrong kind is an error naming notebook, parameter and value,
    before any notebook runs (YAML 1.1 reads 5e-1 as text, for instance)."""
    optional = declared.startswith("Optional[") and declared.endswith("]")
    kind = declared[len("Optional["):-1] if optional else declared
    if kind not in _KINDS or (value is None and optional):
        return
    ok = isinstance(value, _KINDS[kind]) and not (kind in ("float", "int") and isinstance(value, bool))
    if ok and kind == "float" and not math.isfinite(float(value)):
        raise ValueError(f"parameter {name} of {notebook}: {value!r} is not a finite number")
    if not ok:
        hint = ""
        if isinstance(value, str) and kind in ("float", "int"):
            hint = " (YAML reads numbers like 5e-1 as text: write 0.5 or 5.0e-1)"
        raise ValueError(f"parameter {name} of {notebook} is {'an optional ' if optional else 'a '}{kind}, "
                         f"not {value!r} ({type(value).__name__}){hint}")


def _share(x):
    return 0 <= x <= 1


def _positive(x):
    return x > 0


def _non_negative(x):
    return x >= 0


def _methods() -> list[str]:
    """The solver methods a run may name: the registry's (workbench.solvers.registry), third-party ones included."""
    from ..solvers.registry import methods

    return methods()


# what the shipped notebooks' parameters must be, beyond their type: checked for every run before
# the first notebook starts (a report of 50 runs must not fail in run 37 on a value it was given)
VALUE_RULES = {
    "STEP_S": (_positive, "a time step > 0 [s]"),
    "SOC_MIN": (_share, "a SoC in [0, 1]"), "SOC_MAX": (_share, "a SoC in [0, 1]"),
    "SOC_WINDOW": (lambda x: 0 < x <= 0.8, "a SoC window width in (0, 0.8]"),
    "RECUPERATION": (_share, "a share in [0, 1]"), "BUDGET_EUR": (_non_negative, "a budget >= 0 [EUR]"),
    "BATTERY_FACTOR": (_positive, "a number of strings > 0"), "T_START": (_non_negative, "a time >= 0 [s]"),
    "T_END": (_positive, "a time > 0 [s]"), "COMPARE_HORIZON_S": (_non_negative, "a horizon >= 0 [s]"),
    "NOISE_MPS": (_non_negative, "a speed error >= 0 [m/s]"), "HORIZON_M": (_non_negative, "a horizon >= 0 [m]"), "FROM_SOC": (_share, "a SoC in [0, 1]"),
    "FROM_TIME_S": (_non_negative, "a time >= 0 [s]"), "LEVELS": (lambda x: x >= 2, "at least 2 SoC levels"),
    "PARETO_LEVELS": (lambda x: x >= 2, "at least 2 SoC levels"), "STEPS": (lambda x: x >= 3, "at least 3 steps"),
    "STATES": (lambda x: x >= 1, "at least 1 state"),
    "PREVIEW": (lambda x: x in ("perfect", "smoothed", "noisy"), "one of perfect, smoothed, noisy"),
    "COST": (lambda x: x in ("added_cost_eur", "added_mass_kg"), "added_cost_eur or added_mass_kg"),
    "METHOD": (lambda x: x in _methods(), lambda: f"one of {', '.join(_methods())} (or None: the default)"),
    "STRINGS": (lambda x: isinstance(x, int) and x >= 1, "a whole number of strings >= 1"),
    "TRIP_T_END": (_positive, "a time > 0 [s]"), "REPEATS": (lambda x: isinstance(x, int) and x >= 1, "a whole number >= 1"),
    "GRID_CO2_G_PER_KWH": (_non_negative, "a grid CO2 intensity >= 0 [g/kWh]"),
    "CHARGING_EFFICIENCY": (lambda x: 0 < x <= 1, "an efficiency in (0, 1]"),
    "LEVEL_CURRENT_A": (_positive, "a level current > 0 [A]"), "SOC_WINDOW_END": (_share, "a SoC in [0, 1]"),
    "SYNTHETIC": (lambda x: isinstance(x, int) and x >= 0, "a whole number of synthetic cycles >= 0"),
    "SYNTHETIC_DURATION_S": (lambda x: x >= 60, "a length >= 60 [s]"),
    "GRADE_SIGMA": (lambda x: 0 <= x <= 0.1, "a grade spread in [0, 0.1]"),
    "SOC_OFFSET": (lambda x: -0.05 < x < 0.05, "a SoC offset in (-0.05, 0.05), inside the default window"),
    "EPOCHS": (lambda x: isinstance(x, int) and x >= 1, "a whole number of epochs >= 1"),
    "DAGGER": (lambda x: isinstance(x, int) and x >= 0, "a whole number of DAgger rounds >= 0"),
    "VALIDATION": (lambda x: isinstance(x, int) and x >= 0, "a whole number of validation cycles >= 0"), "SEED": (lambda x: isinstance(x, int) and x >= 0, "a seed >= 0"),
}
VALUE_RULES["LEVELS"] = (lambda x: 2 <= x <= 200_000, "a number of SoC levels in [2, 200000]")
VALUE_RULES["PARETO_LEVELS"] = VALUE_RULES["LEVELS"]
LIST_RULES = {"LEVELS": "LEVELS", "STEP_WIDTHS_S": "STEP_S", "CONVERGENCE_LEVELS": "LEVELS",
              "CONVERGENCE_GRID_LEVELS": "LEVELS", "CONVERGENCE_MIXED_LEVELS": "LEVELS", "BATTERY_FACTORS": "BATTERY_FACTOR",
              "SOC_WINDOWS": "SOC_WINDOW", "RECUPERATION_SHARES": "RECUPERATION", "HORIZONS": "COMPARE_HORIZON_S", "HORIZONS_M": "HORIZON_M",
              "PARETO_PENALTIES": "NOISE_MPS", "REPEATS": "REPEATS", "GRIDS": "GRID_CO2_G_PER_KWH",
              "PLUGIN_SOC_WINDOW": "SOC_WINDOW_END", "SOC_OFFSETS": "SOC_OFFSET"}


FILE_PARAMETERS = ("VEHICLE", "CYCLE", "CYCLES", "SWEEP_TABLE", "STUDY_TABLE", "PLUGIN_VEHICLE", "TRIP_CYCLE",
                   "TRAINING_CYCLES", "HELD_OUT_CYCLES", "EVALUATE_CYCLES", "SHOW_CYCLE")
#: the cycle lists of the learning notebook, each loaded before the run
CYCLE_LISTS = ("TRAINING_CYCLES", "HELD_OUT_CYCLES", "EVALUATE_CYCLES")
EITHER_VEHICLE = {"01_required_torques"}  # the notebooks that take a conventional VEHICLE as well as a hybrid


def _absolute_files(params: dict) -> dict:
    """The parameters with every file name that exists from here (the user's folder) made
    absolute: the notebooks run in notebooks/, where a relative name would mean another file."""
    def absolute(v):
        if isinstance(v, str) and v.strip() and Path(v).exists() and not Path(v).is_absolute():
            return str(Path(v).resolve())
        return v

    out = dict(params)
    for key in FILE_PARAMETERS:
        if key in out:
            out[key] = [absolute(v) for v in out[key]] if isinstance(out[key], list) else absolute(out[key])
    return out


def _declared_defaults(declared: dict) -> dict:
    """The notebooks' own default values (the first notebook's where several declare one)."""
    import ast

    out = {}
    for info in declared.values():
        for name, spec in info.items():
            try:
                out.setdefault(name, ast.literal_eval(spec.get("default", "None")))
            except (ValueError, SyntaxError):
                pass
    return out


def check_parameter_values(params: dict, defaults: dict | None = None) -> None:
    """The values of one run against VALUE_RULES, the vehicle and cycles loaded (a typo in a name
    is found here, not in a notebook), and the pairs that must be ordered (SOC_MIN < SOC_MAX,
    T_START < T_END); ValueError naming the parameter and the reason."""
    from ..errors import InputError

    def bad(name, value, why):
        return ValueError(f"parameter {name}: {value!r} is not {why}")

    for name, value in params.items():
        if value is None or isinstance(value, bool):
            continue
        rule = VALUE_RULES.get(name)
        items = [(name, value, rule)]
        if isinstance(value, list) and name in LIST_RULES:
            items = [(f"{name}[{k}]", v, VALUE_RULES[LIST_RULES[name]]) for k, v in enumerate(value)]
        for label, v, r in items:
            if r is None or isinstance(v, bool):
                continue
            try:
                ok = (not isinstance(v, float) or math.isfinite(v)) and r[0](v)
            except TypeError:
                ok = False
            if not ok:
                raise bad(label, v, r[1]() if callable(r[1]) else r[1])
    from ..models.cycle import DriveCycle
    from ..models.vehicle import Vehicle

    full = {**(defaults or {}), **params}
    try:
        if isinstance(params.get("VEHICLE"), str):
            Vehicle.load(params["VEHICLE"])
    except InputError as e:
        raise ValueError(f"parameter VEHICLE: {e}") from None
    try:
        for c in [params["CYCLE"]] if isinstance(params.get("CYCLE"), str) else []:
            DriveCycle.load(c)
        if isinstance(params.get("CYCLES"), str):
            raise ValueError(f"parameter CYCLES: {params['CYCLES']!r} is one name, not a list of cycles: write [\"{params['CYCLES']}\"]")
        for k, c in enumerate(params.get("CYCLES") or []):
            if isinstance(c, str):
                DriveCycle.load(c)
    except InputError as e:
        raise ValueError(f"parameter CYCLE{'S' if 'CYCLES' in params else ''}: {e}") from None
    for key in (*CYCLE_LISTS, "SHOW_CYCLE"):
        value = params.get(key)
        if value is None:
            continue
        if key != "SHOW_CYCLE" and not isinstance(value, list):
            raise ValueError(f"parameter {key}: {value!r} is not a list of cycles: write [\"{value}\"]")
        if key != "SHOW_CYCLE" and not value:
            raise ValueError(f"parameter {key}: an empty list: name at least one cycle")
        for c in [value] if key == "SHOW_CYCLE" else value:
            try:
                DriveCycle.load(c)
            except InputError as e:
                raise ValueError(f"parameter {key}: {e}") from None
    if any(k in params for k in ("EVALUATE_CYCLES", "HELD_OUT_CYCLES", "TRAINING_CYCLES", "SHOW_CYCLE")):
        train_ = full.get("TRAINING_CYCLES") or []
        held = full.get("HELD_OUT_CYCLES") or []
        leak = sorted(set(train_) & set(held))
        if leak:
            raise ValueError(f"parameter HELD_OUT_CYCLES: {leak} are training cycles too: the evaluation cycles are never "
                             "used in training")
        from ..errors import InputError as _Input
        from ..learn.dataset import Split

        try:
            Split.check_overlap([DriveCycle.load(c) for c in train_], [DriveCycle.load(c) for c in held], "parameters")
        except _Input as e:
            raise ValueError(f"parameter HELD_OUT_CYCLES: {e}") from None
        stray = [c for c in (full.get("EVALUATE_CYCLES") or []) + [full.get("SHOW_CYCLE")] if c is not None and c not in held]
        if stray:
            raise ValueError(f"parameter EVALUATE_CYCLES/SHOW_CYCLE: {stray} are not among HELD_OUT_CYCLES {held}: a model is "
                             "evaluated on held-out cycles only")
    step = full.get("STEP_S")
    if isinstance(step, (int, float)) and not isinstance(step, bool) and step > 1 and isinstance(full.get("CYCLE"), str) \
            and isinstance(full.get("VEHICLE"), str):
        from ..models.longitudinal import check_resampling

        cycle = DriveCycle.load(full["CYCLE"]).part(full.get("T_START"), full.get("T_END"))
        try:
            check_resampling(Vehicle.load(full["VEHICLE"]), cycle, cycle.resample(float(step)), float(step))
        except InputError as e:
            raise ValueError(f"parameter STEP_S: {e}") from None
    if isinstance(full.get("CYCLE"), str) and (params.get("T_START") is not None or params.get("T_END") is not None):
        cycle = DriveCycle.load(full["CYCLE"])
        try:
            cycle.part(full.get("T_START"), full.get("T_END")).check_moves()
        except InputError:
            raise ValueError(f"parameters T_START = {full.get('T_START')!r}, T_END = {full.get('T_END')!r}: the part of "
                             f"{full['CYCLE']} ({cycle.time_s[0]:g}-{cycle.time_s[-1]:g} s) between them has less than "
                             "two samples or never moves (no distance for g/km)") from None
    for lo, hi in (("SOC_MIN", "SOC_MAX"), ("T_START", "T_END")):
        if (lo in params or hi in params) and isinstance(full.get(lo), (int, float)) and isinstance(full.get(hi), (int, float)) \
                and not full[lo] < full[hi]:
            given = lambda k: f"{k} = {full[k]!r}{'' if k in params else ' (its default)'}"  # noqa: E731
            raise ValueError(f"parameters {given(lo)} and {given(hi)}: {lo} must be below {hi}")


def check_vehicle_kind(params: dict, defaults: dict, notebooks: list[str], declared: dict) -> None:
    """The notebooks that solve a hybrid refuse a conventional VEHICLE before they run."""
    vehicle = params.get("VEHICLE", defaults.get("VEHICLE"))
    needs_hybrid = [nb for nb in notebooks if "VEHICLE" in declared[nb] and nb not in EITHER_VEHICLE]
    if isinstance(vehicle, str) and needs_hybrid:
        from ..models.vehicle import Vehicle

        if not Vehicle.load(vehicle).is_hybrid:
            raise ValueError(f"parameter VEHICLE: {vehicle} has no motor and battery, and {needs_hybrid} need a hybrid "
                             f"(of the notebooks, {sorted(EITHER_VEHICLE)} take a conventional car too)")


def declared_parameters(notebook: str) -> dict[str, tuple[str, object]]:
    """The parameters a shipped notebook declares in its ``parameters`` cell, read without
    papermill: name -> (the annotation as written, 'Optional[int]', and the default value)."""
    import ast

    import nbformat

    nb = nbformat.read(str(NOTEBOOK_DIR / f"{notebook}.ipynb"), as_version=4)
    cell = next(c for c in nb.cells if "parameters" in c.get("metadata", {}).get("tags", []))
    out = {}
    for node in ast.parse(cell.source).body:
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            try:
                default = ast.literal_eval(node.value) if node.value is not None else None
            except ValueError:
                default = None
            out[node.target.id] = (ast.unparse(node.annotation), default)
    return out


class ParameterError(ValueError):
    """A notebook's parameter refused by ``check_parameters``. In a notebook (and so in plain
    papermill's output) it shows as its one line, without a traceback."""

    def _render_traceback_(self):  # IPython's hook for an exception's own rendering
        return [f"{type(self).__name__}: {self}"]


def check_parameters(namespace: dict, notebook: str) -> None:
    """The first cell after a notebook's parameters: its parameters checked as ``workbench report``
    checks them before any run (the declared type, VALUE_RULES, the vehicle and cycles found, the
    ordered pairs, a hybrid where one is needed), so that plain papermill with a bad value fails
    here, with the report's one-line message, instead of deep in the computation or not at all.

    Parameters
    ----------
    namespace : dict
        The notebook's ``globals()`` after the parameters cell (and papermill's injected one).
    notebook : str
        The notebook's name, '04_optimal_operation': its shipped parameters cell gives the
        declared types and defaults.

    Raises
    ------
    ParameterError
        A ValueError naming the parameter, its value and the rule (a typo in a name cannot be seen
        from inside the notebook: papermill only warns of it)."""
    declared = declared_parameters(notebook)
    skip = (RESULTS_PARAMETER, "INTERACTIVE")
    given = {k: namespace[k] for k in declared if k in namespace and k not in skip}
    defaults = {k: default for k, (_, default) in declared.items()}
    try:
        for key, value in given.items():
            check_parameter(notebook, key, value, declared[key][0])
        changed = {k: v for k, v in given.items() if _clean(v) != _clean(defaults[k]) or type(v) is not type(defaults[k])}
        check_parameter_values(changed, defaults)
        check_vehicle_kind(changed, defaults, [notebook], {notebook: declared})
    except ValueError as e:
        raise ParameterError(str(e)) from None


def execute(notebook: str, params: dict, run_dir: Path, kernel_name: str = "python3") -> dict:
    """Run one notebook with the parameters it declares; returns what it recorded."""
    import papermill as pm
    from papermill.exceptions import PapermillExecutionError

    src = NOTEBOOK_DIR / f"{notebook}.ipynb"
    run_dir = Path(run_dir).resolve()
    accepted = notebook_parameters(src)
    results_path = run_dir / f"{notebook}.results.json"
    own = {k: v for k, v in params.items() if k in accepted}
    if RESULTS_PARAMETER in accepted:
        own[RESULTS_PARAMETER] = str(results_path)
    if "INTERACTIVE" in accepted:
        own["INTERACTIVE"] = False  # the explorer never runs in a batch
    out = run_dir / f"{notebook}.ipynb"
    try:
        # The kernel's own log (its "running over TCP without encryption" warning, printed once per
        # notebook, and its traceback when a report is stopped mid-cell) is not the user's business:
        # the kernel is local and dies with the run; a cell's own error comes back through nbclient.
        pm.execute_notebook(str(src), str(out), parameters=own, kernel_name=kernel_name, progress_bar=False,
                            cwd=str(NOTEBOOK_DIR), log_output=False,
                            extra_arguments=["--IPKernelApp.log_level=CRITICAL"])
    except PapermillExecutionError as e:
        first_line = str(e.evalue).splitlines()[0] if e.evalue else ""
        if out.exists():  # the page of a failed notebook shows what did run and the traceback
            try:
                export_html(out, run_dir / f"{notebook}.html")
            except Exception:  # noqa: BLE001 - the failure itself is what gets reported
                pass
        raise NotebookFailed(f"{notebook}.ipynb failed in cell {e.cell_index} (execution count {e.exec_count}): "
                             f"{e.ename}: {first_line}") from None
    export_html(out, run_dir / f"{notebook}.html")
    return json.loads(results_path.read_text()) if results_path.exists() else {}


_MATH = re.compile(r"(`[^`]*`)|\$\$(.+?)\$\$|\$([^$\n]+?)\$", re.S)


def markdown_math_to_mathml(source: str) -> str:
    """$$...$$ and $...$ in a markdown cell become MathML, which browsers typeset without
    MathJax or a network; code spans are left alone."""
    from latex2mathml.converter import convert

    def repl(m):
        if m.group(1):
            return m.group(1)
        if m.group(2) is not None:
            return "\n\n" + convert(m.group(2).strip(), display="block") + "\n\n"
        return convert(m.group(3).strip())

    return _MATH.sub(repl, source)


TEMPLATES = Path(__file__).resolve().parent / "templates"
PLOTLY_MIMETYPE = "application/vnd.plotly.v1+json"


def _has_figures(nb) -> bool:
    return any(PLOTLY_MIMETYPE in out.get("data", {}) or "Plotly.newPlot" in str(out.get("data", {}).get("text/html", ""))
               for cell in nb.cells for out in cell.get("outputs", []))


def export_html(ipynb: Path, html_path: Path):
    """A self-contained HTML page that needs no network: one inline copy of plotly.js in its head
    when it has figures (the figures' own HTML embeds none: workbench.viz.plots.figure_html), the
    equations as MathML, no MathJax, no require.js. A page copied alone still draws."""
    import nbformat
    from nbconvert import HTMLExporter
    from plotly.offline import get_plotlyjs

    nb = nbformat.read(str(ipynb), as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "markdown":
            cell.source = markdown_math_to_mathml(cell.source)
        if "injected-parameters" in cell.metadata.get("tags", []):  # the results path is the runner's business
            cell.source = "\n".join(ln for ln in cell.source.splitlines() if not ln.startswith(RESULTS_PARAMETER))
    run = html_path.parent.name
    nb.metadata["title"] = f"{notebook_title(nb) or html_path.stem} ({run})"  # the tab's title, not "Notebook"
    exporter = HTMLExporter(template_name="offline", extra_template_basedirs=[str(TEMPLATES)])
    resources = {"workbench_plotlyjs": get_plotlyjs() if _has_figures(nb) else ""}
    body, _ = exporter.from_notebook_node(nb, resources=resources)
    write_text_atomically(html_path, body)  # a full disk leaves no truncated page


def notebook_title(nb) -> str | None:
    """The notebook's first level-1 heading ('# 4 · The optimal operation on a cycle'), without
    the '#'; None if it has none."""
    for cell in nb.cells:
        if cell.cell_type == "markdown":
            for line in cell.source.splitlines():
                if line.startswith("# "):
                    return line[2:].strip()
    return None


def _write_json(path: Path, data) -> None:
    """A JSON file written whole or not at all (a temporary file renamed onto it)."""
    write_text_atomically(path, json.dumps(data, indent=1))


LOCK_NAME = ".workbench-report.lock"


class ReportLock:
    """One report at a time in a folder: a lock file holding the writer's process id, taken over
    only when that process no longer runs (a report that was killed)."""

    def __init__(self, out_dir: Path):
        self.path = out_dir / LOCK_NAME

    def __enter__(self):
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                try:
                    pid = int(self.path.read_text().strip() or 0)
                except (OSError, ValueError):
                    pid = 0
                if pid and _alive(pid):
                    raise ValueError(f"{self.path.parent}: another report (process {pid}) is writing into this folder; "
                                     f"wait for it or use another --out") from None
                self.path.unlink(missing_ok=True)  # a report that died: its lock is stale
                continue
            with os.fdopen(fd, "w") as f:
                f.write(str(os.getpid()))
            return self
        raise ValueError(f"{self.path}: cannot take the report lock")

    def __exit__(self, *exc):
        self.path.unlink(missing_ok=True)
        return False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it runs, as another user
        return True
    return True


def _interrupted_run_dir(out_dir: Path, name: str, params: dict) -> Path | None:
    """With --resume: the folder of an interrupted run of the same parameters (its status says
    running or waiting), emptied for the run to start again; None if there is none."""
    import shutil

    for run_dir in [out_dir / name] + sorted(out_dir.glob(f"{glob.escape(name)}-[0-9]*")):
        try:
            st = json.loads((run_dir / "status.json").read_text())
        except (OSError, ValueError):
            continue
        if not st.get("ok") and "finished" not in st and _clean(st.get("parameters")) == _clean(params):
            for p in run_dir.iterdir():  # what an interrupted run of these parameters left: replaced by this run
                shutil.rmtree(p) if p.is_dir() else p.unlink()
            return run_dir
    return None


def _fresh_run_dir(out_dir: Path, name: str) -> Path:
    """The run's folder: ``name``, or ``name-2``, ``name-3``, ... where an earlier report already
    wrote one, so that nothing of an earlier run is overwritten or mixed with the new one."""
    run_dir, k = out_dir / name, 1
    while run_dir.exists():
        k += 1
        run_dir = out_dir / f"{name}-{k}"
    run_dir.mkdir(parents=True)
    return run_dir


def run_report(base: dict | None = None, grid: dict | None = None, notebooks: list[str] | None = None,
               out_dir: str | Path = "reports", progress=say_line, kernel_name: str = "python3",
               scheduler=None, workers: int | None = None, resume: bool = False) -> list[dict]:
    """Execute ``notebooks`` for every parameter combination; returns the runs' status.

    Everything is checked before the first notebook runs (parameters declared and of the
    declared type, the grid's size, distinct run names). Each run gets a folder of its own (a
    name taken by an earlier report gets a suffix); its status is written before and after it,
    every file atomically, and the index after every run and on an interrupt; a lock keeps a
    second report out of the same folder.

    ``scheduler`` (see workbench.studies.execution: 'synchronous', 'local', tcp://HOST:PORT):
    the runs are Dask tasks, each run's notebooks executed on a worker in a folder of its own and
    its files written here as it finishes (so workers need no shared file system). ``resume``:
    a run whose folder already holds a finished, successful run of the same parameters and
    notebooks is kept and listed, not run again (an interrupted report goes on where it stopped)."""
    base = dict(base or {})
    grid = dict(grid or {})
    notebooks = notebooks or NOTEBOOKS
    out_dir = Path(out_dir).resolve()  # the notebooks run in notebooks/: every path they get is absolute
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"{out_dir}: the report folder is a file")
    existing = next(p for p in (out_dir, *out_dir.parents) if p.exists())
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"{out_dir}: {'the report folder' if existing == out_dir else f'its folder {existing}'} is not writable")
    declared = {nb: notebook_parameters(NOTEBOOK_DIR / f"{nb}.ipynb") for nb in notebooks}
    names = set().union(*(set(d) for d in declared.values()))
    unknown = sorted((set(base) | set(grid)) - names)
    if unknown:
        raise ValueError(f"parameter(s) {unknown} are declared by none of the notebooks {notebooks}; "
                         f"they declare {sorted(names - {RESULTS_PARAMETER, 'INTERACTIVE'})}")
    runs = expand_grid(base, grid)
    for params in runs:
        for nb, info in declared.items():
            for key, value in params.items():
                if key in info:
                    check_parameter(nb, key, value, info[key].get("inferred_type_name", ""))
    labels = [run_name(params, list(grid) or sorted(base)) for params in runs]
    if len(set(labels)) < len(labels):
        clash = next(x for x in labels if labels.count(x) > 1)
        same = [p for p, x in zip(runs, labels) if x == clash]
        raise ValueError(f"runs {same} would share the folder name '{clash}'; give values that differ in letters, "
                         f"digits or . _ - =")
    runs = [_absolute_files(params) for params in runs]  # the notebooks run in notebooks/: a relative file is the user's
    defaults = _declared_defaults(declared)
    for params in runs:  # the values themselves (ranges, the vehicle and cycles found), still before any run
        check_parameter_values(params, defaults)
        check_vehicle_kind(params, defaults, notebooks, declared)
    out_dir.mkdir(parents=True, exist_ok=True)
    statuses = []
    with ReportLock(out_dir):
        kept = {}
        if resume:
            for n, (params, name) in enumerate(zip(runs, labels)):
                done = _finished_run(out_dir, name, params, notebooks)
                if done is not None:
                    kept[n] = done
                    progress(f"[run {n + 1}/{len(runs)} {name}] finished earlier in {done['run']}/: kept")
        if scheduler is not None:
            try:
                return _run_on_dask(runs, labels, notebooks, out_dir, kernel_name, progress, scheduler, workers, kept, resume)
            finally:
                write_index(out_dir)
        try:
            with bar(len(runs) * len(notebooks), f"report: {len(runs)} run(s) x {len(notebooks)} notebook(s)",
                     unit="notebook", delay_s=0.0) as shown:
                for n, (params, name) in enumerate(zip(runs, labels), start=1):
                    if n - 1 in kept:
                        statuses.append(kept[n - 1])
                        shown.update(len(notebooks))
                        continue
                    run_dir = (resume and _interrupted_run_dir(out_dir, name, params)) or _fresh_run_dir(out_dir, name)
                    if run_dir.name != name and not resume:
                        progress(f"[run {n}/{len(runs)} {name}] {out_dir / name} holds an earlier report: "
                                 f"this run goes to {run_dir.name}/")
                    statuses.append(_run(n, len(runs), run_dir, params, notebooks, kernel_name, progress, shown))
                    write_index(out_dir)
        finally:
            write_index(out_dir)  # also after an interrupt: every finished run is listed
    return statuses


def _finished_run(out_dir: Path, name: str, params: dict, notebooks: list[str]) -> dict | None:
    """The status of a successful earlier run of these parameters and notebooks (in ``name`` or
    ``name-2``, ...), with its results; None if there is none."""
    candidates = [out_dir / name] + sorted(out_dir.glob(f"{glob.escape(name)}-[0-9]*"))
    for run_dir in candidates:
        try:
            st = json.loads((run_dir / "status.json").read_text())
            results = json.loads((run_dir / "results.json").read_text())
        except (OSError, ValueError):
            continue
        if (st.get("ok") and _clean(st.get("parameters")) == _clean(params) and list(st.get("notebooks", {})) == list(notebooks)
                and all((run_dir / f"{nb}.html").exists() for nb in notebooks)):
            return dict(st, run=run_dir.name, results=results)
    return None


def _remote_notebook(payload) -> dict:
    """On a Dask worker: one notebook of a run executed in a folder of the worker's own; returns
    its status entry, what it recorded and every file it wrote, as bytes (so that workers need no
    shared file system)."""
    import tempfile

    params, notebook, name, kernel_name = payload
    with tempfile.TemporaryDirectory(prefix="workbench-report-") as tmp:
        run_dir = Path(tmp) / name
        run_dir.mkdir()
        t0 = time.perf_counter()
        try:
            results = execute(notebook, params, run_dir, kernel_name)
            entry = {"ok": True, "seconds": round(time.perf_counter() - t0, 1)}
        except NotebookFailed as e:
            results, entry = {}, {"ok": False, "error": str(e)}
        files = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()}
    return {"entry": entry, "results": results, "files": files}


def _run_on_dask(runs, labels, notebooks, out_dir: Path, kernel_name, progress, scheduler, workers, kept,
                 resume: bool = False) -> list[dict]:
    """Every notebook of every run a Dask task of its own, so that each one's end is shown as it
    arrives (``[run 1/4 CYCLE=NEDC] 04_optimal_operation done in 41.2 s``) and the notebooks of a
    run go to several workers. A notebook that fails marks its run failed; the run's other
    notebooks, already under way in parallel, still finish and are kept."""
    from ..studies.execution import run_tasks

    statuses = dict(kept)
    tasks, folders, arrived_of = [], {}, {}
    for n, (params, name) in enumerate(zip(runs, labels)):
        if n in kept:
            continue
        # taken now: two runs never share a folder
        run_dir = (resume and _interrupted_run_dir(out_dir, name, params)) or _fresh_run_dir(out_dir, name)
        folders[n] = run_dir
        arrived_of[n] = {}
        status = {"run": run_dir.name, "parameters": params, "notebooks": {}, "ok": False,
                  "error": "waiting for a Dask worker (or interrupted)", "started": time.strftime("%Y-%m-%d %H:%M:%S")}
        _write_json(run_dir / "parameters.json", params)
        _write_json(run_dir / "status.json", status)
        tasks += [(f"{n}/{nb}", (params, nb, run_dir.name, kernel_name)) for nb in notebooks]

    def arrived(key, record):
        n_text, _, nb = key.partition("/")
        n = int(n_text)
        run_dir = folders[n]
        if "files" in record:
            for file_name, data in record["files"].items():
                write_atomically(run_dir / file_name, lambda tmp, data=data: tmp.write_bytes(data))
            entry, results = record["entry"], record["results"]
        else:  # the worker died: the notebook failed, the report goes on
            entry, results = {"ok": False, "error": f"{nb}: {record.get('reason', 'failed on its worker')}"}, {}
        got = arrived_of[n]
        got[nb] = (entry, results)
        done = entry["ok"]
        progress(f"[run {n + 1}/{len(runs)} {run_dir.name}] {nb} " + (f"done in {entry['seconds']:.1f} s" if done else
                                                                     f"FAILED: {entry['error']}"))
        ordered = [x for x in notebooks if x in got]  # the status lists the notebooks in their order
        errors = [got[x][0]["error"] for x in ordered if not got[x][0]["ok"]]
        status = {"run": run_dir.name, "parameters": runs[n], "notebooks": {x: got[x][0] for x in ordered},
                  "ok": not errors and len(got) == len(notebooks),
                  "error": errors[0] if errors else (None if len(got) == len(notebooks) else "running (or interrupted)")}
        all_results = {x: got[x][1] for x in ordered if got[x][0]["ok"]}
        _write_json(run_dir / "results.json", all_results)
        if len(got) == len(notebooks):
            status["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
            progress(f"[run {n + 1}/{len(runs)} {run_dir.name}] " + ("done" if status["ok"] else f"FAILED: {status['error']}"))
        _write_json(run_dir / "status.json", status)
        write_index(out_dir)
        statuses[n] = dict(status, results=all_results)
        return {"status": "ok" if done else "failed"}

    run_tasks(_remote_notebook, tasks, scheduler=scheduler, workers=workers, largest_batch=1,
              desc=f"report: {len(runs) - len(kept)} run(s) x {len(notebooks)} notebook(s)", on_result=arrived)
    return [statuses[n] for n in sorted(statuses)]


def _run(n, total, run_dir, params, notebooks, kernel_name, progress, shown) -> dict:
    name = run_dir.name
    _write_json(run_dir / "parameters.json", params)
    status = {"run": name, "parameters": params, "notebooks": {}, "ok": False, "error": "running (or interrupted)",
              "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    _write_json(run_dir / "status.json", status)
    results = {}
    error = None
    for nb in notebooks:
        progress(f"[run {n}/{total} {name}] {nb} ...")
        t0 = time.perf_counter()
        try:
            results[nb] = execute(nb, params, run_dir, kernel_name)
            status["notebooks"][nb] = {"ok": True, "seconds": round(time.perf_counter() - t0, 1)}
            progress(f"[run {n}/{total} {name}] {nb} done in {time.perf_counter() - t0:.1f} s")
            shown.update()
        except NotebookFailed as e:
            error = str(e)
            status["notebooks"][nb] = {"ok": False, "error": error}
            progress(f"[run {n}/{total} {name}] FAILED: {e}")
            shown.update(len(notebooks) - notebooks.index(nb))  # the rest of this run is not run
            break
        finally:
            _write_json(run_dir / "results.json", results)
    status.update(ok=error is None, error=error, finished=time.strftime("%Y-%m-%d %H:%M:%S"))
    _write_json(run_dir / "status.json", status)
    status["results"] = results
    return status


def headline(results: dict) -> dict:
    """The headline numbers of a run, from notebook 04. ``saving_vs_same_engine`` compares the
    hybrid with a conventional car that has the hybrid's engine and fuel (best gear): the saving
    of hybridisation, without the fuel switch that ``saving_vs_best_gear`` (against the gasoline
    car) contains."""
    def number(v):  # a results file edited or written by something else shows blanks, never fails
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None

    r4 = results.get("04_optimal_operation", {})
    r4 = r4 if isinstance(r4, dict) else {}
    out = {k: number(r4.get(k)) for k in ("co2_g_per_km", "conventional_best_gear_co2_g_per_km",
                                          "conventional_prescribed_gears_co2_g_per_km", "saving_vs_best_gear", "soc_final")}
    breakdown = r4.get("breakdown")
    same_engine = number(breakdown.get("natural gas")) if isinstance(breakdown, dict) else None
    out["saving_vs_same_engine"] = (None if not same_engine or out["co2_g_per_km"] is None
                                    else 1 - out["co2_g_per_km"] / same_engine)
    return out


_TITLES: dict[str, str] = {}


def shipped_title(notebook: str) -> str:
    """'04_optimal_operation' -> '4 · The optimal operation on a cycle' (the shipped notebook's
    first heading; the name itself for a notebook without one or not shipped)."""
    if notebook not in _TITLES:
        import nbformat

        try:
            title = notebook_title(nbformat.read(str(NOTEBOOK_DIR / f"{notebook}.ipynb"), as_version=4))
        except (OSError, ValueError):
            title = None
        _TITLES[notebook] = title or notebook
    return _TITLES[notebook]


def _read_run(run_dir: Path) -> tuple[dict | None, dict, str | None]:
    """A run folder's status and results as the index needs them, or (None, {}, why) for a folder
    that holds no run of a workbench report (a foreign or malformed status.json): the index lists
    every run and names what it skipped, it never fails on a file it did not write."""
    try:
        st = json.loads((run_dir / "status.json").read_text())
    except (OSError, ValueError) as e:
        return None, {}, f"status.json unreadable ({type(e).__name__})"
    kinds = {"notebooks": dict, "parameters": dict, "ok": bool}
    if not isinstance(st, dict) or any(not isinstance(st.get(k), t) for k, t in kinds.items()) \
            or not all(isinstance(v, dict) for v in st["notebooks"].values()):
        return None, {}, "status.json is not a workbench report's (no notebooks, parameters and ok)"
    try:
        res = json.loads((run_dir / "results.json").read_text()) if (run_dir / "results.json").exists() else {}
    except (OSError, ValueError):
        res = {}
    if not isinstance(res, dict) or not all(isinstance(v, dict) for v in res.values()):
        res = {}
    return st, res, None


def write_index(out_dir: Path):
    """reports/index.html: every run found in the folder, with its headline numbers and links to
    its notebooks by title; folders whose status.json is not a run's are named, not listed."""
    rows, skipped = [], []
    for status_file in sorted(Path(out_dir).glob("*/status.json")):
        run_dir = status_file.parent
        st, res, why = _read_run(run_dir)
        if st is None:
            skipped.append(f"<li>{html.escape(run_dir.name)}/: {html.escape(why)}</li>")
            continue
        h = headline(res)
        fmt = lambda v, f: "" if not isinstance(v, (int, float)) or isinstance(v, bool) else format(v, f)  # noqa: E731
        links = "<br>".join(f'<a href="{html.escape(run_dir.name)}/{html.escape(nb)}.html"'
                            + ('' if info.get("ok", True) else ' class="bad" title="failed: the page shows where"')
                            + f'>{html.escape(shipped_title(nb))}</a>'
                            for nb, info in st["notebooks"].items() if (run_dir / f"{nb}.html").exists())
        params = ", ".join(f"{k}={v}" for k, v in st["parameters"].items())
        state = "ok" if st["ok"] else f"<span class='bad'>{html.escape(str(st.get('error') or 'failed'))}</span>"
        saving = h["saving_vs_best_gear"]
        same = h["saving_vs_same_engine"]
        rows.append(f"<tr><td>{html.escape(run_dir.name)}</td><td>{html.escape(params)}</td>"
                    f"<td>{fmt(h['co2_g_per_km'], '.2f')}</td><td>{fmt(h['conventional_prescribed_gears_co2_g_per_km'], '.2f')}</td>"
                    f"<td>{fmt(h['conventional_best_gear_co2_g_per_km'], '.2f')}</td>"
                    f"<td>{fmt(None if not isinstance(saving, (int, float)) else 100 * saving, '.1f')}</td>"
                    f"<td>{fmt(None if not isinstance(same, (int, float)) else 100 * same, '.1f')}</td>"
                    f"<td>{links}</td><td>{state}</td></tr>")
    note = (f"<p>Not listed (their status.json is not a run of a workbench report):</p><ul>{''.join(skipped)}</ul>"
            if skipped else "")
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>workbench reports</title><link rel="icon" href="data:,">
<style>body{{font-family:sans-serif;margin:2em}} table{{border-collapse:collapse}} td,th{{border:1px solid #ccc;padding:4px 8px;text-align:left}}
th{{background:#f0f0f0}} .bad{{color:#b00}}</style></head><body>
<h1>workbench reports</h1><p>Generated {time.strftime('%Y-%m-%d %H:%M')}. Headline numbers from 04_optimal_operation. The
saving against the conventional gasoline car includes the switch to the hybrid's fuel; the next column is the saving of the
hybrid against a conventional car with the hybrid's own engine (the decomposition is in notebook 04).</p>
<table><tr><th>run</th><th>parameters</th><th>hybrid g CO2/km</th><th>conventional, prescribed gears</th>
<th>conventional, best gear</th><th>saving [%]</th><th>of it, by the hybrid: against its engine in the conventional car [%]</th>
<th>notebooks</th><th>status</th></tr>
{''.join(rows)}</table>{note}</body></html>"""
    write_text_atomically(Path(out_dir) / "index.html", page)
