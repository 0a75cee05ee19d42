"""Issue 10, the map rules: what a map gives beyond its edges (``map_extrapolation``,
``table_extrapolation``), an efficiency-map motor's losses where the map has none
(``no_load_losses``) and the dragged engine's fuel cut-off (``fuel_cut_off``)."""

from pathlib import Path

import numpy as np
import pytest

from workbench import DriveCycle, InputError, Vehicle, optimize, required_torques
from workbench.models.components import Battery, bilinear, cover_grid
from workbench.models.conventional import conventional_co2
from workbench.models.design import variant
from workbench.shipped import MAPS_DIR
from conftest import every_method

RPM = 2 * np.pi / 60


def _grid_file(source: Path, target: Path, keep_columns) -> Path:
    """The grid file ``source`` with the value columns ``keep_columns`` makes (a function of the
    row's values, the header's torque axis included -> the values to write; ``header`` tells
    which)."""
    out = []
    for line in source.read_text().splitlines():
        if line.startswith("#") or not line.strip():
            out.append(line)
            continue
        cells = line.split(",")
        head, values = cells[0], cells[1:]
        out.append(",".join([head] + keep_columns(values, not head[:1].isdigit())))
    target.write_text("\n".join(out) + "\n")
    return target


def test_cover_grid_refuses_under_error_and_extends_by_the_edge_or_the_edge_cell_otherwise():
    rows, cols = np.array([1.0, 2.0]), np.array([10.0, 20.0, 30.0])
    z = np.array([[1.0, 2.0, 4.0], [3.0, 4.0, 6.0]])
    need = ((0.0, 2.0, "r"), (0.0, 30.0, "c"))
    with pytest.raises(InputError, match=r"torque axis: covers 10 to 30 N m, but the power train needs 0 N m \(c\): extend"):
        cover_grid("m.csv", rows, np.array(cols), z, (1.0, 2.0, "r"), (0.0, 30.0, "c"), "error", "[x] k",
                   ("speed", 1.0, "rpm"), ("torque", 1.0, "N m"))
    r, c, v, added = cover_grid("m.csv", rows, cols, z, *need, "linear", "[x] k", ("speed", 1.0, "rpm"), ("torque", 1.0, "N m"))
    assert list(r) == [0.0, 1.0, 2.0] and list(c) == [0.0, 10.0, 20.0, 30.0] and len(added) == 2
    # the edge cell's plane continued: z = 2 r + (t - 10) / 10 - 1 near the corner (1, 10)
    assert v[0, 0] == pytest.approx(bilinear(rows, cols, z, 0.0, 0.0, "linear")) == pytest.approx(-2.0)
    assert v[1:, 1:] == pytest.approx(z)  # the map's own points untouched
    _, _, v, _ = cover_grid("m.csv", rows, cols, z, *need, "clamp", "[x] k", ("speed", 1.0, "rpm"), ("torque", 1.0, "N m"))
    assert v[0, 0] == z[0, 0] and v[0, 1:] == pytest.approx(z[0]) and v[1:, 0] == pytest.approx(z[:, 0])


# --- the engine map below its first column ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def engine_maps(tmp_path_factory):
    """The shipped CO2 map with its 0 N m column made the linear continuation of the next two
    (``full``), and the same map without that column (``cut``): ``linear`` extrapolation of the
    cut map must give the full one back."""
    d = tmp_path_factory.mktemp("engine")
    src = MAPS_DIR / "engine_cng_1600_co2.csv"

    axis = []

    def continued(values, header):
        if header:  # the torque axis stays
            axis[:] = [float(x) for x in values]
            return values
        (t1, t2), (v1, v2) = axis[1:3], (float(values[1]), float(values[2]))
        return [f"{v1 - (t1 - axis[0]) * (v2 - v1) / (t2 - t1):.12g}"] + values[1:]

    full = _grid_file(src, d / "full.csv", continued)
    cut = _grid_file(full, d / "cut.csv", lambda values, header: values[1:])
    return full, cut


