"""The dynamic programs, mostly the paper's exact-level method: brute force, invariants, the paper's findings,
infeasibility, driveability. The default method's trust is tested in test_trust.py."""

import dataclasses
import itertools
import json
import math

import numpy as np
import pytest

from conftest import PAPER, constant_cycle
from workbench import InfeasibleError, optimize, replay, required_torques
from workbench.cli import main as cli_main
from workbench import Operation, Settings
from workbench.solvers.grid import grid_controls
from workbench.solvers.optimize import prepare


# ------------------------------------------------------------------------------------------
# Brute force on problems small enough to enumerate
# ------------------------------------------------------------------------------------------
TINY = dict(soc_min=0.599, soc_max=0.601, soc_levels=8, step_s=0.5, method="exact", error_estimate=False)


@pytest.fixture(scope="module")
def two_gear_hybrid(hybrid):
    return dataclasses.replace(hybrid, gear_ratios=hybrid.gear_ratios[2:4], driveline_efficiency=hybrid.driveline_efficiency[2:4])


def reference_stage_cost(v, req, t, soc, k, s: Settings):
    """Independent scalar implementation of the exact method's transition cost [g] (dp docstring)."""
    bat, mot, eng = v.battery, v.motor, v.engine
    dt = req.step_s
    dq = s.delta_soc * bat.capacity_as
    i_b = k * dq / dt
    if abs(i_b) > bat.max_charge_current_a + 1e-9:
        return math.inf
    p_b = float(bat.power_from_current_w(soc, i_b))
    i_m = (-p_b - v.auxiliary_power_w) / mot.u_meas_v
    best = math.inf
    if req.standstill[t]:
        if k == 0:
            best = 0.0
        w = v.standstill_charging_speed_radps
        te = float(mot.torque_from_current_nm(w, i_m)[0])
        if np.isfinite(te) and max(float(mot.min_torque_nm(w)), -float(eng.max_torque_nm(w))) - 1e-9 <= te <= 1e-9:
            best = min(best, float(eng.co2_rate_g_per_s(w, max(-te, 0.0))) * dt)
        return best
    for g in range(req.n_gears):
        # the engine's inertia counts where it runs (coupled); electric driving and braking see the decoupled torque
        w, treq, dec = req.speed_radps[t, g], req.torque_nm[t, g], req.decoupled_torque_nm[t, g]
        if w > mot.max_speed_radps:
            continue
        te = float(mot.torque_from_current_nm(w, i_m)[0])
        x_of = lambda torque: float(bat.current_from_power_a(soc, -float(mot.current_a_at(w, torque)) * mot.u_meas_v)) * dt / dq  # noqa: E731
        if dec > 0 and dec <= float(mot.max_torque_nm(w)) and np.isfinite(x_of(dec)) and k == math.floor(x_of(dec) + 1e-9):
            best = 0.0  # electric, rounded to the level on the discharge side
        if treq > 0:
            w_ce = max(w, eng.idle_speed_radps)
            if k == 0 and w <= eng.max_speed_radps and treq <= float(eng.max_torque_nm(w_ce)):
                best = min(best, float(eng.co2_rate_g_per_s(w_ce, treq)) * dt)  # engine alone, motor without current
            if np.isfinite(te) and w <= eng.max_speed_radps and te <= treq + 1e-9 and treq - te <= float(eng.max_torque_nm(w_ce)) + 1e-9:
                best = min(best, float(eng.co2_rate_g_per_s(w_ce, max(treq - te, 0.0))) * dt)
        if dec <= 0:
            lo = max(float(mot.min_torque_nm(w)), v.recuperation_share * dec)
            if (np.isfinite(te) and lo - 1e-9 <= te <= 1e-9) or k == 0:
                best = 0.0  # recuperating, or machines off on the friction brakes
    return best


def brute_force_exact(v, cycle, s: Settings):
    req = required_torques(v, cycle, s.step_s)
    grid = s.soc_min + s.delta_soc * np.arange(s.soc_levels + 1)
    i0 = s.soc_levels // 2
    ks = range(-s.soc_levels, s.soc_levels + 1)
    table = {(t, i, k): reference_stage_cost(v, req, t, grid[i], k, s)
             for t in range(req.n_steps) for i in range(len(grid)) for k in ks if 0 <= i + k < len(grid)}
    best = math.inf
    for seq in itertools.product(ks, repeat=req.n_steps):
        if sum(seq) != 0:
            continue
        i, total = i0, 0.0
        for t, k in enumerate(seq):
            if not 0 <= i + k < len(grid):
                total = math.inf
                break
            total += table[(t, i, k)]
            i += k
        best = min(best, total)
    return best


