"""The predictive (receding-horizon DP) controller: the whole cycle known recovers the DP, more
preview never costs CO2, a noisy preview without noise is the perfect one, limits hold.

What it gains by its preview is measured with the paper's free starts and shifts (FREE): its plans
are the mixed method's backward pass without the slot of the step before, so only there are the
plans and the drive one model (with physics transitions the drive pays pulses the plans do not
see: tests/test_simulated_transitions.py)."""

import re

import numpy as np
import pytest

from workbench import InputError, Settings, optimize
from workbench.control import Predictive, simulate, soc_correction_factor

QUIET = dict(with_reference=False)
FREE = Settings(transitions="free")           # the plans' own model: starts and shifts free
QUIET_FREE = dict(with_reference=False, settings=FREE)


@pytest.fixture(scope="module")
def eudc(nedc):
    return nedc.part(780, 1180)


@pytest.fixture(scope="module")
def eudc_dp(hybrid, eudc):
    return optimize(hybrid, eudc, FREE)


@pytest.fixture(scope="module")
def eudc_price(hybrid, eudc):
    return soc_correction_factor(hybrid, eudc, FREE)


def _corrected(r, price):
    return (r.co2_g - price * (r.soc[-1] - r.soc[0])) / (r.distance_m / 1000)


def test_the_whole_cycle_with_a_perfect_preview_recovers_the_dp_within_its_error_estimate(hybrid, nedc):
    price = soc_correction_factor(hybrid, nedc, FREE)
    dp = optimize(hybrid, nedc, FREE)
    r = simulate(hybrid, nedc, Predictive(horizon_s=1e9, price_g_per_soc=price), **QUIET_FREE)
    assert abs(_corrected(r, price) - dp.co2_g_per_km) <= dp.error_estimate_g_per_km
    assert abs(r.soc[-1] - r.soc[0]) < 1e-3


def test_more_preview_never_costs_co2_and_always_beats_no_preview(hybrid, eudc, eudc_dp, eudc_price):
    j = [_corrected(simulate(hybrid, eudc, Predictive(horizon_s=h, price_g_per_soc=eudc_price), **QUIET_FREE), eudc_price)
         for h in (0, 10, 60, 1e9)]
    assert all(b <= a + 0.02 for a, b in zip(j, j[1:])), j      # 0.02 g/km: the candidates' torque sampling
    assert j[1] < j[0] - 0.2 and j[-1] <= eudc_dp.co2_g_per_km + eudc_dp.error_estimate_g_per_km
    # no preview is a constant price of charge: nothing below the DP, and no better than the DP with preview
    assert j[0] > eudc_dp.co2_g_per_km


def test_a_noisy_preview_without_noise_is_the_perfect_one_and_noise_costs(hybrid, eudc, eudc_price):
    perfect = simulate(hybrid, eudc, Predictive(horizon_s=20, price_g_per_soc=eudc_price), **QUIET_FREE)
    silent = simulate(hybrid, eudc, Predictive(horizon_s=20, preview="noisy", noise_mps=0.0, price_g_per_soc=eudc_price),
                      **QUIET_FREE)
    np.testing.assert_array_equal(perfect.gear, silent.gear)
    np.testing.assert_allclose(perfect.soc, silent.soc, rtol=0, atol=0)
    noisy = [simulate(hybrid, eudc, Predictive(horizon_s=20, preview="noisy", noise_mps=1.0, seed=s, price_g_per_soc=eudc_price),
                      **QUIET_FREE) for s in (1, 2)]
    none = simulate(hybrid, eudc, Predictive(horizon_s=0, price_g_per_soc=eudc_price), **QUIET_FREE)
    j_noisy = np.mean([_corrected(r, eudc_price) for r in noisy])
    # noise costs, but a preview that errs by 1 m/s at 10 s ahead is still worth most of a perfect one
    # (an independent error per sample had made half the plans undriveable: 134 g/km on the NEDC)
    assert _corrected(perfect, eudc_price) - 0.02 <= j_noisy < _corrected(none, eudc_price) - 0.5 * (
        _corrected(none, eudc_price) - _corrected(perfect, eudc_price)), (j_noisy, _corrected(perfect, eudc_price))