def test_an_engine_map_that_starts_above_0_nm_is_refused_by_default_naming_the_rule(hybrid, engine_maps):
    full, cut = engine_maps
    with pytest.raises(InputError, match=r"cut.csv: torque axis: covers 13.1368 to .* N m, but the power train needs 0 N m "
                                         r"\(from 0 N m to the full-load torque .*\): extend the map, or set \[engine\] "
                                         r"map_extrapolation = 'clamp' or 'linear'"):
        variant(hybrid, {"engine.map": str(cut)})
    with pytest.raises(InputError, match=r"\[engine\] map_extrapolation: 'linaer' is not one of \['error', 'clamp', 'linear'\]; "
                                         r"did you mean 'linear'"):
        variant(hybrid, {"engine.map": str(cut), "engine.map_extrapolation": "linaer"})


def test_linear_extrapolation_of_an_engine_map_gives_the_map_it_was_cut_from_and_its_optimum(hybrid, engine_maps):
    full, cut = engine_maps
    a = variant(hybrid, {"engine.map": str(full)})
    b = variant(hybrid, {"engine.map": str(cut), "engine.map_extrapolation": "linear"})
    assert np.array_equal(a.engine.torque_nm, b.engine.torque_nm)
    assert np.allclose(a.engine.co2_g_per_s, b.engine.co2_g_per_s, rtol=1e-7)
    assert b.engine.extrapolated == ("torque 0 N m (linear)",) and a.engine.extrapolated == ()
    cycle = DriveCycle.load("NEDC").part(0, 200)
    ra = optimize(a, cycle, error_estimate=False, with_reference=False)
    rb = optimize(b, cycle, error_estimate=False, with_reference=False)
    assert rb.co2_g == pytest.approx(ra.co2_g, rel=1e-6)
    assert ra.engine_on.any()


def test_clamp_holds_the_first_column_down_to_0_nm(hybrid, engine_maps):
    _, cut = engine_maps
    c = variant(hybrid, {"engine.map": str(cut), "engine.map_extrapolation": "clamp"}).engine
    w = np.array([1000.0, 2000.0, 4000.0]) * RPM
    assert np.allclose(c.co2_rate_g_per_s(w, 0.0), c.co2_rate_g_per_s(w, 13.1368))
    assert np.allclose(c.co2_rate_g_per_s(w, 5.0), c.co2_rate_g_per_s(w, 13.1368))


def test_a_linear_extrapolation_that_gives_negative_co2_is_refused(hybrid, tmp_path):
    src = MAPS_DIR / "engine_cng_1600_co2.csv"

    def steep(values, header):  # first kept column small, the next large: the line through them is < 0 at 0 N m
        if header:
            return values[1:]
        return [f"{0.01:g}", f"{float(values[2]) * 3:.6g}"] + values[3:]

    path = _grid_file(src, tmp_path / "steep.csv", steep)
    with pytest.raises(InputError, match=r"steep.csv: speed \d+ rpm, torque 0 N m: negative CO2 flow .* \(linear extrapolation"):
        variant(hybrid, {"engine.map": str(path), "engine.map_extrapolation": "linear"})


# --- the motor map ----------------------------------------------------------------------------------------------------
def test_a_motor_map_short_of_its_speeds_follows_its_rule(hybrid, tmp_path):
    text = (MAPS_DIR / "motor_pm49_current.csv").read_text().splitlines()
    data = [k for k, line in enumerate(text) if line[:1].isdigit()]
    path = tmp_path / "motor.csv"
    path.write_text("\n".join(text[: data[0]] + text[data[1]:]) + "\n")  # without the 0 rpm row
    with pytest.raises(InputError, match=r"motor.csv: speed axis: covers \d+ to 8500 rpm, but the power train needs 0 rpm"):
        variant(hybrid, {"motor.map": str(path)})
    top = tmp_path / "top.csv"
    top.write_text("\n".join(text[: data[-1]]) + "\n")  # without the 8500 rpm row
    lin = variant(hybrid, {"motor.map": str(top), "motor.map_extrapolation": "linear"}).motor
    assert lin.extrapolated == ("speed 8500 rpm (linear)",)
    s1, s2 = (float(text[data[k]].split(",")[0]) * RPM for k in (-3, -2))
    t = np.array([-40.0, 20.0, 50.0])
    i1, i2 = lin.current_a_at(np.full(3, s1), t), lin.current_a_at(np.full(3, s2), t)
    assert np.allclose(lin.current_a_at(np.full(3, 8500 * RPM), t), i2 + (8500 * RPM - s2) * (i2 - i1) / (s2 - s1))
    assert np.allclose(lin.current_a_at(np.full(3, 8500 * RPM), t), hybrid.motor.current_a_at(np.full(3, 8500 * RPM), t),
                       rtol=0.05, atol=1.0)  # near the measured row it replaces


