"""Causal strategies against the optimum: replay, limits, ECMS, SoC correction."""

import numpy as np
import pandas as pd
import pytest

from conftest import constant_cycle
from workbench import InfeasibleError
from workbench.control import ECMS, Command, Recorded, RuleBased, Strategy, compare, simulate


@pytest.fixture(scope="module")
def comparison(hybrid, nedc):
    return compare(hybrid, nedc)


def test_a_recorded_trajectory_that_is_the_dps_optimum_gives_the_dps_cost(hybrid, nedc, nedc_result, tmp_path):
    path = tmp_path / "dp.csv"
    nedc_result.to_dataframe()[["time_s", "gear", "motor_torque_nm", "engine_on", "control_mode"]].to_csv(path, index=False)
    r = simulate(hybrid, nedc, Recorded.from_csv(path), with_reference=False)
    assert r.co2_g == pytest.approx(nedc_result.co2_g, rel=1e-12)
    np.testing.assert_allclose(r.soc, nedc_result.soc, atol=1e-12)  # the default method's SoC is a forward simulation
    np.testing.assert_array_equal(r.operation, nedc_result.operation)
    np.testing.assert_array_equal(r.mode, nedc_result.mode)


def test_a_recorded_trajectory_of_the_wrong_length_names_the_rows(hybrid, nedc, tmp_path):
    path = tmp_path / "short.csv"
    path.write_text("gear,motor_torque_nm\n0,0\n1,5\n")
    with pytest.raises(Exception, match="2 rows for 2360 steps"):
        simulate(hybrid, nedc, Recorded.from_csv(path))


class Fixed(Strategy):
    def __init__(self, gear, torque, on):
        self.cmd = Command(gear, torque, on)
        self.name = "fixed"

    def control(self, view, sim):
        return self.cmd


def test_a_command_beyond_the_motor_limit_is_reported_with_step_and_limit(hybrid):
    c = constant_cycle([10.0, 10.5, 11.0])
    with pytest.raises(InfeasibleError, match=r"step 0 \(t = 0 s, 36.9 km/h\): motor torque 1000.0 N m outside its limits \[-?[0-9.]+, [0-9.]+\] N m"):
        simulate(hybrid, c, Fixed(3, 1000.0, True), with_reference=False)


def test_an_undriveable_gear_or_engine_torque_is_reported(hybrid):
    fast = constant_cycle([33.0, 33.0, 33.0])
    with pytest.raises(InfeasibleError, match=r"gear 1 turns the motor at \d+ rpm, above its 8500 rpm"):
        simulate(hybrid, fast, Fixed(1, 0.0, True), with_reference=False)
    with pytest.raises(InfeasibleError, match=r"engine off but the motor gives 0.0 of the [0-9.]+ N m required in gear 5"):
        simulate(hybrid, fast, Fixed(5, 0.0, False), with_reference=False)


def test_the_simulator_conserves_charge_and_energy_bookkeeping(hybrid, nedc):
    """Each step's SoC change is the charge of its start's or shift's pulse E / U_i (TR.5, from the
    SoC the step starts from) and eq. 2.8 of its current, and the current gives the battery power
    by eqs. 2.7 and 2.9 at the SoC after the pulse."""
    from workbench.control.simulator import Simulator
    from workbench.models.transitions import count_transitions

    sim = Simulator(hybrid, nedc)
    r = sim.run(RuleBased(), with_reference=False)
    column = np.where(r.gear > 0, r.gear - 1, hybrid.n_gears)
    pulse_j = count_transitions(sim.transitions, column, r.mode).battery_j
    assert np.count_nonzero(pulse_j) > 20  # its starts and shifts
    u_i = hybrid.battery.u_internal(r.soc[:-1])
    pulse_charge = np.where(pulse_j > 0, 1.0, hybrid.battery.coulombic_efficiency) * -pulse_j / u_i
    soc = r.soc[:-1] + pulse_charge / hybrid.battery.capacity_as  # the SoC the step's current flows from
    dsoc = r.soc[1:] - soc
    np.testing.assert_allclose(dsoc, hybrid.battery.soc_rate_per_s(r.battery_current_a) * 0.5, atol=1e-15)
    u_term = hybrid.battery.u_internal(soc) + hybrid.battery.resistance(soc, r.battery_current_a >= 0) * r.battery_current_a
    np.testing.assert_allclose(u_term * r.battery_current_a, r.battery_power_w, atol=1e-6)