@pytest.mark.parametrize("speeds", [[10.0, 10.5, 11.0, 10.8, 10.0], [0.0, 0.0, 1.0, 2.0, 1.5]],
                         ids=["moving-and-braking", "standstill-launch-braking"])
def test_exact_method_equals_brute_force_on_a_tiny_problem(two_gear_hybrid, speeds):
    cycle = constant_cycle(speeds)
    s = Settings(**TINY, voltage_blocks=9)
    r = optimize(two_gear_hybrid, cycle, s, with_reference=False)
    bf = brute_force_exact(two_gear_hybrid, cycle, s)
    assert np.isfinite(bf)
    assert r.co2_g == pytest.approx(bf, rel=1e-9, abs=1e-12)


def test_grid_method_equals_brute_force_over_its_control_grid(two_gear_hybrid):
    v = two_gear_hybrid
    cycle = constant_cycle([10.0, 10.5, 11.0, 10.8])
    s = Settings(soc_min=0.599, soc_max=0.601, soc_levels=2000, method="grid", torque_points=3, final_soc="free",
                 error_estimate=False, transitions="free")  # the brute force's model
    r = optimize(v, cycle, s, with_reference=False)
    req = required_torques(v, cycle, s.step_s)
    controls, *_ = grid_controls(prepare(v, cycle, s))
    co2, p_batt, valid = controls
    bat = v.battery
    best = math.inf
    for seq in itertools.product(range(co2.shape[1]), repeat=req.n_steps):
        soc, total = 0.6, 0.0
        for t, c in enumerate(seq):
            i_b = float(bat.current_from_power_a(soc, p_batt[t, c])) if valid[t, c] else math.nan
            if not np.isfinite(i_b) or abs(i_b) > 100:
                total = math.inf
                break
            soc += i_b * s.step_s / bat.capacity_as
            if not s.soc_min - 1e-12 <= soc <= s.soc_max + 1e-12:
                total = math.inf
                break
            total += co2[t, c]
        best = min(best, total)
    assert np.isfinite(best)
    assert r.co2_g >= best - 1e-9          # a feasible path cannot beat the optimum
    assert r.co2_g == pytest.approx(best, rel=1e-3)


# ------------------------------------------------------------------------------------------
# Invariants on the default problem (NEDC, 0.5 s, 1000 levels)
# ------------------------------------------------------------------------------------------
def test_charge_is_sustained_and_soc_stays_in_the_window(nedc_paper):
    r = nedc_paper
    assert r.soc[-1] == pytest.approx(r.soc[0], abs=1e-12)
    assert r.soc.min() >= 0.55 - 1e-12 and r.soc.max() <= 0.65 + 1e-12


def test_forward_replay_reproduces_cost_and_soc(hybrid, nedc, nedc_paper):
    nedc_result = nedc_paper
    rp = replay(hybrid, nedc, nedc_result)
    assert rp["co2_g"] == pytest.approx(nedc_result.co2_g, rel=1e-12)
    # the DP takes U_i and R_i per voltage block of 0.01 SoC: the replay's exact U_i(SoC) differs
    # by less than 0.05 % of the voltage, which moves the SoC by far less than one level (1e-4)
    assert np.max(np.abs(rp["soc"] - nedc_result.soc)) < 1e-5


def test_with_one_voltage_block_per_level_the_replay_is_exact(hybrid):
    cycle = constant_cycle([0, 1, 2, 3, 4, 4, 4, 3, 2, 1, 0, 0])
    r = optimize(hybrid, cycle, method="exact", soc_levels=200, voltage_blocks=201, with_reference=False)
    rp = replay(hybrid, cycle, r)
    np.testing.assert_allclose(rp["soc"], r.soc, atol=1e-12)


def test_dp_is_never_above_the_never_use_the_battery_sequence(nedc_paper):
    r = nedc_paper
    tab = r.decision_tables
    i0 = 500
    b = tab.block_of_level[i0]
    engine_only = tab.cost_g[:, b, -tab.k_lo]  # level step 0 in every step: no battery current at all
    assert np.all(np.isfinite(engine_only))
    assert r.co2_g < engine_only.sum()
    assert r.co2_g < 0.95 * engine_only.sum()  # measured: 930.5 g against 1065.0 g