def test_zero_no_load_losses_draw_no_current_where_the_efficiency_map_has_no_losses(hybrid):
    eff = MAPS_DIR / "motor_pm49_efficiency.csv"
    nearest = variant(hybrid, {"motor.map": str(eff)}).motor
    zero = variant(hybrid, {"motor.map": str(eff), "motor.no_load_losses": "zero"}).motor
    j0 = int(np.nonzero(zero.torque_nm == 0)[0][0])
    assert np.all(zero.current_a[:, j0] == 0) and np.all(zero.current_a[0] == 0)
    assert np.all(nearest.current_a[1:, j0] > 0) and np.all(nearest.current_a[0, :j0] > 0)  # the rule's invented losses
    inside = np.ones(zero.current_a.shape, bool)
    inside[:, j0] = inside[0] = False
    assert np.allclose(zero.current_a[inside], nearest.current_a[inside])  # the same where the map has them
    # fewer losses cannot cost CO2 (within the two error estimates)
    r_near, r_zero = optimize(variant(hybrid, {"motor.map": str(eff)}), "NEDC"), optimize(
        variant(hybrid, {"motor.map": str(eff), "motor.no_load_losses": "zero"}), "NEDC")
    assert r_zero.co2_g_per_km <= r_near.co2_g_per_km + r_near.error_estimate_g_per_km + r_zero.error_estimate_g_per_km
    with pytest.raises(InputError, match=r"'current_a': \[motor\] no_load_losses = 'zero' applies to an efficiency map"):
        variant(hybrid, {"motor.no_load_losses": "zero"})


# --- the battery table ------------------------------------------------------------------------------------------------
def test_a_battery_table_is_extended_to_soc_0_and_1_by_its_rule(tmp_path):
    src = (MAPS_DIR / "battery_nimh6_module.csv").read_text().splitlines()
    lines = [ln for ln in src if not ln[:2] in ("0,", "1,")]  # without SoC 0 and 1
    path = tmp_path / "battery.csv"
    path.write_text("\n".join(lines) + "\n")
    kept = Battery.from_file(path)
    assert kept.soc[0] == pytest.approx(0.1) and kept.soc[-1] == pytest.approx(0.9)
    lin = Battery.from_file(path, extrapolation="linear")
    assert lin.soc[0] == 0 and lin.soc[-1] == 1
    assert lin.u_internal(0.0) == pytest.approx(7.4047 - (7.5106 - 7.4047))  # the first segment continued
    assert lin.u_internal(1.0) == pytest.approx(7.9143 + (7.9143 - 7.8078))
    clamp = Battery.from_file(path, extrapolation="clamp")
    assert clamp.u_internal(0.0) == pytest.approx(7.4047) and clamp.resistance(1.0, True) == pytest.approx(0.0204)
    with pytest.raises(InputError, match="table_extrapolation"):
        Battery.from_file(path, extrapolation="nearest")


def test_the_default_table_rule_refuses_a_soc_window_beyond_the_table(hybrid, tmp_path):
    src = (MAPS_DIR / "battery_nimh6_module.csv").read_text().splitlines()
    path = tmp_path / "battery.csv"
    path.write_text("\n".join(ln for ln in src if not ln.startswith(("0,", "0.1,", "0.2,", "1,"))) + "\n")  # 0.3 .. 0.9
    short = variant(hybrid, {"battery.file": str(path)})
    with pytest.raises(InputError, match=r"covers SoC 0.3-0.9, not the SoC window"):
        optimize(short, "NEDC", soc_min=0.2, error_estimate=False, with_reference=False)
    extended = variant(hybrid, {"battery.file": str(path), "battery.table_extrapolation": "clamp"})
    r = optimize(extended, DriveCycle.load("NEDC").part(0, 200), soc_min=0.2, error_estimate=False, with_reference=False)
    assert r.soc.min() >= 0.2 - 1e-9


# --- the gearbox maps -------------------------------------------------------------------------------------------------
def _gearbox_map(path: Path, speeds, torques, value) -> str:
    rows = ["# values: efficiency", "speed_rpm\\torque_nm," + ",".join(f"{t:g}" for t in torques)]
    rows += [f"{s:g}," + ",".join(f"{value(s, t):.9g}" for t in torques) for s in speeds]
    path.write_text("\n".join(rows) + "\n")
    return path.name


