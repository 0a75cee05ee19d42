"""Answers a researcher can trust: brute force against independent physics, replays with
auxiliaries, the error estimate against fine solves, resolution in physical terms, feasibility
and the physics fixes (engine inertia only while coupled, the shift timer)."""

import dataclasses
import itertools
import math

import numpy as np
import pytest

from conftest import constant_cycle, method_names
from workbench import DriveCycle, InfeasibleError, InputError, Mode, Settings, optimize, replay, required_torques
from workbench.errors import ReplayError
from workbench.solvers.optimize import prepare

QUIET = dict(with_reference=False, error_estimate=False)


# ------------------------------------------------------------------------------------------
# Brute force against an independent implementation of the physics (not the power-train module)
# ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def odd_hybrid(hybrid):
    """All five gears, a geared motor, lossy charging, different charge and discharge resistances
    and current limits: every rule has a chance to matter."""
    bat = dataclasses.replace(hybrid.battery, coulombic_efficiency=0.93, r_charge_ohm=hybrid.battery.r_charge_ohm * 1.6,
                              max_charge_current_a=45.0, max_discharge_current_a=70.0)
    return dataclasses.replace(hybrid, battery=bat, motor_ratio=1.3)


def independent_stage_cost(v, req, t, soc, k_step, dq, dt):
    """Least CO2 [g] of a step of ``k_step`` SoC levels (charge dq [A s] per level) over every gear
    and mode, written from the paper's equations and the exact method's documented rules, without
    the power-train module: engine on within eq. 4.2, recuperation up to the share, standstill
    charging up to the engine's full load, and the modes of fixed current (electric driving at
    the level of least discharge at or beyond its need, the engine alone, the friction brakes, all
    off) at their level. No auxiliaries here: the motor without current draws nothing."""
    bat, mot, eng = v.battery, v.motor, v.engine
    eta = bat.coulombic_efficiency
    current = k_step * dq / dt / (eta if k_step > 0 else 1.0)                   # eq. 4.1
    if current > bat.max_charge_current_a + 1e-9 or -current > bat.max_discharge_current_a + 1e-9:
        return math.inf
    u = float(bat.u_internal(soc))
    r_i = float(np.interp(soc, bat.soc, bat.r_charge_ohm if current >= 0 else bat.r_discharge_ohm))
    p_b = (u + r_i * current) * current                                        # eqs. 2.7, 2.9
    i_m = -p_b / mot.u_meas_v                                                  # eq. 2.6
    k = v.motor_ratio
    best = 0.0 if k_step == 0 and req.standstill[t] else math.inf             # standstill, all off
    if req.standstill[t]:
        w = v.standstill_charging_speed_radps
        te = float(mot.torque_from_current_nm(w * k, i_m)[0])
        # the motor generates at most what the engine can give at the charging speed
        if np.isfinite(te) and -float(eng.max_torque_nm(w)) / k - 1e-9 <= te <= 1e-9:
            best = min(best, float(eng.co2_rate_g_per_s(w, max(-k * te, 0.0))) * dt)
        return best
    for g in range(req.n_gears):
        w = req.speed_radps[t, g]
        wm = w * k
        if wm > mot.max_speed_radps:
            continue
        te = float(mot.torque_from_current_nm(wm, i_m)[0])
        coupled, decoupled = req.torque_nm[t, g], req.decoupled_torque_nm[t, g]
        w_ce = max(w, eng.idle_speed_radps)
        t_full = float(eng.max_torque_nm(w_ce))
        if coupled > 0 and w <= eng.max_speed_radps:
            tce = coupled - k * te
            if np.isfinite(te) and -1e-9 <= tce <= t_full + 1e-9 and te <= coupled / k + 1e-9:
                best = min(best, float(eng.co2_rate_g_per_s(w_ce, max(tce, 0.0))) * dt)  # engine on, eq. 4.2
            if k_step == 0 and coupled <= t_full:
                best = min(best, float(eng.co2_rate_g_per_s(w_ce, coupled)) * dt)   # the engine alone
        if decoupled > 0 and decoupled / k <= float(mot.max_torque_nm(wm)):
            # electric driving: the first level at or beyond the need, on the discharge side
            p_need = -float(mot.current_a_at(wm, decoupled / k)) * mot.u_meas_v
            i_need = float(bat.current_from_power_a(soc, p_need))
            if np.isfinite(i_need) and k_step == math.floor(i_need * dt / dq + 1e-9) and np.isfinite(te):
                best = min(best, 0.0)
        if decoupled <= 0:
            if k_step == 0:
                best = min(best, 0.0)                                           # the friction brakes alone
            if np.isfinite(te) and v.recuperation_share * decoupled / k - 1e-9 <= te <= 1e-9:
                best = min(best, 0.0)                                           # recuperation, at most the share
    return best


