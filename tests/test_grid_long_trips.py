"""The grid method on a plug-in's charge-depleting trip (issue 23): a boundary line for each slot
of the step before, so that a start's or a shift's pulse into the cell below a slot's lowest
feasible node does not shrink the feasible region step by step; and its cost, which does not grow
with the pack (the levels span the window, not the charge).

Before the lines per slot, the grid refused these problems ("no feasible solution on the grid
from SoC 0.9000"): the region shrank by a node every few dozen steps (150 times over the Vail
route at 150 levels) until no SoC of the start was feasible."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.models.design import variant
from workbench.models.vehicle import Vehicle
from workbench.shipped import MAPS_DIR
from workbench.solvers.grid import GridSolver, shared_boundary_line
from workbench.solvers.optimize import optimize, prepare

DEPLETING = dict(soc_min=0.2, soc_initial=0.9, soc_max=0.95, final_soc="free", grid_co2_g_per_kwh=400.0,
                 transitions="physics", with_reference=False)


def plugin(strings: int):
    return variant(Vehicle.load(MAPS_DIR / "plugin_wagon_cng.toml"), {"battery.strings_in_parallel": strings})


@pytest.fixture(scope="module")
def pack():
    return plugin(3)


def test_each_slots_line_keeps_the_feasible_region_of_a_free_end(pack):
    """With a free end every SoC of the window can finish the trip (the engine can always drive
    and charge), so the lowest feasible SoC of some slot is the boundary line of all slots (no
    pulses) at every step, to a cell: it never climbs the window."""
    settings = {k: v for k, v in DEPLETING.items() if k != "with_reference"}
    problem = prepare(pack, "WLTC_3b", None, method="grid", soc_levels=37, torque_points=4, **settings)
    rec = GridSolver().backward_with_slots(problem, lambda line: None)
    shared = shared_boundary_line(problem, rec.controls)
    ds = float(problem.settings.delta_soc)
    lowest = np.nanmin(np.where(np.isfinite(rec.lines.soc), rec.lines.soc, np.nan), axis=1)
    assert np.all(lowest <= shared.soc_lo + ds + 1e-12), np.max(lowest - shared.soc_lo)
    # and every slot's line (every slot the step before allows) stays within a cell and the SoC of
    # its largest pulse of that line: from any slot the engine can start or the gear change
    bat = pack.battery
    n1 = rec.values.shape[0] - 1
    drop = np.max(rec.slots.pulse_j, axis=2) / (bat.lowest_internal_voltage_v * bat.model.capacity_as)  # (n, S)
    active = np.zeros((n1, rec.values.shape[1]), bool)
    active[1:] = rec.slots.allowed[:-1]
    line, bound = rec.lines.soc[:-1], shared.soc_lo[:-1, None] + ds + np.maximum(drop, 0.0) + 1e-9
    assert np.all(line[active] <= np.broadcast_to(bound, line.shape)[active]), np.max((line - bound)[active])
    # the nodes agree with the lines: below a slot's line inf, at its first node above it finite
    n, S, x = rec.values.shape
    grid = problem.soc_grid
    for t in range(0, n, 97):
        for p in range(S):
            line = rec.lines.soc[t, p]
            if not np.isfinite(line):
                assert not np.isfinite(rec.values[t, p]).any()
                continue
            assert not np.isfinite(rec.values[t, p][grid < line - 1e-12]).any()
            assert np.isfinite(rec.values[t, p][np.argmax(grid >= line - 1e-12)])


def test_a_coarse_grid_solves_a_full_pack_and_agrees_with_a_fine_one(pack):
    """37 levels of 0.02 and 4 torque points (what the error estimate asks of a 150-level solve) were
    refused; now within 0.01 g/km of 150 levels and 11 points, and of the mixed method's corridor
    (82.801 g/km, +0/-0.012, benchmarks/bench_plugin.py)."""
    coarse = optimize(pack, "WLTC_3b", method="grid", soc_levels=37, torque_points=4, error_estimate=False, **DEPLETING)
    fine = optimize(pack, "WLTC_3b", method="grid", soc_levels=150, torque_points=11, error_estimate=False, **DEPLETING)
    assert coarse.co2_g_per_km == pytest.approx(fine.co2_g_per_km, abs=0.01)
    assert fine.co2_g_per_km == pytest.approx(82.80, abs=0.02)
    assert 0.45 < fine.soc[-1] < 0.6  # the bottom does not bind at 400 g/kWh: charge is worth the grid's price


def test_a_trip_that_spends_the_pack_to_the_bottom_meets_the_mixed_method_within_their_bars():
    """From 0.45 on a 3.5 kWh pack the WLTC 3b spends the pack to the window's bottom: starts and
    pulses at the bottom, where one line for all slots lost the region (refused at 60 levels). The
    grid's optimum lies above the mixed method's converged one (it is a feasible operation of the
    same problem, replayed) by no more than the two error bars."""
    small = plugin(1)
    problem = dict(DEPLETING, soc_max=0.5, soc_initial=0.45)
    mixed = optimize(small, "WLTC_3b", **problem)
    grid = optimize(small, "WLTC_3b", method="grid", soc_levels=60, torque_points=11, **problem)
    assert grid.soc[-1] < 0.23 and mixed.soc[-1] < 0.22  # spent from 0.45 (0.221 and 0.211)
    assert grid.co2_g_per_km >= mixed.co2_g_per_km - mixed.error_estimate_g_per_km
    assert grid.co2_g_per_km - mixed.co2_g_per_km <= grid.error_estimate_g_per_km + mixed.error_estimate_g_per_km


def test_the_grids_cost_does_not_grow_with_the_pack():
    """The grid's levels span the window, not the charge: a pack of 1 and of 6 strings (3.5 and
    21 kWh) take the same levels and controls, so the same state x control evaluations to within the
    controls the pack's limits refuse: a larger pack refuses fewer, 27 % more evaluations at six
    times the charge, where the mixed method's levels grow six times (benchmarks/bench_plugin.py)."""
    counts = {}
    for strings in (1, 6):
        r = optimize(plugin(strings), "WLTC_3b", method="grid", soc_levels=40, torque_points=6, error_estimate=False,
                     **DEPLETING)
        counts[strings] = (r.settings.soc_levels, r.counts["state_control_evaluations"])
    assert counts[1][0] == counts[6][0] == 40
    assert counts[1][1] < counts[6][1] < 1.35 * counts[1][1]


