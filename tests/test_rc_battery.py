"""A first-order RC battery ([battery] model = "rc", eqs. RC.1-RC.3 of workbench/models/battery_model.py):
its physics in the compiled rules, in the simulator and every shipped strategy; the DP refuses it
and solves its steady-state reduction only when asked."""

import dataclasses
import re
import shutil

import numpy as np
import pytest
from conftest import method_names

from workbench import InputError, Vehicle, optimize
from workbench.control.simulator import Simulator, simulate
from workbench.control.strategies import ECMS, RuleBased
from workbench.models import battery_model as bm

R1_OHM = 0.5    # the pack's R_1 (the table's R_0 is 1.2-1.5 Ohm: 240 NiMH cells)
TAU_S = 20.0    # R_1 C_1
STEP_S = 0.5


def rc_of(vehicle, r1_ohm=R1_OHM, tau_s=TAU_S, **battery):
    bat = dataclasses.replace(vehicle.battery, resistance_model="rc", polarisation_resistance_ohm=r1_ohm,
                              polarisation_time_constant_s=tau_s, **battery)
    return dataclasses.replace(vehicle, battery=bat)


@pytest.fixture(scope="module")
def rc(hybrid):
    return rc_of(hybrid)


@pytest.fixture(scope="module")
def urban(nedc):
    return nedc.slice(0, 195)  # the first urban cycle of the NEDC


def replay_rc(battery, soc0, power_w, step_s=STEP_S, pulse_j=None):
    """The RC pack's SoC, U_1 and current for a sequence of terminal powers (the compiled replay),
    each step after the pulse of its start or shift (``pulse_j`` [J], none by default)."""
    n = len(power_w)
    soc, u1, current = np.empty(n + 1), np.empty(n + 1), np.empty(n)
    pulse_j = np.zeros(n) if pulse_j is None else np.ascontiguousarray(pulse_j, float)
    first_bad = bm.rc_replay(r0_model(battery), float(battery.polarisation_resistance_ohm), float(battery.polarisation_time_constant_s),
                             float(soc0), 0.0, np.ascontiguousarray(power_w, float), pulse_j, float(step_s), soc, u1, current)
    return soc, u1, current, int(first_bad)


def pulses_of(vehicle, cycle, r):
    """The battery's pulse of every step's start or shift in a drive (TR.1-TR.4), as the simulator paid them."""
    from workbench.models.transitions import count_transitions
    from workbench.solvers.optimize import prepare

    problem = prepare(vehicle, cycle, r.settings, check=False)
    return count_transitions(problem.transitions, np.where(r.gear > 0, r.gear - 1, problem.windows.neutral), r.mode).battery_j


def r0_model(battery):
    """The BatteryModel of the table's R_0 alone (the RC pack's .model is its steady-state reduction)."""
    return dataclasses.replace(battery, resistance_model="rint", polarisation_resistance_ohm=0.0,
                               polarisation_time_constant_s=0.0).model


# ---------------------------------------------------------------------------------------------
# The compiled rules
# ---------------------------------------------------------------------------------------------
def test_the_polarisation_voltage_follows_the_analytic_step_response_at_a_constant_current():
    """Eq. RC.2 chained step by step at a constant current from a rested pack is the analytic
    step response U_1(t) = R_1 I (1 - e^{-t/tau}), at every step, for charge and discharge, and
    relaxes back as e^{-t/tau} once the current stops."""
    t = STEP_S * np.arange(1, 401)
    for current in (-40.0, 25.0):
        u, got = 0.0, []
        for _ in t:
            u = bm.polarisation_after_v(u, R1_OHM, TAU_S, current, STEP_S)
            got.append(u)
        np.testing.assert_allclose(got, R1_OHM * current * (1 - np.exp(-t / TAU_S)), rtol=1e-12, atol=1e-13)
        u_end, relaxed = got[-1], []
        for _ in t:
            u = bm.polarisation_after_v(u, R1_OHM, TAU_S, 0.0, STEP_S)
            relaxed.append(u)
        np.testing.assert_allclose(relaxed, u_end * np.exp(-t / TAU_S), rtol=1e-12, atol=1e-13)


