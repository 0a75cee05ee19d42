"""The control layer plans through a solver's public interface: a backward pass over a window of
steps with a terminal value, and the step's best decision against it (workbench.solvers.values)."""

import ast
from pathlib import Path

import numpy as np

import workbench

PACKAGE = Path(workbench.__file__).resolve().parent
INTERNALS = ("workbench.solvers.kernels", "workbench.solvers.mixed", "workbench.solvers.grid", "workbench.solvers.exact")


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative to workbench.control
                base = ".".join(["workbench"] + (["control"] if node.level == 1 else []) + ([base] if base else []))
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


def test_the_control_layer_imports_no_solver_internals():
    """No strategy or controller imports a solver's kernels or one method's module: the
    predictive controller imported solvers.mixed, solvers.kernels and grid.battery_limits and
    called kernels directly; it now takes the method from the registry and the terminal values
    from workbench.solvers.values."""
    offending = {p.name: sorted(n for n in _imports(p) if n.startswith(INTERNALS))
                 for p in sorted((PACKAGE / "control").glob("*.py"))}
    assert not {k: v for k, v in offending.items() if v}, offending


def test_every_terminal_value_decides_as_its_values_say(hybrid):
    """PriceLine, EndWindow and a solver's CostToGo answer the same two questions: V at a SoC
    (Python) and the step's best candidate (compiled); the compiled choice is the argmin of CO2 dt
    + V over the candidates the battery's rules allow, for random candidates."""
    from workbench.models import battery_model as bm
    from workbench.solvers import prepare, solver
    from workbench.solvers.values import EndWindow, PriceLine
    from workbench import DriveCycle, Settings

    problem = prepare(hybrid, DriveCycle.load("NEDC").slice(0, 60), Settings(error_estimate=False), check=False)
    plan = solver("mixed")().backward(problem, terminal_value_g=900.0 * (0.6 - problem.soc_grid), start=10, end=40)
    battery = hybrid.battery.model
    rng = np.random.default_rng(3)
    window = (0.55, 0.65)
    checked = 0
    for value, row in ((PriceLine(900.0, 0.6), 0), (EndWindow(0.5995, 0.6005), 0), (plan, 5), (plan, 0)):
        for _ in range(40):
            soc = float(rng.uniform(0.57, 0.63))
            co2 = rng.uniform(0.0, 3.0, 30)
            power = rng.uniform(-40e3, 40e3, 30)
            at = bm.battery_at(battery, soc)
            i = hybrid.battery.current_from_power_a(soc, power)
            s_next = soc + hybrid.battery.soc_rate_per_s(np.nan_to_num(i)) * 0.5
            ok = hybrid.battery.within_limits(soc, i, power) & (s_next >= window[0]) & (s_next <= window[1])
            j = np.where(ok, co2 * 0.5 + np.where(ok, value.at(row, s_next), np.inf), np.inf)
            expected = int(np.argmin(j)) if np.isfinite(j).any() else -1
            assert value.best_decision(row, co2, power, soc, 0.5, battery, window) == expected
            checked += expected >= 0
            assert at.max_charge_current_a == 100.0
    assert checked > 60