def brute_force_exact_levels(v, cycle, levels, soc_min, soc_max, final="sustain"):
    """The optimum over every sequence of level steps (the exact method's state space)."""
    req = required_torques(v, cycle, 0.5)
    grid = soc_min + (soc_max - soc_min) / levels * np.arange(levels + 1)
    dq = (soc_max - soc_min) / levels * v.battery.capacity_as
    i0 = levels // 2
    target = None if final == "free" else i0
    cost = {}
    best = math.inf
    for seq in itertools.product(range(-levels, levels + 1), repeat=req.n_steps):
        if target is not None and i0 + sum(seq) != target:
            continue
        i, total = i0, 0.0
        for t, kstep in enumerate(seq):
            j = i + kstep
            if not 0 <= j <= levels:
                total = math.inf
                break
            key = (t, i, kstep)
            if key not in cost:
                cost[key] = independent_stage_cost(v, req, t, grid[i], kstep, dq, 0.5)
            total += cost[key]
            i = j
        best = min(best, total)
    return best


@pytest.mark.parametrize("speeds, final", [([10.0, 11.0, 12.5, 12.0, 10.5], "sustain"), ([0.0, 0.0, 0.0, 1.5, 3.0], "sustain"),
                                           ([30.0, 30.1, 30.0, 29.9, 30.0], "free"), ([2.0, 2.6, 3.2, 3.8, 4.4], "sustain"),
                                           ([9.0, 8.0, 7.0, 6.0, 5.0], "free")],
                         ids=["accelerating-then-braking", "standstill-charging-then-launch", "top-gear-cruise",
                              "electric-launch", "recuperating-deceleration"])
def test_the_exact_method_equals_an_independent_brute_force_with_every_rule_active(odd_hybrid, speeds, final):
    from workbench.solvers.exact import ExactSolver

    levels, lo, hi = 8, 0.597, 0.603
    cycle = constant_cycle(speeds)
    settings = dict(soc_min=lo, soc_max=hi, soc_levels=levels, method="exact", voltage_blocks=levels + 1, final_soc=final,
                    error_estimate=False)
    trajectory = ExactSolver().solve(prepare(odd_hybrid, cycle, Settings(**settings)), lambda line: None)
    bf = brute_force_exact_levels(odd_hybrid, cycle, levels, lo, hi, final)
    assert np.isfinite(bf)
    assert trajectory.objective_g == pytest.approx(bf, rel=1e-9, abs=1e-12)
    # the DP's own battery model gives the currents it claims
    dq = (hi - lo) / levels * odd_hybrid.battery.capacity_as
    k = np.round(np.diff(trajectory.soc) / ((hi - lo) / levels)).astype(int)
    np.testing.assert_allclose(trajectory.battery_current_a, np.where(k > 0, k * dq / 0.5 / 0.93, k * dq / 0.5), atol=1e-9)


