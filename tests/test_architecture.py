"""The architecture as a contract: import layers, a light core, solvers as plug-ins, a wheel that
carries its data, and a package that works under python -OO and without a writable cache."""

import ast
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import workbench
from conftest import in_background
from workbench.solvers import METHODS, solver
from workbench.solvers.base import Solver

PACKAGE = Path(workbench.__file__).resolve().parent
ROOT = PACKAGE.parent
# models <- solvers <- control <- studies (and the contract suites) <- viz / report <- cli
LAYERS = {"errors": 0, "units": 0, "shipped": 0, "progress": 0, "files": 0, "models": 1, "solvers": 2, "control": 3, "studies": 4,
          "contracts": 4, "learn": 4, "viz": 5, "report": 5, "cli": 6}
SCREEN = {"plotly", "ipywidgets", "papermill", "IPython", "nbformat", "nbconvert", "yaml", "latex2mathml", "jupyterlab"}


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).with_suffix("")
        yield path, rel.parts


def _imports(path: Path, parts: tuple) -> list[str]:
    """Absolute names of everything a module imports (relative imports resolved)."""
    tree = ast.parse(path.read_text())
    package = ["workbench", *parts[:-1]] if parts[-1] != "__init__" else ["workbench", *parts[:-1]]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
                out += [name] + [f"{name}.{a.name}" for a in node.names]
            else:
                out.append(node.module)
    return out


def _layer(name: str) -> int | None:
    parts = name.split(".")
    if parts[0] != "workbench" or len(parts) == 1:
        return None
    return LAYERS.get(parts[1])


def test_every_module_imports_only_from_its_own_layer_or_the_ones_below():
    violations = []
    for path, parts in _modules():
        if parts == ("__init__",):
            continue
        own = LAYERS[parts[0]]
        for name in _imports(path, parts):
            layer = _layer(name)
            if layer is not None and layer > own:
                violations.append(f"{'/'.join(parts)} imports {name}")
            if layer == own == 5 and name.split(".")[1] != parts[0]:
                violations.append(f"{'/'.join(parts)} imports {name} (viz and report stay apart)")
    assert not violations, violations


def test_the_core_never_imports_a_screen_or_notebook_library():
    offending = []
    for path, parts in _modules():
        if LAYERS.get(parts[0], 0) <= LAYERS["studies"]:
            for name in _imports(path, parts):
                if name.split(".")[0] in SCREEN:
                    offending.append(f"{'/'.join(parts)} imports {name}")
    assert not offending, offending


def test_the_top_level_package_imports_only_models_and_solvers():
    """At import time; the one entry of a higher layer, ``workbench.sweep`` (issue 13 asks for it
    there), imports its layer when it is called, and ``import workbench`` loads no study."""
    tree = ast.parse((PACKAGE / "__init__.py").read_text())
    lazy = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert lazy == {"sweep"}, lazy
    names = _imports(PACKAGE / "__init__.py", ("__init__",))
    allowed_lazy = {"workbench.studies.design", "workbench.studies.design.sweep"}
    assert all((_layer(n) or 0) <= LAYERS["solvers"] or n in allowed_lazy for n in names), names
    out = _run("import sys, workbench; print(sorted(m for m in sys.modules if m.startswith(('workbench.studies', 'dask'))))")
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stdout + out.stderr


def test_the_layer_checker_sees_a_violation(tmp_path):
    # the contract test itself must be able to fail: an upward import is found
    bad = tmp_path / "bad.py"
    bad.write_text("from ..control import simulator\nfrom ..viz import plots\n")
    names = _imports(bad, ("models", "bad"))
    assert "workbench.control.simulator" in names and max(_layer(n) for n in names) > LAYERS["models"]


def _run(code: str, env=None, cwd=None, flags=()):
    return subprocess.run([sys.executable, *flags, "-c", code], capture_output=True, text=True, env=env, cwd=cwd)


SHORT = "import workbench as wb; c = wb.DriveCycle.load('NEDC').slice(0, 60); r = wb.optimize(cycle=c, soc_levels=200)\n"


def test_an_optimisation_loads_no_screen_library():
    out = _run(SHORT + "import sys; print(sorted(m for m in {'plotly','ipywidgets','papermill','IPython','nbformat','nbconvert'} if m in sys.modules))")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


# the subprocesses of the three slow tests below (each compiles the kernels for itself) run beside
# the suite: conftest.in_background
@in_background("test_python_minus_oo_runs_the_main_job")
def _minus_oo_job(folder):
    return _run("import workbench; r = workbench.optimize(); print(round(r.co2_g_per_km, 4), len(r.assumptions))", flags=("-OO",))


def test_python_minus_oo_runs_the_main_job(background):
    out = background["test_python_minus_oo_runs_the_main_job"].result()
    assert out.returncode == 0, out.stderr
    co2, n_assumptions = out.stdout.split()
    assert float(co2) > 0 and int(n_assumptions) >= 5


