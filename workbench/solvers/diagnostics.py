"""Why a problem has no solution: the first step and the constraint, in words."""

from __future__ import annotations

import numpy as np

from ..errors import InfeasibleError
from ..units import KMH_PER_MPS
from . import kernels


def boost_reason(problem, t: int) -> str:
    """Why a traction step fails: the motor's share of the torque and the battery current it takes."""
    vehicle, req, settings = problem.vehicle, problem.required, problem.settings
    eng, mot, bat = vehicle.engine, vehicle.motor, vehicle.battery
    best = None
    for g in range(req.n_gears):
        w, treq = req.speed_radps[t, g], req.torque_nm[t, g]
        if treq <= 0 or w > mot.max_speed_radps:
            continue
        ce = eng.max_torque_nm(max(w, eng.idle_speed_radps)) if w <= eng.max_speed_radps else 0.0
        t_em = max(treq - ce, 0.0) / vehicle.motor_ratio
        if t_em > mot.max_torque_nm(w):
            continue
        i_m = float(mot.current_a_at(w, t_em))
        i_b = float(bat.current_from_power_a(settings.soc_max, -i_m * mot.u_meas_v - vehicle.auxiliary_power_w))
        if best is None or (np.isfinite(i_b) and -i_b < best[3]):
            best = (g, t_em, i_m, -i_b if np.isfinite(i_b) else np.inf)
    if best is None:
        return ""
    g, t_em, i_m, i_b = best
    limit = f"{bat.max_discharge_current_a:g} A" if np.isfinite(bat.max_discharge_current_a) else "no current limit"
    taken = f"{i_b:.1f} A" if np.isfinite(i_b) else "more than the pack's maximum power"
    return (f": at best gear {g + 1} needs {t_em:.1f} N m from the motor ({i_m:.1f} A at {mot.u_meas_v:g} V), which takes "
            f"{taken} from the battery even at SoC {settings.soc_max}; the battery allows {limit}")


def diagnose_exact(problem, cost, block_of_level, k_lo, target):
    """Raise the InfeasibleError that says where the exact method's problem fails; cost (n, B, K)."""
    req, settings, name = problem.required, problem.settings, problem.cycle.name
    soc_grid = problem.soc_grid
    n = cost.shape[0]
    dead = np.nonzero(~np.isfinite(cost).any(axis=(1, 2)))[0]
    if dead.size:
        t = int(dead[0])
        raise InfeasibleError(
            f"{name}: step {t} (t = {req.time_s[t]:g} s, {req.speed_mps[t] * KMH_PER_MPS:.1f} km/h, "
            f"{req.acceleration_mps2[t]:.2f} m/s^2, grade {100 * req.grade_m_per_m[t]:.1f} %): no gear and mode can take "
            f"this step at any SoC level ({dead.size} such steps in all){boost_reason(problem, t)}",
            step=t, time_s=float(req.time_s[t]))
    reach = np.zeros((n + 1, len(soc_grid)), np.bool_)
    kernels.reachable_levels(cost, block_of_level, k_lo, problem.initial_level, reach)
    for t in range(n):
        if not reach[t + 1].any():
            raise InfeasibleError(
                f"{name}: step {t} (t = {req.time_s[t]:g} s, {req.speed_mps[t] * KMH_PER_MPS:.1f} km/h): no "
                f"transition keeps the SoC inside the window [{settings.soc_min}, {settings.soc_max}] from any SoC "
                f"reachable so far ({soc_grid[reach[t]].min():.4f}-{soc_grid[reach[t]].max():.4f})",
                step=t, time_s=float(req.time_s[t]))
    target_level = None if target is None else int(np.argmin(np.abs(soc_grid - target)))
    if settings.is_augmented and (target is None or reach[n, target_level]):
        raise InfeasibleError(f"{name}: the problem is feasible without the driveability constraints, but no path "
                              f"keeps them (no shift when braking: {settings.no_shift_when_braking}, minimum time "
                              f"between shifts {settings.min_shift_interval_s:g} s)")
    if target is not None:
        r = np.nonzero(reach[n])[0]
        raise InfeasibleError(
            f"{name}: the final SoC {target:.4f} cannot be reached: at the end of the cycle (step {n}) the "
            f"reachable SoC is {soc_grid[r[0]]:.4f}-{soc_grid[r[-1]]:.4f} inside the window "
            f"[{settings.soc_min}, {settings.soc_max}]", step=n, time_s=float(req.time_s[-1] + req.step_s))
    raise InfeasibleError(f"{name}: no feasible solution (final SoC rule {settings.final_soc})")
