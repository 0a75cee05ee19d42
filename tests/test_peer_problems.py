"""Issue 27: the defects met when posing the DPM and DynaProg HEV examples with the workbench's
keys (``maps/README.md``, "Posing a problem as DPM or DynaProg do"), each with the physics that
decides it. The peers' motor maps are shipped in ``maps/examples/`` (DPM's PM25, DynaProg's AC75)."""

from pathlib import Path

import numpy as np
import pytest

from workbench import DriveCycle, InputError, optimize
from workbench.models.components import Motor, bilinear
from workbench.models.design import variant
from workbench.models.tables import read_grid
from workbench.shipped import MAPS_DIR
from conftest import method_names

EXAMPLES = MAPS_DIR / "examples"
RPM = 2 * np.pi / 60


def _finer(axis, k: int) -> np.ndarray:
    """The axis with k - 1 points added evenly in every interval."""
    return np.unique(np.concatenate([np.linspace(a, b, k + 1) for a, b in zip(axis[:-1], axis[1:])]))


def resampled_efficiency_map(source: Path, target: Path, k: int) -> Path:
    """The efficiency map ``source`` on a grid k times finer in both axes, its efficiency
    interpolated bilinearly (the map as DPM and DynaProg read it), written to ``target``."""
    g = read_grid(source, "speed_rpm", "torque_nm")
    speeds, torques = _finer(g.row_values, k), _finer(g.column_values, k)
    s, t = np.meshgrid(speeds, torques, indexing="ij")
    eta = bilinear(g.row_values, g.column_values, g.values, s, t)
    lines = [f"# u_meas_v: {g.metadata['u_meas_v']}", "# values: efficiency",
             "speed_rpm\\torque_nm," + ",".join(f"{x:.12g}" for x in torques)]
    lines += [f"{w:.12g}," + ",".join(f"{x:.12g}" for x in row) for w, row in zip(speeds, eta)]
    target.write_text("\n".join(lines) + "\n")
    return target


# --- 3. a limit and the map point it lies on, up to round-off ------------------------------------------------------
@pytest.mark.parametrize("rule", ["zero", "nearest"])
def test_a_valid_efficiency_map_resampled_finer_is_not_refused_for_the_round_off_of_its_torque_limit(tmp_path, rule):
    """DPM's motor map resampled x8 and x16: the generating limit interpolated from the limit curve
    and the map point it lies on differ by a few 1e-15 N m; that is one point, not a torque step
    at which the current 'stays' (it was refused: "torque -87.5 -> -87.5 N m: current stays")."""
    limits = EXAMPLES / "motor_pm25_dpm_limits.csv"
    for k in (2, 4, 8, 16):
        path = resampled_efficiency_map(EXAMPLES / "motor_pm25_dpm_efficiency.csv", tmp_path / f"x{k}.csv", k)
        motor = Motor.from_files(path, limits, no_load_losses=rule)
        # the inverse is exact at the limits and inside, at every map speed below the top speed
        for w in motor.speed_radps[(motor.speed_radps > 0) & (motor.speed_radps <= motor.max_speed_radps)][::7]:
            lo, hi = float(motor.min_torque_nm(w)), float(motor.max_torque_nm(w))
            t = np.array([lo, 0.5 * (lo + hi), hi])
            back = motor.torque_from_current_nm(np.full(3, w), motor.current_a_at(np.full(3, w), t))
            assert back == pytest.approx(t, abs=1e-9)


