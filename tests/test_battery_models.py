"""The battery's rules are one compiled set that every solver and strategy asks (models/battery_model.py),
and a second resistance model stands behind them without a solver edit."""

import dataclasses

import numpy as np
import pytest

from workbench import InputError, Vehicle, optimize
from workbench.models import battery_model as bm
from conftest import method_names

RISING = 150.0  # A: the pack's resistance doubles at 150 A (the pack's limit is 100 A: at most x 1.67)


@pytest.fixture(scope="module")
def rising(hybrid):
    bat = dataclasses.replace(hybrid.battery, resistance_model="rint_current", resistance_doubling_current_a=RISING)
    return dataclasses.replace(hybrid, battery=bat)


@pytest.fixture(scope="module")
def urban(nedc):
    return nedc.slice(0, 195)  # the first urban cycle of the NEDC


def test_the_compiled_current_is_the_root_of_eq_2_10_in_both_models(hybrid, rising):
    """Eq. 2.10: the current a terminal power gives, put back through U_term I = (U_i + R I) I
    (eqs. 2.7, 2.9), gives that power, for the paper's resistance (closed root) and the rising one
    (Newton's method); the rising resistance takes more current to discharge and gives less to
    charge at the same power, and none beyond its lower maximum power."""
    soc = np.linspace(0.5, 0.7, 9)[:, None]
    power = np.array([-40e3, -10e3, -2e3, -1.0, 0.0, 1.0, 3e3, 20e3, 60e3])[None, :]
    for vehicle in (hybrid, rising):
        bat = vehicle.battery
        i = bat.current_from_power_a(soc, power)
        ok = np.isfinite(i)
        assert ok[:, 1:].all()  # up to 10 kW of discharge both packs deliver
        back = bat.power_from_current_w(np.broadcast_to(soc, i.shape)[ok], i[ok])
        np.testing.assert_allclose(back, np.broadcast_to(power, i.shape)[ok], rtol=1e-12, atol=1e-6)
    i_rint = hybrid.battery.current_from_power_a(soc, power)
    i_rise = rising.battery.current_from_power_a(soc, power)
    dis, chg = power[0] < -1.0, power[0] > 1.0
    assert (i_rise[:, dis & np.isfinite(i_rint[0])] < i_rint[:, dis & np.isfinite(i_rint[0])]).all()  # more discharge current
    assert (i_rise[:, chg] < i_rint[:, chg]).all()  # less charge for the same power
    at = bm.battery_at(rising.battery.model, 0.6)
    i_max = bm.most_discharge_current_a(at)
    p_max = -bm.power_from_current_w(at, i_max)
    assert p_max < -bm.power_from_current_w(bm.battery_at(hybrid.battery.model, 0.6),
                                           bm.most_discharge_current_a(bm.battery_at(hybrid.battery.model, 0.6)))
    for x in (0.97, 0.999):  # the discharge power falls on both sides of the maximum-power current
        assert -bm.power_from_current_w(at, i_max * x) < p_max and -bm.power_from_current_w(at, i_max / x) < p_max
    assert np.isnan(bm.current_from_power_a(at, -p_max * 1.001))


