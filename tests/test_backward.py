"""The backward vehicle model, eqs. 2.1-2.5, and the vehicle file options."""

import dataclasses

import numpy as np
import pytest

from conftest import constant_cycle
from workbench import Vehicle, driveability, required_torques, torque_summary
from workbench.shipped import MAPS_DIR


def test_constant_speed_road_load_power_equals_the_analytic_value(hybrid):
    v = 20.0
    req = required_torques(hybrid, constant_cycle([v] * 5))
    p_analytic = hybrid.mass_kg * 9.81 * hybrid.rolling_resistance * v + 0.5 * 1.2 * hybrid.drag_coefficient * hybrid.frontal_area_m2 * v ** 3
    p_wheel = req.wheel_torque_nm * req.wheel_speed_radps
    np.testing.assert_allclose(p_wheel, p_analytic, rtol=1e-12)
    # at the gearbox input the driveline losses are added (eq. 2.3), in every gear the same power
    p_in = req.torque_nm * req.speed_radps
    np.testing.assert_allclose(p_in, p_analytic / 0.92, rtol=1e-12)


def test_slope_resistance_adds_m_g_sin_alpha(hybrid):
    flat = required_torques(hybrid, constant_cycle([15.0] * 3))
    hill = required_torques(hybrid, constant_cycle([15.0] * 3, grade=0.05))
    alpha = np.arctan(0.05)
    extra = hybrid.mass_kg * 9.81 * (np.sin(alpha) + hybrid.rolling_resistance * (np.cos(alpha) - 1))
    np.testing.assert_allclose(hill.force_n - flat.force_n, extra, rtol=1e-12)


def test_acceleration_torque_includes_four_wheels_and_the_engine_side_inertia(hybrid):
    a, dt = 1.0, 0.5
    c = constant_cycle([10.0, 10.5], step_s=dt)
    req = required_torques(hybrid, c)
    base = required_torques(hybrid, constant_cycle([10.25, 10.25], step_s=dt))
    r = hybrid.wheel_radius_m
    i_n = hybrid.gear_ratios
    extra_wheel = hybrid.mass_kg * a * r + 4 * hybrid.wheel_inertia_kg_m2 * a / r           # eq. 2.2
    expected = extra_wheel / (i_n * 0.92) + hybrid.engine_side_inertia_kg_m2 * i_n * a / r  # eqs. 2.3, 2.4
    np.testing.assert_allclose(req.torque_nm[0] - base.torque_nm[0], expected, rtol=1e-10)
    np.testing.assert_allclose(req.speed_radps[0], 10.25 / r * i_n)                         # eq. 2.5


def test_braking_power_flows_back_through_the_driveline_with_its_losses(hybrid):
    req = required_torques(hybrid, constant_cycle([20.0, 18.0]))
    tau_wh = req.wheel_torque_nm[0]
    assert tau_wh < 0
    i_n = hybrid.gear_ratios
    np.testing.assert_allclose(req.torque_nm[0], tau_wh * 0.92 / i_n + hybrid.engine_side_inertia_kg_m2 * i_n * (-4.0) / hybrid.wheel_radius_m)


def test_traction_work_over_a_step_contains_the_change_of_kinetic_energy(hybrid):
    h = dataclasses.replace(hybrid, rolling_resistance=0.0, drag_coefficient=0.0)
    c = constant_cycle([5.0, 9.0])
    req = required_torques(h, c)
    work = req.force_n[0] * req.speed_mps[0] * req.step_s
    assert work == pytest.approx(0.5 * h.mass_kg * (9.0 ** 2 - 5.0 ** 2), rel=1e-12)


def test_standstill_needs_no_torque(hybrid):
    req = required_torques(hybrid, constant_cycle([0.0, 0.0, 0.0], grade=0.1))
    assert np.all(req.standstill)
    assert np.all(req.torque_nm == 0)


def test_coast_down_coefficients_replace_rolling_and_wind_resistance(hybrid):
    f0, f1, f2 = 120.0, 0.5, 0.4
    h = dataclasses.replace(hybrid, road_load_n=(f0, f1, f2))
    req = required_torques(h, constant_cycle([25.0] * 3))
    np.testing.assert_allclose(req.force_n, f0 + f1 * 25 + f2 * 625)


