"""A third-party solver and strategy, registered through the entry-point groups workbench.solvers
and workbench.strategies by a tiny package (its own dist-info) in a temporary folder: listed by the
registries, usable from the CLI and the report runner, and checked by the contract suites."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from workbench.control.registry import strategies
from workbench.solvers.registry import methods

PLUGIN = textwrap.dedent('''
    """A tiny third-party package for workbench: a solver that wraps the exact-level method, and a strategy."""
    from workbench.control.strategies import RuleBased
    from workbench.solvers.base import Solver
    from workbench.solvers.registry import solver

    EXACT = solver("exact")


    class WrappedExact(Solver):
        name = "wrapped-exact"
        label = "the exact-level method, wrapped"
        assumptions = ("a third-party wrapper of the exact-level method",) + EXACT.assumptions
        work_rate_per_s = 123e6
        final_soc_tolerance_levels = EXACT.final_soc_tolerance_levels
        replay_hint = EXACT.replay_hint
        supports_driveability = EXACT.supports_driveability

        @classmethod
        def default_levels(cls, settings, vehicle):
            return EXACT.default_levels(settings, vehicle)

        @classmethod
        def coarser(cls, settings):
            return EXACT.coarser(settings)

        def solve(self, problem, say):
            return EXACT().solve(problem, say)


    class Gentle(RuleBased):
        """The rule-based strategy without electric driving."""
        name = "gentle"

        def __init__(self):
            super().__init__(ev_speed_kmh=0.0)
''')

ENTRY_POINTS = textwrap.dedent('''
    [workbench.solvers]
    wrapped-exact = wb_plugin:WrappedExact

    [workbench.strategies]
    gentle = wb_plugin:Gentle
''')


def _package(folder: Path, name: str = "wb-plugin", entry_points: str = ENTRY_POINTS, module: str = PLUGIN) -> Path:
    site = folder / "site"
    site.mkdir(parents=True)
    (site / "wb_plugin.py").write_text(module)
    dist = site / f"{name.replace('-', '_')}-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(entry_points)
    return site


def _run(site: Path, code: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), *filter(None, [os.environ.get("PYTHONPATH")])]),
               NUMBA_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    return _package(tmp_path_factory.mktemp("plugin"))


def test_a_package_on_the_path_adds_its_solver_and_strategy_to_the_registries(site, tmp_path):
    p = _run(site, textwrap.dedent('''
        import json
        from workbench.control.registry import STRATEGIES, strategies, strategy
        from workbench.solvers.registry import METHODS, methods, solver
        from workbench.report.runner import check_parameter_values
        check_parameter_values({"METHOD": "wrapped-exact"})  # the report runner takes the registry's methods
        print(json.dumps({"methods": methods(), "strategies": strategies(), "origin": METHODS.origin("wrapped-exact"),
                          "rate": solver("wrapped-exact").work_rate_per_s, "gentle": strategy("gentle")().ev_speed_kmh,
                          "strategy_origin": STRATEGIES.origin("gentle")}))
    '''), tmp_path)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["methods"] == sorted([*methods(), "wrapped-exact"]) and out["strategies"] == sorted([*strategies(), "gentle"])
    assert out["origin"] == out["strategy_origin"] == "wb-plugin 0.1"
    assert out["rate"] == 123e6 and out["gentle"] == 0.0
    assert "wrapped-exact" not in methods() and "gentle" not in strategies()  # this process never saw the package


def test_the_cli_solves_with_a_registered_method(site, tmp_path):
    csv = tmp_path / "short.csv"
    csv.write_text("time_s,speed_mps\n" + "".join(f"{0.5 * k:g},{v}\n" for k, v in enumerate([0, 0, 1, 2, 3, 2, 1, 0])))
    args = ["optimize", "--method", "wrapped-exact", "--cycle", str(csv), "--levels", "200", "--no-paper-grid", "--quiet",
            "--json", str(tmp_path / "r.json")]
    p = _run(site, f"import sys; from workbench.cli import main; sys.exit(main({args!r}))", tmp_path)
    assert p.returncode == 0, p.stderr
    plain = _run(site, f"import sys; from workbench.cli import main; sys.exit(main({[*args[:2], 'exact', *args[3:-1], str(tmp_path / 'e.json')]!r}))",
                 tmp_path)
    assert plain.returncode == 0, plain.stderr
    mine, exact = (json.loads((tmp_path / f).read_text()) for f in ("r.json", "e.json"))
    text = json.dumps(mine)
    assert "wrapped-exact" in text and "a third-party wrapper of the exact-level method" in text
    key = next(k for k in ("co2_g_per_km", "co2_g") if k in json.dumps(exact))
    assert json.dumps(mine).count(key) >= 1
    # the wrapper gives the exact method's optimum
    assert _numbers(mine, key) == _numbers(exact, key)


def test_the_cli_compares_a_registered_strategy(site, tmp_path):
    from workbench import DriveCycle

    csv = tmp_path / "ece.csv"
    DriveCycle.load("NEDC").slice(0, 120).to_dataframe()[["time_s", "speed_mps"]].to_csv(csv, index=False)
    args = ["compare", "--cycle", str(csv), "--strategy", "gentle", "--quiet", "--csv", str(tmp_path / "t.csv")]
    p = _run(site, f"import sys; from workbench.cli import main; sys.exit(main({args!r}))", tmp_path)
    assert p.returncode == 0, p.stderr
    import pandas as pd

    table = pd.read_csv(tmp_path / "t.csv")
    row = table[table["strategy"] == "gentle"].iloc[0]
    rule = table[table["strategy"] == "rule-based"].iloc[0]
    assert row["co2_g_per_km"] > 0 and pd.isna(row["failure"])
    assert row["co2_g_per_km"] != rule["co2_g_per_km"]  # its own rules: no electric driving


def _numbers(tree, key):
    """Every number stored under ``key`` anywhere in a JSON tree."""
    if isinstance(tree, dict):
        return [x for k, v in tree.items() for x in ([v] if k == key and isinstance(v, (int, float)) else _numbers(v, key))]
    if isinstance(tree, list):
        return [x for v in tree for x in _numbers(v, key)]
    return []


def test_the_contract_suites_check_the_registered_solver_and_strategy(site, tmp_path):
    p = _run(site, textwrap.dedent('''
        from workbench import contracts
        from workbench.control.registry import strategy
        f = contracts.check_solver("wrapped-exact")
        g = contracts.check_strategy(strategy("gentle"))
        print("ok", round(f["launch"]["co2_g"], 6), round(f["launch"]["brute_force_co2_g"], 6), sorted(g))
    '''), tmp_path)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip().splitlines()[-1].startswith("ok ") and "gentle" in p.stdout


def test_a_registered_strategy_that_reads_the_future_fails_its_contract(tmp_path):
    cheat = PLUGIN + textwrap.dedent('''

        class Cheat(RuleBased):
            name = "cheat"

            def control(self, view, sim):
                sim.req.speed_mps[min(view.step + 3, sim.req.n_steps - 1)]
                return super().control(view, sim)
    ''')
    site = _package(tmp_path / "cheat", entry_points="[workbench.strategies]\ncheat = wb_plugin:Cheat\n", module=cheat)
    p = _run(site, textwrap.dedent('''
        from workbench import contracts
        from workbench.control.registry import strategy
        try:
            contracts.check_strategy(strategy("cheat"))
        except contracts.ContractError as e:
            print("refused:", e.failures[0])
    '''), tmp_path)
    assert p.returncode == 0, p.stderr
    assert "refused: cheat: causality: strategy 'cheat' read the required torques.speed_mps of step 3 at step 0" in p.stdout


def test_a_package_that_takes_a_built_in_name_is_an_error_naming_it(tmp_path):
    site = _package(tmp_path / "clash", name="clash-plugin", entry_points="[workbench.solvers]\nexact = wb_plugin:WrappedExact\n")
    p = _run(site, "from workbench.solvers.registry import methods; methods()", tmp_path)
    assert p.returncode != 0
    assert ("entry point group workbench.solvers: exact: clash-plugin 0.1 registers a method under a name that workbench "
            "already uses (workbench.solvers.exact:ExactSolver)") in p.stderr


def test_a_registered_target_that_does_not_load_is_an_error_naming_the_package(tmp_path):
    site = _package(tmp_path / "broken", name="broken-plugin", entry_points="[workbench.solvers]\nbroken = wb_plugin:Missing\n")
    p = _run(site, textwrap.dedent('''
        from workbench import InputError, optimize
        try:
            optimize(method="broken")
        except InputError as e:
            print("refused:", e)
    '''), tmp_path)
    assert p.returncode == 0, p.stderr
    assert "refused: entry point group workbench.solvers: broken: broken-plugin 0.1 registers 'wb_plugin:Missing', which " \
           "cannot be loaded" in p.stdout