def test_free_end_is_never_more_expensive_than_charge_sustaining(hybrid, nedc, nedc_paper):
    nedc_result = nedc_paper
    free = optimize(hybrid, nedc, final_soc="free", with_reference=False, **PAPER)
    assert free.co2_g <= nedc_result.co2_g
    assert free.soc[-1] < nedc_result.soc[-1]


def test_the_stored_decision_tables_give_the_optimal_continuation(nedc_paper):
    r = nedc_paper
    tab = r.decision_tables
    full = tab.continuation(0, r.soc[0])
    np.testing.assert_allclose(full["soc_end"], r.soc[1:], atol=1e-12)
    np.testing.assert_allclose(full["soc_start"], r.soc[:-1], atol=1e-12)
    assert full["co2_g"].sum() == pytest.approx(r.co2_g, rel=1e-12)
    np.testing.assert_array_equal(full["gear"], r.gear)
    mid = tab.continuation(1200, r.soc[1200])
    np.testing.assert_allclose(mid["soc_end"], r.soc[1201:], atol=1e-12)
    assert mid["step"].iloc[0] == 1200
    # from another SoC the continuation is still charge-sustaining to the target
    other = tab.continuation(1200, 0.58)
    assert other["soc_end"].iloc[-1] == pytest.approx(r.soc[0], abs=1e-12)


def test_the_cost_to_go_is_the_optimum_at_the_start_and_the_continuation_cost_everywhere(nedc_paper):
    r = nedc_paper
    tab = r.decision_tables
    v = tab.cost_to_go()
    n, x = tab.policy.shape
    assert v.shape == (n + 1, x)
    i0 = int(np.argmin(np.abs(tab.soc_grid - r.soc[0])))
    assert v[0, i0] == pytest.approx(r.co2_g, rel=1e-12)
    # charge-sustaining: at the end only the initial level is allowed
    assert v[n, i0] == 0.0 and np.isinf(np.delete(v[n], i0)).all()
    for step, soc in ((1200, r.soc[1200]), (1200, 0.58), (2000, 0.62)):
        i = int(np.argmin(np.abs(tab.soc_grid - soc)))
        assert v[step, i] == pytest.approx(tab.continuation(step, soc)["co2_g"].sum(), rel=1e-12)
    # one step before the end, a higher SoC is never dearer to finish from than a lower one (that
    # must charge to the target, where the higher one may discharge to it)
    assert np.all(np.diff(v[n - 1][np.isfinite(v[n - 1])]) <= 1e-9)


@pytest.mark.parametrize("steps,states,seed", [(3, 1, 0), (6, 4, 3), (7, 3, 11), (5, 5, 2)])
def test_the_bellman_example_backward_and_forward_equal_brute_force(steps, states, seed):
    from workbench.studies.analysis import bellman_example, combinations_eq_3_2, decisions_eq_3_1
    back = bellman_example(steps, states, seed, direction="backward")
    fwd = bellman_example(steps, states, seed, direction="forward")
    assert back.optimum == fwd.optimum == back.brute_force_optimum
    for ex in (back, fwd):
        assert len(ex.path) == steps and ex.path[0] == ex.path[-1] == 0
        assert sum(ex.costs[s][ex.path[s], ex.path[s + 1]] for s in range(steps - 1)) == ex.optimum
        assert ex.decisions == decisions_eq_3_1(states, steps)
        assert ex.combinations == combinations_eq_3_2(states, steps)
    # the cost-to-go at the start and the cost so far at the end are both the optimum; in between,
    # cost so far + cost-to-go is the optimum on the optimal path and never below it elsewhere
    assert back.value[0][0] == fwd.value[-1][0] == back.optimum
    for s in range(steps):
        total = fwd.value[s] + back.value[s]
        assert total[back.path[s]] == back.optimum and total.min() == back.optimum
    with pytest.raises(ValueError, match="direction"):
        bellman_example(direction="sideways")


