"""A third-party method registered through the entry-point group workbench.solvers (the tiny
package of tests/test_entry_points.py, which sets none of the attributes below) gets, without a
code edit, what every place that lists methods needs: a work figure for the design-study planner,
a colour of its own in the figures, a place in the grid-convergence study with level counts, the
compile message's kernel list, and the registry's default method stays the shipped one."""

import json

from test_entry_points import _package, _run

from workbench.solvers.registry import default_method

CODE = r'''
import json
import numpy as np
from workbench import Vehicle, DriveCycle
from workbench.solvers.base import Solver
from workbench.solvers.registry import METHODS, default_method, solver
from workbench.solvers.settings import Settings
from workbench.solvers import jit, resolution
from workbench.studies import analysis, design
from workbench.viz import plots

v, c = Vehicle.load("hybrid_wagon_cng"), DriveCycle.load("NEDC")
name = "wrapped-exact"
cls = solver(name)
s = resolution.resolve(Settings(method=name, error_estimate=False), v, cls)
n = c.duration_s / s.step_s
counted = cls.planned_transitions_per_state(s, v)
calls = []

class Solved:
    co2_g_per_km, runtime_s = 80.0, 1.0

def stub(vehicle, cycle, method, soc_levels, **kwargs):
    calls.append((method, soc_levels))
    return Solved()

analysis.optimize = stub
df = analysis.grid_convergence(v, "NEDC", method_levels={m: () for m in METHODS if m != name})
print(json.dumps({
    "methods": list(METHODS),
    "planned_s": design.solve_seconds(v, c, Settings(method=name, error_estimate=False)),
    "expected_s": n * (s.soc_levels + 1) * counted * Solver.study_work_factor / cls.work_rate_per_s,
    "counted": counted,
    "colour": plots.method_colour(name),
    "built_in_colours": [solver(m).colour for m in METHODS if m != name],
    "convergence": sorted({int(x) for x in df.loc[df["method"] == name, "soc_levels"]}),
    "default_levels": cls.default_levels(Settings(method=name), v),
    "kernels": list(jit.solve_kernels(name)),
    "announced": jit.announce_compilation([name], lambda line: None),
    "default": default_method(), "driveability_default": default_method(True),
}))
'''


def test_a_registered_method_gets_a_work_figure_a_colour_convergence_levels_and_no_default_without_an_edit(tmp_path):
    site = _package(tmp_path / "plugin")
    done = _run(site, CODE, tmp_path)
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout.strip().splitlines()[-1])
    assert "wrapped-exact" in got["methods"]
    # the planner counts its level steps as a level method's, at its own time guard's rate (123e6 / s)
    assert got["counted"] > 1 and abs(got["planned_s"] / got["expected_s"] - 1) < 1e-12 and got["planned_s"] > 0
    # a colour of the palette that no built-in method has
    assert got["colour"].startswith("#") and got["colour"] not in got["built_in_colours"]
    # the convergence study runs it, at a quarter, a half, once and twice its default levels
    d = got["default_levels"]
    assert got["convergence"] == sorted({d // 4, d // 2, d, 2 * d})
    # the compile message knows no kernel of it (it runs the exact method's, which it does not declare)
    assert got["kernels"] == [] and got["announced"] >= 0
    # an installed package does not change the defaults
    assert (got["default"], got["driveability_default"]) == (default_method(), default_method(True))
