"""The DP optimum against causal strategies, with SoC correction."""

from __future__ import annotations

import dataclasses
import time

from ..errors import WorkbenchError
from ..progress import bar
from ..solvers.base import soc_corrected_co2_g
from ..solvers.optimize import load_cycle, load_vehicle, optimize
from ..solvers.result import with_error_bar
from ..solvers.settings import Settings
from ..units import KM_PER_M
from .simulator import simulate
from .strategies import ECMS, RuleBased, tune_ecms


def soc_corrected_g_per_km(result, price_g_per_soc: float) -> float:
    """g CO2/km with the final SoC difference charged (or credited) at ``price_g_per_soc``, so that
    results that end at different SoC compare: (CO2 - price (SoC_end - SoC_start)) / distance."""
    return soc_corrected_co2_g(result.co2_g, price_g_per_soc, result.soc[-1], result.soc[0]) / (result.distance_m * KM_PER_M)


def soc_correction_factor(vehicle, cycle, settings: Settings | None = None, delta: float = 0.005) -> float:
    """g CO2 per unit of SoC on this cycle: the DP optimum's marginal cost of the final SoC,
    (CO2(final = s0 - d) - CO2(final = s0 + d)) / (2 d). For an RC pack, whose second state the DP
    does not hold, the optimum of its steady-state reduction (:meth:`Vehicle.with_steady_state_battery`)."""
    vehicle = load_vehicle(vehicle).with_steady_state_battery()
    s = dataclasses.replace(settings or Settings(), error_estimate=False)
    s0 = s.initial_soc
    lo = optimize(vehicle, cycle, dataclasses.replace(s, final_soc=s0 - delta), with_reference=False)
    hi = optimize(vehicle, cycle, dataclasses.replace(s, final_soc=s0 + delta), with_reference=False)
    return (hi.co2_g - lo.co2_g) / (hi.soc[-1] - lo.soc[-1])  # the end SoC reached (at or above the target)


def compare(vehicle, cycle, settings: Settings | None = None, strategies=None, progress=None, extra=()):
    """The DP and the strategies on one cycle: a DataFrame with SoC-corrected figures.

    ``strategies=None`` runs the shipped set (ECMS tuned on this cycle, the rule-based strategy,
    A-ECMS); ``extra`` strategies (a recorded trajectory, your own) are added to it."""
    vehicle = load_vehicle(vehicle)
    cycle = load_cycle(cycle)
    settings = settings or Settings()
    say = progress or (lambda line: None)
    strategies, extra = (None if strategies is None else list(strategies)), list(extra)
    runs = 3 + (3 if strategies is None else len(strategies)) + len(extra)  # the tuning of ECMS is one run
    with bar(runs, f"{cycle.name}: the DP and the strategies", unit="run") as shown:
        table, results = _compare(vehicle, cycle, settings, strategies, extra, say, shown)
    return table, results


def _compare(vehicle, cycle, settings, strategies, extra, say, shown):
    import pandas as pd

    # the DP holds one state (the SoC): an RC pack's optima are those of its steady-state Rint
    # reduction (R_0 + R_1), and say so; the strategies drive the RC pack itself
    solved = vehicle.with_steady_state_battery()
    on = "" if solved is vehicle else ", on the steady-state Rint reduction R_0 + R_1"
    if on:
        say(f"the DP columns are computed on the RC pack's steady-state Rint reduction (R_0 + R_1 = R_i(SoC) + "
            f"{vehicle.battery.polarisation_resistance_ohm:.4g} Ohm): the DP holds one state, the SoC, not the "
            "polarisation voltage; the strategies drive the RC pack")
    dp = optimize(solved, cycle, settings)
    shown.update()
    paper = optimize(solved, cycle, dataclasses.replace(settings, method="exact", soc_levels=1000, error_estimate=False),
                     with_reference=False)
    shown.update()
    grid = optimize(solved, cycle, dataclasses.replace(settings, method="grid", soc_levels=200, torque_points=21,
                                                       error_estimate=False), with_reference=False)
    shown.update()
    lam = soc_correction_factor(solved, cycle, settings)
    say(f"DP optimum {with_error_bar(dp.co2_g_per_km, dp.co2_error_estimate_g_per_km)} ({dp.method}, {dp.settings.soc_levels} levels{on}); the paper's exact "
        f"levels {paper.co2_g_per_km:.2f}, the grid method {grid.co2_g_per_km:.2f}; SoC correction {lam:.1f} g per unit SoC")
    results = {f"DP, {dp.method} ({dp.settings.soc_levels} levels){on}": dp, f"DP, the paper's exact levels (1000){on}": paper,
               f"DP, grid method (200 levels, 21 torques){on}": grid}
    if strategies is None:
        s_star, ecms = tune_ecms(vehicle, cycle, settings, price_g_per_soc=lam)
        ecms.method = f"ECMS (s = {s_star:.3f}, tuned)"
        results[f"ECMS (tuned s = {s_star:.3f})"] = ecms
        say(f"ECMS tuned: s = {s_star:.3f}")
        shown.update()
        strategies = [RuleBased(), ECMS(adaptive=True)]
    failed = {}
    for st in list(strategies) + list(extra):
        t0 = time.perf_counter()
        try:
            results[st.name] = simulate(vehicle, cycle, st, settings, with_reference=False)
        except WorkbenchError as e:  # a strategy that breaks a limit fails its own row, not the table
            failed[st.name] = str(e)
            say(f"{st.name}: failed: {e}")
            shown.update()
            continue
        shown.update()
        say(f"{st.name}: {results[st.name].co2_g_per_km:.2f} g/km in {time.perf_counter() - t0:.1f} s")
    rows = []
    best = min(soc_corrected_g_per_km(r, lam) for r in (dp, paper, grid))
    for name, r in results.items():
        corrected = soc_corrected_g_per_km(r, lam)
        summary = r.summary()
        rows.append({"strategy": name, "co2_g_per_km": r.co2_g_per_km, "error_estimate_g_per_km": r.co2_error_estimate_g_per_km,
                     "soc_final": float(r.soc[-1]),
                     "soc_corrected_co2_g_per_km": corrected, "gap_to_optimum_percent": 100 * (corrected / best - 1),
                     "gear_shifts_per_min": summary["gear_shifts_per_min"], "engine_starts": summary["engine_starts"],
                     "runtime_s": r.runtime_s, "failure": None})
    for name, reason in failed.items():
        rows.append({"strategy": name, "co2_g_per_km": float("nan"), "error_estimate_g_per_km": None,
                     "soc_final": float("nan"), "soc_corrected_co2_g_per_km": float("nan"),
                     "gap_to_optimum_percent": float("nan"), "gear_shifts_per_min": float("nan"),
                     "engine_starts": float("nan"), "runtime_s": float("nan"), "failure": reason})
    table = pd.DataFrame(rows)
    table.attrs["soc_correction_g_per_unit_soc"] = lam
    table.attrs["optimum_battery"] = (f"the RC pack's steady-state Rint reduction ({solved.name}): the DP holds one state"
                                      if on else "the vehicle's own battery model")
    table.attrs["soc_correction_method"] = ("CO2 equivalent of the final SoC difference at the DP optimum's marginal cost of "
                                            "charge on this cycle: central difference of the optimum over final SoC +-0.005")
    return table, results