def test_the_cost_to_go_along_the_path_is_the_co2_still_to_come_and_its_slope_the_value_of_charge(hybrid, nedc_paper):
    from workbench.studies import value_of_charge
    r = nedc_paper
    v = value_of_charge(r, hybrid.battery)
    to_come = r.co2_g - np.concatenate([[0.0], np.cumsum(r.co2_g_per_s * r.settings.step_s)])
    assert np.allclose(v["cost_to_go_g"], to_come, atol=1e-6 * r.co2_g)
    assert np.all(np.diff(v["cost_to_go_g"]) <= 1e-9)          # CO2 is never negative
    slope = v["value_g_per_percent_soc"].to_numpy()
    assert np.nanmin(slope) > 0                                 # more charge never costs more
    # the slope predicts the continuation from a level a few steps of SoC above the path
    tab, step = r.decision_tables, 600
    d_soc = 5 * (tab.soc_grid[1] - tab.soc_grid[0])
    above = tab.continuation(step, r.soc[step] + d_soc)["co2_g"].sum()
    assert v["cost_to_go_g"][step] - above == pytest.approx(slope[step] * 100 * d_soc, rel=0.05)
    e = v["equivalence_g_per_kwh"].median()
    assert 400 < e < 1000, e


def test_decision_counts_are_reported_against_eqs_3_1_and_3_2(nedc_paper):
    c = nedc_paper.counts
    x, n = 1001, 2360
    assert c["decisions_eq_3_1"] == x * x * (n - 3) + 2 * x
    assert c["log10_combinations_eq_3_2"] == pytest.approx((n - 2) * math.log10(x))
    assert 0 < c["transitions_evaluated"] < c["decisions_eq_3_1"] / 20


# ------------------------------------------------------------------------------------------
# Grid convergence and the two methods
# ------------------------------------------------------------------------------------------
def test_refining_the_soc_grid_converges_and_the_two_methods_approach_each_other(hybrid, nedc):
    grid = optimize(hybrid, nedc, method="grid", soc_levels=200, with_reference=False, error_estimate=False).co2_g_per_km
    exact = [optimize(hybrid, nedc, method="exact", soc_levels=n, with_reference=False, error_estimate=False).co2_g_per_km
             for n in (500, 1000, 2000)]
    assert exact[0] > exact[1] > exact[2] > grid - 0.5
    gaps = [e - grid for e in exact]
    assert gaps[0] > gaps[1] > gaps[2]
    assert exact[1] - exact[2] < exact[0] - exact[1]  # the cost changes less and less
    grid_fine = optimize(hybrid, nedc, method="grid", soc_levels=400, with_reference=False, error_estimate=False).co2_g_per_km
    # doubling the grid moves the optimum by 0.12 %: 81.007, 80.912, 80.811 and 80.809 g/km at 100, 200, 400 and 800
    # levels (with one boundary line per slot; 0.11 % with one line for all slots, which held the optimum higher)
    assert abs(grid_fine - grid) < 0.0015 * grid


# ------------------------------------------------------------------------------------------
# The paper's qualitative findings on the NEDC
# ------------------------------------------------------------------------------------------
def test_recuperation_wherever_the_model_allows_it(nedc_paper):
    r = nedc_paper
    tab = r.decision_tables
    levels = np.round((r.soc - 0.55) / 1e-4).astype(int)
    k = np.diff(levels)
    steps = np.arange(len(k))
    ks = tab.k_lo + np.arange(tab.cost_g.shape[2])
    feasible = np.isfinite(tab.cost_g[steps, tab.block_of_level[levels[:-1]]])
    k_max = np.where(feasible, ks[None, :], -10**6).max(axis=1)
    braking = (r.required_torque_nm < 0) & (r.gear > 0)
    can_charge = braking & (k_max >= 1)
    assert can_charge.sum() > 200
    # wherever braking can charge the battery by at least one level, the optimum charges the most it can
    np.testing.assert_array_equal(k[can_charge], k_max[can_charge])
    recup = r.operation == Operation.RECUPERATION
    assert np.all(recup[can_charge])
    # the motor never takes more than a third of the decelerating torque (current rounded down to levels)
    share = r.motor_torque_nm[recup] / r.required_torque_nm[recup]
    assert np.all(share <= 1 / 3 + 1e-9)
    assert np.median(share) > 0.28


