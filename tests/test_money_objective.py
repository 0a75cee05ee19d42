"""A plug-in hybrid's charge-depleting problem in money (issue 23, item 2): the fuel's cost at
``fuel_price_eur_per_kg`` plus the cost of the grid's electricity that recharges the pack at
``electricity_price_eur_per_kwh``. The cost follows from the result's own figures (the fuel burnt
from its CO2 and the fuel's CO2 per gram, the grid's kWh), the DP minimises it (the optimum at one
pair of prices is no dearer, at those prices, than the optimum at another pair), its error bar is
the cost's, and bad prices are refused by name."""

import math
from dataclasses import replace

import pytest

from workbench import InputError, optimize
from workbench.control.simulator import simulate
from workbench.control.strategies import PlugInECMS
from workbench.models.cycle import DriveCycle
from workbench.solvers.base import electricity_weight_g_per_kwh, fuel_price_eur_per_g_co2
from workbench.solvers.optimize import error_bound
from workbench.solvers.settings import Settings

# the shipped 6 Ah pack over a wide window, from nearly full, on the NEDC's first urban part
DEPLETING = dict(soc_min=0.3, soc_max=0.9, soc_initial=0.9, final_soc="free", level_current_a=8.0)
QUIET = dict(with_reference=False, error_estimate=False)
CNG_EUR_PER_KG = 1.60
PRICES = (0.10, 0.40, 1.50)  # EUR/kWh: cheap night tariff, a household's, a fast charger's far above


@pytest.fixture(scope="module")
def urban():
    return DriveCycle.load("NEDC").part(0, 195)


@pytest.fixture(scope="module")
def by_price(hybrid, urban):
    return {p: optimize(hybrid, urban, fuel_price_eur_per_kg=CNG_EUR_PER_KG, electricity_price_eur_per_kwh=p,
                        **DEPLETING, **QUIET) for p in PRICES}


def cost_at(result, fuel_price, electricity_price, co2_per_g_fuel):
    """The cost [EUR] of a result's decisions at other prices, from its own figures only."""
    fuel_kg = result.co2_g / co2_per_g_fuel / 1000.0
    return fuel_kg * fuel_price + result.grid_electricity_kwh * electricity_price


# ---- the exchange rate ----------------------------------------------------------------------------
def test_the_fuel_of_the_shipped_engine_is_known_per_gram(hybrid):
    # the CNG map's own metadata: 48.0 MJ/kg x 56.0 g/MJ = 2.688 g CO2 per g of methane-rich gas
    assert hybrid.engine.co2_g_per_g_fuel == pytest.approx(2.688, rel=1e-12)
    s = Settings(final_soc="free", fuel_price_eur_per_kg=1.6, electricity_price_eur_per_kwh=0.4)
    assert fuel_price_eur_per_g_co2(hybrid, s) == pytest.approx(1.6 / 2688.0, rel=1e-14)
    # one kWh at 0.40 EUR buys the fuel of 0.40 / (1.6 / 2688) = 672 g of CO2
    assert electricity_weight_g_per_kwh(hybrid, s) == pytest.approx(672.0, rel=1e-12)
    assert electricity_weight_g_per_kwh(hybrid, replace(s, fuel_price_eur_per_kg=None, electricity_price_eur_per_kwh=None,
                                                        grid_co2_g_per_kwh=300.0)) == 300.0
    assert electricity_weight_g_per_kwh(hybrid, Settings()) is None


# ---- the optimum ----------------------------------------------------------------------------------
def test_the_cost_is_the_fuel_and_the_electricity_at_their_prices(by_price, hybrid):
    c = hybrid.engine.co2_g_per_g_fuel
    for p, r in by_price.items():
        assert r.settings.objective == "money"
        assert r.cost_eur == pytest.approx(cost_at(r, CNG_EUR_PER_KG, p, c), rel=1e-9), p
        km = r.distance_m / 1000.0
        assert r.cost_eur_per_100km == pytest.approx(r.cost_eur / km * 100.0, rel=1e-12)
        s = r.summary()
        assert s["objective"] == "money" and s["cost_eur_per_100km"] == r.cost_eur_per_100km
        assert s["co2_g_per_km"] == pytest.approx(r.co2_g / km, rel=1e-12)  # no grid intensity: the engine's
        assert s["grid_co2_g_per_km"] is None


def test_each_optimum_is_the_cheapest_at_its_own_prices(by_price, hybrid):
    c = hybrid.engine.co2_g_per_g_fuel
    for p, r in by_price.items():
        mine = cost_at(r, CNG_EUR_PER_KG, p, c)
        for q, other in by_price.items():
            if q != p:  # another optimum's decisions, priced at p: never cheaper (to the level rounding)
                assert cost_at(other, CNG_EUR_PER_KG, p, c) >= mine - 1e-4 * abs(mine), (p, q)