def test_the_step_s_terminal_power_is_the_mean_of_the_rc_pack_s_power_over_the_step(hybrid):
    """Eq. RC.3 against the RC pack integrated finely: at a constant current over a step from
    any U_1, the mean of U_t I = (U_i + R_0 I + U_1(s)) I over the step (10^5 sub-intervals) is
    the power the compiled pack over the step gives, and its eq. 2.10 root gives the current
    back; the share phi is 1 for tau >> dt and 0 for tau = 0."""
    at = bm.battery_at(r0_model(rc_of(hybrid).battery), 0.6)
    s = (np.arange(100_000) + 0.5) / 100_000 * STEP_S  # midpoints
    for u1 in (-3.0, 0.0, 2.0):
        for current in (-60.0, -5.0, 10.0, 45.0):
            for tau in (0.7, TAU_S):
                u_of_s = u1 * np.exp(-s / tau) + R1_OHM * current * (1 - np.exp(-s / tau))
                r0 = at.r_charge_ohm if current >= 0 else at.r_discharge_ohm
                mean_power = float(np.mean((at.u_internal_v + r0 * current + u_of_s) * current))
                step = bm.rc_over_step(at, u1, R1_OHM, tau, STEP_S)
                p = bm.power_from_current_w(step, current)
                assert p == pytest.approx(mean_power, rel=1e-9, abs=1e-9)
                assert bm.current_from_power_a(step, p) == pytest.approx(current, rel=1e-12, abs=1e-12)
    assert bm.polarisation_share(1e9, STEP_S) == pytest.approx(1.0, abs=1e-9)
    assert bm.polarisation_share(0.0, STEP_S) == 0.0


# ---------------------------------------------------------------------------------------------
# The simulator and the strategies
# ---------------------------------------------------------------------------------------------
def _drive(vehicle, cycle, strategy):
    sim = Simulator(vehicle, cycle)
    return sim, sim.run(strategy, with_reference=False)


def test_no_branch_resistance_is_the_rint_pack_to_the_last_bit_and_tau_to_zero_its_steady_state(hybrid, urban):
    """R_1 = 0 (any tau) drives exactly as the Rint pack (same decisions, currents, SoC, CO2, to
    the last bit); tau = 0 exactly as the Rint pack with R_0 + R_1; tau = 1e-9 s within 1e-9 of it."""
    for strategy in (RuleBased, lambda: ECMS(2.5, points=9)):
        rint = simulate(hybrid, urban, strategy(), with_reference=False)
        none = simulate(rc_of(hybrid, r1_ohm=0.0), urban, strategy(), with_reference=False)
        for k in ("soc", "battery_current_a", "battery_power_w", "motor_torque_nm", "gear", "mode"):
            assert np.array_equal(getattr(rint, k), getattr(none, k)), k
        assert rint.co2_g == none.co2_g
        reduced = rc_of(hybrid).with_steady_state_battery()
        steady = simulate(reduced, urban, strategy(), with_reference=False)
        at_once = simulate(rc_of(hybrid, tau_s=0.0), urban, strategy(), with_reference=False)
        for k in ("soc", "battery_current_a", "battery_power_w", "motor_torque_nm"):
            assert np.array_equal(getattr(steady, k), getattr(at_once, k)), k
        fast = simulate(rc_of(hybrid, tau_s=1e-9), urban, strategy(), with_reference=False)
        assert np.array_equal(steady.gear, fast.gear) and np.array_equal(steady.mode, fast.mode)
        np.testing.assert_allclose(fast.soc, steady.soc, rtol=0, atol=1e-9)
        np.testing.assert_allclose(fast.battery_current_a, steady.battery_current_a, rtol=1e-9, atol=1e-9)