def _with_gearbox(tmp_path, name: str, rule: str | None, braking_rule: str | None = None) -> Vehicle:
    import re

    text = Path(Vehicle.load().path).read_text()
    extra = (f'\nmap_extrapolation = "{rule}"' if rule else "") + (f'\nbraking_rule = "{braking_rule}"' if braking_rule else "")
    text = re.sub(r"(?m)^efficiency = 0\.92.*\n", f'efficiency_map = "{name}"{extra}\n', text)
    path = tmp_path / f"gearbox_{rule}_{braking_rule}.toml"
    path.write_text(text)
    return Vehicle.load(path)


def test_a_gearbox_map_short_of_the_speeds_driven_follows_its_rule(tmp_path):
    name = _gearbox_map(tmp_path / "short.csv", [0, 2000], [0, 100, 300], lambda s, t: 0.92)
    c = DriveCycle.load("NEDC")
    for rule in ("error", None):  # 'error' is the default, as for every other map
        with pytest.raises(InputError, match=r"short.csv: NEDC, step \d+ \(t = [\d.]+ s\), gear \d: \d+ rpm, [\d.]+ N m is "
                                             r"beyond the map \(0 to 2000 rpm, 0 to 300 N m\); \d+ such points"):
            required_torques(_with_gearbox(tmp_path, name, rule), c, 0.5)
    constant = required_torques(_with_gearbox(tmp_path, name, "clamp"), c, 0.5).torque_nm
    assert np.allclose(constant, required_torques(_with_gearbox(tmp_path, name, "linear"), c, 0.5).torque_nm, rtol=1e-12)
    base = required_torques(Vehicle.load(), c, 0.5).torque_nm  # efficiency 0.92: a constant map extends to itself
    assert np.allclose(constant, base, rtol=1e-12)
    rising = _gearbox_map(tmp_path / "rising.csv", [0, 2000], [0, 100, 300], lambda s, t: 0.90 + 0.04 * s / 2000)
    with pytest.raises(InputError, match=r"linear extrapolation gives the efficiency 1.0\d+ at"):
        required_torques(_with_gearbox(tmp_path, rising, "linear"), c, 0.5)


# --- the dragged engine's fuel cut-off --------------------------------------------------------------------------------
def _dragged(vehicle):
    return variant(vehicle, {"engine.fuel_cut_off": "drag_torque"}).engine


@pytest.mark.parametrize("name", ["conventional_wagon_gasoline", "hybrid_wagon_cng"])
def test_the_dragged_engines_fuel_continues_the_maps_low_load_line_without_a_kink_at_0_nm(name):
    # issue 26: the straight line from the 0 N m flow to zero at -T_drag left the map's own slope
    # by 0.41-1.81 times at 0 N m. Now the slope left of 0 N m is the map's right of it: one-sided
    # differences over h = 1e-3 N m differ by the parabola's curvature, |a| h / s = h |T_drag - T0|
    # / T_drag^2 <= 5e-5 on these maps (the map's side is exactly linear in its first cell), so
    # 1e-4; the map itself changes its slope by more than that at its first interior column.
    engine = _dragged(Vehicle.load(name))
    w = np.linspace(engine.idle_speed_radps, engine.max_speed_radps, 301)
    h = 1e-3
    m0 = engine.co2_rate_g_per_s(w, 0.0)
    right = (engine.co2_rate_g_per_s(w, h) - m0) / h
    left = (m0 - engine.co2_rate_g_per_s(w, -h)) / h
    jump = np.abs(left / right - 1)
    assert jump.max() < 1e-4
    t1, t2 = engine.torque_nm[1], engine.torque_nm[2]
    own = np.abs((engine.co2_rate_g_per_s(w, t2) - engine.co2_rate_g_per_s(w, t1)) / (t2 - t1) / right - 1)
    assert own.max() > 1e-2 > jump.max()  # the map's own kinks between its cells are larger
    assert np.all(engine.co2_rate_g_per_s(w, 0.0) == Vehicle.load(name).engine.co2_rate_g_per_s(w, 0.0))