def test_the_error_estimate_is_the_same_beside_the_solve_and_after_it(pack, monkeypatch):
    """With two cores the grid method's finer control grid is solved beside the main solve and the
    coarser rows after it (optimize.coarse_solves_beside); with one, all after it: the same rows,
    in the same order, and the same bar."""
    from workbench.solvers import jit

    import importlib

    opt = importlib.import_module("workbench.solvers.optimize")  # the module (the package exports its function)

    kw = dict(DEPLETING, method="grid", soc_levels=40, torque_points=6)
    futures = []
    beside_of = opt.coarse_solves_beside
    monkeypatch.setattr(opt, "coarse_solves_beside", lambda problem: futures.append(beside_of(problem)) or futures[-1])
    monkeypatch.setattr(jit, "threads", lambda: 2)
    beside = optimize(pack, "WLTC_3b", **kw)
    monkeypatch.setattr(jit, "threads", lambda: 1)
    in_turn = optimize(pack, "WLTC_3b", **kw)
    assert futures[0] is not None and futures[0].control_grid_only and futures[1] is None  # beside, then in turn
    rows = lambda r: [(row.get("soc_levels"), row.get("torque_points"), row["co2_g_per_km"])  # noqa: E731
                      for row in r.resolution_study]
    assert rows(beside) == rows(in_turn) and len(rows(beside)) == 3
    assert beside.error_estimate_g_per_km == in_turn.error_estimate_g_per_km > 0
    assert beside.counts.get("error_estimate_note") == in_turn.counts.get("error_estimate_note")
    assert beside.counts["finer_control_grid"] == in_turn.counts["finer_control_grid"]


def test_the_cli_names_the_grids_torque_points_not_a_level_current(tmp_path, capsys):
    """A grid level is not a control step (its controls are the torque points): the headline says
    the points, where a level method's says its current of one level per step."""
    from workbench.cli import main

    code = main(["optimize", "--vehicle", str(MAPS_DIR / "plugin_wagon_cng.toml"), "--cycle", "WLTC_3b", "--soc-min", "0.2",
                 "--soc-max", "0.95", "--soc-initial", "0.9", "--final-soc", "free", "--grid-co2", "400", "--method", "grid",
                 "--levels", "40", "--torque-points", "6", "--no-paper-grid", "--quiet"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "40 SoC levels in [0.2, 0.95], 6 torque points, the cost-to-go interpolated" in out, out
    assert "A per level" not in out.split("Optimal operation")[1].splitlines()[0]
