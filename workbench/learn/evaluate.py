"""The learned strategies against the optimum and the shipped strategies on held-out cycles
(issue 24, item 3).

:func:`evaluate` runs, on each cycle: the DP optimum (the workbench's default method with its
error bar), ECMS tuned to sustain the charge on that very cycle (it knows the cycle: a bound
for ECMS, not a real-time strategy), A-ECMS, the predictive controller with a 20 s preview
(:class:`~workbench.control.predictive.Predictive`), and every learned strategy of every model
(:mod:`workbench.learn.policies`), the first model's also with noisy speed and SoC sensors.
Every row is SoC-corrected at the DP optimum's marginal cost of charge on the cycle
(:func:`~workbench.control.compare.soc_correction_factor`), as ``workbench compare`` ranks
strategies. A cycle any model was trained on is refused: the evaluation is on held-out cycles
only.
"""

from __future__ import annotations

import time

import numpy as np

from ..control.compare import soc_correction_factor, soc_corrected_g_per_km
from ..control.simulator import simulate
from ..control.strategies import ECMS, tune_ecms
from ..errors import InputError, WorkbenchError
from ..models.cycle import DriveCycle
from ..progress import bar, say
from ..solvers.optimize import load_cycle, load_vehicle, optimize
from ..solvers.settings import Settings
from .dataset import HELD_OUT
from .model import Model, load
from .policies import Imitation, LearnedPriceECMS

NOISE = {"speed_noise_mps": 0.5, "soc_noise": 0.005}   # sensors: 0.5 m/s and 0.5 % of SoC (1 sigma)
PREDICTIVE_HORIZON_S = 20.0


def learned_strategies(model: Model, label: str, **noise) -> list:
    """The learned strategies of one model."""
    tag = f" {label}" if label else ""
    return [Imitation(model, imitate="prior", name=f"learned prior, {model.header.get('prior_g', 0.3):g} g{tag}", **noise),
            Imitation(model, imitate="engine", name=f"imitated engine + learned price{tag}", **noise),
            Imitation(model, imitate="slot", name=f"imitated gear and engine + learned price{tag}", **noise),
            Imitation(model, imitate="all", name=f"imitation{tag}", **noise),
            LearnedPriceECMS(model, name=f"ECMS at the learned price{tag}", **noise)]


def evaluate(models, cycles=HELD_OUT, vehicle=None, settings: Settings | None = None, predictive: bool = True,
             noise: dict | None = NOISE, progress: bool = True):
    """The evaluation table: a row per (cycle, strategy).

    Parameters
    ----------
    models : dict of name -> Model or model file, or one of them
        The learned models (``{"network": ..., "linear": ...}``).
    cycles : sequence of str or DriveCycle
        The held-out cycles; one that any model was trained on is refused.
    predictive : bool
        Run the predictive controller (a 20 s preview) too.
    noise : dict, optional
        The sensor noise of the robustness rows (the first model's strategies once more).

    Returns
    -------
    pandas.DataFrame
        ``cycle, strategy, co2_g_per_km, soc_final, soc_corrected_co2_g_per_km, gap_to_dp_percent,
        dp_error_bar_percent, engine_starts, gear_shifts, infeasible_requests, decisions_per_s, runtime_s,
        failure``; ``attrs["goal"]`` whether the strategy named in advance (the first model's
        learned prior) came within 1.5 % of the DP and beat A-ECMS on each cycle (:func:`goal`).
    """
    import pandas as pd

    from ..control.predictive import Predictive

    if isinstance(models, (Model, str)) or hasattr(models, "__fspath__"):
        models = {"": models}
    models = {k: (m if isinstance(m, Model) else load(m)) for k, m in dict(models).items()}
    if not models:
        raise InputError("evaluate", "models", "no model to evaluate")
    vehicle = load_vehicle(vehicle)
    first = next(iter(models.values()))
    trained = first.header["settings"]
    settings = settings or Settings(step_s=trained["step_s"], soc_min=trained["soc_min"], soc_max=trained["soc_max"],
                                    transitions=trained["transitions"])
    for label, m in models.items():
        h = m.header["settings"]
        asked = {"step_s": settings.step_s, "soc_min": settings.soc_min, "soc_max": settings.soc_max,
                 "transitions": settings.transitions}
        differ = {k: (h.get(k), v) for k, v in asked.items() if h.get(k) != v}
        if differ:
            raise InputError("evaluate", "settings", f"model {label or m.kind!r} was trained on optima with "
                             f"{ {k: a for k, (a, _) in differ.items()} }, the evaluation asks for "
                             f"{ {k: b for k, (_, b) in differ.items()} }: evaluate with the settings it was trained for")
    cycles = [load_cycle(c) for c in ([cycles] if isinstance(cycles, (str, DriveCycle)) else cycles)]
    if not cycles:
        raise InputError("evaluate", "cycles", "no held-out cycle to evaluate on")
    for c in cycles:
        for label, m in models.items():
            trained = m.split.is_trained_on(c)
            if trained is not None:
                raise InputError("evaluate", f"cycle '{c.name}'", f"model {label or m.kind!r} was trained on it (as "
                                 f"'{trained}'): evaluate on held-out cycles only")
        for label, m in models.items():
            m.check_vehicle(vehicle, settings.step_s, source=f"model {label or m.kind!r}")
    rows = []
    per_cycle = 4 + 5 * len(models) + (5 if noise else 0)
    with bar(len(cycles) * per_cycle, "the learned strategies against the optimum", unit="run") as shown:
        for c in cycles:
            rows += _cycle_rows(vehicle, c, settings, models, predictive, noise, shown, progress, Predictive)
    table = pd.DataFrame(rows)
    table.attrs["goal"] = goal(table)
    return table


