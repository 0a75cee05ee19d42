"""Motor, battery and engine models against their defining equations."""

import numpy as np
import pytest

from workbench.models.components import Motor
from workbench.shipped import MAPS_DIR
from workbench.units import RAD_PER_S_PER_RPM


def test_motor_torque_from_current_round_trips_through_the_current_map(hybrid):
    m = hybrid.motor
    rng = np.random.default_rng(1)
    speed = rng.uniform(0, m.max_speed_radps, 300)
    frac = rng.uniform(0, 1, 300)
    torque = m.min_torque_nm(speed) + frac * (m.max_torque_nm(speed) - m.min_torque_nm(speed))
    current = m.current_a_at(speed, torque)
    np.testing.assert_allclose(m.torque_from_current_nm(speed, current), torque, atol=1e-9)


def test_motor_current_rises_with_torque_and_standstill_torque_costs_current(hybrid):
    m = hybrid.motor
    t = np.linspace(0, float(m.max_torque_nm(0.0)), 50)
    i = m.current_a_at(np.zeros_like(t), t)
    assert np.all(np.diff(i) > 0)
    # the paper's point: at standstill mechanical power is zero but the current is not
    assert i[-1] > 20.0  # 274 N m at 0 rpm: the copper losses of 500 rpm, 9.7 kW
    assert m.current_a_at(0.0, 0.0) == pytest.approx(0.0)
    # generating at speed gives current back
    assert m.current_a_at(3000 * RAD_PER_S_PER_RPM, -100.0) < -50.0


def test_current_beyond_the_motor_range_has_no_torque(hybrid):
    m = hybrid.motor
    assert np.isnan(m.torque_from_current_nm(200.0, 1e5))


def test_current_map_from_efficiency_map_equals_the_shipped_current_map():
    a = Motor.from_files(MAPS_DIR / "motor_pm49_current.csv", MAPS_DIR / "motor_pm49_limits.csv")
    b = Motor.from_files(MAPS_DIR / "motor_pm49_efficiency.csv", MAPS_DIR / "motor_pm49_limits.csv")
    np.testing.assert_allclose(a.current_a, b.current_a, rtol=1e-6, atol=1e-6)


def test_electrical_power_over_mechanical_power_is_the_mapped_efficiency(hybrid):
    m = hybrid.motor
    w, t = 3000 * RAD_PER_S_PER_RPM, 98.0  # a grid point of MC_PM49: eta = 0.9233 (row 3000 rpm, col 98 N m)
    p_el = m.electric_power_w(w, t)
    assert t * w / p_el == pytest.approx(0.9229, abs=1e-3)


def test_battery_current_of_eq_2_10_reproduces_the_requested_terminal_power(hybrid):
    b = hybrid.battery
    for soc in (0.3, 0.55, 0.6, 0.8):
        for p in (-20000.0, -5000.0, 0.0, 3000.0, 15000.0):
            i = b.current_from_power_a(soc, p)
            u_term = b.u_internal(soc) + b.resistance(soc, i >= 0) * i  # eq. 2.7
            assert u_term * i == pytest.approx(p, abs=1e-6)  # eq. 2.9
            assert np.sign(i) == np.sign(p)


def test_discharge_beyond_the_batterys_maximum_power_is_impossible(hybrid):
    b = hybrid.battery
    u, r = b.u_internal(0.6), b.resistance(0.6, False)
    assert np.isfinite(b.current_from_power_a(0.6, -0.999 * u * u / (4 * r)))
    assert np.isnan(b.current_from_power_a(0.6, -1.001 * u * u / (4 * r)))


def test_soc_integrates_a_constant_current_linearly(hybrid):
    b = hybrid.battery
    soc = b.integrate_soc(0.6, np.full(100, -21.6), 1.0)  # 21.6 A for 100 s = 0.6 Ah of 6 Ah
    assert soc[-1] == pytest.approx(0.6 - 0.1, abs=1e-12)
    np.testing.assert_allclose(np.diff(soc), -21.6 / b.capacity_as)


def test_pack_voltage_and_resistance_scale_with_modules_in_series(hybrid):
    b = hybrid.battery
    assert b.u_internal(0.6) == pytest.approx(40 * 7.7294)
    assert b.resistance(0.6, False) == pytest.approx(40 * 0.0269)
    assert b.resistance(0.6, True) == pytest.approx(40 * 0.0198)
    assert b.capacity_as == pytest.approx(6.0 * 3600)


def test_level_current_of_eq_4_1_changes_soc_by_one_level(hybrid):
    b = hybrid.battery
    i = b.current_for_soc_step_a(1e-4, 0.5)
    assert i == pytest.approx(1e-4 * 21600 / 0.5)
    assert float(b.soc_rate_per_s(i)) * 0.5 == pytest.approx(1e-4)


def test_engine_burns_nothing_when_dragged_and_idles_at_its_zero_load_flow(hybrid, conventional):
    e = hybrid.engine
    assert e.co2_rate_g_per_s(2000 * RAD_PER_S_PER_RPM, -10.0) == 0.0
    # CNG: 56 g/MJ against gasoline 73.4 g/MJ at the same efficiency
    ratio = e.co2_rate_g_per_s(2000 * RAD_PER_S_PER_RPM, 80.0) / conventional.engine.co2_rate_g_per_s(2000 * RAD_PER_S_PER_RPM, 80.0)
    assert ratio == pytest.approx(56.0 / 73.4, rel=1e-5)  # files carry 6 digits
    # gasoline idle: about 0.6 l/h of a 1.6 l engine
    fuel_l_per_h = conventional.engine.idle_co2_g_per_s / 3.16 * 3600 / 745
    assert 0.4 < fuel_l_per_h < 0.9


def test_engine_best_efficiency_is_that_of_a_1990s_si_engine(conventional):
    e = conventional.engine
    w = e.speed_radps[:, None]
    t = e.torque_nm[None, :]
    fuel_mj_per_s = e.co2_g_per_s / 73.4
    with np.errstate(divide="ignore", invalid="ignore"):
        eff = np.where(t > 0, w * t / 1e6 / fuel_mj_per_s, 0)
    assert 0.30 < np.nanmax(eff) < 0.36  # 68 ug/(W s) of gasoline at 43 MJ/kg: 34 %