def test_a_gearbox_efficiency_per_gear_applies_to_its_gear(tmp_path):
    text = (MAPS_DIR / "hybrid_wagon_cng.toml").read_text().replace("efficiency = 0.92 ", "efficiency = [0.90, 0.92, 0.94, 0.95, 0.96] ")
    p = tmp_path / "v.toml"
    p.write_text(text.replace('"engine_cng', f'"{MAPS_DIR}/engine_cng').replace('"motor_pm49', f'"{MAPS_DIR}/motor_pm49').replace('"battery_nimh6', f'"{MAPS_DIR}/battery_nimh6'))
    v = Vehicle.load(p)
    np.testing.assert_allclose(v.driveline_efficiency, [0.90, 0.92, 0.94, 0.95, 0.96])
    req = required_torques(v, constant_cycle([20.0] * 3))
    p_in = (req.torque_nm * req.speed_radps)[0]
    np.testing.assert_allclose(p_in * v.driveline_efficiency, p_in[0] * 0.90, rtol=1e-12)


def test_a_motor_ratio_scales_motor_speed_and_its_inertia_on_the_shaft(hybrid):
    h = dataclasses.replace(hybrid, motor_ratio=2.0)
    assert h.engine_side_inertia_kg_m2 == pytest.approx(hybrid.engine.inertia_kg_m2 + 4 * hybrid.motor.inertia_kg_m2)


def test_a_gear_is_driveable_when_both_machines_together_exceed_the_required_torque(hybrid, conventional):
    c = constant_cycle([8.0, 11.0])  # hard acceleration at low speed
    for v in (hybrid, conventional):
        req = required_torques(v, c)
        d = driveability(v, req)
        np.testing.assert_array_equal(d.driveable[0], (req.torque_nm[0] <= d.max_torque_nm[0]) & (d.engine_ok[0] | d.motor_ok[0]))
    dh = driveability(hybrid, required_torques(hybrid, c)).max_torque_nm[0]
    dc = driveability(conventional, required_torques(conventional, c)).max_torque_nm[0]
    assert np.all(dh > dc)


def test_required_torque_summary_of_the_conventional_car_on_the_nedc(conventional, nedc):
    s = torque_summary(conventional, required_torques(conventional, nedc, 0.5))
    assert list(s["gear"]) == [1, 2, 3, 4, 5]
    # peak torque grows with the overall ratio, first gear overspeeds on the EUDC
    assert np.all(np.diff(s["peak_required_torque_nm"]) > 0)
    assert s["peak_speed_rpm"][0] > 6000 and s["driveable_share_of_moving_time"][2] > 0.95


def _vehicle_with_efficiency_map(tmp_path, values):
    grid = tmp_path / "gearbox_eff.csv"
    rows = "\n".join(f"{s}," + ",".join(str(values(s, t)) for t in (0, 50, 100, 200)) for s in (0, 2000, 4000, 8000))
    grid.write_text("# values: efficiency\nspeed_rpm\\torque_nm,0,50,100,200\n" + rows + "\n")
    text = (MAPS_DIR / "hybrid_wagon_cng.toml").read_text().replace(
        "efficiency = 0.92 ", f'efficiency_map = "{grid}"\nmap_extrapolation = "clamp"\n# ').replace('"engine_cng', f'"{MAPS_DIR}/engine_cng').replace(
        '"motor_pm49', f'"{MAPS_DIR}/motor_pm49').replace('"battery_nimh6', f'"{MAPS_DIR}/battery_nimh6')
    p = tmp_path / "v.toml"
    p.write_text(text)
    return Vehicle.load(p)


def test_a_constant_gearbox_efficiency_map_equals_the_constant_efficiency(tmp_path, hybrid):
    v = _vehicle_with_efficiency_map(tmp_path, lambda s, t: 0.92)
    c = constant_cycle([0, 5, 10, 15, 15, 12, 8, 0])
    np.testing.assert_allclose(required_torques(v, c).torque_nm, required_torques(hybrid, c).torque_nm, rtol=1e-12)


def test_a_gearbox_efficiency_map_over_torque_is_solved_for_the_input_torque(tmp_path):
    v = _vehicle_with_efficiency_map(tmp_path, lambda s, t: 0.80 + 0.001 * t)  # better at higher load
    req = required_torques(v, constant_cycle([20.0] * 3))
    tau_in = req.torque_nm[0]
    eta = v.efficiency_map(req.speed_radps[0], tau_in)
    # eq. 2.3 holds with the efficiency at the solved input torque
    np.testing.assert_allclose(tau_in * v.gear_ratios * eta, req.wheel_torque_nm[0], rtol=1e-9)
    assert np.all(np.diff(eta) > 0)  # higher gears carry more input torque, with better efficiency