def test_load_point_shifting_at_constant_speed(hybrid, nedc, nedc_result):
    r = nedc_result
    req = required_torques(hybrid, nedc, 0.5)
    const = (np.abs(req.acceleration_mps2) < 1e-9) & (req.speed_mps > 0) & r.engine_on
    assert const.sum() > 100
    lps = r.operation == Operation.LOAD_POINT_SHIFT
    assert np.mean(lps[const]) > 0.5
    assert np.all(r.motor_torque_nm[const & lps] < 0)


def test_the_hybrid_optimum_is_clearly_below_the_conventional_car(nedc_result):
    ref = nedc_result.reference
    assert ref["conventional_prescribed_gears_co2_g_per_km"] == pytest.approx(150, abs=10)  # the paper: about 150
    assert nedc_result.co2_g_per_km < 0.7 * ref["conventional_prescribed_gears_co2_g_per_km"]
    assert nedc_result.co2_g_per_km < ref["conventional_best_gear_co2_g_per_km"]
    assert ref["conventional_best_gear_co2_g_per_km"] < ref["conventional_prescribed_gears_co2_g_per_km"]
    assert 70 < nedc_result.co2_g_per_km < 100  # the paper: 88.27 g/km for its car


def test_the_battery_discharges_before_the_final_deceleration_and_recharges_in_it(nedc_result):
    r = nedc_result
    t = r.time_s
    before = (t > 1100) & (t < 1130)
    final_braking = t > 1150
    assert r.soc[:-1][before].min() < r.soc[0] - 0.005
    assert np.all(np.diff(r.soc[:-1][final_braking]) >= 0)


# ------------------------------------------------------------------------------------------
# Infeasible set-ups fail with a message that says where and why
# ------------------------------------------------------------------------------------------
def test_an_unreachable_final_soc_fails_naming_the_step(hybrid, nedc):
    short = nedc.slice(0, 15)
    with pytest.raises(InfeasibleError, match=r"final SoC 0.6500 cannot be reached: at the end of the cycle \(step 30\) the reachable SoC is 0.5500-0.5[0-9]+"):
        optimize(hybrid, short, soc_initial=0.55, final_soc=0.65, with_reference=False, **PAPER)


def test_the_grid_method_reports_an_infeasible_final_soc(hybrid, nedc):
    with pytest.raises(InfeasibleError, match=r"from the initial SoC 0.5500 the end condition \(SoC >= 0.6500\) cannot be met"):
        optimize(hybrid, nedc.slice(0, 15), soc_initial=0.55, final_soc=0.65, method="grid", soc_levels=50,
                 with_reference=False)


def test_cli_exits_non_zero_with_a_message_on_an_infeasible_problem(tmp_path, nedc, capsys):
    short = tmp_path / "first_15_s.csv"
    nedc.slice(0, 15).to_dataframe()[["time_s", "speed_mps", "grade_m_per_m"]].to_csv(short, index=False)
    code = cli_main(["optimize", "--cycle", str(short), "--soc-initial", "0.55", "--final-soc", "0.65", "--quiet"])
    assert code == 3
    err = capsys.readouterr().err
    assert "workbench: infeasible:" in err and "SoC >= 0.6500 at the end cannot be reached" in err
    code = cli_main(["optimize", "--cycle", "does_not_exist", "--quiet"])
    assert code == 2
    assert "no such cycle" in capsys.readouterr().err


def test_cli_writes_the_stable_json_interface(tmp_path, nedc):
    path = tmp_path / "ece.csv"
    nedc.slice(0, 195).to_dataframe()[["time_s", "speed_mps", "grade_m_per_m"]].to_csv(path, index=False)
    out = tmp_path / "r.json"
    csv = tmp_path / "r.csv"
    assert cli_main(["optimize", "--cycle", str(path), "--levels", "200", "--json", str(out), "--csv", str(csv), "--quiet"]) == 0
    data = json.loads(out.read_text())
    for key in ("co2_g_per_km", "co2_g", "distance_km", "soc_initial", "soc_final", "runtime_s", "method", "soc_levels", "step_s"):
        assert key in data["summary"]
    assert data["summary"]["distance_km"] == pytest.approx(nedc.slice(0, 195).distance_m / 1000, rel=1e-9)
    assert data["reference"]["conventional_prescribed_gears_co2_g_per_km"] is None  # this cycle has no gear column
    assert data["reference"]["conventional_best_gear_co2_g_per_km"] > data["summary"]["co2_g_per_km"]
    assert len(data["time_series"]["soc_end"]) == 390
    assert csv.read_text().startswith("time_s,speed_kmh,gear,mode")


