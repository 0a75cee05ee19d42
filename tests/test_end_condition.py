"""The end of the cycle (issue 26, point 3): the default charge-sustaining end is soft, so the
optimum does not buy a fraction of a level with a standstill-charging burst in its last step;
the charge it leaves short is priced at the marginal price of charge and the headline is the
corrected figure; an end the user gives stays hard."""

import numpy as np
import pytest

from workbench import Mode, optimize
from workbench.solvers import mixed
from workbench.solvers.base import final_values, soc_corrected_co2_g, soft_final_values
from workbench.solvers.optimize import prepare

QUIET = dict(with_reference=False, error_estimate=False)

# the default optimum with the hard end (main before the soft end, commit c6595a1): its last step
# charged at standstill on both; measured after: NEDC 80.2102 (raw 80.1705, 2.0 levels short),
# WLTC 3b 91.4700 (raw 91.4391, 3.5 levels short)
HARD_END_G_PER_KM = {"NEDC": 80.24545498766525, "WLTC_3b": 91.48702531587146}


@pytest.fixture(scope="module", params=sorted(HARD_END_G_PER_KM))
def default_optimum(request, hybrid):
    return request.param, optimize(hybrid, request.param, **QUIET)


def test_the_last_step_of_the_default_optimum_is_no_standstill_charging(default_optimum):
    cycle, r = default_optimum
    assert r.mode[-1] != Mode.STANDSTILL_CHARGING, cycle
    assert not r.engine_on[-1], cycle


def test_the_corrected_figure_is_below_the_hard_ends_by_what_the_burst_cost(default_optimum, hybrid):
    cycle, _ = default_optimum
    r = optimize(hybrid, cycle, transitions="free", **QUIET)  # the figures above had free starts and shifts
    # the burst bought a level at about three times its price (NEDC: 0.63 g against 0.22 g)
    assert HARD_END_G_PER_KM[cycle] - 0.12 < r.co2_g_per_km < HARD_END_G_PER_KM[cycle] - 0.01, cycle


def test_the_headline_is_the_co2_of_the_decisions_plus_the_charge_the_end_lacks_at_its_price(default_optimum, hybrid):
    cycle, r = default_optimum
    s = r.summary()
    target = r.soc[0]
    price = s["end_price_g_per_soc"]
    assert 1000 < price < 1300  # g per unit SoC: 0.2 g per 8 A level at the NEDC's step
    assert s["soc_deficit"] == pytest.approx(target - r.soc[-1], abs=1e-15) and s["soc_deficit"] > 0
    assert s["soc_deficit"] <= mixed.SOFT_END_LEVELS * r.settings.delta_soc + 1e-12  # within the band
    km = r.distance_m / 1000
    assert r.co2_g_per_km == pytest.approx((r.co2_g + price * s["soc_deficit"]) / km, rel=1e-13)
    assert r.co2_g_per_km == pytest.approx(soc_corrected_co2_g(r.co2_g, price, r.soc[-1], target) / km, rel=1e-13)
    assert s["co2_g_per_km_uncorrected"] == pytest.approx(r.co2_g / km, rel=1e-13)
    assert s["co2_g_per_km_uncorrected"] < r.co2_g_per_km
    assert s["co2_g_per_km_kind"].startswith("SoC-corrected")
    # the replay (run inside optimize) reproduces the decisions' own SoC and CO2, not the correction
    assert r.counts["soc_final_replayed"] == pytest.approx(r.soc[-1], abs=1e-9)


def test_the_soft_terminal_value_is_the_price_times_the_charge_lacking_over_the_band(hybrid):
    problem = prepare(hybrid, "NEDC")
    grid, ds = problem.soc_grid, problem.settings.delta_soc
    target = problem.settings.initial_soc
    price = 1234.5
    v = soft_final_values(problem, grid, price, 3.0)
    hard = final_values(problem, grid)
    above = grid >= target - 1e-12
    np.testing.assert_array_equal(v[above], hard[above])
    np.testing.assert_array_equal(v[above], 0.0)
    band = (grid < target - 1e-12) & (grid >= target - 3 * ds - 1e-12)
    assert band.sum() == 3
    np.testing.assert_allclose(v[band], price * (target - grid[band]), rtol=1e-12)
    np.testing.assert_allclose(v[band], price * ds * np.array([3, 2, 1]), rtol=1e-9)
    assert np.all(np.isinf(v[~above & ~band]))