def test_a_prediction_the_car_cannot_drive_shortens_the_plan_and_keeps_the_limits(hybrid, eudc, eudc_price):
    """A wild noisy preview (20 m/s at 10 s ahead) predicts speed jumps no power train can follow:
    the plans end before them (or the price alone decides); the controller still drives within
    every limit and is no worse than a whole kilometre's CO2 against no preview."""
    st = Predictive(horizon_s=20, preview="noisy", noise_mps=20.0, seed=1, price_g_per_soc=eudc_price)
    r = simulate(hybrid, eudc, st, **QUIET)
    none = simulate(hybrid, eudc, Predictive(horizon_s=0, price_g_per_soc=eudc_price), **QUIET)
    assert st.cut_plans > 0 and st.dead_plans > 0
    assert (r.soc >= 0.55 - 1e-5).all() and (r.soc <= 0.65 + 1e-5).all()
    assert _corrected(r, eudc_price) < _corrected(none, eudc_price) + 0.5


@pytest.mark.parametrize("preview", ["perfect", "smoothed", "noisy"])
def test_every_preview_keeps_the_battery_and_soc_limits(hybrid, eudc, eudc_price, preview):
    r = simulate(hybrid, eudc, Predictive(horizon_s=20, preview=preview, noise_mps=3.0, price_g_per_soc=eudc_price), **QUIET)
    bat = hybrid.battery
    assert np.all(r.battery_current_a <= bat.max_discharge_current_a + 1e-9)
    assert np.all(r.battery_current_a >= -bat.max_charge_current_a - 1e-9)
    assert 0.55 - 1e-9 <= r.soc.min() and r.soc.max() <= 0.65 + 1e-9
    assert r.summary()["soc_final_replayed"] is None or abs(r.summary()["soc_final_replayed"] - r.soc[-1]) < 1e-9


def test_the_price_of_charge_comes_from_the_global_dp_or_another_cycle(hybrid, eudc):
    st = Predictive(horizon_s=0)
    simulate(hybrid, eudc, st, **QUIET)
    assert st.price == pytest.approx(soc_correction_factor(hybrid, eudc), rel=1e-9)
    other = Predictive(horizon_s=0, price_from="UDDS")
    simulate(hybrid, eudc, other, **QUIET)
    assert other.price != st.price and 300 < other.price < 3000   # g CO2 per unit SoC


@pytest.mark.parametrize("kwargs,message", [
    (dict(preview="crystal ball"), r"preview: 'crystal ball' is not one of"),
    (dict(horizon_s=-5), r"horizon_s: -5 is not a finite number >= 0"),
    (dict(horizon_s=float("nan")), r"horizon_s: nan is not a finite number"),
    (dict(replan_every_s=0), r"replan_every_s: 0 must be positive"),
    # accepted before, or a bare traceback (issue 25): each names the argument, the value and the range
    (dict(price_g_per_soc=float("nan")), r"Predictive: price_g_per_soc: nan is not a finite number > 0 \(g CO2 per unit of SoC"),
    (dict(price_g_per_soc=-1e9), r"price_g_per_soc: -1000000000.0 is not a finite number > 0.*drains the battery"),
    (dict(price_g_per_soc="1000"), r"price_g_per_soc: '1000' is not a finite number > 0"),
    (dict(points=0), r"Predictive: points: 0 is not a whole number in 2-1000"),
    (dict(points=-3), r"points: -3 is not a whole number in 2-1000"),
    (dict(points=10**7), r"points: 10000000 is not a whole number in 2-1000"),
    (dict(points=4.5), r"points: 4.5 is not a whole number in 2-1000"),
    (dict(seed="x"), r"Predictive: seed: 'x' is not a whole number >= 0"),
    (dict(seed=-1), r"seed: -1 is not a whole number >= 0"),
    (dict(seed=True), r"seed: True is not a whole number >= 0"),
])
def test_bad_predictive_settings_are_input_errors(kwargs, message):
    with pytest.raises(InputError, match=message) as e:
        Predictive(**kwargs)
    assert len(str(e.value).splitlines()) == 1