@pytest.mark.parametrize("name", ["conventional_wagon_gasoline", "hybrid_wagon_cng"])
def test_the_dragged_engine_burns_nothing_at_its_drag_torque_and_less_the_more_it_is_dragged(name):
    engine = _dragged(Vehicle.load(name))
    w = np.linspace(engine.idle_speed_radps, engine.max_speed_radps, 301)
    drag = engine.drag_nm(w)
    assert np.all(drag > 0)
    assert np.all(engine.co2_rate_g_per_s(w, -drag) == 0) and np.all(engine.co2_rate_g_per_s(w, -2 * drag) == 0)
    assert np.all(engine.co2_rate_g_per_s(w, -0.999 * drag) > 0)
    torque = np.linspace(-1.0, 0.0, 201)[None, :] * drag[:, None]
    flow = engine.co2_rate_g_per_s(np.broadcast_to(w[:, None], torque.shape), torque)
    assert np.all(np.diff(flow, axis=1) > 0)  # monotone: dragging harder never costs fuel
    assert np.all(Vehicle.load(name).engine.co2_rate_g_per_s(w, -0.5 * drag) == 0)  # the default cuts at 0 N m


def test_the_dragged_engines_flow_is_the_willans_parabola_of_the_public_map_at_1000_rpm(conventional):
    # maps/engine_gasoline_1600_co2.csv (ADVISOR FC_SI95 at 1.6 l) at 1000 rpm: 0.496429 g/s at
    # 0 N m, 0.73813 g/s at 13.1368 N m; maps/engine_gasoline_1600_full_load.csv: drag 14.8969 N m.
    # The map's own line reaches zero at -27.0 N m, beyond the drag torque: its losses T0 = 27.0 N m
    # fall to the drag torque quadratically, m(T) = m0 + s T + (s D - m0) (T / D)^2.
    m0, s, d = 0.496429, (0.73813 - 0.496429) / 13.1368, 14.8969
    assert m0 / s == pytest.approx(26.98, abs=0.01)
    engine = _dragged(conventional)
    w = 1000 * RPM
    for t in (-0.25 * d, -0.5 * d, -0.75 * d):
        assert engine.co2_rate_g_per_s(w, t) == pytest.approx(m0 + s * t + (s * d - m0) * (t / d) ** 2, rel=1e-12)
    assert engine.co2_rate_g_per_s(w, -0.5 * d) == pytest.approx(0.75 * m0 - s * d / 4, rel=1e-12)  # 0.30380 g/s
    assert engine.co2_rate_g_per_s(w, -0.5 * d) == pytest.approx(0.30380, abs=1e-5)  # the straight line gave 0.24821


def test_with_fuel_cut_off_at_the_drag_torque_a_gentle_coast_is_fuelled_along_the_willans_parabola(conventional):
    # a gentle deceleration in 4th gear (-0.2 m/s^2 from 72 km/h): the road load leaves the engine
    # less to absorb than its drag. The NEDC's decelerations in its own gears are all steeper.
    drag = _dragged(conventional)
    coast = DriveCycle(np.arange(21.0), np.linspace(20.0, 16.0, 21), gear=np.full(21, 4), name="coast")
    base = conventional_co2(conventional, coast, 1.0, "prescribed")
    dragged = conventional_co2(variant(conventional, {"engine.fuel_cut_off": "drag_torque"}), coast, 1.0, "prescribed")
    t, s = dragged["engine_torque_nm"], dragged["engine_speed_radps"]
    assert base["co2_g"] == 0 and base["fuel_cut"].all()
    assert np.all((t < 0) & (t > -drag.drag_nm(s))) and dragged["engine_burning"].all()
    assert dragged["co2_g"] == pytest.approx(np.sum(drag.dragged_co2_g_per_s(s, t)))
    assert 0 < dragged["co2_g"] < np.sum(drag.co2_rate_g_per_s(s, 0.0))
    nedc = DriveCycle.load("NEDC")
    assert conventional_co2(variant(conventional, {"engine.fuel_cut_off": "drag_torque"}), nedc, 0.5, "prescribed")[
        "co2_g"] == pytest.approx(conventional_co2(conventional, nedc, 0.5, "prescribed")["co2_g"], rel=1e-12)


@pytest.mark.parametrize("cycle, g_per_km", [("UDDS", 132.490), ("WLTC_3b", 136.223)])
def test_the_conventional_car_dragged_to_its_drag_torque_burns_the_measured_figures(conventional, cycle, g_per_km):
    # best gear per step, 0.5 s: 130.231 (UDDS) and 134.470 (WLTC 3b) g/km with the fuel cut at
    # 0 N m; the straight line gave 132.267 and 136.071 (maps/README.md, fuel_cut_off)
    r = conventional_co2(variant(conventional, {"engine.fuel_cut_off": "drag_torque"}), DriveCycle.load(cycle), 0.5, "best")
    assert r["co2_g_per_km"] == pytest.approx(g_per_km, abs=5e-4)


