"""The teaching figures of notebooks 03, 05 and 06 tell the truth: exact counts up to the paper's
10^396 paths, value axes that do not zoom a small change across the plot, warm runtimes, and
driveability fronts whose offset from the default optimum is shown and explained."""

import math

import numpy as np
import pandas as pd
import pytest

from workbench import DriveCycle, Settings, optimize
from workbench.errors import InputError
from workbench.solvers.registry import METHODS
from workbench.studies import analysis
from workbench.viz import plots


# ------------------------------------------------------------------------------------------
# Notebook 03: decisions (eq. 3.1) against combinations (eq. 3.2)
# ------------------------------------------------------------------------------------------
def test_eqs_3_1_and_3_2_give_the_papers_counts_for_200_steps_and_100_states():
    d = analysis.decisions_eq_3_1(100, 200)
    c = analysis.combinations_eq_3_2(100, 200)
    assert d == 100 ** 2 * 197 + 200 == 1_970_200 and analysis.power_of_ten_text(d) == "1.97·10^6"
    assert c == 10 ** 396 and analysis.power_of_ten_text(c) == "10^396"
    assert analysis.log10_count(c) == 396.0


def test_the_counts_are_exact_for_numpy_integers_that_overflowed_int64():
    # 10 ** np.int64(20) wrapped around to 7.8e18; the paper's sizes went through float64 as inf
    assert analysis.combinations_eq_3_2(10, np.int64(22)) == 10 ** 20
    assert analysis.combinations_eq_3_2(np.int64(1000), np.int64(200)) == 10 ** 594
    assert analysis.decisions_eq_3_1(np.int32(100_000), np.int64(10_000)) == 10 ** 10 * 9997 + 200_000
    assert type(analysis.combinations_eq_3_2(np.int64(10), np.int64(22))) is int


@pytest.mark.parametrize("states, steps", [(2.5, 10), (10, 2), (0, 10), ("10", 10)])
def test_a_count_of_states_or_steps_that_is_not_a_whole_number_in_range_is_refused(states, steps):
    with pytest.raises(InputError, match="eq. 3.[12]: (states|steps): "):
        analysis.combinations_eq_3_2(states, steps)
    with pytest.raises(InputError, match="eq. 3.1: (states|steps): "):
        analysis.decisions_eq_3_1(states, steps)


def test_a_count_is_written_rounded_in_integer_arithmetic_at_any_size():
    text = analysis.power_of_ten_text
    assert [text(56), text(9999), text(10_000), text(1_978_500), text(9_996_000)] == ["56", "9999", "10^4", "1.98·10^6", "10^7"]
    assert text(3 * 10 ** 500 + 1) == "3·10^500" and text(10 ** 396, html=True) == "10<sup>396</sup>"


def test_the_decision_count_figure_reaches_the_papers_10_to_the_396_paths_without_a_float_overflow():
    fig = plots.decision_count_figure()
    traces = {t.name: t for t in fig.data}
    brute = traces["brute force, eq. 3.2, 100 states"]
    at_200 = list(brute.x).index(200)
    assert brute.y[at_200] == pytest.approx(396.0)                       # log10 of the exact count
    assert "10<sup>396</sup>" in brute.customdata[at_200]
    dp = traces["DP, eq. 3.1, 100 states"]
    assert dp.y[list(dp.x).index(200)] == pytest.approx(math.log10(1_970_200))
    # every curve runs to the last step (none stops where int64 or float64 end), the steepest to 10^594
    assert all(t.x[-1] == 200 and np.all(np.isfinite(np.asarray(t.y, float))) for t in fig.data if t.name.startswith(("DP", "brute")))
    assert traces["brute force, eq. 3.2, 1000 states"].y[-1] == pytest.approx(594.0)
    # the paper's point is marked and named with its numbers; the axis reads in powers of ten
    paper = traces["the paper: 100 states, 200 steps"]
    assert list(paper.text) == ["d = 1.97·10<sup>6</sup> decisions", "c = 10<sup>396</sup> paths"]
    y = fig.layout.yaxis
    assert y.range[1] >= 594 and "10<sup>400</sup>" in y.ticktext and len(set(y.ticktext)) == len(y.ticktext)


# ------------------------------------------------------------------------------------------
# Notebook 05: the sweep figures' two value axes, and warm runtimes
# ------------------------------------------------------------------------------------------
def _sweep(savings_percent, co2=(80.25, 79.90)):
    return pd.DataFrame({"battery_factor": [1.0, 2.0][: len(co2)], "co2_g_per_km": list(co2),
                         "conventional_best_gear_co2_g_per_km": [131.60] * len(co2),
                         "saving_vs_best_gear": [s / 100 for s in savings_percent]})


def _span_share(axis, values):
    values = np.asarray(values, float)
    return (np.nanmax(values) - np.nanmin(values)) / (axis.range[1] - axis.range[0])