def test_the_top_gear_case_needs_the_top_gear(odd_hybrid):
    # without the fifth gear the brute force's optimum of that case is dearer: a solver that
    # skipped the top gear could not pass the equality above
    cycle = constant_cycle([30.0, 30.1, 30.0, 29.9, 30.0])
    four_gears = dataclasses.replace(odd_hybrid, gear_ratios=odd_hybrid.gear_ratios[:4],
                                     driveline_efficiency=odd_hybrid.driveline_efficiency[:4])
    five = brute_force_exact_levels(odd_hybrid, cycle, 8, 0.597, 0.603, "free")
    assert brute_force_exact_levels(four_gears, cycle, 8, 0.597, 0.603, "free") > five + 0.01


# ------------------------------------------------------------------------------------------
# The grid method against a brute force that builds its controls from the physics
# ------------------------------------------------------------------------------------------
def independent_grid_controls(v, req, t, points):
    """(CO2 [g], battery power [W]) of every control of a step, from the equations: engine on with
    the motor on a torque grid across eq. 4.2's window, electric driving, the engine alone, and in
    braking recuperation up to the share, or the friction brakes."""
    mot, eng, k = v.motor, v.engine, v.motor_ratio
    out = []
    for g in range(req.n_gears):
        w = req.speed_radps[t, g]
        wm = w * k
        if wm > mot.max_speed_radps:
            continue
        t_gen, t_mot = float(mot.min_torque_nm(wm)), float(mot.max_torque_nm(wm))
        coupled, decoupled = req.torque_nm[t, g], req.decoupled_torque_nm[t, g]
        w_ce = max(w, eng.idle_speed_radps)
        power = lambda te: -float(mot.current_a_at(wm, te)) * mot.u_meas_v - v.auxiliary_power_w  # noqa: E731
        if coupled > 0 and w <= eng.max_speed_radps:
            t_max = float(eng.max_torque_nm(w_ce))
            lo, hi = max(t_gen, (coupled - t_max) / k), min(t_mot, coupled / k)
            if lo <= hi:
                for te in np.linspace(lo, hi, points):
                    out.append((float(eng.co2_rate_g_per_s(w_ce, max(coupled - k * te, 0.0))) * 0.5, power(te)))
            if coupled <= t_max:
                out.append((float(eng.co2_rate_g_per_s(w_ce, coupled)) * 0.5, -v.auxiliary_power_w))
        if decoupled > 0 and decoupled / k <= t_mot:
            out.append((0.0, power(decoupled / k)))
        if decoupled <= 0:
            for te in np.linspace(max(t_gen, v.recuperation_share * decoupled / k), 0.0, points):
                out.append((0.0, power(te)))
            out.append((0.0, -v.auxiliary_power_w))
    return out


@pytest.mark.parametrize("final", ["free", "sustain"])
def test_the_grid_method_equals_a_brute_force_over_controls_built_from_the_physics(odd_hybrid, final):
    v = odd_hybrid
    cycle = constant_cycle([10.0, 10.5, 11.0, 10.2])
    r = optimize(v, cycle, soc_min=0.599, soc_max=0.601, soc_levels=2000, method="grid", torque_points=3,
                 final_soc=final, transitions="free", **QUIET)  # the brute force's model
    req = required_torques(v, cycle, 0.5)
    controls = [independent_grid_controls(v, req, t, 3) for t in range(req.n_steps)]
    bat = v.battery
    best = math.inf
    for seq in itertools.product(*controls):
        soc, total = 0.6, 0.0
        for co2, p in seq:
            i_b = float(bat.current_from_power_a(soc, p))
            if not np.isfinite(i_b) or i_b > bat.max_charge_current_a or -i_b > bat.max_discharge_current_a:
                total = math.inf
                break
            soc += float(bat.soc_rate_per_s(i_b)) * 0.5
            if not 0.599 - 1e-12 <= soc <= 0.601 + 1e-12:
                total = math.inf
                break
            total += co2
        if final == "sustain" and soc < 0.6 - 1e-12:  # the end at or above the start: the boundary line matters
            total = math.inf
        best = min(best, total)
    assert np.isfinite(best)
    assert r.co2_g >= best - 1e-9          # a feasible path cannot beat the optimum over the same controls
    assert r.co2_g == pytest.approx(best, rel=1e-3)