# ------------------------------------------------------------------------------------------
# Vehicle options in the optimisation
# ------------------------------------------------------------------------------------------
ECE = dict(soc_levels=400, with_reference=False, error_estimate=False)
ECE_PAPER = dict(ECE, method="exact")


def test_an_auxiliary_load_costs_co2_and_the_exact_method_refuses_what_its_levels_cannot_hold(hybrid, nedc):
    from workbench.errors import InputError

    ece = nedc.slice(0, 195)
    aux_vehicle = dataclasses.replace(hybrid, auxiliary_power_w=400.0)
    base = optimize(hybrid, ece, **ECE)
    aux = optimize(aux_vehicle, ece, **ECE)
    # the auxiliaries' energy costs at least what the engine at its best efficiency needs for it
    energy_j = 400.0 * (ece.time_s[-1] - ece.time_s[0])
    best_g_per_j = float(np.nanmin(hybrid.engine.specific_co2_map_g_per_kwh())) / 3.6e6
    assert aux.co2_g - base.co2_g > 0.9 * energy_j * best_g_per_j / 1.2  # the battery round trip may help a little
    assert aux.counts["soc_final_replayed"] == pytest.approx(aux.soc[-1], abs=1e-9)
    # the paper's method must round the auxiliaries' current to a level at standstill: its result
    # would not replay, so it is refused with the reason and the numbers (before the replay)
    with pytest.raises(InputError, match=r"the 400 W of auxiliaries draw 1\.30 A .*0\.120 of a SoC level per step "
                                         r"\(10\.80 A.*nearest whole level.*Use method 'mixed'"):
        optimize(aux_vehicle, ece, **ECE_PAPER)


def test_a_coulombic_efficiency_makes_charging_dearer(hybrid, nedc):
    ece = nedc.slice(0, 195)
    lossy = dataclasses.replace(hybrid, battery=dataclasses.replace(hybrid.battery, coulombic_efficiency=0.9))
    base = optimize(hybrid, ece, **ECE_PAPER)
    r = optimize(lossy, ece, **ECE_PAPER)
    assert r.co2_g > base.co2_g
    charging = r.battery_current_a > 0
    assert charging.any()
    # a charging step of k levels needs k / 0.9 times the current of one level per step
    level_current = r.settings.delta_soc * lossy.battery.capacity_as / r.settings.step_s
    k = r.battery_current_a[charging] * 0.9 / level_current
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)


def test_a_battery_power_limit_is_respected(hybrid, nedc):
    ece = nedc.slice(0, 195)
    limited = dataclasses.replace(hybrid, battery=dataclasses.replace(hybrid.battery, max_discharge_power_w=5000.0, max_charge_power_w=5000.0))
    r = optimize(limited, ece, **ECE)
    assert np.all(np.abs(r.battery_power_w) <= 5000.0 + 1e-6)
    assert r.co2_g >= optimize(hybrid, ece, **ECE).co2_g


def test_a_lower_recuperation_share_recuperates_less_and_costs_more(hybrid, nedc):
    full = optimize(hybrid, nedc, **ECE)
    low = optimize(dataclasses.replace(hybrid, recuperation_share=0.1), nedc, **ECE)
    assert low.co2_g > full.co2_g
    assert low.counts["friction_brake_energy_j"] > full.counts["friction_brake_energy_j"]


def test_a_climb_longer_than_the_window_can_boost_fails_naming_the_step(hybrid):
    # 120 km/h up a 12 % grade needs about 84 kW at the gearbox: more than the engine's 79 kW in any
    # gear, so the motor must boost in every step until the window's lower bound is reached
    climb = constant_cycle([33.33] * 1200, grade=0.12, name="climb")
    with pytest.raises(InfeasibleError, match=r"climb: step \d+ \(t = [0-9.]+ s, 120.0 km/h\): no (transition|decision) keeps the SoC inside the window"):
        optimize(hybrid, climb, soc_levels=200, with_reference=False)


# ------------------------------------------------------------------------------------------
# Driveability: the DP augmented by the previous gear and engine state
# ------------------------------------------------------------------------------------------
def test_the_augmented_dp_without_penalties_gives_the_plain_cost(hybrid, nedc, nedc_paper):
    r = optimize(hybrid, nedc, augmented=True, with_reference=False, **PAPER)
    assert r.co2_g == pytest.approx(nedc_paper.co2_g, rel=1e-12)
    assert r.counts["state_slots"] == 12