def test_cheaper_electricity_is_drawn_more(by_price):
    socs = [by_price[p].soc[-1] for p in PRICES]
    assert socs[0] < socs[1] < socs[2], socs
    fuel = [by_price[p].co2_g for p in PRICES]
    assert fuel[0] < fuel[1] < fuel[2], fuel


def test_money_is_the_co2_problem_at_the_electricitys_weight(by_price, hybrid, urban):
    # the cost over the fuel's price per gram of CO2 is CO2_fuel + w E_grid: the optimum at a grid
    # intensity of w is the same operation
    r = by_price[0.40]
    w = electricity_weight_g_per_kwh(hybrid, r.settings)
    co2 = optimize(hybrid, urban, grid_co2_g_per_kwh=w, **DEPLETING, **QUIET)
    assert (co2.soc == r.soc).all() and (co2.gear == r.gear).all()
    assert r.objective_g_per_km == pytest.approx(co2.co2_g_per_km, rel=1e-12)
    rate = fuel_price_eur_per_g_co2(hybrid, r.settings)
    assert r.cost_eur_per_100km == pytest.approx(co2.co2_g_per_km * rate * 100.0, rel=1e-12)


def test_the_error_bar_is_the_costs(hybrid, urban):
    r = optimize(hybrid, urban, fuel_price_eur_per_kg=CNG_EUR_PER_KG, electricity_price_eur_per_kwh=0.40,
                 grid_co2_g_per_kwh=400.0, with_reference=False, **DEPLETING)
    rows = r.resolution_study
    assert len(rows) == 3 and all("cost_eur_per_100km" in row for row in rows)
    rate = fuel_price_eur_per_g_co2(hybrid, r.settings)
    for row in rows:  # each row's cost is its objective at the fuel's price
        assert row["cost_eur_per_100km"] == pytest.approx(row["objective_g_per_km"] * rate * 100.0, rel=1e-12)
    assert rows[0]["cost_eur_per_100km"] == pytest.approx(r.cost_eur_per_100km, rel=1e-12)
    assert r.cost_error_estimate_eur_per_100km == pytest.approx(r.error_estimate_g_per_km * rate * 100.0, rel=1e-12)
    # the bar is the bound of the objective's rows, not of the CO2's: at 400 g/kWh of CO2 against the
    # electricity's 672 g/kWh of cost the two rows differ
    assert r.error_estimate_g_per_km == pytest.approx(error_bound([row["objective_g_per_km"] for row in rows]), rel=1e-12)
    assert abs(error_bound([row["co2_g_per_km"] for row in rows]) - r.error_estimate_g_per_km) > 0.5  # 3.63 against 0.75
    assert r.co2_error_estimate_g_per_km is None
    s = r.summary()
    assert s["co2_g_per_km_error_estimate"] is None  # the bar is not the CO2's: the CO2 is not what was minimised
    assert s["cost_eur_per_100km_error_estimate"] == r.cost_error_estimate_eur_per_100km
    # with a grid intensity too, the grid's CO2 is reported (not minimised)
    assert s["grid_co2_g_per_km"] == pytest.approx(r.grid_co2_g / (r.distance_m / 1000.0), rel=1e-12)
    assert s["co2_g_per_km"] == pytest.approx(s["fuel_co2_g_per_km"] + s["grid_co2_g_per_km"], rel=1e-12)
    assert "EUR/100 km" in repr(r)


def test_plug_in_ecms_prices_the_battery_at_the_electricitys_cost(hybrid, urban):
    money = Settings(fuel_price_eur_per_kg=CNG_EUR_PER_KG, electricity_price_eur_per_kwh=0.40, **DEPLETING)
    w = electricity_weight_g_per_kwh(hybrid, money)
    as_co2 = replace(money, fuel_price_eur_per_kg=None, electricity_price_eur_per_kwh=None, grid_co2_g_per_kwh=w)
    a, b = PlugInECMS(plan="grid-price"), PlugInECMS(plan="grid-price")
    ra, rb = simulate(hybrid, urban, a, money), simulate(hybrid, urban, b, as_co2)
    assert a.s_grid == pytest.approx(b.s_grid, rel=1e-12) and a.s_grid > 0
    assert (ra.soc == rb.soc).all()
    assert ra.cost_eur == pytest.approx(cost_at(ra, CNG_EUR_PER_KG, 0.40, hybrid.engine.co2_g_per_g_fuel), rel=1e-9)