# ------------------------------------------------------------------------------------------
# Every method replays to its own SoC and CO2, auxiliaries included
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("method", method_names())
def test_every_method_replays_with_auxiliaries_and_coulombic_losses(hybrid, nedc, method):
    v = dataclasses.replace(hybrid, auxiliary_power_w=500.0,
                            battery=dataclasses.replace(hybrid.battery, coulombic_efficiency=0.95))
    ece = nedc.slice(0, 390)
    try:
        r = optimize(v, ece, method=method, **QUIET)
    except InputError as e:  # the exact-level method: its levels cannot take this problem, and it says so
        assert f"{method} method" in str(e) or f"method '{method}'" in str(e), e
        pytest.skip(f"method {method} refuses this problem, naming itself: {e}")
    rp = replay(v, ece, r)
    np.testing.assert_allclose(rp["soc"], r.soc, atol=1e-12)
    assert rp["co2_g"] == pytest.approx(r.co2_g, rel=1e-12)
    assert r.summary()["soc_final_replayed"] == pytest.approx(r.soc[-1], abs=1e-12)
    # charge-sustaining: at or above the start, or (the mixed method's soft end) within its band below
    band = r.counts.get("end_band_levels", 0.0) * r.settings.delta_soc
    assert r.soc[-1] >= r.soc[0] - band - 1e-12


def test_the_auxiliaries_cost_at_least_their_energy_at_the_engines_best_efficiency(hybrid, nedc):
    base = optimize(hybrid, nedc, **QUIET)
    aux = optimize(dataclasses.replace(hybrid, auxiliary_power_w=500.0), nedc, **QUIET)
    energy_j = 500.0 * 1180.0                                         # 590 kJ over the NEDC
    best_g_per_j = float(np.nanmin(hybrid.engine.specific_co2_map_g_per_kwh())) / 3.6e6
    # the CO2 with the charge the soft end lacks priced (the headline's)
    assert (aux.co2_g + aux.end_correction_g) - (base.co2_g + base.end_correction_g) >= energy_j * best_g_per_j  # >= 97 g
    band = aux.counts.get("end_band_levels", 0.0) * aux.settings.delta_soc
    assert aux.soc[-1] >= aux.soc[0] - band - 1e-12
    assert aux.counts["soc_final_replayed"] == pytest.approx(aux.soc[-1], abs=1e-12)


def test_a_result_that_does_not_replay_is_an_error_not_a_result(hybrid, nedc):
    # one voltage block: U_i and R_i of the window's centre for every level, which the replay does not share
    with pytest.raises(ReplayError, match=r"does not replay: its SoC 0.60000 at the end, replayed 0.5[0-9]+.*voltage_blocks"):
        optimize(hybrid, nedc, method="exact", soc_levels=1000, voltage_blocks=1, **QUIET)
    # the auxiliaries' current rounded to levels is refused before the replay, with its numbers (test_peer_problems.py)
    with pytest.raises(InputError, match=r"the 500 W of auxiliaries draw [\d.]+ A from the battery where the machines are off"):
        optimize(dataclasses.replace(hybrid, auxiliary_power_w=500.0), nedc, method="exact", soc_levels=1000, **QUIET)