def test_penalties_trade_co2_for_fewer_shifts_and_starts(hybrid, nedc):
    ece = nedc.slice(0, 390)
    base = optimize(hybrid, ece, augmented=True, soc_levels=500, with_reference=False)
    shifts = optimize(hybrid, ece, shift_penalty_g=0.5, soc_levels=500, with_reference=False)
    starts = optimize(hybrid, ece, start_penalty_g=1.0, soc_levels=500, with_reference=False)
    b, s, e = base.summary(), shifts.summary(), starts.summary()
    assert s["gear_shifts"] < b["gear_shifts"] and shifts.co2_g >= base.co2_g - 1e-9
    assert e["engine_starts"] < b["engine_starts"] and starts.co2_g >= base.co2_g - 1e-9
    # the objective is CO2 plus the penalties, so the penalised optimum is the best trade-off
    objective = shifts.counts["objective_with_penalties_g"]
    assert objective == pytest.approx(shifts.co2_g + 0.5 * s["gear_shifts"], rel=1e-9)
    assert objective <= base.co2_g + 0.5 * b["gear_shifts"] + 1e-9


def test_gear_chatter_counts_shifts_there_and_back_and_not_through_neutral():
    from workbench.studies import gear_chatter
    gear = [0, 1, 1, 2, 1, 1, 0, 2, 3, 3, 3, 3, 3, 3, 2]   # 1-2-1 quickly; 1-0-2 is no shift; 2-3, 3 s later 3-2
    c = gear_chatter(gear, step_s=0.5, within_s=1.0)
    assert c["gear_shifts"] == 4 and c["shifts_back_within"] == 1
    assert gear_chatter(gear, step_s=0.5, within_s=3.0)["shifts_back_within"] == 2
    assert gear_chatter([0, 0, 3, 3], 0.5)["gear_shifts"] == 0


def test_no_shift_while_braking(hybrid, nedc):
    ece = nedc.slice(0, 390)
    r = optimize(hybrid, ece, no_shift_when_braking=True, soc_levels=500, with_reference=False)
    req = required_torques(hybrid, ece, 0.5)
    braking = req.wheel_torque_nm < 0
    g = r.gear
    shift = np.zeros_like(braking)
    shift[1:] = (g[1:] != g[:-1]) & (g[1:] > 0) & (g[:-1] > 0)
    assert not np.any(shift & braking)
    free = optimize(hybrid, ece, soc_levels=500, with_reference=False)
    gf = free.gear
    shift_free = np.zeros_like(braking)
    shift_free[1:] = (gf[1:] != gf[:-1]) & (gf[1:] > 0) & (gf[:-1] > 0)
    assert np.any(shift_free & braking)  # without the constraint the optimum does shift while braking
    assert r.co2_g >= free.co2_g - 1e-9


def test_a_minimum_time_between_shifts_is_kept(hybrid, nedc):
    ece = nedc.slice(0, 390)
    free = optimize(hybrid, ece, augmented=True, soc_levels=300, with_reference=False)
    r = optimize(hybrid, ece, min_shift_interval_s=3.0, soc_levels=300, with_reference=False)
    assert r.counts["shift_timer_states"] == 7

    def shift_steps(res):
        g = res.gear
        return np.nonzero((g[1:] != g[:-1]) & (g[1:] > 0) & (g[:-1] > 0))[0] + 1

    gaps = np.diff(shift_steps(r))
    assert gaps.size > 0 and gaps.min() >= 6           # 3 s at 0.5 s steps
    assert np.diff(shift_steps(free)).min() < 6         # the unconstrained optimum shifts faster
    assert r.co2_g >= free.co2_g - 1e-9


def test_a_motor_ratio_turns_the_motor_faster_and_the_replay_still_matches(hybrid, nedc):
    ece = nedc.slice(0, 195)
    geared = dataclasses.replace(hybrid, motor_ratio=1.5)
    r = optimize(geared, ece, method="exact", soc_levels=400, voltage_blocks=401, with_reference=False)
    driving = (r.gear > 0) & ~r.motor_off
    np.testing.assert_allclose(r.motor_speed_radps[driving], 1.5 * r.gearbox_speed_radps[driving])
    rp = replay(geared, ece, r)
    assert rp["co2_g"] == pytest.approx(r.co2_g, rel=1e-12)
    np.testing.assert_allclose(rp["soc"], r.soc, atol=1e-12)