def test_a_half_point_change_of_the_saving_does_not_climb_across_the_sweep_figure():
    df = _sweep([38.80, 39.30])
    fig = plots.sweep_figure(df, "battery_factor", "t", "x")
    co2_axis, saving_axis = fig.layout.yaxis, fig.layout.yaxis2
    for axis, values in ((co2_axis, np.r_[df["co2_g_per_km"], df["conventional_best_gear_co2_g_per_km"]]),
                         (saving_axis, 100 * df["saving_vs_best_gear"])):
        assert axis.range is not None and axis.range[0] <= 0 < np.nanmax(values) <= axis.range[1]   # from zero, all shown
        assert len(set(axis.ticktext)) == len(axis.ticktext) >= 3                                 # no '38.8' twice
        assert [float(t) for t in axis.ticktext] == pytest.approx(list(axis.tickvals))             # labels say the values
    assert _span_share(saving_axis, 100 * df["saving_vs_best_gear"]) < 0.02   # 0.5 points: a sliver, not the plot
    assert _span_share(co2_axis, df["co2_g_per_km"]) < 0.01


def test_the_cycle_sweep_marks_a_cycle_the_hybrid_cannot_drive_and_keeps_its_axes_honest():
    df = pd.DataFrame({"cycle": ["NEDC", "US06"], "co2_g_per_km": [80.25, None],
                       "conventional_best_gear_co2_g_per_km": [131.6, 170.2], "saving_vs_best_gear": [0.39, None]})
    fig = plots.sweep_figure(df, "cycle", "t", "cycle")
    assert [a.text for a in fig.layout.annotations if a.x == "US06"] == ["not driveable"]
    assert fig.layout.yaxis.range[1] >= 170.2 and fig.layout.yaxis2.range[0] == 0


def test_nice_axis_labels_are_distinct_and_hold_every_value():
    for values in ([38.80, 38.84], [0.0012, 0.0013], [-3.0, 45.0], [-5.0, -2.0], [np.nan, 7.0], []):
        axis = plots.nice_axis(values)
        finite = [v for v in values if v == v]
        assert len(set(axis["ticktext"])) == len(axis["ticktext"]) >= 2
        assert axis["range"][0] <= min(finite + [0.0]) and max(finite + [0.0]) <= axis["range"][1]


def test_grid_convergence_times_warm_runs_only(monkeypatch, hybrid):
    """A stub solver whose first call per method costs 100 s (compiling) and every later call 1 s:
    the table reports only warm runs, whatever the machine's speed."""
    calls = []

    class Solved:
        def __init__(self, runtime_s):
            self.co2_g_per_km, self.runtime_s = 80.0, runtime_s

    def stub(vehicle, cycle, method, soc_levels, **kwargs):
        calls.append((method, soc_levels))
        return Solved(100.0 if [m for m, _ in calls].count(method) == 1 else 1.0)

    monkeypatch.setattr(analysis, "optimize", stub)
    names = list(METHODS)
    given = {m: (100, 200) if k == 0 else (50 + k,) for k, m in enumerate(names)}
    df = analysis.grid_convergence(hybrid, "NEDC", method_levels=given)
    timed = sum(len(v) for v in given.values())
    assert list(df["runtime_s"]) == [1.0] * timed
    assert list(dict.fromkeys(df["method"])) == names                                 # every registered method, in order
    assert calls[:2] == [(names[0], 100), (names[0], 100)] and len(calls) == timed + len(names)  # one warm-up per method
    assert "warm" in df.attrs["runtime"]
    fig = plots.convergence_figure(df)
    assert "warm" in fig.layout.annotations[1].text      # the runtime panel says its runtimes are warm


def test_the_convergence_figure_gives_each_method_one_colour_in_both_panels():
    a, b = list(METHODS)[:2]
    df = pd.DataFrame({"method": [a, a, b, b], "soc_levels": [250, 500, 135, 270],
                       "co2_g_per_km": [90.0, 86.0, 80.4, 80.3], "runtime_s": [0.1, 0.2, 0.1, 0.2]})
    fig = plots.convergence_figure(df)
    colours = {}
    for t in fig.data:
        colours.setdefault(t.legendgroup, set()).add(t.line.color)
    assert colours.keys() == {a, b} and all(len(c) == 1 for c in colours.values())
    assert colours[a] != colours[b]
    assert "both" not in fig.layout.title.text


# ------------------------------------------------------------------------------------------
# Notebook 06: the driveability fronts and their offset from the default optimum
# ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fronts(hybrid):
    part = DriveCycle.load("NEDC").part(0, 200)
    return analysis.driveability_fronts(hybrid, [part], [1.0], Settings(soc_levels=200)), part