def test_the_cli_shows_the_cost_with_its_error_bar(tmp_path, capsys, urban):
    from workbench.cli import main

    path = tmp_path / "ece.csv"
    urban.to_dataframe()[["time_s", "speed_mps"]].to_csv(path, index=False)
    assert main(["optimize", "--cycle", str(path), "--soc-min", "0.3", "--soc-max", "0.9", "--soc-initial", "0.9",
                 "--final-soc", "free", "--level-current", "8", "--fuel-price", "1.6", "--electricity-price", "0.4",
                 "--no-paper-grid", "--quiet"]) == 0
    text = capsys.readouterr().out
    line = next(x for x in text.splitlines() if "cost, fuel and electricity" in x)
    assert "EUR/100 km" in line and "(+0/-" in line
    assert "672 g of CO2" in text  # the exchange rate, said


def test_free_electricity_costs_only_the_fuel_and_the_cli_says_so(tmp_path, capsys, urban):
    from workbench.cli import main

    path = tmp_path / "ece.csv"
    urban.to_dataframe()[["time_s", "speed_mps"]].to_csv(path, index=False)
    # the ECE part from 0.9 drives on the pack alone: the cost is 0, and no ratio divides by it
    assert main(["optimize", "--cycle", str(path), "--soc-min", "0.3", "--soc-max", "0.9", "--soc-initial", "0.9",
                 "--final-soc", "free", "--level-current", "8", "--fuel-price", "1.6", "--electricity-price", "0",
                 "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "cost, fuel and electricity" in text and "the paper's method, its grid" in text


def test_a_stored_study_keeps_its_key_when_the_prices_are_not_given(hybrid, urban):
    from workbench.studies.design import settings_record, task_key

    s = Settings()
    assert "fuel_price_eur_per_kg" not in settings_record(s) and "electricity_price_eur_per_kwh" not in settings_record(s)
    priced = replace(s, final_soc="free", fuel_price_eur_per_kg=1.6, electricity_price_eur_per_kwh=0.4)
    assert settings_record(priced)["fuel_price_eur_per_kg"] == 1.6
    assert task_key(hybrid, urban, priced) != task_key(hybrid, urban, replace(priced, electricity_price_eur_per_kwh=0.5))


def test_converge_in_g_per_km_is_refused_for_the_money_objective(hybrid, urban):
    with pytest.raises(InputError, match="converge_g_per_km"):
        optimize(hybrid, urban, fuel_price_eur_per_kg=1.6, electricity_price_eur_per_kwh=0.4, converge_g_per_km=0.1,
                 with_reference=False, **DEPLETING)


def test_tables_beside_the_cost_show_no_co2_bar(by_price):
    r = by_price[0.40]
    assert r.co2_error_estimate_g_per_km is None and r.summary()["co2_g_per_km_error_estimate"] is None


# ---- bad input ------------------------------------------------------------------------------------
@pytest.mark.parametrize("kw, key", [
    (dict(fuel_price_eur_per_kg=1.6), "electricity_price_eur_per_kwh"),
    (dict(electricity_price_eur_per_kwh=0.4), "fuel_price_eur_per_kg"),
    (dict(fuel_price_eur_per_kg=0.0, electricity_price_eur_per_kwh=0.4), "fuel_price_eur_per_kg"),
    (dict(fuel_price_eur_per_kg=-1.0, electricity_price_eur_per_kwh=0.4), "fuel_price_eur_per_kg"),
    (dict(fuel_price_eur_per_kg=1.6, electricity_price_eur_per_kwh=-0.1), "electricity_price_eur_per_kwh"),
    (dict(fuel_price_eur_per_kg=math.nan, electricity_price_eur_per_kwh=0.4), "fuel_price_eur_per_kg"),
    (dict(fuel_price_eur_per_kg=1.6, electricity_price_eur_per_kwh=math.inf), "electricity_price_eur_per_kwh"),
    (dict(fuel_price_eur_per_kg="1.6", electricity_price_eur_per_kwh=0.4), "fuel_price_eur_per_kg"),
])
def test_bad_prices_are_refused_by_name(kw, key):
    with pytest.raises(InputError, match=key):
        Settings(final_soc="free", **kw).validate()


def test_prices_need_an_end_that_draws_on_the_grid():
    with pytest.raises(InputError, match="sustain"):
        Settings(fuel_price_eur_per_kg=1.6, electricity_price_eur_per_kwh=0.4).validate()


def test_an_engine_that_does_not_know_its_fuel_is_refused(hybrid, urban):
    blind = replace(hybrid, engine=replace(hybrid.engine, co2_g_per_g_fuel=None))
    with pytest.raises(InputError, match="co2_g_per_g_fuel"):
        optimize(blind, urban, fuel_price_eur_per_kg=1.6, electricity_price_eur_per_kwh=0.4, **DEPLETING, **QUIET)