def test_a_resistance_that_rises_with_current_costs_co2_in_every_solver_and_replays(hybrid, rising, urban):
    """The rising resistance, declared on the battery alone, runs through the mixed, exact and
    grid methods (no solver knows it: tests/test_kernels.py), each result replays through the
    model (optimize checks it), and its optimum needs more CO2 than the paper's resistance (more
    loss for every ampere-second): the right direction, and a small effect (the pack's currents
    stay below 100 A, the resistance at most 1.67 times)."""
    fast = {"exact": {"soc_levels": 540}, "grid": {"soc_levels": 100}}  # every other method at its defaults
    for method in method_names():
        extra = fast.get(method, {})
        free = dict(transitions="free")  # the recorded powers at the SoC each step starts from (no start's pulse before)
        base = optimize(vehicle=hybrid, cycle=urban, method=method, with_reference=False, error_estimate=False, **extra, **free)
        more = optimize(vehicle=rising, cycle=urban, method=method, with_reference=False, error_estimate=False, **extra, **free)
        assert more.co2_g_per_km > base.co2_g_per_km + 1e-3, method
        assert more.co2_g_per_km < base.co2_g_per_km * 1.05, method
        assert abs(more.counts["soc_final_replayed"] - more.soc[-1]) < 1e-5, method
        # the recorded currents and powers are the rising model's: U_term I with R (1 + |I| / I_2)
        soc = more.soc[:-1]
        r = np.where(more.battery_current_a >= 0, np.interp(soc, rising.battery.soc, rising.battery.r_charge_ohm),
                     np.interp(soc, rising.battery.soc, rising.battery.r_discharge_ohm))
        if method != "exact":  # the exact method takes U_i, R_i at its voltage blocks' centres
            expected = (rising.battery.u_internal(soc) + r * (1 + np.abs(more.battery_current_a) / RISING)
                        * more.battery_current_a) * more.battery_current_a
            np.testing.assert_allclose(more.battery_power_w, expected, rtol=1e-9, atol=1e-6)


def test_the_simulator_and_the_strategies_run_the_second_model_unchanged(hybrid, rising, urban):
    """The causal simulator (battery_step) and a strategy's feasible candidates use the same
    compiled rules: a rule-based drive on the rising resistance keeps the pack's limits and its
    SoC integrates the model's own current (eq. 2.8)."""
    from workbench.control.simulator import simulate
    from workbench.control.strategies import RuleBased

    from workbench.control.simulator import Simulator

    runs = {name: simulate(v, urban, RuleBased(), with_reference=False) for name, v in (("rint", hybrid), ("rising", rising))}
    r = runs["rising"]
    bat = rising.battery
    soc = Simulator(rising, urban).soc_after_transitions(r)  # each step's current flows after its start's or shift's pulse
    np.testing.assert_allclose(r.battery_current_a, bat.current_from_power_a(soc, r.battery_power_w), rtol=1e-12,
                               atol=1e-9)
    np.testing.assert_allclose(r.soc[1:] - soc, bat.soc_rate_per_s(r.battery_current_a) * 0.5, rtol=1e-12, atol=1e-15)
    assert np.all(np.abs(r.battery_current_a) <= 100.0 + 1e-6)
    assert not np.array_equal(runs["rint"].soc, r.soc)  # the model changed the drive


def test_the_vehicle_file_declares_the_model_and_its_keys_are_checked(tmp_path):
    """`[battery] model = "rint_current"` with `resistance_doubling_current_a` (of one string)
    loads the second model; a doubling current without the model, the model without it, or an
    unknown model is refused naming the key."""
    import shutil

    from workbench.shipped import MAPS_DIR

    for f in MAPS_DIR.iterdir():
        if f.suffix == ".csv":
            shutil.copy(f, tmp_path / f.name)
    text = (MAPS_DIR / "hybrid_wagon_cng.toml").read_text()
    assert "[battery]\n" in text

    def write(extra: str):
        path = tmp_path / "v.toml"
        path.write_text(text.replace("[battery]\n", "[battery]\n" + extra + "\n"))
        return path

    v = Vehicle.load(write('model = "rint_current"\nresistance_doubling_current_a = 150.0'))
    assert v.battery.resistance_model == "rint_current" and v.battery.resistance_doubling_current_a == 150.0
    assert Vehicle.load(write('model = "rint"')).battery.resistance_model == "rint"
    for extra, key in (('resistance_doubling_current_a = 150.0', "resistance_doubling_current_a"),
                       ('model = "rint_current"', "resistance_doubling_current_a"),
                       ('model = "rc2"', "model"), ('model = "rint_current"\nresistance_doubling_current_a = -3.0', "resistance_doubling_current_a")):
        with pytest.raises(InputError, match=key):
            Vehicle.load(write(extra))