# --- 6. the grid method's resolution study names its torque points -------------------------------------------------
def test_the_grid_methods_resolution_study_stores_and_prints_the_torque_points_it_halves(tmp_path, capsys):
    """The grid method's error estimate halves the motor-torque points with the levels
    (GridSolver.coarser: 21 -> 11 -> 6); the study rows and the printed study say so, the level
    methods' rows have no torque points."""
    from workbench.cli import main

    part = DriveCycle.load("NEDC").slice(0, 195)
    grid = optimize("hybrid_wagon_cng", part, method="grid", soc_levels=100, torque_points=21, with_reference=False)
    assert [row["torque_points"] for row in grid.resolution_study] == [21, 11, 6]
    assert [row["soc_levels"] for row in grid.resolution_study] == [100, 50, 25]
    mixed = optimize("hybrid_wagon_cng", part, with_reference=False)
    assert all("torque_points" not in row for row in mixed.resolution_study)
    path = tmp_path / "ece.csv"
    part.to_dataframe()[["time_s", "speed_mps"]].to_csv(path, index=False)
    assert main(["optimize", "--cycle", str(path), "--method", "grid", "--levels", "100", "--torque-points", "21",
                 "--no-paper-grid", "--quiet"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if "resolution study" in x)
    assert "100 levels x 21 torque points" in line and "50 levels x 11 torque points" in line and "25 levels x 6 torque points" in line


# --- 1. a standing start under the forward kinematics ---------------------------------------------------------------
def test_a_step_from_rest_under_forward_kinematics_moves_at_its_mean_speed_and_pays_the_launch(hybrid):
    """The forward kinematics take a step at its start speed; a step from rest (0 -> 2 m/s) would
    be a torque at 0 rpm, which takes no mechanical power. It moves (its mean speed is positive),
    so it is taken at v1 / 2: the accelerating force times that speed over the step is the
    launch's kinetic energy m v1^2 / 2 exactly (DPM and DynaProg give it no force at all)."""
    from workbench import required_torques

    c = DriveCycle(np.arange(5.0), np.array([0.0, 2.0, 4.0, 4.0, 0.0]), name="launch")
    fwd = required_torques(hybrid, c, 1.0, "forward")
    assert fwd.speed_mps[0] == pytest.approx(1.0) and np.allclose(fwd.speed_mps[1:], [2.0, 4.0, 4.0])
    work_j = hybrid.mass_kg * fwd.acceleration_mps2[0] * fwd.speed_mps[0] * 1.0
    assert work_j == pytest.approx(0.5 * hybrid.mass_kg * 2.0 ** 2)
    assert np.all(fwd.speed_radps[0] > 0) and np.all(fwd.torque_nm[0] > 0)  # the machines turn and drive


@pytest.mark.parametrize("method", method_names())
def test_zero_no_load_losses_solve_a_standing_start_under_forward_kinematics(hybrid, method):
    """[motor] no_load_losses = 'zero' (no current at 0 rpm) with the forward kinematics was
    refused on any cycle with a standing start ("step 20 ... starts from rest"); the step from rest
    now turns the motor at its mean speed, where the map has current, and every launch is driven."""
    v = variant(hybrid, {"motor.map": str(MAPS_DIR / "motor_pm49_efficiency.csv"), "motor.no_load_losses": "zero"})
    part = DriveCycle.load("NEDC").part(0, 250)
    r = optimize(v, part, step_s=1.0, kinematics="forward", method=method, error_estimate=False, with_reference=False)
    speed = np.asarray(part.speed_mps)
    launches = np.nonzero((speed[:-1] == 0) & (speed[1:] > 0))[0]
    assert launches.size >= 2
    assert np.all(r.gear[launches] > 0) and np.all(r.gearbox_speed_radps[launches] > 0)
    assert r.co2_g > 0 and np.isfinite(r.co2_g)


# --- 4. a gearbox efficiency map over input torque, below the spin loss ---------------------------------------------
def _spin_loss_gearbox(tmp_path, signed: bool = False) -> Path:
    """A gearbox map over input torque from a loss model: a spin loss of 1-2 N m (rising with
    speed) and 3 % of the torque, eta = (T - spin - 0.03 T) / T, at least 0.05. Below the spin
    loss eta rises steeply with T: the fixed point T <- tau_out / (i eta(T)) diverges there."""
    speeds = [0, 1000, 2000, 3000, 4000, 5000, 6000, 7000, 12000]
    torques = [0, 1, 2, 3, 5, 10, 20, 50, 100, 200, 400]
    if signed:
        torques = [-t for t in torques[:0:-1]] + torques

    def eta(s, t):
        spin = 1.0 + s / 6000
        return 0.05 if t == 0 else max((abs(t) - spin - 0.03 * abs(t)) / abs(t), 0.05)

    rows = ["# values: efficiency", "speed_rpm\\torque_nm," + ",".join(f"{t:g}" for t in torques)]
    rows += [f"{s:g}," + ",".join(f"{eta(s, t):.9g}" for t in torques) for s in speeds]
    path = tmp_path / ("spin_signed.csv" if signed else "spin.csv")
    path.write_text("\n".join(rows) + "\n")
    return path


def _with_gearbox_map(tmp_path, gearbox: Path, extra: str = ""):
    import re

    from workbench import Vehicle

    text = Path(Vehicle.load().path).read_text()
    text = re.sub(r"(?m)^efficiency = 0\.92.*\n", f'efficiency_map = "{gearbox}"\n{extra}', text)
    path = tmp_path / f"{gearbox.stem}.toml"
    path.write_text(text.replace('"engine_cng', f'"{MAPS_DIR}/engine_cng').replace('"motor_pm49', f'"{MAPS_DIR}/motor_pm49')
                    .replace('"battery_nimh6', f'"{MAPS_DIR}/battery_nimh6'))
    return Vehicle.load(path)


def _eq_2_3_residual(vehicle, req):
    """|tau_in eta i - tau_wh| (traction) and |tau_in i - tau_wh eta| (braking) over |tau_wh| at
    every moving step and gear a machine can turn, from the required torques' own tau_in."""
    i_n = vehicle.gear_ratios[None, :]
    w_in = (req.speed_mps / vehicle.wheel_radius_m)[:, None] * i_n
    alpha_in = i_n * (req.acceleration_mps2 / vehicle.wheel_radius_m)[:, None]
    tau_in = req.decoupled_torque_nm - vehicle.decoupled_inertia_kg_m2 * alpha_in
    tau_wh = np.broadcast_to(req.wheel_torque_nm[:, None], tau_in.shape)
    eta = vehicle.efficiency_map(w_in, tau_in)
    res = np.where(tau_wh >= 0, tau_in * eta * i_n - tau_wh, tau_in * i_n - tau_wh * eta)
    top = max(vehicle.engine.max_speed_radps, vehicle.motor.max_speed_radps / vehicle.motor_ratio)
    relevant = ~req.standstill[:, None] & (w_in <= top) & (np.abs(tau_wh) > 1e-6)
    return np.abs(res[relevant]) / np.abs(tau_wh[relevant])


@pytest.mark.parametrize("signed", [False, True])
def test_eq_2_3_holds_on_every_step_and_gear_with_a_gearbox_map_below_its_spin_loss(tmp_path, signed):
    """The input torque on a map over input torque is solved piece by piece of the map (exact);
    the fixed-point iteration it replaces left 166 of 5361 UDDS step x gear points more than
    0.1 % off, up to 94 %, with no warning."""
    from workbench import required_torques

    v = _with_gearbox_map(tmp_path, _spin_loss_gearbox(tmp_path, signed))
    req = required_torques(v, DriveCycle.load("UDDS"), 1.0)
    assert _eq_2_3_residual(v, req).max() < 1e-9
    # below the spin loss at the input, nearly all the traction torque goes into it
    small = (req.wheel_torque_nm > 0) & (req.wheel_torque_nm / v.gear_ratios[0] < 0.5) & ~req.standstill
    assert small.any()


def test_where_the_gearbox_map_has_several_input_torques_the_result_says_which_was_taken(tmp_path):
    """Braking on this map: tau_in = tau_wh eta(tau_in) / i has a second, spurious root near
    eta(0) |tau_wh| / i where eta rises steeply; the largest received torque is taken (the branch
    that tends to |tau_wh| / i minus the losses), and the result's notes say how often."""
    from workbench import required_torques

    v = _with_gearbox_map(tmp_path, _spin_loss_gearbox(tmp_path))
    req = required_torques(v, DriveCycle.load("UDDS"), 1.0)
    note = next(n for n in req.notes if "more than one input torque" in n)
    assert "braking the largest received torque" in note
    strong = (req.wheel_torque_nm < -200) & ~req.standstill  # far above the spin loss: the physical branch
    i_n = v.gear_ratios[None, :]
    alpha_in = i_n * (req.acceleration_mps2 / v.wheel_radius_m)[:, None]
    tau_in = (req.decoupled_torque_nm - v.decoupled_inertia_kg_m2 * alpha_in)[strong, 4]
    lossless = (req.wheel_torque_nm[:, None] / i_n)[strong, 4]
    assert np.all(tau_in / lossless > 0.9)  # not the spurious root near 0.05 of it


# --- 5. an efficiency map read as DPM and DynaProg read it ----------------------------------------------------------
def _native_power_w(path: Path, w, t):
    """P_el of the efficiency map interpolated bilinearly in efficiency: P / eta motoring, P eta
    generating (DynaProg's hev.m, DPM's hev.m)."""
    g = read_grid(path, "speed_rpm", "torque_nm")
    eta = bilinear(g.row_values * RPM, g.column_values, g.values, w, t)
    p = w * t
    return np.where(p > 0, p / eta, p * eta)


@pytest.mark.parametrize("name", ["motor_ac75", "motor_pm25_dpm"])
def test_map_interpolation_efficiency_keeps_the_peers_reading_of_their_efficiency_maps(name):
    """DynaProg's (AC75) and DPM's (PM25) motor maps: read bilinearly in the current derived on
    their own grid (the default) the electrical power differs from their own reading (bilinear in
    efficiency) by up to 24-40 % of the mechanical power (mean 2-3 %); with map_interpolation =
    'efficiency' the resampled map is within the 1 % it states."""
    eff, limits = EXAMPLES / f"{name}_efficiency.csv", EXAMPLES / f"{name}_limits.csv"
    native = Motor.from_files(eff, limits, no_load_losses="zero", interpolation="efficiency")
    default = Motor.from_files(eff, limits, no_load_losses="zero")
    assert "resampled on load" in native.interpolation_note and "at most 0.7" in native.interpolation_note
    rng = np.random.default_rng(27)
    w = rng.uniform(0.0, native.max_speed_radps, 4000)
    t = rng.uniform(native.published_min_torque_nm(w), native.max_torque_nm(w))
    floor_w = 0.01 * native.max_power_w
    expected = _native_power_w(eff, w, t)

    def error(motor):
        return np.abs(motor.electric_power_w(w, t) - expected) / np.maximum(np.abs(w * t), floor_w)

    assert error(native).max() < 0.01
    assert error(default).max() > 0.2 and error(default).mean() > 0.01


def test_the_efficiency_reading_is_named_in_the_results_assumptions_and_needs_the_peers_no_load_rule(hybrid):
    base = {"motor.map": str(EXAMPLES / "motor_ac75_efficiency.csv"), "motor.limits": str(EXAMPLES / "motor_ac75_limits.csv")}
    v = variant(hybrid, {**base, "motor.no_load_losses": "zero", "motor.map_interpolation": "efficiency"})
    r = optimize(v, DriveCycle.load("NEDC").part(0, 200), error_estimate=False, with_reference=False)
    assert any("map_interpolation = 'efficiency'" in a and "resampled on load" in a for a in r.assumptions)
    with pytest.raises(InputError, match=r"map_interpolation: 'efficiency' reads the map as DPM and DynaProg do.*"
                                         r"needs \[motor\] no_load_losses = 'zero'"):
        variant(hybrid, {**base, "motor.map_interpolation": "efficiency"})
    with pytest.raises(InputError, match=r"'current_a': \[motor\] map_interpolation = 'efficiency' applies to an efficiency map"):
        variant(hybrid, {"motor.map_interpolation": "efficiency"})
    with pytest.raises(InputError, match=r"map_interpolation"):
        variant(hybrid, {**base, "motor.map_interpolation": "spline"})


# --- 2. the exact method's whole levels and a fixed current ---------------------------------------------------------
DP_KW = dict(cycle="UDDS", step_s=1.0, kinematics="forward", soc_min=0.4, soc_max=0.7, soc_initial=0.6,
             final_soc=(0.599, 0.601), with_reference=False, transitions="free")  # DynaProg's model: starts and shifts free


def test_the_exact_method_names_the_level_rounding_of_a_fixed_current_where_the_power_train_can_take_the_step():
    """DynaProg's example at 3000 levels (9 A a level): creeping at 0.1 km/h the engine cannot run
    (below its first map speed) and electric driving draws 2.32-4.74 A with the auxiliaries, no
    whole level. The diagnosis said "no gear and mode can take this step at any SoC ... the
    battery allows no current limit"; it now names the level rounding with the numbers, and the
    mixed method solves the problem."""
    from workbench import InfeasibleError, Vehicle

    v = Vehicle.load(EXAMPLES / "dynaprog_hev.toml")
    with pytest.raises(InfeasibleError, match=r"step 1100 .*: the power train can take this step .*whole SoC levels of "
                                              r"9\.00 A .*electric in gear 1: -4\.7\d to -2\.3\d A.*Use method 'mixed'"):
        optimize(v, method="exact", soc_levels=3000, error_estimate=False, **DP_KW)
    mixed = optimize(v, error_estimate=False, **DP_KW)
    assert 0.599 - 1e-9 <= mixed.soc[-1] <= 0.601 + 1e-9 and mixed.counts["soc_replay_max_deviation"] < 1e-5


def test_the_exact_method_refuses_a_path_whose_rounded_auxiliary_current_moves_its_soc_naming_the_currents():
    """The worked example with 700 W of auxiliaries: where the machines are off the battery feeds
    2.28 A, 1.057 levels of 2.16 A; the level table takes it as one level, and the path's SoC
    drifts off the battery's. That was a replay error after the solve; it is refused with the
    numbers (no whole level balances the energy there), and the mixed method takes the
    auxiliaries' current exactly at every standstill step."""
    from workbench import Vehicle

    v = variant(Vehicle.load(EXAMPLES / "saturn_p2.toml"), {"battery.auxiliary_power_w": 700.0})
    kw = {**DP_KW, "final_soc": (0.595, 0.605)}
    with pytest.raises(InputError, match=r"method 'exact': the 700 W of auxiliaries draw 2\.28 A from the battery where "
                                         r"the machines are off, 1\.05\d of a SoC level per step \(2\.16 A.*nothing draws or "
                                         r"gives the difference\. Use method 'mixed'"):
        optimize(v, method="exact", soc_levels=3000, error_estimate=False, **kw)
    mixed = optimize(v, error_estimate=False, **kw)
    still = mixed.gear == 0
    soc = mixed.soc[:-1][still]
    bat = v.battery
    expected = bat.current_from_power_a(soc, np.full(soc.shape, -700.0))
    off = mixed.operation[still] == 0  # standstill, both machines off
    assert off.sum() > 100 and np.allclose(mixed.battery_current_a[still][off], expected[off], rtol=1e-9, atol=1e-9)


# --- the examples -----------------------------------------------------------------------------------------------------
def test_dynaprogs_example_loads_and_solves_inside_its_final_window_with_its_figure():
    from workbench import Vehicle

    v = Vehicle.load(EXAMPLES / "dynaprog_hev.toml")
    assert v.engine.max_power_w == pytest.approx(41.0e3, rel=0.01) and v.motor_ratio == 1.74
    assert v.battery.capacity_as == pytest.approx(25 * 3600) and v.auxiliary_power_w == 700.0
    # ADVISOR's MC_AC75 is a 75 kW motor up to 10000 rpm (its speed axis once read as rad/s made it 713 kW)
    assert v.motor.max_power_w == pytest.approx(75e3, rel=0.01) and v.motor.limit_speed_radps[-1] * 60 / (2 * np.pi) == pytest.approx(1e4)
    r = optimize(v, **DP_KW)
    assert r.co2_g_per_km == pytest.approx(99.12, abs=0.01)
    # the one-sided bar covers the refined grid's 98.96 (maps/examples/README.md) and is not vacuous
    assert r.co2_g_per_km - r.error_estimate_g_per_km <= 98.96 < r.co2_g_per_km and r.error_estimate_g_per_km < 2.0
    assert 0.599 - 1e-9 <= r.soc[-1] <= 0.601 + 1e-9
    assert any("map_interpolation = 'efficiency'" in a for a in r.assumptions)


def test_a_linear_gearbox_extrapolation_that_gives_no_input_torque_is_refused_naming_the_step(tmp_path):
    """Continued linearly beyond 20 N m, this map's efficiency falls so fast that T eta(T) never
    exceeds 10 N m: a demand above that has no input torque (the fixed point returned a number)."""
    from workbench import required_torques

    path = tmp_path / "falling.csv"
    path.write_text("# values: efficiency\nspeed_rpm\\torque_nm,0,10,20\n" +
                    "\n".join(f"{s},0.9,0.9,0.5" for s in (0, 3000, 12000)) + "\n")
    v = _with_gearbox_map(tmp_path, path, 'map_extrapolation = "linear"\n')
    with pytest.raises(InputError, match=r"falling.csv: UDDS, step \d+ \(t = \d+ s\), gear \d: no input torque gives the "
                                         r"[\d.]+ N m .*linear extrapolation stays below it"):
        required_torques(v, DriveCycle.load("UDDS"), 1.0)