def test_the_rc_pack_s_energy_balances_its_losses_in_every_step_of_a_drive(rc, urban):
    """Over every step of a rule-based drive of the RC pack, the terminal energy P dt is the
    chemical energy U_i I dt, the losses R_0 I^2 dt and integral(U_1^2 / R_1) dt, and the change of
    the energy (C_1 / 2) U_1^2 in the branch's capacitor (the integral in closed form), to 1e-9."""
    sim, r = _drive(rc, urban, RuleBased())
    bat = rc.battery
    u1 = sim.polarisation_v
    i, p = r.battery_current_a, r.battery_power_w
    soc = np.array([sim.soc_after_transition(s, e) for s, e in zip(r.soc[:-1], pulses_of(rc, urban, r))])  # TR.5 first
    assert np.max(np.abs(u1)) > 1.0  # the branch matters on this drive
    c1 = TAU_S / R1_OHM
    a, b = R1_OHM * i, u1[:-1] - R1_OHM * i  # U_1(s) = a + b e^{-s/tau} in a step
    dt = STEP_S
    u1_squared = (a * a * dt + 2 * a * b * TAU_S * -np.expm1(-dt / TAU_S) + b * b * TAU_S / 2 * -np.expm1(-2 * dt / TAU_S))
    r0 = np.where(i >= 0, np.interp(soc, bat.soc, bat.r_charge_ohm), np.interp(soc, bat.soc, bat.r_discharge_ohm))
    balance = bat.u_internal(soc) * i * dt + r0 * i * i * dt + u1_squared / R1_OHM + 0.5 * c1 * (u1[1:] ** 2 - u1[:-1] ** 2)
    np.testing.assert_allclose(balance, p * dt, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(u1[1:], [bm.polarisation_after_v(x, R1_OHM, TAU_S, y, dt) for x, y in zip(u1[:-1], i)],
                               rtol=0, atol=0)


@pytest.mark.parametrize("strategy", [RuleBased(), ECMS(2.5, points=9), ECMS(adaptive=True, points=9)],
                         ids=lambda s: s.name)
def test_every_causal_strategy_drives_the_rc_pack_within_its_limits_and_replays(hybrid, urban, strategy):
    """The rule-based strategy, ECMS and A-ECMS on an RC pack with a charge current limit of 20 A
    and a discharge limit of 60 A: every current within the limits, and the drive replays through
    the RC pack's compiled replay (its powers give its currents and SoC); the RC pack moves the
    drive (its currents differ from the steady-state reduction's for the same powers)."""
    v = rc_of(hybrid, max_charge_current_a=20.0, max_discharge_current_a=60.0)
    r = simulate(v, urban, strategy, with_reference=False)
    assert np.all(r.battery_current_a <= 20.0 + 1e-9) and np.all(r.battery_current_a >= -60.0 - 1e-9)
    soc, u1, current, first_bad = replay_rc(v.battery, r.soc[0], r.battery_power_w, pulse_j=pulses_of(v, urban, r))
    assert first_bad == len(current)
    np.testing.assert_allclose(soc, r.soc, rtol=0, atol=1e-12)
    np.testing.assert_allclose(current, r.battery_current_a, rtol=1e-12, atol=1e-9)
    assert r.counts["polarisation_final_v"] == pytest.approx(u1[-1], abs=1e-12)
    steady = v.battery.steady_state().current_from_power_a(r.soc[:-1], r.battery_power_w)
    assert np.max(np.abs(steady - r.battery_current_a)) > 0.05


def test_the_simulator_judges_the_limits_with_the_rc_pack_s_current_at_its_polarisation(hybrid, urban):
    """The limits hold with the RC pack's current of eq. RC.3: after a charge (U_1 > 0) a power,
    charging or discharging, takes less current than from a rested pack (U_i + phi U_1 is
    higher), after a discharge (U_1 < 0) more. With the current limit between the polarised and
    the rested current, the simulator takes the command at U_1 = +6 V and refuses it from the
    rested pack and at U_1 = -6 V, naming the current."""
    from workbench.control.strategies import Recorded
    from workbench.errors import InfeasibleError

    drive = simulate(rc_of(hybrid), urban, RuleBased(), with_reference=False)

    for sign, key in ((-1, "max_discharge_current_a"), (1, "max_charge_current_a")):
        t = int(np.argmax(sign * drive.battery_power_w))  # the step of the largest discharge (charge) power
        power, soc = float(drive.battery_power_w[t]), float(drive.soc[t])
        at = bm.battery_at(r0_model(rc_of(hybrid).battery), soc)
        rested = bm.current_from_power_a(bm.rc_over_step(at, 0.0, R1_OHM, TAU_S, STEP_S), power)
        u1 = 6.0  # after a charge: the branch holds 6 V
        polarised = bm.current_from_power_a(bm.rc_over_step(at, u1, R1_OHM, TAU_S, STEP_S), power)
        assert sign * power > 1e3 and abs(polarised) < abs(rested)
        limit = 0.5 * (abs(rested) + abs(polarised))
        sim = Simulator(rc_of(hybrid, **{key: limit}), urban)
        cmd = Recorded(drive.gear, drive.motor_torque_nm, drive.engine_on, mode=drive.mode).control(
            sim.view(t, soc, 0), sim)
        assert sim.evaluate(t, cmd, soc, polarisation_v=u1)["battery_current_a"] == pytest.approx(polarised, rel=1e-12)
        for other in (0.0, -u1):  # rested, and after a discharge: more current than the limit
            with pytest.raises(InfeasibleError, match="battery current .* beyond the limits"):
                sim.evaluate(t, cmd, soc, polarisation_v=other)


def test_the_predictive_controller_plans_on_the_steady_state_reduction_and_drives_the_rc_pack(rc, urban):
    """The predictive controller's plans are the DP's on the RC pack's steady-state reduction
    (R_0 + R_1), its drive runs the RC pack: the result replays through the RC replay, and its
    compiled decisions equal its Python reference decisions step by step."""
    from workbench.control.predictive import Predictive

    p = Predictive(horizon_s=10.0, price_g_per_soc=1000.0, points=9)
    r = simulate(rc, urban, p, with_reference=False)
    assert p.plan_battery is not None and "steady-state Rint reduction" in p.plan_vehicle.name
    np.testing.assert_allclose(p.plan_vehicle.battery.r_discharge_ohm, rc.battery.r_discharge_ohm + R1_OHM, rtol=1e-15)
    soc, u1, current, first_bad = replay_rc(rc.battery, r.soc[0], r.battery_power_w, pulse_j=pulses_of(rc, urban, r))
    assert first_bad == len(current)
    np.testing.assert_allclose(soc, r.soc, rtol=0, atol=1e-12)
    reference = Predictive(horizon_s=10.0, price_g_per_soc=1000.0, points=9)
    reference.reference_decisions = True
    r2 = simulate(rc, urban, reference, with_reference=False)
    assert np.array_equal(r.gear, r2.gear) and np.array_equal(r.mode, r2.mode)
    np.testing.assert_allclose(r.motor_torque_nm, r2.motor_torque_nm, rtol=0, atol=1e-9)


# ---------------------------------------------------------------------------------------------
# The DP: refused, the reduction on request; compare says what it computed
# ---------------------------------------------------------------------------------------------
def test_every_dp_method_refuses_the_rc_pack_and_names_what_to_do(rc, urban):
    """The DP holds one state: an RC vehicle is refused by every registered method, naming the
    key and the ways on (the steady-state reduction, a strategy); the reduction is solved, and
    its result names it."""
    from workbench.solvers.optimize import prepare
    from workbench.solvers.registry import solver

    for method in method_names():
        with pytest.raises(InputError, match=r"\[battery\] model: 'rc' adds a second state.*with_steady_state_battery"):
            optimize(rc, urban, method=method, with_reference=False, error_estimate=False)
        with pytest.raises(InputError, match=r"\[battery\] model: 'rc' adds a second state"):  # the public Solver API too
            solver(method)().solve(prepare(rc, urban, method=method), lambda line: None)
    reduced = rc.with_steady_state_battery()
    r = optimize(reduced, urban, with_reference=False, error_estimate=False)
    assert "steady-state Rint reduction" in r.vehicle_name
    r0_alone = dataclasses.replace(rc, battery=dataclasses.replace(rc.battery, resistance_model="rint",
                                                                    polarisation_resistance_ohm=0.0,
                                                                    polarisation_time_constant_s=0.0))
    assert r.co2_g_per_km > optimize(r0_alone, urban, with_reference=False, error_estimate=False).co2_g_per_km  # R_0 + R_1 loses more


def test_workbench_optimize_refuses_an_rc_vehicle_file_in_one_line_before_any_work(tmp_path, capsys, monkeypatch):
    """The CLI: `workbench optimize --vehicle <RC file>` exits 2 with the refusal naming the file and
    the key, before the cycle's torques are computed."""
    import importlib

    from workbench.cli import main
    from workbench.shipped import MAPS_DIR

    for f in MAPS_DIR.iterdir():
        if f.suffix == ".csv":
            shutil.copy(f, tmp_path / f.name)
    text = (MAPS_DIR / "hybrid_wagon_cng.toml").read_text().replace(
        "[battery]\n", '[battery]\nmodel = "rc"\npolarisation_resistance_ohm = 0.4\npolarisation_time_constant_s = 25.0\n')
    (tmp_path / "rc.toml").write_text(text)

    def never(*a, **k):
        raise AssertionError("the computation began before the RC pack was refused")

    monkeypatch.setattr(importlib.import_module("workbench.solvers.optimize"), "required_torques", never)
    jit = importlib.import_module("workbench.solvers.jit")  # as on a fresh machine: every kernel still to compile
    monkeypatch.setattr(jit, "is_ready", lambda kernel: False)
    monkeypatch.setattr(jit, "_announced", set())
    code = main(["optimize", "--vehicle", str(tmp_path / "rc.toml")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err  # one line: the refusal, no compile message before it
    assert re.search(r"rc\.toml: \[battery\] model: 'rc' adds a second state.*workbench compare", err[-1]), err


def test_compare_on_an_rc_vehicle_says_the_optimum_columns_are_the_steady_state_reduction_s(rc, urban):
    """`compare` on an RC vehicle: the DP rows are computed on the steady-state reduction and
    named so (rows and the table's attrs), the strategies drive the RC pack (their runs carry
    the RC note), and every row has a figure."""
    from workbench.control.compare import compare

    lines = []
    table, results = compare(rc, urban, strategies=[RuleBased()], progress=lines.append)
    dp_rows = [name for name in table["strategy"] if name.startswith("DP")]
    assert len(dp_rows) == 3 and all(name.endswith("on the steady-state Rint reduction R_0 + R_1") for name in dp_rows)
    assert "steady-state Rint reduction" in table.attrs["optimum_battery"]
    assert any("computed on the RC pack's steady-state Rint reduction" in line for line in lines)
    assert any("first-order RC battery" in a for a in results["rule-based"].assumptions)
    assert table["co2_g_per_km"].notna().all()


# ---------------------------------------------------------------------------------------------
# The vehicle file
# ---------------------------------------------------------------------------------------------
def test_the_vehicle_file_declares_the_rc_branch_per_string_and_refuses_bad_values(tmp_path):
    """`[battery] model = "rc"` with polarisation_resistance_ohm (of one string: two strings
    halve it) and polarisation_time_constant_s loads; a negative, NaN, infinite or missing value,
    an RC key without the model, the other model's doubling current with it and an unknown key are
    refused naming the file and the key."""
    from workbench.shipped import MAPS_DIR

    for f in MAPS_DIR.iterdir():
        if f.suffix == ".csv":
            shutil.copy(f, tmp_path / f.name)
    text = (MAPS_DIR / "hybrid_wagon_cng.toml").read_text()
    assert "[battery]\n" in text and "strings_in_parallel" not in text

    def write(extra: str):
        path = tmp_path / "v.toml"
        path.write_text(text.replace("[battery]\n", "[battery]\n" + extra + "\n"))
        return path

    rc_keys = 'model = "rc"\npolarisation_resistance_ohm = 0.4\npolarisation_time_constant_s = 25.0'
    b = Vehicle.load(write(rc_keys)).battery
    assert (b.resistance_model, b.polarisation_resistance_ohm, b.polarisation_time_constant_s) == ("rc", 0.4, 25.0)
    b2 = Vehicle.load(write(rc_keys + "\nstrings_in_parallel = 2")).battery
    assert (b2.polarisation_resistance_ohm, b2.polarisation_time_constant_s) == (0.2, 25.0)
    for extra, key in (('model = "rc"\npolarisation_resistance_ohm = -0.4\npolarisation_time_constant_s = 25.0', "polarisation_resistance_ohm"),
                       ('model = "rc"\npolarisation_resistance_ohm = 0.4\npolarisation_time_constant_s = nan', "polarisation_time_constant_s"),
                       ('model = "rc"\npolarisation_resistance_ohm = inf\npolarisation_time_constant_s = 25.0', "polarisation_resistance_ohm"),
                       ('model = "rc"\npolarisation_resistance_ohm = 0.4', "polarisation_time_constant_s"),
                       ('model = "rc"\npolarisation_time_constant_s = 25.0', "polarisation_resistance_ohm"),
                       ('polarisation_resistance_ohm = 0.4\npolarisation_time_constant_s = 25.0', "polarisation_resistance_ohm"),
                       ('model = "rc"\npolarisation_resistance_ohm = 0.4\npolarisation_time_constant_s = 25.0\n'
                        'polarisation_capacitance_f = 60.0', "polarisation_capacitance_f"),
                       (rc_keys + "\nresistance_doubling_current_a = 150.0", "resistance_doubling_current_a"),
                       ('model = "rcc"', "model")):
        with pytest.raises(InputError, match=rf"v\.toml: \[battery\] {key}") as e:
            Vehicle.load(write(extra))
        assert "Traceback" not in str(e.value)


def test_a_battery_built_in_python_is_checked_for_the_rc_branch(hybrid):
    """check_battery: an RC pack with a negative or NaN branch, or a Rint pack with a branch, is refused."""
    from workbench.models.components import check_battery

    for model, r1, tau in (("rc", -0.1, 20.0), ("rc", 0.1, float("nan")), ("rint", 0.1, 20.0), ("rint_current", 0.0, 5.0)):
        bat = dataclasses.replace(hybrid.battery, resistance_model=model, polarisation_resistance_ohm=r1,
                                  polarisation_time_constant_s=tau,
                                  resistance_doubling_current_a=150.0 if model == "rint_current" else np.inf)
        with pytest.raises(InputError, match="polarisation"):
            check_battery(bat, "python")


def test_the_python_pack_over_a_step_is_the_compiled_rc_over_step_point_by_point(rc):
    """Battery.over_step (the simulator's and the strategies' pack of a step, a shifted table) and
    battery_model.rc_over_step (the compiled rule of eq. RC.3 that rc_replay uses) give the same
    current for a power and the same limits at random SoC, U_1 and powers: the rule is coded in
    both, so they are held together here."""
    bat = rc.battery
    rng = np.random.default_rng(7)
    for _ in range(200):
        soc = rng.uniform(0.5, 0.7)
        u1 = rng.uniform(-8.0, 8.0)
        power = rng.uniform(-20e3, 15e3)
        step = rng.choice([0.5, 1.0, 2.0])
        py = bat.over_step(u1, step)
        at = bm.rc_over_step(bm.battery_at(r0_model(bat), soc), u1, float(bat.polarisation_resistance_ohm),
                             float(bat.polarisation_time_constant_s), step)
        i_py, i_c = float(py.current_from_power_a(soc, power)), float(bm.current_from_power_a(at, power))
        assert i_py == pytest.approx(i_c, rel=1e-12, abs=1e-12) or (np.isnan(i_py) and np.isnan(i_c))
        if np.isfinite(i_c):
            assert bool(py.within_limits(soc, i_py, power)) == bool(bm.within_limits(at, i_c, power))