def test_one_power_limit_rule_with_one_tolerance_everywhere(hybrid):
    """The power limits are one compiled rule with one tolerance (POWER_TOLERANCE_W): the
    Python battery, the simulator's battery step and the kernels' BatteryAt agree at the limit."""
    from workbench.models.powertrain import battery_step

    bat = dataclasses.replace(hybrid.battery, max_charge_power_w=6000.0, max_discharge_power_w=5000.0)
    tol = bm.POWER_TOLERANCE_W
    p = np.array([6000.0, 6000.0 + 0.5 * tol, 6000.0 + 2 * tol, -5000.0, -5000.0 - 0.5 * tol, -5000.0 - 2 * tol])
    expected = [True, True, False, True, True, False]
    assert bat.power_within(p).tolist() == expected
    at = bm.battery_at(bat.model, 0.6)
    assert [bool(bm.power_within(at, float(x))) for x in p] == expected
    assert [battery_step(bat, 0.6, float(x), 0.5)[2] is None for x in p] == expected


def test_the_second_model_has_its_own_fingerprint_and_the_paper_s_keeps_its_old_one(hybrid, rising):
    """A study's cache keys (models.design.fingerprint) tell the two models apart; the paper's
    resistance leaves the fingerprint of every existing vehicle as it was (the shipped design
    study's stored fingerprint still matches: tests/test_design_study.py)."""
    from workbench.models.design import fingerprint

    assert fingerprint(rising) != fingerprint(hybrid)
    other = dataclasses.replace(rising, battery=dataclasses.replace(rising.battery, resistance_doubling_current_a=2 * RISING))
    assert fingerprint(other) != fingerprint(rising)


@pytest.mark.parametrize("step_a", [8.0, 7.3, 0.61])
def test_a_level_step_is_within_the_current_limits_exactly_when_its_current_is(hybrid, step_a):
    """The level methods' rule (level_steps_within, eq. 4.1) and the current limit (current_within)
    are one rule with one tolerance (CURRENT_TOLERANCE_A): a limit a few tolerances either side
    of a level's current allows that level step exactly when current_within allows its current.
    (Before, the kernels took floor(I / dI + 1e-9), a tolerance of 1e-9 levels: 8e-9 A at 8 A per
    level, where current_within allows 1e-9 A, so a limit 5e-9 A below a level's current let the
    level methods take a current every other rule refuses.)"""
    tol = bm.CURRENT_TOLERANCE_A
    charge_step_a = step_a / hybrid.battery.coulombic_efficiency
    for k in (1, 3, 7):
        for off in (-5.0, -2.0, -0.5, 0.5, 2.0, 5.0):
            chg, dis = k * charge_step_a + off * tol, k * step_a + off * tol
            bat = dataclasses.replace(hybrid.battery, max_charge_current_a=chg, max_discharge_current_a=dis)
            at = bm.battery_at(bat.model, 0.6)
            first, last = bm.level_steps_within(at, step_a, charge_step_a, -20, 20)
            assert (last >= k) == bool(bm.current_within(at, k * charge_step_a)), (k, off)
            assert (first <= -k) == bool(bm.current_within(at, -k * step_a)), (k, off)
            assert last in (k - 1, k) and first in (-k, -k + 1)
            x_min, x_max = bm.level_step_bounds(at, step_a, charge_step_a)
            assert np.floor(x_max) == last and np.ceil(x_min) == first  # the real-valued steps: the same bounds
    no_limit = bm.battery_at(dataclasses.replace(hybrid.battery, max_charge_current_a=np.inf,
                                                 max_discharge_current_a=np.inf).model, 0.6)
    assert bm.level_steps_within(no_limit, step_a, charge_step_a, -20, 20) == (-20, 20)