def _cycle_rows(vehicle, cycle, settings, models, predictive, noise, shown, progress, Predictive) -> list:
    t0 = time.perf_counter()
    dp = optimize(vehicle, cycle, settings, with_reference=False)
    lam = soc_correction_factor(vehicle, cycle, settings)
    shown.update()
    best = soc_corrected_g_per_km(dp, lam)
    bar_pct = 100 * (dp.co2_error_estimate_g_per_km or 0.0) / dp.co2_g_per_km
    km = dp.distance_m / 1000.0

    def row(name, r, strategy=None, runtime_s=None, failure=None):
        if r is None:
            return {"cycle": cycle.name, "strategy": name, "co2_g_per_km": np.nan, "soc_final": np.nan,
                    "soc_corrected_co2_g_per_km": np.nan, "gap_to_dp_percent": np.nan, "dp_error_bar_percent": bar_pct,
                    "engine_starts": np.nan, "gear_shifts": np.nan, "infeasible_requests": np.nan, "decisions_per_s": np.nan,
                    "runtime_s": runtime_s, "failure": failure}
        corrected = soc_corrected_g_per_km(r, lam)
        return {"cycle": cycle.name, "strategy": name, "co2_g_per_km": r.co2_g_per_km, "soc_final": float(r.soc[-1]),
                "soc_corrected_co2_g_per_km": corrected, "gap_to_dp_percent": 100 * (corrected / best - 1),
                "dp_error_bar_percent": bar_pct, "engine_starts": r.engine_starts, "gear_shifts": r.gear_shifts,
                "infeasible_requests": getattr(strategy, "infeasible_requests", np.nan),
                "decisions_per_s": (strategy.decisions_per_s() if hasattr(strategy, "decisions_per_s")
                                    else r.soc.size / max(runtime_s or r.runtime_s, 1e-9)),
                "runtime_s": runtime_s if runtime_s is not None else r.runtime_s, "failure": None}

    rows = [row("DP optimum", dp, runtime_s=time.perf_counter() - t0)]
    rows[0]["decisions_per_s"] = np.nan
    t1 = time.perf_counter()
    s_star, tuned = tune_ecms(vehicle, cycle, settings, price_g_per_soc=lam)
    rows.append(row(f"ECMS (tuned on the cycle, s = {s_star:.3f})", tuned, runtime_s=time.perf_counter() - t1))
    shown.update()
    runs = [ECMS(adaptive=True)]
    if predictive:
        runs.append(Predictive(horizon_s=PREDICTIVE_HORIZON_S))
    else:
        shown.update()
    for label, m in models.items():
        runs += learned_strategies(m, f"({label})" if label else "")
    if noise:
        label, m = next(iter(models.items()))
        runs += learned_strategies(m, f"({label}, noisy speed and SoC)" if label else "(noisy speed and SoC)", **noise)
    for st in runs:
        t2 = time.perf_counter()
        try:
            r = simulate(vehicle, cycle, st, settings, with_reference=False)
            rows.append(row(st.name, r, st, time.perf_counter() - t2))
        except WorkbenchError as e:  # a strategy that breaks a limit fails its own row
            rows.append(row(st.name, None, runtime_s=time.perf_counter() - t2, failure=str(e)))
        shown.update()
        if progress:
            say(f"{cycle.name}: {st.name}: {rows[-1]['soc_corrected_co2_g_per_km']:.2f} g/km")
    return rows


def goal(table) -> dict:
    """Issue 24's goal per cycle for the strategy named in advance, the first model's learned
    prior (the first learned row: not the best of the rows on the held-out cycle, which would be a
    choice made on the test): within 1.5 % of the DP and below A-ECMS."""
    out = {}
    for cycle, part in table.groupby("cycle", sort=False):
        learned = part[part.strategy.str.startswith("learned prior") & ~part.strategy.str.contains("noisy")]
        a = part[part.strategy == "A-ECMS"]["soc_corrected_co2_g_per_km"]
        if learned.empty or learned.soc_corrected_co2_g_per_km.isna().all():
            out[cycle] = {"strategy": None, "within_1_5_percent": False, "better_than_a_ecms": False}
            continue
        k = learned.index[0]
        gap = float(learned.loc[k, "gap_to_dp_percent"])
        mine = float(learned.loc[k, "soc_corrected_co2_g_per_km"])
        # an A-ECMS that cannot drive the cycle (it leaves the SoC window) is beaten by one that can
        beaten = bool(a.size) and np.isfinite(mine) and (not np.isfinite(float(a.iloc[0])) or mine < float(a.iloc[0]))
        out[cycle] = {"strategy": learned.loc[k, "strategy"], "gap_to_dp_percent": gap,
                      "within_1_5_percent": bool(np.isfinite(gap) and gap <= 1.5), "better_than_a_ecms": beaten,
                      "a_ecms_failed": bool(a.size) and not np.isfinite(float(a.iloc[0]))}
    return out