def test_the_fronts_start_at_zero_penalty_and_carry_their_offset_from_the_default_optimum(fronts, hybrid):
    fronts, part = fronts
    default = optimize(hybrid, part, with_reference=False)                # the page's optimum, independently
    zero = optimize(hybrid, part, Settings(soc_levels=200, augmented=True, error_estimate=False), with_reference=False)
    for df in fronts.values():
        assert list(df["penalty_g"]) == [0.0, 1.0]                          # 0 added: the front's own origin
        a = df.attrs
        assert a["method"] == "exact" and a["soc_levels"] == 200 and a["level_current_a"] == pytest.approx(21.6)
        assert a["zero_penalty_co2_g_per_km"] == pytest.approx(zero.co2_g_per_km, rel=1e-12)
        assert a["default_co2_g_per_km"] == pytest.approx(default.co2_g_per_km, rel=1e-12)
        assert a["default_error_estimate_g_per_km"] == pytest.approx(default.error_estimate_g_per_km, rel=1e-12)
        assert a["offset_g_per_km"] == pytest.approx(zero.co2_g_per_km - default.co2_g_per_km, rel=1e-12)
        # the exact method at 21.6 A per level is far above the default and drives less electrically
        assert a["offset_g_per_km"] > 5 * a["default_error_estimate_g_per_km"]
        assert a["electric_time_share"] < a["default_electric_time_share"]
        assert df["co2_above_zero_penalty_g_per_km"].iloc[0] == 0.0
    table = analysis.front_offsets(fronts)
    assert list(table["cycle"]) == [part.name]                              # one row per cycle
    assert table["offset_g_per_km"].iloc[0] == pytest.approx(zero.co2_g_per_km - default.co2_g_per_km, rel=1e-12)


def test_the_pareto_figure_shows_the_default_optimum_its_band_and_the_offset_it_computed(fronts):
    fronts, part = fronts
    a = next(iter(fronts.values())).attrs
    fig = plots.pareto_figure(fronts)
    lines = [s for s in fig.layout.shapes if s.type == "line"]
    bands = [s for s in fig.layout.shapes if s.type == "rect"]
    assert lines and all(s.y0 == pytest.approx(a["default_co2_g_per_km"]) for s in lines)
    est = a["default_error_estimate_g_per_km"]
    # the band is the one-sided error bar: the converged optimum lies in [J - est, J]
    assert bands and all(s.y0 == pytest.approx(a["default_co2_g_per_km"] - est) and s.y1 == pytest.approx(a["default_co2_g_per_km"])
                         for s in bands)
    words = " ".join(x.text.replace("<br>", " ") for x in fig.layout.annotations)
    assert f"{a['offset_g_per_km']:+.2f} g/km ({a['offset_percent']:+.1f} %)" in words
    assert f"default optimum {a['default_co2_g_per_km']:.2f} (+0/&minus;{est:.2f})" in words
    assert f"starts at {a['zero_penalty_co2_g_per_km']:.2f} g/km" in words and "200 levels (21.60 A per level" in words
    stars = [t for t in fig.data if t.name.endswith("zero penalty")]
    assert stars and all(t.y[0] == pytest.approx(a["zero_penalty_co2_g_per_km"]) for t in stars)
    # the lower panels: the fronts above their own zero-penalty point, which starts at 0
    below = [t for t in fig.data if t.yaxis == "y3"]
    assert below and all(t.y[0] == 0.0 for t in below)


def test_the_shift_and_the_start_front_share_one_zero_penalty_solve(monkeypatch, hybrid):
    solves = []
    real = analysis.optimize

    def counting(vehicle, cycle, settings=None, **kwargs):
        solves.append((settings.shift_penalty_g, settings.start_penalty_g, settings.is_augmented))
        return real(vehicle, cycle, settings, **kwargs)

    monkeypatch.setattr(analysis, "optimize", counting)
    analysis.driveability_fronts(hybrid, [DriveCycle.load("NEDC").part(0, 100)], [0.0, 1.0], Settings(soc_levels=200))
    assert sorted(solves) == sorted([(0.0, 0.0, False), (0.0, 0.0, True), (1.0, 0.0, True), (0.0, 1.0, True)])


def test_the_offset_table_gives_electric_driving_in_percent_of_the_time(fronts):
    fronts, part = fronts
    a = next(iter(fronts.values())).attrs
    row = analysis.front_offsets(fronts).iloc[0]
    assert row["electric_time_percent"] == pytest.approx(100 * a["electric_time_share"])
    assert row["default_electric_time_percent"] == pytest.approx(100 * a["default_electric_time_share"])


# ------------------------------------------------------------------------------------------
# The other figures of notebooks 03 and 06
# ------------------------------------------------------------------------------------------
def test_the_cost_to_go_figure_names_the_exact_methods_levels_beside_its_g_per_km(hybrid):
    part = DriveCycle.load("NEDC").part(0, 120)
    exact = optimize(hybrid, part, method="exact", soc_levels=200, error_estimate=False, with_reference=False)
    title = plots.cost_to_go_figure(exact, hybrid.battery).layout.title.text
    assert f"({exact.co2_g_per_km:.2f} g/km)" in title and "200 levels of 21.60 A" in title and "rounded" in title


def test_a_result_that_ends_at_another_soc_says_so_beside_its_g_per_km(hybrid):
    from workbench import control

    part = DriveCycle.load("NEDC").part(0, 390)
    rule = control.simulate(hybrid, part, control.RuleBased(), with_reference=False)
    title = plots.result_figure(rule).layout.title.text
    assert f"SoC {rule.soc[0]:.4f} -> {rule.soc[-1]:.4f} (not SoC-corrected)" in title
    dp = optimize(hybrid, part, with_reference=False)  # charge-sustaining, its soft end priced in the headline
    assert "not SoC-corrected" not in plots.result_figure(dp).layout.title.text