def test_the_hybrid_never_drags_its_engine_so_the_fuel_cut_off_rule_leaves_its_optimum(hybrid, nedc_result):
    r = optimize(variant(hybrid, {"engine.fuel_cut_off": "drag_torque"}), "NEDC", with_reference=False)
    assert r.co2_g_per_km == pytest.approx(nedc_result.co2_g_per_km, rel=1e-12)
    assert (r.engine_torque_nm[r.engine_on] >= 0).all()


def test_a_drag_torque_rule_without_a_drag_column_is_refused(hybrid, tmp_path):
    src = (MAPS_DIR / "engine_cng_1600_full_load.csv").read_text().splitlines()
    out = [ln if ln.startswith("#") else ",".join(ln.split(",")[:2]) for ln in src]
    path = tmp_path / "full_load.csv"
    path.write_text("\n".join(out) + "\n")
    with pytest.raises(InputError, match=r"\[engine\] fuel_cut_off: 'drag_torque', but .*full_load.csv gives no drag torque"):
        variant(hybrid, {"engine.full_load": str(path), "engine.fuel_cut_off": "drag_torque"})


# --- SoC-dependent battery current limits -------------------------------------------------------------------------------
def _battery_with_limits(tmp_path, discharge, charge) -> Path:
    """The shipped module table with current-limit columns (of one string) given as functions of SoC."""
    out = []
    for line in (MAPS_DIR / "battery_nimh6_module.csv").read_text().splitlines():
        if line.startswith("#"):
            out.append(line)
        elif line.startswith("soc"):
            out.append(line + ",max_discharge_current_a,max_charge_current_a")
        else:
            soc = float(line.split(",")[0])
            out.append(f"{line},{discharge(soc):g},{charge(soc):g}")
    path = tmp_path / "limited_battery.csv"
    path.write_text("\n".join(out) + "\n")
    return path


def _low_soc_limit(soc):  # 10 A up to SoC 0.5, 100 A from 0.6 (the table's points are 0.1 apart)
    return 10.0 if soc <= 0.5 else 100.0


def _limits_kept(r, battery) -> np.ndarray:
    i, soc = r.battery_current_a, r.soc[:-1]
    return (i <= battery.max_charge_current_at(soc) + 1e-6) & (-i <= battery.max_discharge_current_at(soc) + 1e-6)


@pytest.mark.parametrize("method, extra", every_method(exact={"soc_levels": 1000}, grid={"soc_levels": 200}))
def test_soc_dependent_current_limits_hold_at_the_soc_of_every_step_in_every_method(hybrid, tmp_path, method, extra):
    path = _battery_with_limits(tmp_path, _low_soc_limit, _low_soc_limit)
    v = variant(hybrid, {"battery.file": str(path)})
    assert v.battery.soc_dependent_limits
    assert v.battery.max_discharge_current_at(0.45) == pytest.approx(10.0) and v.battery.max_charge_current_at(0.55) == pytest.approx(55.0)
    assert v.battery.max_discharge_current_at(0.7) == 100.0  # the file's constant (100 A) caps the column
    # the limits at the SoC each step starts from: with free transitions (a start's pulse moves the SoC
    # its current flows from; tests/test_transitions.py)
    kw = dict(soc_initial=0.5, soc_min=0.4, soc_max=0.8, error_estimate=False, with_reference=False, transitions="free",
              **extra)
    free = optimize(hybrid, "NEDC", method=method, **kw)
    assert not _limits_kept(free, v.battery).all()  # the rule binds: the free optimum breaks it
    r = optimize(v, "NEDC", method=method, **kw)
    assert _limits_kept(r, v.battery).all()
    assert r.co2_g_per_km > free.co2_g_per_km