def test_the_mountain_route_is_driven_charge_sustaining_with_recuperation_downhill(hybrid):
    from workbench import DriveCycle

    vail = DriveCycle.load("NREL2VAIL").resample(0.5)
    r = optimize(hybrid, vail, error_estimate=False)
    assert r.soc[0] - 1e-12 <= r.soc[-1] <= r.soc[0] + r.settings.delta_soc  # charge-sustaining, at or above the start
    assert r.distance_m == pytest.approx(139_720, rel=1e-3)
    ref = r.reference["conventional_best_gear_co2_g_per_km"]
    assert 0.6 * ref < r.co2_g_per_km < 0.9 * ref          # measured: 118.0 against 154.3 g/km
    downhill = vail.grade_m_per_m[:-1] < -0.03
    recup = r.operation == Operation.RECUPERATION
    assert np.mean(recup[downhill]) > 0.5                 # measured: 66 %; the rest mostly on the brakes (window full)


# ------------------------------------------------------------------------------------------
# The figures in the README, pinned
# ------------------------------------------------------------------------------------------
def test_the_paper_grid_figures_are_reproduced(hybrid, nedc, nedc_paper):
    assert nedc_paper.co2_g_per_km == pytest.approx(84.69590476005474, rel=1e-6)
    ref = nedc_paper.reference
    assert ref["conventional_prescribed_gears_co2_g_per_km"] == pytest.approx(147.64011529053502, rel=1e-6)
    assert ref["conventional_best_gear_co2_g_per_km"] == pytest.approx(131.5960772904709, rel=1e-6)
    grid = optimize(hybrid, nedc, method="grid", soc_levels=200, with_reference=False, error_estimate=False,
                    transitions="free")  # the accuracy table's: starts and shifts free
    assert grid.co2_g_per_km == pytest.approx(80.34442408609335, rel=1e-6)


def test_stage_costs_computed_in_ranges_of_steps_equal_one_range(hybrid, monkeypatch):
    """The stage-cost kernel runs over ranges of steps (Ctrl-C is seen between them): ranges of 16
    steps must give the tables, and the optimum, of one range over the whole cycle."""
    from workbench import DriveCycle, optimize
    from workbench.solvers import exact, kernels

    part = DriveCycle.load("NEDC").part(0, 200)
    calls = []
    real = kernels.exact_stage_costs

    def counted(*a):  # (..., t_start, t_end, t_out)
        calls.append((a[-3], a[-2]))
        return real(*a)

    monkeypatch.setattr(kernels, "exact_stage_costs", counted)
    monkeypatch.setattr(exact, "STAGE_WORK_PER_RANGE", 1e9)
    whole = [optimize(hybrid, part, method=m, error_estimate=False, with_reference=False, **kw)
             for m, kw in (("mixed", {}), ("exact", {"soc_levels": 500}))]
    assert calls == [(0, 400), (0, 400)]
    calls.clear()
    monkeypatch.setattr(exact, "STAGE_WORK_PER_RANGE", 1.0)  # the smallest ranges: 16 steps
    ranged = [optimize(hybrid, part, method=m, error_estimate=False, with_reference=False, **kw)
              for m, kw in (("mixed", {}), ("exact", {"soc_levels": 500}))]
    assert calls[:3] == [(0, 16), (16, 32), (32, 48)] and len(calls) == 2 * 25
    for a, b in zip(whole, ranged):
        assert b.co2_g == a.co2_g and np.array_equal(a.motor_torque_nm, b.motor_torque_nm)
    # the mixed method keeps only the costs, copied out of each range's own tables: a range held to
    # a byte is one step, and gives the same tables and optimum
    calls.clear()
    monkeypatch.setattr(exact, "STAGE_WORK_PER_RANGE", 1e9)
    monkeypatch.setattr(exact, "STAGE_RANGE_BYTES", 1)
    single = optimize(hybrid, part, method="mixed", error_estimate=False, with_reference=False)
    assert calls[:3] == [(0, 1), (1, 2), (2, 3)] and len(calls) == 400
    assert single.co2_g == whole[0].co2_g and np.array_equal(single.motor_torque_nm, whole[0].motor_torque_nm)