@pytest.mark.parametrize("kwargs,message", [
    (dict(preview="smoothed", smoothing_s=1e9), r"Predictive: smoothing_s: 1e\+09 s is longer than the cycle .* \(400 s\): "
                                                r"the speeds ahead are averaged over 0-400 s"),     # asked for 7.45 GiB
    (dict(price_g_per_soc=1e9), r"price_g_per_soc: 1e\+09 g per unit of SoC is .* g CO2 per kWh of this 1.85 kWh battery; "
                                r"at most 10,000 g/kWh"),                                             # a unit slip
])
def test_what_the_cycle_or_the_battery_bounds_is_refused_when_the_drive_starts(hybrid, eudc, kwargs, message):
    with pytest.raises(InputError, match=message):
        simulate(hybrid, eudc, Predictive(horizon_s=20, **({"price_g_per_soc": 1000.0} | kwargs)), **QUIET)


def test_a_candidate_table_beyond_the_memory_limit_is_refused_before_it_is_built(hybrid, eudc, monkeypatch):
    """points=10**7 reached 13.8 GB; the largest points allowed are held to the solvers' table limit."""
    from workbench.models.powertrain import PowertrainWindows

    def never(self, points):
        raise AssertionError("the candidate table was built")

    monkeypatch.setattr(PowertrainWindows, "_build_candidate_table", never)
    monkeypatch.setenv("WORKBENCH_MEMORY_LIMIT_GIB", "0.01")
    with pytest.raises(InputError, match=r"Predictive: points: 1000: the candidate table of .* would take [0-9.]+ GiB "
                                         r"\([0-9,]+ torque windows x 1000 torques\); use fewer points \(the limit is 0.01 GiB; "
                                         r"WORKBENCH_MEMORY_LIMIT_GIB lifts it\)"):
        simulate(hybrid, eudc, Predictive(horizon_s=20, points=1000, price_g_per_soc=1000.0), **QUIET)


def test_two_points_per_window_is_the_fewest_and_keeps_the_battery_in_use(hybrid, eudc, eudc_price):
    """points=0 gave windows of no torque: the controller could only drive electric or without the
    motor, and drained the battery. Two points (both ends of each window) is the fewest allowed."""
    r = simulate(hybrid, eudc, Predictive(horizon_s=20, points=2, price_g_per_soc=eudc_price), **QUIET_FREE)
    assert r.soc[-1] >= r.soc[0] - 1e-6 and r.co2_g_per_km > 0