def test_a_constant_limit_column_equals_the_constant_key(hybrid, tmp_path, nedc_result):
    """20 A binds on the NEDC (the optimum draws up to 28 A): given as a column (the constants
    lifted out of the way) or as the constant keys, the same optimum, and not the free one."""
    path = _battery_with_limits(tmp_path, lambda soc: 20.0, lambda soc: 20.0)
    column = variant(hybrid, {"battery.file": str(path), "battery.max_discharge_current_a": 1e6,
                              "battery.max_charge_current_a": 1e6})
    keys = variant(hybrid, {"battery.max_discharge_current_a": 20.0, "battery.max_charge_current_a": 20.0})
    a, b = optimize(column, "NEDC", with_reference=False), optimize(keys, "NEDC", with_reference=False)
    assert a.co2_g_per_km == pytest.approx(b.co2_g_per_km, rel=1e-12)
    assert a.co2_g_per_km > nedc_result.co2_g_per_km + nedc_result.error_estimate_g_per_km
    assert np.abs(a.battery_current_a).max() <= 20.0 + 1e-6 < np.abs(nedc_result.battery_current_a).max()


def _mid_soc_limit(soc):  # 10 A up to SoC 0.6, 100 A from 0.7: 10-19 A where ECMS and the rules keep the SoC
    return 10.0 if soc <= 0.6 else 100.0


def test_the_causal_strategies_keep_soc_dependent_limits(hybrid, tmp_path):
    from workbench.control import ECMS, RuleBased, simulate

    path = _battery_with_limits(tmp_path, _mid_soc_limit, _mid_soc_limit)
    v = variant(hybrid, {"battery.file": str(path)})
    from workbench import Settings

    paper = Settings(transitions="free")  # the limits at the SoC each step starts from (no start's pulse first)
    for strategy in (ECMS(), RuleBased()):
        free = simulate(hybrid, "NEDC", strategy, paper, with_reference=False)
        assert not _limits_kept(free, v.battery).all(), strategy  # the limit binds where they drive
        r = simulate(v, "NEDC", strategy, paper, with_reference=False)
        assert _limits_kept(r, v.battery).all(), strategy


def test_a_non_positive_limit_in_the_table_is_named(tmp_path):
    path = _battery_with_limits(tmp_path, lambda soc: 0.0 if soc == 0.3 else 50.0, lambda soc: 50.0)
    with pytest.raises(InputError, match=r"column 'max_discharge_current_a', SoC 0.3: 0 must be positive"):
        Battery.from_file(path)
    strings = Battery.from_file(_battery_with_limits(tmp_path, lambda soc: 40.0, lambda soc: 30.0), strings_in_parallel=2)
    assert strings.max_discharge_current_at(0.5) == 80.0 and strings.max_charge_current_at(0.5) == 60.0  # per string
    assert strings.scaled(1.5).max_charge_current_at(0.2) == pytest.approx(90.0)


@pytest.mark.parametrize("rule", ["clamp", "linear"])
def test_a_motor_map_extended_into_free_energy_is_refused(hybrid, tmp_path, rule):
    """The shipped current map without its 0 rpm row: held (clamp) or continued (linear) down to
    standstill it would return more electrical power than the mechanical power it takes in."""
    text = (MAPS_DIR / "motor_pm49_current.csv").read_text().splitlines()
    data = [k for k, line in enumerate(text) if line[:1].isdigit()]
    path = tmp_path / "motor.csv"
    path.write_text("\n".join(text[: data[0]] + text[data[1]:]) + "\n")
    with pytest.raises(InputError, match=rf"speed 0 rpm, torque -?[\d.]+ N m: the motor would give [\d.e+]+ W more than it "
                                         rf"takes in .*\(the {rule} extrapolation beyond the map"):
        variant(hybrid, {"motor.map": str(path), "motor.map_extrapolation": rule})


def test_the_gearbox_check_skips_braking_points_when_braking_is_lossless(tmp_path):
    """A signed map down to -1 N m only: braking beyond it is refused under 'error' while the
    braking losses read the map, and ignored when braking is lossless (no efficiency is read)."""
    name = _gearbox_map(tmp_path / "signed.csv", [0, 9000], [-1, 0, 100, 400], lambda s, t: 0.92)
    c = DriveCycle.load("NEDC")
    with pytest.raises(InputError, match=r"signed.csv: NEDC, step \d+ .* is beyond the map"):
        required_torques(_with_gearbox(tmp_path, name, "error"), c, 0.5)
    lossless = required_torques(_with_gearbox(tmp_path, name, "error", "lossless"), c, 0.5)
    plain = required_torques(_with_gearbox(tmp_path, name, None, "lossless"), c, 0.5)
    assert np.allclose(lossless.torque_nm, plain.torque_nm, rtol=1e-12)


