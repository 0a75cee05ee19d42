"""Issue 10 (the part that is done): problems from other DP tools posed with vehicle-file keys and
settings: a prescribed gear schedule for the hybrid, the stage kinematics, standstill charging
switched off, the reference car named by the vehicle file, a vehicle saved from Python."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench import DriveCycle, InfeasibleError, InputError, Mode, Vehicle, optimize, required_torques
from workbench.models.design import fingerprint, variant
from conftest import every_method


# --- prescribed gears -----------------------------------------------------------------------------
def test_with_prescribed_gears_the_hybrid_drives_the_cycles_gear_in_every_moving_step(hybrid, nedc_result):
    r = optimize(hybrid, "NEDC", prescribed_gears=True)
    gear = DriveCycle.load("NEDC").resample(0.5).gear[:-1]
    moving = r.gear > 0
    assert moving.sum() == (r.speed_mps > 0).sum()
    assert np.array_equal(r.gear[moving], gear[moving])
    assert r.gear_shifts < nedc_result.gear_shifts / 3  # the schedule's shifts, not the optimum's chattering
    # a constraint cannot lower the optimum (beyond the two error estimates)
    assert r.co2_g_per_km >= nedc_result.co2_g_per_km - r.error_estimate_g_per_km - nedc_result.error_estimate_g_per_km
    assert r.co2_g_per_km > nedc_result.co2_g_per_km + 1.0  # measured 82.02 against 80.25
    assert r.summary()["prescribed_gears"] is True


def _cycle_with_gears(speeds, gears, step_s=1.0):
    t = step_s * np.arange(len(speeds))
    return DriveCycle(t, np.asarray(speeds, float), gear=np.asarray(gears), name="geared")


def test_a_prescribed_gear_that_cannot_drive_its_step_is_infeasible_and_named(hybrid):
    speeds = [0, 3, 6, 9, 12, 15, 18, 21, 21, 21, 15, 8, 0]  # 3 m/s^2 up to 21 m/s
    with pytest.raises(InfeasibleError, match=r"step \d+ .*the prescribed gear 5 cannot drive it"):
        optimize(hybrid, _cycle_with_gears(speeds, [5] * len(speeds)), step_s=1.0, prescribed_gears=True, with_reference=False)
    gentle = [0, 1.5, 3, 4.5, 6, 7.5, 9, 9, 9, 6, 3, 0]
    r = optimize(hybrid, _cycle_with_gears(gentle, [1, 1, 1, 2, 2, 2, 3, 3, 3, 2, 1, 0]), step_s=1.0,
                 prescribed_gears=True, with_reference=False)
    assert list(r.gear) == [1, 1, 1, 2, 2, 2, 3, 3, 3, 2, 1]


@pytest.mark.parametrize("gears, match", [([1, 1, 9, 2, 2, 0], "prescribed gear 9 does not exist"),
                                          ([1, 1, 0, 2, 2, 0], "neutral")])
def test_a_prescribed_gear_beyond_the_gearbox_or_neutral_while_moving_is_named(hybrid, gears, match):
    with pytest.raises(InputError, match=match):
        optimize(hybrid, _cycle_with_gears([0, 3, 6, 6, 3, 0], gears), step_s=1.0, prescribed_gears=True, with_reference=False)


def test_prescribed_gears_on_a_cycle_without_gears_is_an_input_error(hybrid):
    with pytest.raises(InputError, match="prescribes no gears"):
        optimize(hybrid, "WLTC_3b", prescribed_gears=True)


# --- stage kinematics ------------------------------------------------------------------------------
def test_forward_kinematics_takes_the_speed_at_the_start_of_the_step(hybrid):
    c = DriveCycle(np.arange(5.0), np.array([0.0, 2.0, 4.0, 4.0, 0.0]), name="ramp")
    mean = required_torques(hybrid, c, 1.0)
    fwd = required_torques(hybrid, c, 1.0, "forward")
    # the step from rest moves: it is taken at its mean speed (tests/test_peer_problems.py)
    assert np.allclose(mean.speed_mps, [1, 3, 4, 2]) and np.allclose(fwd.speed_mps, [1, 2, 4, 4])
    assert np.allclose(mean.acceleration_mps2, fwd.acceleration_mps2)
    assert fwd.distance_m == pytest.approx(11.0) and mean.distance_m == pytest.approx(10.0)
    flat = DriveCycle(np.arange(5.0), np.full(5, 10.0), name="flat")  # constant speed: the same problem
    assert np.allclose(required_torques(hybrid, flat, 1.0).torque_nm, required_torques(hybrid, flat, 1.0, "forward").torque_nm)


def test_the_kinematics_changes_the_udds_result_and_the_result_says_which(hybrid):
    mean = optimize(hybrid, "UDDS", step_s=1.0)
    fwd = optimize(hybrid, "UDDS", step_s=1.0, kinematics="forward")
    assert abs(fwd.co2_g_per_km / mean.co2_g_per_km - 1) > 0.01  # several times the error estimates
    assert fwd.summary()["kinematics"] == "forward" and mean.summary()["kinematics"] == "mean"
    with pytest.raises(InputError, match="kinematics"):
        optimize(hybrid, "UDDS", kinematics="backward")


# --- standstill charging, the reference car ---------------------------------------------------------------
def test_standstill_charging_switched_off_never_charges_at_standstill(hybrid):
    off = variant(hybrid, {"hybrid.standstill_charging": False})
    assert not off.standstill_charging and hybrid.standstill_charging
    # from a low start to a high target the optimum charges at standstill when it may
    kw = dict(soc_initial=0.552, final_soc=0.648, step_s=1.0, with_reference=False, transitions="free")
    on_r = optimize(hybrid, DriveCycle.load("NEDC").part(0, 200), **kw)
    off_r = optimize(off, DriveCycle.load("NEDC").part(0, 200), **kw)
    assert (on_r.mode == Mode.STANDSTILL_CHARGING).any()
    assert not (off_r.mode == Mode.STANDSTILL_CHARGING).any()
    # fewer choices cannot do better, beyond the discretisation error estimates of both
    assert off_r.co2_g_per_km >= on_r.co2_g_per_km - on_r.error_estimate_g_per_km - off_r.error_estimate_g_per_km
    with pytest.raises(InputError, match="standstill_charging.*true or false"):
        variant(hybrid, {"hybrid.standstill_charging": "no"})


def _without_reference(tmp_path) -> Path:
    import re

    text = Path(Vehicle.load().path).read_text()
    path = tmp_path / "mine.toml"
    path.write_text(re.sub(r"(?m)^\[reference\]\n(.+\n)*", "", text))
    assert "[reference]" not in path.read_text()
    return path


def test_the_saving_is_measured_against_the_reference_the_file_names_and_none_without_it(tmp_path, nedc_result):
    assert nedc_result.reference["vehicle"] == Vehicle.load("conventional_wagon_gasoline").name
    mine = Vehicle.load(_without_reference(tmp_path))
    assert mine.reference is None
    r = optimize(mine, DriveCycle.load("NEDC").part(0, 200), step_s=1.0)
    assert r.reference["vehicle"] is None and r.reference["conventional_best_gear_co2_g_per_km"] is None
    assert "no [reference]" in r.reference["notes"][0]
    out = subprocess.run([sys.executable, "-m", "workbench.cli", "optimize", "--vehicle", str(tmp_path / "mine.toml"),
                          "--no-paper-grid", "--step", "1"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "Conventional reference: none" in out.stdout and "saves" not in out.stdout


def test_a_reference_that_does_not_exist_is_named(tmp_path):
    path = _without_reference(tmp_path)
    path.write_text(path.read_text() + '\n[reference]\nvehicle = "conventional_wagon_gasolin"\n')
    with pytest.raises(InputError, match=r"\[reference\] vehicle.*no shipped vehicle"):
        Vehicle.load(path)


# --- saving a vehicle -----------------------------------------------------------------------------------
def test_a_vehicle_and_a_variant_saved_with_to_toml_load_back_as_the_same_vehicle(hybrid, tmp_path):
    path = tmp_path / "copy.toml"
    hybrid.to_toml(path)
    again = Vehicle.load(path)
    assert fingerprint(again) == fingerprint(hybrid) and again.reference == hybrid.reference
    v = variant(hybrid, {"motor.power_scale": 0.6, "battery.strings_in_parallel": 2})
    v.to_toml(tmp_path / "variant.toml")
    w = Vehicle.load(tmp_path / "variant.toml")
    assert fingerprint(w) == fingerprint(v) and w.mass_kg == pytest.approx(v.mass_kg)
    with pytest.raises(InputError, match="exists"):
        hybrid.to_toml(path)
    import dataclasses

    with pytest.raises(InputError, match="built in Python"):
        dataclasses.replace(hybrid, source_data=None).to_toml()


# --- a terminal SoC window ----------------------------------------------------------------------------
@pytest.mark.parametrize("method, extra", every_method(exact={"soc_levels": 1000}, grid={"soc_levels": 200}))
def test_every_method_ends_inside_a_terminal_soc_window(hybrid, method, extra):
    kw = dict(method=method, error_estimate=False, with_reference=False, **extra)
    r = optimize(hybrid, "NEDC", final_soc=(0.599, 0.601), **kw)
    assert 0.599 - 1e-5 <= r.soc[-1] <= 0.601 + 1e-5
    high = optimize(hybrid, "NEDC", final_soc=(0.62, 0.64), **kw)
    assert 0.62 - 1e-5 <= high.soc[-1] <= 0.64 + 1e-5 and high.co2_g > r.co2_g  # charging 2 % of SoC costs CO2
    free = optimize(hybrid, "NEDC", final_soc="free", **kw)
    whole = optimize(hybrid, "NEDC", final_soc=(0.55, 0.65), **kw)
    assert whole.co2_g_per_km == pytest.approx(free.co2_g_per_km, rel=1e-12)  # the whole window is a free end


def test_a_window_that_admits_a_lower_end_never_costs_more_than_sustaining(hybrid, nedc_result):
    r = optimize(hybrid, "NEDC", final_soc=(0.599, 0.601))
    assert r.co2_g_per_km <= nedc_result.co2_g_per_km + r.error_estimate_g_per_km
    assert r.summary()["final_soc_rule"] == (0.599, 0.601)


@pytest.mark.parametrize("window, match", [((0.6, 0.5), "lo < hi"), ((0.5, 0.6), "lo < hi"), ((0.6,), "two SoC values"),
                                           ((0.6, float("nan")), "finite")])
def test_a_bad_terminal_window_is_named(hybrid, window, match):
    with pytest.raises(InputError, match=match):
        optimize(hybrid, "NEDC", final_soc=window)


# --- the engine: a fuel map with its CO2 factor, a hard minimum speed ---------------------------------------
def test_a_fuel_map_with_its_co2_factor_gives_the_co2_maps_optimum(hybrid, nedc_result):
    fuel = variant(hybrid, {"engine.map": "engine_cng_1600_fuel.csv", "engine.co2_g_per_g_fuel": 48.0 * 56.0 / 1000})
    burning = hybrid.engine.co2_g_per_s > 0
    assert np.allclose(fuel.engine.co2_g_per_s[burning], hybrid.engine.co2_g_per_s[burning], rtol=1e-5)  # the files' rounding
    r = optimize(fuel, "NEDC")
    assert r.co2_g_per_km == pytest.approx(nedc_result.co2_g_per_km, rel=1e-6)
    with pytest.raises(InputError, match=r"co2_g_per_g_fuel.*48.0 MJ/kg x 56.0 g/MJ = 2.688"):
        variant(hybrid, {"engine.map": "engine_cng_1600_fuel.csv"})


def test_an_engine_with_a_hard_minimum_speed_never_runs_coupled_below_it(hybrid, nedc_result):
    v = variant(hybrid, {"engine.min_speed_rpm": 1500.0})
    r = optimize(v, "NEDC")
    coupled = r.engine_on & (r.gear > 0)
    assert coupled.any() and (r.gearbox_speed_radps[coupled] * 60 / (2 * np.pi)).min() >= 1500.0 - 1e-6
    base_coupled = nedc_result.engine_on & (nedc_result.gear > 0)
    assert (nedc_result.gearbox_speed_radps[base_coupled] * 60 / (2 * np.pi)).min() < 1500.0  # the rule binds
    assert r.co2_g_per_km >= nedc_result.co2_g_per_km - r.error_estimate_g_per_km - nedc_result.error_estimate_g_per_km


def test_an_inverter_divides_the_motoring_current_and_multiplies_the_generating_current_by_its_efficiency(hybrid, nedc_result):
    v = variant(hybrid, {"motor.inverter_efficiency": 0.95})
    i0, i1 = hybrid.motor.current_a, v.motor.current_a
    assert np.allclose(i1[i0 > 0], i0[i0 > 0] / 0.95) and np.allclose(i1[i0 <= 0], i0[i0 <= 0] * 0.95)
    r = optimize(v, "NEDC")
    assert r.co2_g_per_km > nedc_result.co2_g_per_km + nedc_result.error_estimate_g_per_km + r.error_estimate_g_per_km
    assert variant(hybrid, {"motor.inverter_efficiency": 1.0}).motor is hybrid.motor
    with pytest.raises(InputError, match=r"inverter_efficiency.*not in \[0.5, 1\]"):
        variant(hybrid, {"motor.inverter_efficiency": 1.2})


# --- gearbox losses: one map per gear over speed and signed torque, and the braking rule ---------------------
def _gear_map(path: Path, value_traction: float, value_braking: float | None = None) -> str:
    torques = [0, 100, 400] if value_braking is None else [-400, -100, -1e-9, 0, 100, 400]
    rows = ["# values: efficiency", "# rows: speed [rpm]", "# columns: torque [N m]",
            "speed_rpm\\torque_nm," + ",".join(f"{t:g}" for t in torques)]
    for speed in (0, 3000, 9000):
        vals = [value_traction if value_braking is None or t >= 0 else value_braking for t in torques]
        rows.append(f"{speed}," + ",".join(f"{x:g}" for x in vals))
    path.write_text("\n".join(rows) + "\n")
    return path.name


def _with_driveline(tmp_path, lines: str) -> Vehicle:
    import re

    text = Path(Vehicle.load().path).read_text()
    text = re.sub(r"(?m)^efficiency = 0\.92.*\n", lines, text)
    path = tmp_path / "geared.toml"
    path.write_text(text)
    return Vehicle.load(path)


def test_per_gear_maps_equal_to_constants_give_the_constants_result(tmp_path, hybrid, nedc_result):
    names = [_gear_map(tmp_path / f"g{k}.csv", 0.92) for k in range(1, 6)]
    v = _with_driveline(tmp_path, f"efficiency_maps = {names!r}\n".replace("'", '"'))
    r = optimize(v, "NEDC")
    assert r.co2_g_per_km == pytest.approx(nedc_result.co2_g_per_km, rel=1e-12)
    per_gear = [0.90, 0.92, 0.94, 0.95, 0.96]
    names = [_gear_map(tmp_path / f"h{k}.csv", e) for k, e in enumerate(per_gear, 1)]
    maps = _with_driveline(tmp_path, f"efficiency_maps = {names!r}\n".replace("'", '"'))
    listed = _with_driveline(tmp_path, f"efficiency = {per_gear}\n")
    c = DriveCycle.load("NEDC")
    assert np.allclose(required_torques(maps, c, 0.5).torque_nm, required_torques(listed, c, 0.5).torque_nm, rtol=1e-12)


def test_a_signed_map_and_the_braking_rule_set_the_torque_when_power_flows_back(tmp_path, hybrid):
    names = [_gear_map(tmp_path / f"s{k}.csv", 0.92, 0.80) for k in range(1, 6)]
    signed = _with_driveline(tmp_path, f"efficiency_maps = {names!r}\n".replace("'", '"'))
    lossless = _with_driveline(tmp_path, "efficiency = 0.92\nbraking_rule = \"lossless\"\n")
    c = DriveCycle.load("NEDC")
    base = required_torques(hybrid, c, 0.5)
    i_n = hybrid.gear_ratios[None, :]
    tau_wh = base.wheel_torque_nm[:, None]
    braking = (tau_wh < 0) & ~base.standstill[:, None]
    s = required_torques(signed, c, 0.5)
    j = hybrid.decoupled_inertia_kg_m2 * i_n * (base.acceleration_mps2 / hybrid.wheel_radius_m)[:, None]
    assert np.allclose(s.decoupled_torque_nm[np.broadcast_to(braking, s.torque_nm.shape)],
                       (tau_wh * 0.80 / i_n + j)[np.broadcast_to(braking, j.shape)])
    lo = required_torques(lossless, c, 0.5)
    assert np.allclose(lo.decoupled_torque_nm[np.broadcast_to(braking, j.shape)], (tau_wh / i_n + j)[np.broadcast_to(braking, j.shape)])
    traction = ~braking & ~base.standstill[:, None] & (tau_wh > 0)
    assert np.allclose(lo.torque_nm[np.broadcast_to(traction, j.shape)], base.torque_nm[np.broadcast_to(traction, j.shape)])
    with pytest.raises(InputError, match="braking_rule.*not one of"):
        _with_driveline(tmp_path, "efficiency = 0.92\nbraking_rule = \"none\"\n")
    with pytest.raises(InputError, match="2 maps for 5 gears"):
        _with_driveline(tmp_path, f"efficiency_maps = {names[:2]!r}\n".replace("'", '"'))


# --- what the review of this session found -----------------------------------------------------------------
def test_the_causal_strategies_follow_a_minimum_speed_and_prescribed_gears(hybrid):
    from workbench.control import Predictive, RuleBased, simulate

    slow = variant(hybrid, {"engine.min_speed_rpm": 1100.0})
    part = DriveCycle.load("Artemis_urban").part(0, 300)
    r = simulate(slow, part, RuleBased(), with_reference=False)  # was an IndexError at a launch
    coupled = r.engine_on & (r.gear > 0)
    assert (r.gearbox_speed_radps[coupled] * 60 / (2 * np.pi) >= 1100 - 1e-6).all()
    nedc = DriveCycle.load("NEDC").part(0, 200)
    from workbench import Settings

    p = simulate(hybrid, nedc, Predictive(horizon_s=10), Settings(prescribed_gears=True), with_reference=False)
    gear = nedc.resample(0.5).gear[:-1]
    assert np.array_equal(p.gear[p.gear > 0], gear[p.gear > 0])


def test_to_toml_refuses_a_vehicle_changed_in_python(hybrid):
    import dataclasses

    with pytest.raises(InputError, match="changed in Python"):
        hybrid.with_battery_strings(2).to_toml()
    with pytest.raises(InputError, match="changed in Python"):
        dataclasses.replace(hybrid, mass_kg=2000.0).to_toml()


def test_a_final_window_between_two_levels_is_named_in_every_method(hybrid):
    for method, extra in (p.values for p in every_method(exact={"soc_levels": 200}, grid={"soc_levels": 100})):
        with pytest.raises((InputError, InfeasibleError), match="final"):
            optimize(hybrid, DriveCycle.load("NEDC").part(0, 100), method=method, final_soc=(0.60002, 0.60008),
                     error_estimate=False, with_reference=False, **extra)


@pytest.mark.parametrize("changes, match", [
    ({"engine.min_speed_rpm": 3000.0}, "above the standstill charging speed"),
    ({"engine.co2_g_per_g_fuel": 2.688}, "not a fuel map"),
    ({"engine.map": "engine_cng_1600_fuel.csv", "engine.co2_g_per_g_fuel": 2.75}, "which fuel is it"),
])
def test_engine_keys_that_contradict_the_files_are_named(hybrid, changes, match):
    with pytest.raises(InputError, match=match):
        variant(hybrid, changes)


# --- the worked example (maps/examples/README.md) ---------------------------------------------------------
def test_the_worked_example_is_reproduced_by_an_independent_method():
    from workbench.shipped import MAPS_DIR

    v = Vehicle.load(MAPS_DIR / "examples" / "saturn_p2.toml")
    assert v.engine.max_power_w == pytest.approx(95.1e3, rel=0.01)  # the Saturn's 1.9 l, from the 1.6 l map
    kw = dict(cycle="UDDS", step_s=1.0, kinematics="forward", soc_min=0.4, soc_max=0.7, soc_initial=0.6,
              final_soc=(0.595, 0.605), transitions="free")  # the README's figures: starts and shifts free
    mixed = optimize(v, **kw)
    assert mixed.co2_g_per_km == pytest.approx(100.35, abs=0.01) and 0.595 - 1e-5 <= mixed.soc[-1] <= 0.605 + 1e-5
    fine = optimize(v, method="grid", soc_levels=1200, torque_points=81, error_estimate=False, with_reference=False, **kw)
    assert abs(fine.co2_g_per_km - mixed.co2_g_per_km) <= mixed.error_estimate_g_per_km  # measured 0.013 <= 0.127
    dynaprog = optimize(v, method="grid", soc_levels=300, torque_points=21, error_estimate=False, with_reference=False, **kw)
    assert fine.co2_g_per_km < dynaprog.co2_g_per_km < fine.co2_g_per_km * 1.005  # the coarse grid: +0.14 %