def test_the_soft_end_prices_the_final_soc_exactly_at_the_dps_own_terminal_value(hybrid):
    """The charge the optimum lacks at the end costs what the second pass's V_n says: lambda per
    unit SoC, linear over the band, so its interpolation between levels is exact (the free
    transitions' path: :meth:`MixedSolver.backward`; the slots' takes the same rule)."""
    problem = prepare(hybrid, "NEDC", error_estimate=False, transitions="free")
    solver = mixed.MixedSolver()
    trajectory = solver.solve(problem, lambda line: None)
    price = trajectory.counts["end_price_g_per_soc"]
    tb = solver.tables(problem)
    hard = solver.backward(problem, tables=tb)
    assert price == mixed.marginal_price_g_per_soc(hard, problem.settings.initial_soc, mixed.PRICE_SPAN_LEVELS)
    terminal = soft_final_values(problem, problem.soc_grid, price, mixed.SOFT_END_LEVELS)
    soft = solver.backward(problem, terminal_value_g=terminal, tables=tb)
    n = problem.required.n_steps
    final = float(trajectory.soc[-1])
    assert trajectory.end_correction_g == pytest.approx(float(soft.at(n, final)[0]), rel=1e-9)
    assert trajectory.end_correction_g == pytest.approx(price * (problem.settings.initial_soc - final), rel=1e-12)
    assert trajectory.objective_g == pytest.approx(float(np.sum(trajectory.co2_g)) + trajectory.end_correction_g, rel=1e-15)


def test_the_price_of_charge_is_the_slope_of_a_linear_cost_to_go():
    class Linear:  # V_0(s) = 500 - 1100 s on a grid of 0.001
        delta_soc = 0.001

        def at(self, t, soc):
            s = np.asarray(soc, float)
            return np.where((s >= 0.5) & (s <= 0.7), 500.0 - 1100.0 * s, np.inf)

    assert mixed.marginal_price_g_per_soc(Linear(), 0.6, 5) == pytest.approx(1100.0, rel=1e-9)
    assert mixed.marginal_price_g_per_soc(Linear(), 0.502, 5) == pytest.approx(1100.0, rel=1e-9)  # one-sided
    assert mixed.marginal_price_g_per_soc(Linear(), 0.8, 5) is None


@pytest.mark.parametrize("final_soc", [0.6, (0.6, 0.601), "free"])
def test_an_end_the_user_gives_stays_hard(hybrid, final_soc):
    r = optimize(hybrid, "NEDC", final_soc=final_soc, **QUIET)
    s = r.summary()
    assert s["end_price_g_per_soc"] is None and s["soc_deficit"] is None and r.end_correction_g == 0.0
    assert r.co2_g_per_km == s["co2_g_per_km_uncorrected"]
    assert s["co2_g_per_km_kind"] == "the CO2 of the decisions"
    if final_soc == "free":
        return
    lo = final_soc if isinstance(final_soc, float) else final_soc[0]
    assert r.soc[-1] >= lo - 1e-9
    if final_soc == 0.6:  # the same end as the hard sustain: the figure of before, the burst included
        r = optimize(hybrid, "NEDC", final_soc=final_soc, transitions="free", **QUIET)
        assert r.co2_g_per_km == pytest.approx(HARD_END_G_PER_KM["NEDC"], abs=1e-9)
        assert r.mode[-1] == Mode.STANDSTILL_CHARGING


def test_the_resolution_study_compares_corrected_figures(nedc_result, hybrid):
    study = nedc_result.resolution_study
    assert study[0]["co2_g_per_km"] == nedc_result.co2_g_per_km
    assert nedc_result.error_estimate_g_per_km == pytest.approx(2.5 * max(abs(a["co2_g_per_km"] - b["co2_g_per_km"])
                                                                          for a, b in zip(study, study[1:])), rel=1e-12)
    # every coarser solve ends softly too, within its own band, and its row is its headline
    coarse = optimize(hybrid, "NEDC", soc_levels=study[1]["soc_levels"], **QUIET)
    assert coarse.co2_g_per_km == pytest.approx(study[1]["co2_g_per_km"], rel=1e-12)
    assert "end_price_g_per_soc" in coarse.counts


@pytest.mark.parametrize("cycle, levels", [("HWFET", 135), ("NEDC", 540)])
def test_the_soft_end_never_costs_more_than_the_hard_one_at_any_soc(hybrid, cycle, levels):
    """The soft end is the looser (V_n at most the hard end's at every SoC), so its cost-to-go is at
    most the hard one's wherever that is finite. Its boundary line starts from the band's lowest
    SoC: without it (from the grid's first level) the feasible region shrank by interpolation near
    the end, and on the HWFET at 135 levels V_0 at the start was 0.08 g/km above the hard end's."""
    problem = prepare(hybrid, cycle, soc_levels=levels, error_estimate=False)
    solver = mixed.MixedSolver()
    tb = solver.tables(problem)
    hard = solver.backward(problem, tables=tb)
    s0 = problem.settings.initial_soc
    price = mixed.marginal_price_g_per_soc(hard, s0, mixed.PRICE_SPAN_LEVELS)
    soft, used_price, _ = solver._soft_end(problem, hard, tb, s0, lambda line: None)
    assert used_price == price
    finite = np.isfinite(hard.values)
    assert np.all(soft.values[finite] <= hard.values[finite] + 1e-9)
    grid = problem.soc_grid
    start = np.abs(grid - s0) < 20 * problem.settings.delta_soc
    assert np.all(np.isfinite(soft.values[0][start]))