def test_a_measured_motor_map_that_gives_free_energy_is_refused_as_data(hybrid, tmp_path):
    """Half the motoring current in one row (still rising with torque): less electrical than
    mechanical power, an error in the data itself, not of an extrapolation."""
    lines = (MAPS_DIR / "motor_pm49_current.csv").read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith("3000,"))
    cells = lines[k].split(",")
    lines[k] = ",".join([cells[0]] + [f"{float(c) * (0.5 if float(c) > 0 else 1.0):.6g}" for c in cells[1:]])
    path = tmp_path / "motor.csv"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"motor.csv: speed 3000 rpm, torque [\d.]+ N m: the motor would give [\d.e+]+ W more "
                                         r"than it takes in \(electrical [\d.e+]+ W against mechanical [\d.e+]+ W\)$"):
        variant(hybrid, {"motor.map": str(path)})


def _steep_limit(soc):  # 3 A up to SoC 0.5, 12 A at 0.6, 40 A from 0.7: 7.5-26 A over the window 0.55-0.65
    return 3.0 if soc <= 0.5 + 1e-9 else (12.0 if soc <= 0.6 + 1e-9 else 40.0)


def _steeply_limited(hybrid, tmp_path):
    """Discharge limited at low SoC, charge at high SoC (12 A each at 0.6): both bind on the ECE."""
    return variant(hybrid, {"battery.file": str(_battery_with_limits(tmp_path, _steep_limit, lambda soc: _steep_limit(1.2 - soc)))})


def test_mixed_grid_and_exact_agree_within_their_error_estimates_under_soc_dependent_limits_that_bind_hard(hybrid, tmp_path):
    """Issue 26: each result J with its one-sided estimate e puts the converged optimum in
    [J - e, J], so every method's interval must meet every other's. The ECE from SoC 0.60 to at
    least 0.61 under limits of 7.5-26 A that the free optimum breaks: before, the mixed method's
    boundary line skipped the window ends beyond the limits (and its blocks took the least limit
    over their levels), 87.65 +- 0.35 g/km above the grid's feasible 87.19."""
    v = _steeply_limited(hybrid, tmp_path)
    ece = DriveCycle.load("NEDC").slice(0, 195)
    kw = dict(final_soc=0.61, with_reference=False, transitions="free")  # the exact method's model
    free = optimize(hybrid, ece, method="mixed", soc_levels=4320, error_estimate=False, **kw)
    assert not _limits_kept(free, v.battery).all()  # the limits bind
    results = {m: optimize(v, ece, method=m, **kw, **extra)
               for m, extra in (("mixed", {"soc_levels": 4320}), ("grid", {"soc_levels": 1000, "torque_points": 101}),
                                ("exact", {"soc_levels": 4320}))}
    for m, r in results.items():
        assert _limits_kept(r, v.battery).all(), m
        assert r.error_estimate_g_per_km is not None, m
    lowest = {m: r.co2_g_per_km - r.error_estimate_g_per_km for m, r in results.items()}
    for m, r in results.items():
        for other, lo in lowest.items():
            assert lo <= r.co2_g_per_km + 1e-9, (other, lo, m, r.co2_g_per_km)


def test_the_mixed_method_keeps_every_levels_own_limit_so_coarse_voltage_blocks_leave_the_limits_alone(hybrid, tmp_path):
    """A voltage block of the level methods used the least limit over its levels: with one block
    over SoC 0.55-0.65 the mixed method kept 7.5 A everywhere against the 7.5-26 A the pack allows
    (75.67 against 74.63 g/km at 4320 levels on the ECE, a bias no level refinement removes). Each
    level now keeps its own limits; the block gives U_i and R_i only (0.01 g/km here)."""
    v = _steeply_limited(hybrid, tmp_path)
    ece = DriveCycle.load("NEDC").slice(0, 195)
    kw = dict(soc_levels=4320, error_estimate=False, with_reference=False)
    fine, one = optimize(v, ece, **kw), optimize(v, ece, voltage_blocks=1, **kw)
    assert one.counts["voltage_blocks"] == 1 and fine.counts["voltage_blocks"] == 10
    assert _limits_kept(one, v.battery).all()
    assert one.co2_g_per_km == pytest.approx(fine.co2_g_per_km, abs=0.02)
