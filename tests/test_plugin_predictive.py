"""What the receding-horizon controller needs on a plug-in's trip (issue 23, item 4): a price of
charge for the whole trip. While the window's bottom does not bind, the grid's price of putting
the charge back is the free end's co-state, and a short perfect preview with it comes within a
fraction of a per cent of the DP. Where the trip outlasts the pack's charge, the bottom binds: the
charge is then worth more than the grid's price (its co-state carries the bottom's shadow price),
the grid's price spends it too early, and a price above it does better. The long trips are in
benchmarks/bench_plugin_predictive.py (WLTC 3b x 4: +1.38 % at the grid's price, +0.22 % at 1.2 times it)."""

import pytest

from workbench import optimize
from workbench.control.predictive import Predictive
from workbench.control.simulator import simulate
from workbench.models.cycle import DriveCycle
from workbench.models.design import variant
from workbench.models.vehicle import Vehicle
from workbench.solvers.base import J_PER_KWH, grid_electricity_j, grid_price_g_per_soc
from workbench.solvers.settings import Settings


@pytest.fixture(scope="module")
def plugin():
    return variant(Vehicle.load("plugin_wagon_cng"), {"battery.strings_in_parallel": 1})  # 3.5 kWh


@pytest.fixture(scope="module")
def trip():
    return DriveCycle.load("WLTC_3b").slice(0, 1022)  # low and medium, to rest: 7.4 km


def drive(plugin, trip, soc_min, factors):
    s = Settings(soc_min=soc_min, soc_max=0.95, soc_initial=0.9, final_soc="free", step_s=1.0, level_current_a=10.0,
                 grid_co2_g_per_kwh=400.0)
    grid_price = grid_price_g_per_soc(plugin, s)  # g per unit of SoC
    dp = optimize(plugin, trip, s, with_reference=False, error_estimate=False)
    runs = {f: simulate(plugin, trip, Predictive(horizon_s=10.0, price_g_per_soc=f * grid_price), s) for f in factors}
    return dp, {f: 100 * (r.co2_g_per_km / dp.co2_g_per_km - 1) for f, r in runs.items()}, runs


def test_where_the_bottom_does_not_bind_the_grids_price_is_enough(plugin, trip):
    dp, above, runs = drive(plugin, trip, 0.6, (1.0,))
    assert dp.soc[-1] > 0.6 + 0.01  # the DP stops spending before the bottom
    assert -0.05 < above[1.0] < 0.5, above


def test_where_the_bottom_binds_the_trip_needs_a_price_above_the_grids(plugin, trip):
    dp, above, runs = drive(plugin, trip, 0.7, (1.0, 1.1))
    assert dp.soc[-1] == pytest.approx(0.7, abs=0.01)  # the DP spends down to the bottom
    assert min(above.values()) > -0.05                  # the DP is the least
    assert above[1.0] > 1.5, above                       # at the grid's price the pack is spent too early
    assert above[1.1] < 0.5 < above[1.0], above          # 10 % above it comes within half a per cent
    assert runs[1.0].soc[500] < runs[1.1].soc[500]       # half way, the grid's price has spent more


def test_by_default_a_plug_ins_charge_is_priced_at_the_grids_price(plugin, trip):
    # the charge-sustaining DP's marginal cost (about 2450 g per unit of SoC here) kept the pack
    # full: +16 % against the DP; the grid's price (1572) spends it as the DP does
    s = Settings(soc_min=0.6, soc_max=0.95, soc_initial=0.9, final_soc="free", step_s=1.0, level_current_a=10.0,
                 grid_co2_g_per_kwh=400.0)
    # the grid's CO2 of recharging from the bottom 0.6 to the initial 0.9, over those 0.3 of SoC
    grid_price = float(grid_electricity_j(plugin.battery, s, 0.6)) * 400.0 / J_PER_KWH / 0.3
    assert grid_price_g_per_soc(plugin, s) == pytest.approx(grid_price, rel=1e-12)
    p = Predictive(horizon_s=10.0)
    r = simulate(plugin, trip, p, s)
    assert p.price == pytest.approx(grid_price, rel=1e-12)
    dp = optimize(plugin, trip, s, with_reference=False, error_estimate=False)
    assert 100 * (r.co2_g_per_km / dp.co2_g_per_km - 1) < 0.5
    assert r.soc[-1] < 0.65