def test_the_preview_cli_prints_the_table_and_writes_the_figure(tmp_path, capsys):
    from workbench.cli import main

    cycle = tmp_path / "short.csv"
    t = np.arange(0, 121.0)
    v = np.clip(np.minimum(t, 120 - t) * 0.5, 0, 14)
    cycle.write_text("time_s,speed_mps\n" + "".join(f"{a:g},{b:g}\n" for a, b in zip(t, v)))
    fig, table = tmp_path / "p.html", tmp_path / "p.csv"
    assert main(["preview", "--cycle", str(cycle), "--horizons", "0,10,whole", "--no-ecms", "--figure", str(fig),
                 "--csv", str(table), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "predictive, 10 s (perfect)" in out and "predictive, whole cycle (perfect)" in out and fig.exists()
    import pandas as pd

    df = pd.read_csv(table)
    whole = df[df["strategy"] == "predictive, whole cycle (perfect)"]["corrected_g_per_km"].iloc[0]
    # the DP's row; its end is soft (issue 26), the whole-cycle plan's hard: on this 0.8 km cycle a
    # burst of standstill charging at the end is about 1 g/km (measured 67.60 against 66.53)
    assert whole == pytest.approx(df["corrected_g_per_km"].iloc[0], abs=1.5)
    assert main(["preview", "--horizons", "ten", "--quiet"]) == 2


def _triangle_cycle(path):
    """Two minutes up to 14 m/s and down: no preview is as good as the DP here, within its error estimate."""
    t = np.arange(0, 121.0)
    v = np.clip(np.minimum(t, 120 - t) * 0.5, 0, 14)
    path.write_text("time_s,speed_mps\n" + "".join(f"{a:g},{b:g}\n" for a, b in zip(t, v)))
    return path


@pytest.mark.parametrize("horizons,message", [
    ("0,0,whole,inf", r"--horizons: '0': is given twice: give each horizon once"),
    ("0,whole,inf", r"--horizons: 'whole' and 'inf': are the same horizon \(the whole cycle NEDC"),
    ("5,0,0m", r"--horizons: '0' and '0m': are the same horizon \(no preview\)"),
    ("20,2000,whole", r"--horizons: '2000' and 'whole': are the same horizon \(the whole cycle NEDC \(1180 s"),
])
def test_a_horizon_given_twice_is_refused_before_any_solve(capsys, monkeypatch, horizons, message):
    """'--horizons 0,0,whole,inf' solved every one of them, twice each."""
    from workbench.cli import main

    def never(*a, **k):
        raise AssertionError("solved before the horizons were checked")

    monkeypatch.setattr("workbench.studies.preview_study", never)
    assert main(["preview", "--horizons", horizons, "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and re.search(message, err), err
    from workbench.studies.analysis import preview_study

    with pytest.raises(InputError, match=r"preview_study: '0 s': is given twice"):
        preview_study("hybrid_wagon_cng", "NEDC", horizons=(0, 20, 0))


def test_a_share_of_a_gap_within_the_error_estimate_is_not_printed(tmp_path, capsys):
    """'preview gain 263 %': a share of a gap between no preview and the DP smaller than the DP's
    own error estimate. The share is left out, and the table says why."""
    import pandas as pd

    from workbench.cli import main

    cycle = _triangle_cycle(tmp_path / "short.csv")
    table = tmp_path / "p.csv"
    assert main(["preview", "--cycle", str(cycle), "--horizons", "0,whole", "--no-ecms", "--figure", str(tmp_path / "p.html"),
                 "--csv", str(table), "--quiet"]) == 0
    out = capsys.readouterr().out
    df = pd.read_csv(table)
    dp, none = df["corrected_g_per_km"].iloc[0], df.loc[df["horizon_s"] == 0, "corrected_g_per_km"].iloc[0]
    estimate = float(re.search(r"\(\+0/-([0-9.]+)\) g/km\): no share", out).group(1))
    assert abs(none - dp) <= estimate                 # the case: no preview is within the DP's error bar
    assert df["preview_gain_percent"].isna().all()
    assert re.search(r"preview gain %: not given: the controller without preview \(0 s\), [0-9.]+ g/km, is within the "
                     r"error estimate of the DP", out), out
    assert df["saving_captured_percent"].notna().all()  # that gap (the battery unused) is far larger than the estimate


def test_the_vectorised_cost_to_go_equals_the_kernels_everywhere(hybrid, eudc):
    import dataclasses

    from workbench import Settings
    from workbench.solvers.mixed import MixedSolver
    from workbench.solvers.optimize import prepare

    problem = prepare(hybrid, eudc, dataclasses.replace(Settings(), error_estimate=False))
    ahead = MixedSolver().backward(problem)           # charge-sustaining: a boundary line near the end
    rng = np.random.default_rng(0)
    soc = np.concatenate([rng.uniform(0.54, 0.66, 400), problem.soc_grid[::7], [0.55, 0.65, 0.6]])
    for t in (0, 100, 700, len(ahead.values) - 2, len(ahead.values) - 1):
        fast, slow = ahead.at(t, soc), ahead.at_reference(t, soc)
        assert np.array_equal(np.isinf(fast), np.isinf(slow))
        np.testing.assert_allclose(fast[np.isfinite(fast)], slow[np.isfinite(slow)], rtol=1e-12, atol=1e-9)
    assert np.isinf(ahead.at(len(ahead.values) - 1, [0.55])).all() and np.isfinite(ahead.at(0, [0.6])).all()


def test_compare_with_the_predictive_strategy_lists_it_beside_the_dp(tmp_path, capsys):
    from workbench.cli import main

    cycle = tmp_path / "short.csv"
    t = np.arange(0, 121.0)
    v = np.clip(np.minimum(t, 120 - t) * 0.5, 0, 14)
    cycle.write_text("time_s,speed_mps\n" + "".join(f"{a:g},{b:g}\n" for a, b in zip(t, v)))
    table = tmp_path / "c.csv"
    assert main(["compare", "--cycle", str(cycle), "--strategy", "predictive", "--horizon", "10", "--step", "1",
                 "--csv", str(table), "--quiet"]) == 0
    import pandas as pd

    df = pd.read_csv(table)
    names = list(df["strategy"])
    assert any(n.startswith("predictive") and "10 s" in n for n in names), names
    dp = df[df["strategy"].str.startswith("DP, mixed")]["soc_corrected_co2_g_per_km"].iloc[0]
    pred = df[df["strategy"].str.startswith("predictive")]["soc_corrected_co2_g_per_km"].iloc[0]
    bar = df[df["strategy"].str.startswith("DP, mixed")]["error_estimate_g_per_km"].iloc[0]
    # a causal controller does not beat the optimum beyond its error estimate (4.6 g/km on this
    # 0.8 km cycle at 1 s and 270 levels; the predictive row 63.75 against 65.72)
    assert pred >= dp - max(0.5, bar)
    assert main(["compare", "--strategy", "predictive", "--horizon", "-5", "--quiet"]) == 2


def test_the_preview_study_on_two_dask_workers_gives_the_serial_rows(hybrid):
    from workbench.models import DriveCycle
    from workbench.studies import preview_study

    part = DriveCycle.load("NEDC").part(780, 1000)
    kw = dict(horizons=(0, 10), with_ecms=True)
    serial = preview_study(hybrid, part, **kw)
    parallel = preview_study(hybrid, part, scheduler="local", workers=2, **kw)
    assert list(serial["strategy"]) == list(parallel["strategy"])
    assert np.array_equal(serial["corrected_g_per_km"].to_numpy(float), parallel["corrected_g_per_km"].to_numpy(float))


@pytest.mark.parametrize("horizon_s", [1e9, 60.0])
def test_the_predictive_controller_ends_inside_a_terminal_window(hybrid, eudc, eudc_price, horizon_s):
    from workbench import Settings

    window = (0.62, 0.625)  # above the initial 0.6: the controller must charge for it
    r = simulate(hybrid, eudc, Predictive(horizon_s=horizon_s, price_g_per_soc=eudc_price), Settings(final_soc=window), **QUIET)
    assert window[0] - 1e-6 <= r.soc[-1] <= window[1] + 1e-6
    free = simulate(hybrid, eudc, Predictive(horizon_s=horizon_s, price_g_per_soc=eudc_price), **QUIET)
    assert free.soc[-1] < window[0]  # without the window it would not end there


def test_a_plan_from_the_whole_cycles_tables_is_the_plan_of_its_own_problem(hybrid, eudc):
    """The controller slices stage costs computed once (a deterministic preview): every plan must
    be the one its own horizon's problem gives, value for value."""
    import dataclasses

    from workbench import Settings
    from workbench.solvers.mixed import MixedSolver
    from workbench.solvers.optimize import prepare

    settings = dataclasses.replace(Settings(), soc_initial=None, final_soc="free", method="mixed", error_estimate=False)
    cycle = eudc.resample(settings.step_s)  # the controller's own samples: step k starts at sample k
    whole = prepare(hybrid, cycle, settings, check=False)
    tables = MixedSolver().tables(whole)
    for start, end in ((100, 140), (0, 40), (whole.required.n_steps - 30, whole.required.n_steps)):
        part = cycle.slice(cycle.time_s[start], cycle.time_s[end])
        own = prepare(hybrid, part, settings, check=False)
        terminal = 3000.0 * (0.6 - own.soc_grid)
        a = MixedSolver().backward(own, terminal_value_g=terminal)
        b = MixedSolver().backward(whole, terminal_value_g=terminal, tables=tables, start=start, end=end)
        assert a.values.shape == b.values.shape == (end - start + 1, len(own.soc_grid))
        assert np.array_equal(a.values, b.values) and np.array_equal(a.boundary.soc_lo, b.boundary.soc_lo)
        assert np.isfinite(a.values[0]).any()


def test_a_plan_reduced_to_the_reachable_band_has_the_full_plans_values_where_the_soc_can_be(hybrid, eudc):
    """backward(reachable_from=) computes only the levels a start SoC can reach: inside that band
    the values must be those of the full recursion, and no decision of the cycle, from any SoC,
    may move the SoC further in a step than the band grows (else the controller would meet inf)."""
    import dataclasses

    from workbench import Settings
    from workbench.control.simulator import Simulator
    from workbench.control.strategies import feasible_candidates
    from workbench.solvers.mixed import MixedSolver, reach_band
    from workbench.solvers.optimize import prepare

    settings = dataclasses.replace(Settings(), soc_initial=None, final_soc="free", method="mixed", error_estimate=False)
    problem = prepare(hybrid, eudc.resample(settings.step_s), settings, check=False)
    tables = MixedSolver().tables(problem)
    grid, ds, dt = problem.soc_grid, problem.settings.delta_soc, settings.step_s
    windows = [(3000.0, 0.6, (100, 140)), (3000.0, 0.556, (0, 40)), (3000.0, 0.6431, (300, 380))]
    # a dear charge makes the decisions at the pack's limit the best ones at the band's edge: the
    # steps where a fixed decision moves further than the whole level steps do (a band grown by a
    # fraction of a level per step lost them at its outermost level), from many SoCs
    steps = tables.fixed.level_step
    beyond = np.flatnonzero(np.nanmax(np.abs(np.where(np.isnan(steps), 0.0, steps)), axis=(1, 2)) > tables.sub.k_hi + 1e-9)
    assert beyond.size > 0
    n = problem.required.n_steps
    for t in beyond[:: max(1, beyond.size // 6)]:
        start = int(min(max(t - 1, 0), n - 10))
        windows += [(5000.0, float(soc), (start, start + 10)) for soc in np.linspace(grid[40], grid[-40], 9)]
    for price, soc, (start, end) in windows:
        terminal = price * (0.6 - grid)
        full = MixedSolver().backward(problem, terminal_value_g=terminal, tables=tables, start=start, end=end)
        band = MixedSolver().backward(problem, terminal_value_g=terminal, tables=tables, start=start, end=end,
                                      reachable_from=(soc, 1))
        first, last = reach_band(tables.battery, dt, len(grid), end - start, grid, ds, (soc, 1))
        assert last[0] - first[0] < 40 and (last - first < len(grid)).sum() >= 5  # narrower than the grid
        for j in range(end - start):
            inside = slice(first[j], last[j])
            np.testing.assert_array_equal(band.values[j, inside], full.values[j, inside])
            assert not np.isfinite(band.values[j, :first[j]]).any() and not np.isfinite(band.values[j, last[j]:]).any()
    # the band's growth per step against the largest SoC move of any candidate decision, from any SoC
    # (without a start's or a shift's pulse: the controller widens the band by those, reach_lead)
    sim = Simulator(hybrid, eudc, dataclasses.replace(settings, transitions="free"))
    first, last = reach_band(tables.battery, dt, len(grid), 3, grid, ds, (0.6, 0))
    per_step = (last[2] - first[2] - 2) / 4  # levels per step: the band's half width after two steps, over two
    largest = 0.0
    for t in range(0, sim.req.n_steps, 3):
        for soc in (grid[0], 0.6, grid[-1]):
            *_, soc_next, ok = feasible_candidates(sim, sim.view(t, soc, 0), 41)
            if ok.any():
                largest = max(largest, float(np.abs(soc_next[ok] - soc).max()) / ds)
    assert 0.5 * per_step < largest <= per_step + 1e-6, (largest, per_step)


def test_the_candidate_table_holds_each_steps_candidates_and_their_costs(hybrid):
    """The strategies read a step's candidates from a table built once for the cycle: it must be
    the per-step candidates, in their order, with the CO2 rate and battery power of the models."""
    from workbench.control.simulator import Simulator

    from workbench import DriveCycle

    win = Simulator(hybrid, DriveCycle.load("WLTC_3b")).windows
    table = win.candidate_table(25)
    for t in range(0, win.n_steps, 5):
        cols, modes, te = win.candidates(t, 25)
        c2, m2, te2, co2, p_b = table.at(t)
        assert np.array_equal(cols, c2) and np.array_equal(modes, m2) and np.array_equal(te, te2)
        assert np.array_equal(co2, win.co2_rate_g_per_s(t, cols, modes, te))
        assert np.array_equal(p_b, win.battery_power_w(t, cols, modes, te))
    assert table.offsets[-1] == table.column.size and (np.diff(table.offsets) > 0).all()
    # the simulator reads a commanded candidate's numbers back; anything else is computed
    t = 400
    cols, modes, te, co2, p_b = table.at(t)
    k = len(cols) // 2
    assert win.tabulated(t, cols[k], modes[k], te[k]) == (p_b[k], co2[k])
    assert win.tabulated(t, cols[k], modes[k], te[k] + 1e-3) is None


def test_the_default_replanning_interval_costs_little_against_replanning_every_step(hybrid, eudc, eudc_price):
    """Re-planning every fifth of the horizon (the default) against every step (the MPC textbook):
    within 0.05 g/km on the EUDC at 20 s and at 60 s."""
    for h in (20.0, 60.0):
        default = Predictive(horizon_s=h, price_g_per_soc=eudc_price)
        assert default.replan_every_s == h / 5
        every = Predictive(horizon_s=h, replan_every_s=0.5, price_g_per_soc=eudc_price)
        a, b = (_corrected(simulate(hybrid, eudc, st, **QUIET_FREE), eudc_price) for st in (default, every))
        assert abs(a - b) < 0.05, (h, a, b)
        assert every.plans > 4 * default.plans


def test_a_horizon_in_metres_reaches_that_distance_of_road_and_looks_past_a_stop(hybrid, nedc, eudc, eudc_price):
    """horizon_m: every plan reaches the first sample where the predicted road has covered the
    distance; at a stop it reaches past the stop; a distance beyond the cycle is the whole cycle;
    more road ahead never costs CO2."""
    from workbench.control.simulator import Simulator

    sim = Simulator(hybrid, nedc)
    st = Predictive(horizon_m=400.0, price_g_per_soc=1000.0)
    st.reset(sim)
    d = st.predicted_m
    stopped = np.flatnonzero(st.predicted_speed[:-1] == 0)
    for start in list(range(0, st.n - 1, 97)) + list(stopped[::40]):
        end = st._horizon_end(start)
        assert end == st.n or (d[end] - d[start] >= 400.0 - 1e-6 and d[end - 1] - d[start] < 400.0), start
    ends = np.array([st._horizon_end(s) for s in stopped])
    assert ((ends > stopped + 1) | (ends == st.n)).all()  # from a stop the plan reaches past it (or to the end)
    assert (st.predicted_speed[ends[ends < st.n]] > 0).all()
    with pytest.raises(InputError, match="not both"):
        Predictive(horizon_s=20.0, horizon_m=400.0)
    whole = simulate(hybrid, eudc, Predictive(horizon_s=1e9, price_g_per_soc=eudc_price), **QUIET)
    beyond = simulate(hybrid, eudc, Predictive(horizon_m=1e6, price_g_per_soc=eudc_price), **QUIET)
    np.testing.assert_array_equal(whole.soc, beyond.soc)
    j = [_corrected(simulate(hybrid, eudc, Predictive(horizon_m=m, price_g_per_soc=eudc_price), **QUIET), eudc_price)
         for m in (0.0, 200.0, 1000.0)]
    assert j[1] < j[0] - 0.2 and j[2] <= j[1] + 0.02, j


@pytest.mark.parametrize("horizon_s, preview, limited", [(20.0, "perfect", False), (0.0, "perfect", False),
                                                        (10.0, "noisy", False), (1e9, "smoothed", False),
                                                        (20.0, "perfect", True), (0.0, "perfect", True)])
def test_the_compiled_decision_is_the_python_decision_step_for_step(hybrid, eudc, eudc_price, horizon_s, preview, limited):
    """The controller decides with kernels.best_candidate (a plan's row, the price line, the end
    window); feasible_candidates and CostToGo.at in Python are the reference: same decisions, also
    where the pack's power limits and SoC-dependent current limits bind (``limited``)."""
    import dataclasses

    vehicle = hybrid
    if limited:
        bat = hybrid.battery
        curve = np.where(np.asarray(bat.soc) <= 0.6, 15.0, 100.0)  # 15 A at or below SoC 0.6, in both directions
        vehicle = dataclasses.replace(hybrid, battery=dataclasses.replace(
            bat, max_charge_power_w=6000.0, max_discharge_power_w=5000.0, charge_current_curve_a=curve,
            discharge_current_curve_a=curve))
    runs = []
    for reference in (False, True):
        st = Predictive(horizon_s=horizon_s, preview=preview, noise_mps=2.0, price_g_per_soc=eudc_price)
        st.reference_decisions = reference
        runs.append(simulate(vehicle, eudc, st, **QUIET))
    if limited:  # the limits bind (the free controller breaks them), and the limited one keeps them
        free = simulate(hybrid, eudc, Predictive(horizon_s=horizon_s, price_g_per_soc=eudc_price), **QUIET)
        low = free.soc[:-1] <= 0.6
        assert (np.abs(free.battery_current_a[low]) > 15.0 + 1e-6).any() and (free.battery_power_w > 6000.0).any()
        assert (free.battery_power_w < -5000.0).any()
        r = runs[0]
        assert (np.abs(r.battery_current_a[r.soc[:-1] <= 0.6]) <= 15.0 + 1e-6).all()
        assert (r.battery_power_w <= 6000.0 + 1e-3).all() and (r.battery_power_w >= -5000.0 - 1e-3).all()
    fast, slow = runs
    np.testing.assert_array_equal(fast.gear, slow.gear)
    np.testing.assert_array_equal(fast.motor_torque_nm, slow.motor_torque_nm)
    np.testing.assert_array_equal(fast.soc, slow.soc)


def test_a_boundary_point_of_infinite_value_gives_inf_not_nan_in_both_interpolations():
    """In the cell the boundary line cuts, V is linear from the boundary point to the node above;
    a boundary point that cannot reach the end either (value inf) must give inf: the kernel's
    decision skips NaN while the Python argmin would pick it."""
    from workbench.solvers import kernels
    from workbench.solvers.mixed import CostToGo

    row = np.array([np.inf, np.inf, 5.0, 4.0])
    boundary = kernels.Boundary(np.array([0.515]), np.array([np.inf]), np.array([0]))
    ahead = CostToGo(row[None, :], boundary, 0.5, 0.01, *([None] * 7), 0, 0)
    for s in (0.517, 0.5199):
        assert kernels._grid_value(row, 0.5, 0.01, s, 0.515, np.inf) == np.inf
        assert ahead.at(0, [s])[0] == np.inf
    assert ahead.at(0, [0.52])[0] == 5.0 and ahead.at(0, [0.51])[0] == np.inf