@in_background("test_without_a_writable_cache_folder_the_kernels_run_uncached_with_one_warning")
def _no_cache_job(folder):
    blocker = folder / "a_file"
    blocker.write_text("")
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    env["HOME"] = str(blocker / "home")  # below a file: nothing can be created there, not even by root
    return _run(SHORT + "print(r.co2_g_per_km)", env=env)


def test_without_a_writable_cache_folder_the_kernels_run_uncached_with_one_warning(background):
    out = background["test_without_a_writable_cache_folder_the_kernels_run_uncached_with_one_warning"].result()
    assert out.returncode == 0, out.stderr
    assert out.stderr.count("no writable folder for numba's cache") == 1


def test_the_numba_cache_goes_to_the_user_cache_folder_not_into_the_package(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    out = _run("import workbench.solvers.jit as j; print(j.CACHE_DIR)", env=env)
    assert out.returncode == 0, out.stderr
    folder = Path(out.stdout.strip())
    assert folder.parent == tmp_path / "cache" / "workbench" / "numba" and len(folder.name) == 16  # a folder per source


def test_a_stale_cache_of_changed_kernels_is_never_loaded(tmp_path):
    """The user-wide cache has a folder per content of the package's sources: a kernel whose source
    changed (after an upgrade, or in another checkout) compiles into a new folder, and an index
    left by another version, whose pickled types may no longer exist, is never read (numba
    unpickles an index before it compares its time stamp: AttributeError on a removed bundle)."""
    from workbench.models import compiled

    key = compiled.source_key()
    assert len(key) == 16 and key == compiled.source_key()  # deterministic
    copy = tmp_path / "workbench"
    shutil.copytree(Path(compiled.__file__).resolve().parent.parent, copy,
                    ignore=shutil.ignore_patterns("__pycache__", "_shipped"))
    kernels = copy / "solvers" / "kernels.py"
    kernels.write_text(kernels.read_text() + "\n# a change\n")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    out = subprocess.run([sys.executable, "-c", "from workbench.models import compiled; print(compiled.source_key())"],
                         cwd=tmp_path, env=dict(env, PYTHONPATH=str(tmp_path)), capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() != key


# ------------------------------------------------------------------------------------------
# Solvers as plug-ins
# ------------------------------------------------------------------------------------------
def test_every_registered_method_is_a_solver_under_its_own_name():
    for name in METHODS:
        cls = solver(name)
        assert issubclass(cls, Solver) and cls.name == name and cls.assumptions


def test_a_new_method_needs_one_module_and_one_registry_line(tmp_path, monkeypatch, capsys):
    (tmp_path / "my_method.py").write_text(
        "from workbench.solvers.grid import GridSolver\n"
        "class CoarseGrid(GridSolver):\n"
        "    name = 'coarse-grid'\n"
        "    assumptions = ('a test method: the grid method under another name',)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(METHODS, "coarse-grid", "my_method:CoarseGrid")
    c = workbench.DriveCycle.load("NEDC").slice(0, 60)
    r = workbench.optimize(cycle=c, method="coarse-grid", soc_levels=50, with_reference=False)
    grid = workbench.optimize(cycle=c, method="grid", soc_levels=50, with_reference=False)
    assert r.method == "coarse-grid" and r.co2_g == pytest.approx(grid.co2_g, rel=1e-12)
    assert "a test method: the grid method under another name" in r.assumptions
    from workbench.cli import main

    path = tmp_path / "c.csv"
    c.to_dataframe()[["time_s", "speed_mps"]].to_csv(path, index=False)
    assert main(["optimize", "--cycle", str(path), "--method", "coarse-grid", "--levels", "50", "--quiet"]) == 0
    assert "method coarse-grid" in capsys.readouterr().out


def test_an_unknown_method_is_an_error_naming_the_known_ones():
    with pytest.raises(workbench.InputError, match=r"method: 'dpm' is not one of \['exact', 'grid'"):
        workbench.optimize(method="dpm")


# ------------------------------------------------------------------------------------------
# The wheel
# ------------------------------------------------------------------------------------------
def _build_wheel(folder: Path) -> dict:
    """The wheel built by pip from a copy of the sources: {"build": pip's CompletedProcess, "src":
    the copy, "wheel": its path (or the list of what pip left where that is not one wheel)}."""
    src = folder / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for name in ("workbench", "maps", "cycles", "notebooks"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    (src / "tools").mkdir()
    shutil.copy(ROOT / "tools" / "build_backend.py", src / "tools")
    out = folder / "dist"
    out.mkdir()
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", str(src),
                            "-w", str(out)], capture_output=True, text=True)
    wheels = list(out.glob("*.whl"))
    return {"build": build, "src": src, "wheel": wheels[0] if len(wheels) == 1 else wheels}


WHEEL_JOB = "test_the_installed_wheel_runs_the_main_jobs_from_another_directory"


@in_background(WHEEL_JOB)
def _installed_wheel_job(folder):
    """The wheel built, installed with pip --target and its main jobs run from another directory
    (in the background: the first run of an installed copy compiles the kernels)."""
    job = {"built": _build_wheel(folder)}
    if job["built"]["build"].returncode != 0 or isinstance(job["built"]["wheel"], list):
        return job
    site = folder / "site"
    job["site"], job["elsewhere"] = site, folder / "elsewhere"
    job["install"] = inst = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site),
                                            str(job["built"]["wheel"])], capture_output=True, text=True)
    if inst.returncode != 0:
        return job
    elsewhere = job["elsewhere"]
    elsewhere.mkdir()
    job["env"] = env = dict(os.environ, PYTHONPATH=str(site))
    job["where"] = _run("import workbench, workbench.shipped as s; print(workbench.__file__); print(s.MAPS_DIR)", env=env,
                        cwd=elsewhere)
    cli = [sys.executable, "-m", "workbench.cli"]
    job["cycles"] = subprocess.run(cli + ["cycles"], capture_output=True, text=True, env=env, cwd=elsewhere)
    job["optimize"] = subprocess.run(cli + ["optimize", "--levels", "200", "--quiet"], capture_output=True, text=True, env=env,
                                     cwd=elsewhere)
    job["report"] = subprocess.run(cli + ["report", "--notebooks", "01", "--set", "T_END=30", "--out", "rep"],
                                   capture_output=True, text=True, env=env, cwd=elsewhere)
    return job