def test_tuned_ecms_is_charge_sustaining_and_within_six_percent_of_the_optimum(comparison):
    table, results = comparison
    row = table[table.strategy.str.startswith("ECMS")].iloc[0]
    assert abs(row.soc_final - 0.6) <= 5e-4
    # measured 5.39 % with starts and shifts priced (the DP plans them, ECMS sees one step; 1.44 %
    # with them free)
    assert 0 <= row.gap_to_optimum_percent < 6.0


def test_no_strategy_beats_the_dp_after_soc_correction(comparison):
    table, _ = comparison
    best_dp = table[table.strategy.str.startswith("DP")].soc_corrected_co2_g_per_km.min()
    strategies = table[~table.strategy.str.startswith("DP")]
    assert np.all(strategies.soc_corrected_co2_g_per_km >= best_dp * (1 - 0.002))
    # the causal A-ECMS ends above its start (it cannot see the final deceleration coming) and
    # the correction brings it back to the comparison
    a = table[table.strategy == "A-ECMS"].iloc[0]
    assert a.soc_final > 0.61 and a.soc_corrected_co2_g_per_km < a.co2_g_per_km
    assert table.attrs["soc_correction_g_per_unit_soc"] > 0


def test_the_rule_based_strategy_drives_the_cycle_within_the_window_and_far_from_the_optimum(comparison):
    table, results = comparison
    r = results["rule-based"]
    assert r.soc.min() >= 0.55 and r.soc.max() <= 0.65
    row = table[table.strategy == "rule-based"].iloc[0]
    assert row.gap_to_optimum_percent > 10


def test_ecms_refuses_an_engine_map_without_its_fuels_co2_per_energy(hybrid, nedc):
    import dataclasses

    bare = dataclasses.replace(hybrid, engine=dataclasses.replace(hybrid.engine, co2_g_per_mj=None))
    with pytest.raises(Exception, match="ECMS needs the fuel's CO2 per energy"):
        simulate(bare, nedc.slice(0, 30), ECMS(), with_reference=False)


def test_the_readme_strategy_table_is_reproduced(comparison):
    table, _ = comparison
    assert table.attrs["soc_correction_g_per_unit_soc"] == pytest.approx(1071.6114866798973, rel=1e-6)
    pinned = {"DP, mixed": (80.69316637239451, 80.69134106952907), "DP, the paper's": (84.69590476005474, 84.69590476005474),
              "DP, grid": (80.91220880049106, 80.90752834675452), "ECMS": (85.0024874019862, 85.03765579843298),
              "rule-based": (105.40920020339804, 102.98388009370666), "A-ECMS": (89.07953444700799, 85.51032584081305)}
    for prefix, (raw, corrected) in pinned.items():
        row = table[table.strategy.str.startswith(prefix)].iloc[0]
        assert row.co2_g_per_km == pytest.approx(raw, rel=1e-6), prefix
        assert row.soc_corrected_co2_g_per_km == pytest.approx(corrected, rel=1e-6), prefix


def test_the_rule_based_strategy_stays_inside_the_battery_limits_on_the_wltc(hybrid):
    # the issue: step 3080 of WLTC_3b asked 121 A from a 100 A pack and stopped the comparison
    r = simulate(hybrid, "WLTC_3b", RuleBased(), with_reference=False)
    assert np.all(np.abs(r.battery_current_a) <= 100.0 + 1e-9)
    assert r.soc.min() >= 0.55 - 1e-5 and r.soc.max() <= 0.65 + 1e-5


def test_a_failing_strategy_fails_its_own_row_not_the_comparison(hybrid, nedc):
    class Broken(Strategy):
        name = "broken"

        def control(self, view, sim):
            return Command(9, 0.0, True)  # a gear the car does not have

    table, results = compare(hybrid, nedc.slice(0, 120), strategies=[RuleBased(), Broken()])
    row = table[table.strategy == "broken"].iloc[0]
    assert np.isnan(row.co2_g_per_km) and "gear 9 commanded at standstill" in row.failure
    assert pd.isna(table[table.strategy == "rule-based"].iloc[0].failure)
    assert "broken" not in results