def test_the_largest_currents_the_limits_allow_are_the_current_limit_or_the_power_limit_s_current(hybrid):
    """most_charge_current_a and most_discharge_within_limits_a: the current limit where the power
    limit allows it, else the current whose terminal power is the power limit (eq. 2.10); on
    discharge never beyond the current of the pack's maximum power."""
    b = hybrid.battery
    at = bm.battery_at(b.model, 0.6)
    assert bm.most_charge_current_a(at) == b.max_charge_current_a
    assert bm.most_discharge_within_limits_a(at) == -b.max_discharge_current_a
    tight = bm.battery_at(dataclasses.replace(b, max_charge_power_w=3000.0, max_discharge_power_w=4000.0).model, 0.6)
    i_c, i_d = bm.most_charge_current_a(tight), bm.most_discharge_within_limits_a(tight)
    assert 0 < i_c < b.max_charge_current_a and -b.max_discharge_current_a < i_d < 0
    assert bm.power_from_current_w(tight, i_c) == pytest.approx(3000.0, abs=1e-9)
    assert bm.power_from_current_w(tight, i_d) == pytest.approx(-4000.0, abs=1e-9)
    free = bm.battery_at(dataclasses.replace(b, max_charge_current_a=np.inf, max_discharge_current_a=np.inf,
                                             max_charge_power_w=np.inf, max_discharge_power_w=np.inf).model, 0.6)
    assert bm.most_charge_current_a(free) == np.inf
    assert bm.most_discharge_within_limits_a(free) == bm.most_discharge_current_a(free)  # the maximum power's current
    assert b.current_margin_a(0.6, [10.0, -30.0]).tolist() == [b.max_charge_current_a - 10.0, b.max_discharge_current_a - 30.0]


def test_the_kernels_limit_at_a_soc_is_the_python_battery_s_where_the_column_crosses_the_constant(hybrid):
    """A current-limit column that crosses the constant limit between two table points: the limit
    is the smaller of the constant and the column interpolated linearly (Battery.max_*_current_at),
    in the kernels' battery_at as well. (Before, the kernels interpolated the column already cut
    at the constant: 30 A at SoC 0.55 for 10 A at 0.5, 100 A at 0.6 under a 50 A constant, where
    the Python battery, the mixed method's level limits and the contract suite allowed 50 A.)"""
    b = hybrid.battery
    curve = np.where(np.asarray(b.soc) <= 0.5 + 1e-9, 10.0, 100.0)
    bat = dataclasses.replace(b, max_charge_current_a=50.0, max_discharge_current_a=50.0,
                              charge_current_curve_a=curve, discharge_current_curve_a=curve[::-1].copy())
    soc = np.linspace(0.0, 1.0, 201)
    at = [bm.battery_at(bat.model, float(s)) for s in soc]
    assert [a.max_charge_current_a for a in at] == bat.max_charge_current_at(soc).tolist()
    assert [a.max_discharge_current_a for a in at] == bat.max_discharge_current_at(soc).tolist()
    assert bat.max_charge_current_at(0.55) == 50.0


def test_the_deliverable_power_is_u_i_squared_over_four_r_i_and_nothing_more_is_delivered(hybrid):
    """Battery.deliverable_power_w (the 'no gear' messages' figure): with the paper's resistance
    the largest discharge power of eq. 2.10 is U_i^2 / (4 R_i) at the SoC; a little less has a
    current, a little more has none."""
    bat = hybrid.battery
    for soc in (0.55, 0.6, 0.65):
        u, r = float(bat.u_internal(soc)), float(bat.resistance(soc, False))
        p = bat.deliverable_power_w(soc)
        assert p == pytest.approx(-u * u / (4 * r), rel=1e-9)
        assert np.isfinite(bat.current_from_power_a(soc, 0.999 * p)) and np.isnan(bat.current_from_power_a(soc, 1.001 * p))