@pytest.fixture(scope="module")
def wheel(request, tmp_path_factory):
    """The wheel: the background job's (conftest.in_background) where its test runs, else built here."""
    background = request.getfixturevalue("background")
    built = background[WHEEL_JOB].result()["built"] if WHEEL_JOB in background else _build_wheel(tmp_path_factory.mktemp("wheel"))
    assert built["build"].returncode == 0, built["build"].stderr
    # the build leaves the source tree as it found it (tools/build_backend.py)
    src = built["src"]
    assert not (src / "build").exists() and not list(src.glob("*.egg-info"))
    (path,) = [built["wheel"]] if isinstance(built["wheel"], Path) else built["wheel"]
    return path


def test_the_wheel_carries_the_shipped_maps_cycles_and_notebooks(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for kind, folder in (("maps", ROOT / "maps"), ("cycles", ROOT / "cycles"), ("notebooks", ROOT / "notebooks")):
        for f in folder.rglob("*"):  # subfolders too (maps/examples, notebooks/data/design_study)
            if f.is_file() and not any(part.startswith(".") or part == "__pycache__" for part in f.relative_to(folder).parts):
                rel = f.relative_to(folder).as_posix()
                assert f"workbench/_shipped/{kind}/{rel}" in names, f"{kind}/{rel} is missing from the wheel"
    assert "workbench/report/templates/offline/index.html.j2" in names  # the offline report template
    meta = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith("METADATA"))).decode()
    core = [line.split(":", 1)[1].strip() for line in meta.splitlines() if line.startswith("Requires-Dist:") and "extra ==" not in line]
    # a light core: the numerics, and tqdm (pure Python, no dependencies) for the terminal's progress bars
    assert sorted(r.split(">")[0].split("=")[0] for r in core) == ["numba", "numpy", "pandas", "tqdm"]


def test_the_installed_wheel_runs_the_main_jobs_from_another_directory(wheel, background):
    job = background[WHEEL_JOB].result()  # built (the wheel fixture checked it), installed and run: _installed_wheel_job
    inst, site, elsewhere = job["install"], job["site"], job["elsewhere"]
    assert inst.returncode == 0, inst.stderr
    out = job["where"]
    assert out.returncode == 0, out.stderr
    assert all(line.startswith(str(site)) for line in out.stdout.split())
    cycles = job["cycles"]
    assert cycles.returncode == 0 and "NEDC" in cycles.stdout and "NREL2VAIL" in cycles.stdout
    opt = job["optimize"]
    assert opt.returncode == 0, opt.stderr
    assert "g/km" in opt.stdout and "best gear per step" in opt.stdout
    rep = job["report"]
    assert rep.returncode == 0, rep.stderr
    assert (elsewhere / "rep" / "index.html").exists() and (elsewhere / "rep" / "T_END=30" / "01_required_torques.html").exists()


def test_the_only_reference_from_the_core_to_the_figures_is_result_plot_at_call_time():
    users = [parts for path, parts in _modules() if LAYERS.get(parts[0], 0) <= LAYERS["studies"]
             and "import_module(\"workbench.viz" in path.read_text()]
    assert users == [("solvers", "result")]


def test_results_vehicles_and_cycles_have_short_reprs(nedc_result, hybrid, nedc):
    for obj in (nedc_result, hybrid, nedc):
        assert len(repr(obj)) < 200
    assert "g CO2/km" in repr(nedc_result) and "(+0/-" in repr(nedc_result)  # the one-sided error bar
    assert "<table>" in nedc_result._repr_html_() and "<table>" in hybrid._repr_html_()
    assert len(nedc_result.plot().data) > 5