# ------------------------------------------------------------------------------------------
# The error estimate
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("cycle_name, part", [("NEDC", (0, 195)), ("NEDC", (780, 1180)), ("UDDS", (0, 505))])
def test_the_error_estimate_brackets_the_error_against_a_fine_solve(hybrid, cycle_name, part):
    cycle = DriveCycle.load(cycle_name).slice(*part)
    r = optimize(hybrid, cycle, with_reference=False)
    fine = optimize(hybrid, cycle, soc_levels=8 * r.settings.soc_levels, **QUIET)
    assert r.error_estimate_g_per_km is not None
    assert [row["soc_levels"] for row in r.resolution_study] == [r.settings.soc_levels, r.settings.soc_levels // 2,
                                                                 r.settings.soc_levels // 4]
    assert abs(r.co2_g_per_km - fine.co2_g_per_km) <= r.error_estimate_g_per_km + 1e-9
    assert fine.co2_g_per_km <= r.co2_g_per_km + 1e-9 + r.error_estimate_g_per_km


def test_the_error_bar_covers_the_artemis_motorway_case_the_bare_change_of_the_resolution_study_missed(hybrid):
    # issue 25: the larger change of the resolution study alone (0.0102 g/km) was below the
    # error against a solve at 8 times the levels (0.0182; at 16 times 0.0199); the bound of the
    # corpus of benchmarks/bench_error_bar.py, 2.5 times that change, covers it
    r = optimize(hybrid, "Artemis_motorway_130", with_reference=False)
    fine = optimize(hybrid, "Artemis_motorway_130", soc_levels=8 * r.settings.soc_levels, **QUIET)
    j = [row["co2_g_per_km"] for row in r.resolution_study]
    bare = max(abs(j[0] - j[1]), abs(j[1] - j[2]))
    error = r.co2_g_per_km - fine.co2_g_per_km
    # (since the soft end of issue 26 the bare change covers this case too: the bound still does)
    assert error <= r.error_estimate_g_per_km
    assert r.error_estimate_g_per_km == pytest.approx(2.5 * bare, rel=1e-12)


def test_every_result_says_its_error_estimate_is_a_one_sided_bound(nedc_result):
    s = nedc_result.summary()
    assert "one-sided" in s["error_estimate_kind"] and "below" in s["error_estimate_kind"]
    e = nedc_result.error_estimate_g_per_km
    assert f"{nedc_result.co2_g_per_km:.2f} (+0/-{e:.2f}) g CO2/km" in repr(nedc_result)


def test_where_a_coarser_resolution_is_refused_the_estimate_refines_instead_of_vanishing(hybrid, nedc):
    # a motor five times larger behind the same pack: the level current sits at its cap (a quarter
    # of the pack's 100 A), and four times coarser is more than the pack can take; the estimate
    # was None with the reason only in the counts
    big = dataclasses.replace(hybrid, motor=hybrid.motor.scaled(5.0))
    lines = []
    r = optimize(big, nedc.slice(0, 195), with_reference=False, progress=lines.append)
    levels = [row["soc_levels"] for row in r.resolution_study]
    assert r.error_estimate_g_per_km is not None and r.error_estimate_g_per_km >= 0
    assert levels == [r.settings.soc_levels, r.settings.soc_levels // 2, r.settings.soc_levels // 4]
    assert "estimated from finer resolutions" in r.counts["error_estimate_note"]
    assert any("refining to" in line for line in lines)
    assert r.counts["soc_final_replayed"] == pytest.approx(r.soc[-1], abs=1e-5)   # the refined result replays


def test_the_default_is_within_a_tenth_of_a_percent_of_the_converged_nedc_optimum(hybrid, nedc):
    # converged: 80.1864 g/km at 17 280 levels (0.25 A per level), still falling about 0.004 per halving,
    # on the paper's model (starts and shifts free: 17 280 levels with the slots would need 4.7 GB)
    converged = 80.1864
    free = optimize(hybrid, nedc, transitions="free", with_reference=False)
    assert -2e-4 < free.co2_g_per_km / converged - 1 < 1e-3  # the soft end's price is first-order: 80.210
    assert free.co2_g_per_km - converged <= free.error_estimate_g_per_km


def test_converge_refines_until_the_estimate_is_below_the_tolerance(hybrid, nedc):
    ece = nedc.slice(0, 195)
    default = optimize(hybrid, ece, with_reference=False)
    tolerance = 0.5 * default.error_estimate_g_per_km
    r = optimize(hybrid, ece, with_reference=False, converge_g_per_km=tolerance)
    assert r.error_estimate_g_per_km <= tolerance
    assert r.settings.soc_levels >= 2 * default.settings.soc_levels
    levels = [row["soc_levels"] for row in r.resolution_study]
    assert levels == [r.settings.soc_levels, r.settings.soc_levels // 2, r.settings.soc_levels // 4]


# ------------------------------------------------------------------------------------------
# Resolution in physical terms
# ------------------------------------------------------------------------------------------
def test_the_default_resolution_is_a_level_current_that_does_not_grow_with_the_battery(hybrid, nedc):
    small = prepare(hybrid, nedc).settings
    big = prepare(hybrid.with_battery_strings(2.0), nedc).settings
    fine = prepare(hybrid, nedc, step_s=0.25).settings
    wide = prepare(hybrid, nedc, soc_min=0.5, soc_max=0.7).settings
    for doubled in (big, fine, wide):
        assert abs(doubled.soc_levels - 2 * small.soc_levels) <= 1


def test_a_bigger_battery_or_a_finer_step_never_looks_worse_at_default_settings(hybrid, nedc, nedc_result):
    big = optimize(hybrid.with_battery_strings(2.0), nedc, **QUIET)
    assert big.co2_g_per_km <= nedc_result.co2_g_per_km + 0.02
    fine = optimize(hybrid, nedc, step_s=0.25, **QUIET)
    assert abs(fine.co2_g_per_km / nedc_result.co2_g_per_km - 1) < 0.01
    assert fine.soc.max() - fine.soc.min() > 0.05  # the battery is used (the issue: it stayed at 0.6000)


def test_a_resolution_that_leaves_the_battery_unusable_is_an_error(hybrid, nedc):
    with pytest.raises(InputError, match=r"one SoC level per step is a current of [0-9.]+ A .* the battery could not be used"):
        optimize(hybrid.with_battery_strings(100.0), nedc.slice(0, 60), method="exact", soc_levels=1000, **QUIET)


# ------------------------------------------------------------------------------------------
# Feasibility and diagnoses
# ------------------------------------------------------------------------------------------
def test_refining_the_grid_method_never_turns_a_feasible_problem_infeasible(hybrid):
    udds = DriveCycle.load("UDDS")
    for levels in (61, 300):
        r = optimize(hybrid, udds, method="grid", step_s=1.0, soc_min=0.4, soc_max=0.7, soc_initial=0.55,
                     soc_levels=levels, transitions="free", **QUIET)  # the model
        assert 0.55 - 1e-12 <= r.soc[-1] <= 0.55 + 0.3 / levels  # the issue: 0.5845 at 61 levels, infeasible at 300


@pytest.mark.parametrize("method", method_names())
def test_every_method_names_the_real_first_infeasible_step_of_us06(hybrid, method):
    with pytest.raises(InfeasibleError, match=r"US06: step 598 \(t = 299 s.*104.3 A from the battery.*allows 100 A") as e:
        optimize(hybrid, "US06", method=method, **QUIET)
    assert e.value.step == 598


# ------------------------------------------------------------------------------------------
# Physics: the engine's inertia only while it is coupled; the shift timer
# ------------------------------------------------------------------------------------------
def test_the_engines_inertia_counts_only_while_clutch1_is_closed(hybrid):
    cycle = constant_cycle([10.0, 12.0, 14.0, 12.0, 10.0])
    req = required_torques(hybrid, cycle, 0.5)
    alpha_in = req.acceleration_mps2[:, None] / hybrid.wheel_radius_m * hybrid.gear_ratios[None, :]
    np.testing.assert_allclose(req.torque_nm - req.decoupled_torque_nm, hybrid.engine.inertia_kg_m2 * alpha_in, atol=1e-12)
    # below idle speed clutch1 slips and the engine stays at idle: no inertia of the engine either
    launch = required_torques(hybrid, constant_cycle([0.0, 2.0, 4.0]), 0.5)
    assert launch.speed_radps[1, -1] < hybrid.engine.idle_speed_radps and launch.decoupled_torque_nm[1, -1] > 0
    assert launch.torque_nm[1, -1] == launch.decoupled_torque_nm[1, -1]
    assert launch.torque_nm[1, 0] > launch.decoupled_torque_nm[1, 0]  # first gear turns above idle
    win = prepare(hybrid, cycle).windows
    for m in Mode:
        expected = req.torque_nm if m in (Mode.HYBRID, Mode.ENGINE_ALONE) else req.decoupled_torque_nm
        if m not in (Mode.STANDSTILL_OFF, Mode.STANDSTILL_CHARGING):
            np.testing.assert_array_equal(win.required_torque_nm[:, :-1, m], expected)


def test_a_running_engine_stays_below_its_speed_limit_and_braking_no_longer_prefers_first_gear(hybrid, nedc_result):
    r = nedc_result
    braking = (r.operation == 6) | (r.operation == 7)
    assert np.all(r.engine_speed_radps[r.engine_on] <= hybrid.engine.max_speed_radps + 1e-9)
    # braking no longer prefers first gear for the engine's inertia credit (the issue: 307 of 356 steps)
    assert np.mean(r.gear[braking & (r.gear > 0)] == 1) < 0.5


@pytest.mark.parametrize("interval_s, steps", [(1.0, 2), (1.5, 3), (3.0, 6)])
def test_a_minimum_time_between_shifts_is_kept_exactly(hybrid, nedc, interval_s, steps):
    ece = nedc.slice(0, 195)
    r = optimize(hybrid, ece, min_shift_interval_s=interval_s, soc_levels=300, **QUIET)
    g = r.gear
    shifts = np.nonzero((g[1:] != g[:-1]) & (g[1:] > 0) & (g[:-1] > 0))[0] + 1
    assert np.diff(shifts).min() == steps  # the optimum chatters, so the bound is reached exactly


def test_standstill_charging_never_asks_more_than_the_engines_full_load(odd_hybrid):
    # with a geared motor the motor could generate more than the engine gives at the charging
    # speed; the window stops at the engine's full load, and an optimum that must charge hard
    # (the pack's limits wide open) stays inside it
    odd_hybrid = dataclasses.replace(odd_hybrid, battery=dataclasses.replace(odd_hybrid.battery, max_charge_current_a=500.0))
    standstill = constant_cycle([0.0] * 11)
    win = prepare(odd_hybrid, standstill, error_estimate=False).windows
    w = odd_hybrid.standstill_charging_speed_radps
    full_load = float(odd_hybrid.engine.max_torque_nm(w))
    generating = float(odd_hybrid.motor.min_torque_nm(w * odd_hybrid.motor_ratio))
    assert generating * odd_hybrid.motor_ratio < -full_load  # the motor alone could take more
    np.testing.assert_allclose(win.motor_lo_nm[:, -1, Mode.STANDSTILL_CHARGING], -full_load / odd_hybrid.motor_ratio)
    r = optimize(odd_hybrid, standstill, final_soc=0.6155, **QUIET)  # 5 s: 0.0166 at most
    charging = r.mode == Mode.STANDSTILL_CHARGING
    assert charging.sum() == 10
    assert np.all(r.engine_torque_nm[charging] <= full_load + 1e-9)
    assert r.engine_torque_nm[charging].max() > 0.8 * full_load  # it does charge hard


def test_a_resolution_too_fine_for_the_memory_is_refused_before_allocating(hybrid, nedc, monkeypatch):
    with pytest.raises(InputError, match=r"would take [0-9.]+ GiB .* use a larger level_current_a, a coarser step"):
        optimize(hybrid, nedc, step_s=0.02, **QUIET)
    # the limit is the environment's where it is set: lower here, so that the default problem is refused
    monkeypatch.setenv("WORKBENCH_MEMORY_LIMIT_GIB", "0.01")
    with pytest.raises(InputError, match=r"the limit is 0.01 GiB; WORKBENCH_MEMORY_LIMIT_GIB lifts it"):
        optimize(hybrid, nedc, **QUIET)
    monkeypatch.setenv("WORKBENCH_MEMORY_LIMIT_GIB", "lots")
    with pytest.raises(InputError, match=r"WORKBENCH_MEMORY_LIMIT_GIB: lots: is not a positive number of GiB"):
        optimize(hybrid, nedc, **QUIET)
