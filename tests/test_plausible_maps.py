"""Physically impossible maps are refused on load, named for what they are (issue 25, point 4).

Each case is a careless user's file that gave a confident number before (exit 0): an engine map in
kg/s (0.08 g/km, "hybrid saves 99.9 %"), divided by 3.6 (22.31) or by 10 (8.03), a map whose CO2
falls as the torque rises (16.11); or an error that blamed the wrong thing: a capacity in mAh ("soc
levels: 539208 levels"), a 1e-13 ohm battery ("refine the SoC levels"), an inverter efficiency of
1e-6 ("the motor and the battery can exchange 2 A"), an engine minimum speed of 19999 rpm (a step
"the battery allows 100 A")."""

import re

import numpy as np
import pytest

from workbench import DriveCycle, Vehicle, optimize
from workbench.cli import main as cli_main
from workbench.errors import InputError
from workbench.models.components import MAX_BRAKE_EFFICIENCY, check_engine
from workbench.shipped import MAPS_DIR

SHIPPED = (MAPS_DIR / "hybrid_wagon_cng.toml").read_text()


def _absolute(text: str) -> str:
    return re.sub(r'^(map|full_load|limits|file) = "([^"]+)"', lambda m: f'{m[1]} = "{MAPS_DIR / m[2]}"', text, flags=re.M)


def _grid_values(edit):
    """An edit of every value cell of a grid file (not the axes)."""
    def apply(text):
        out = []
        for line in text.splitlines():
            if line[:1].isdigit():
                cells = line.split(",")
                out.append(",".join([cells[0]] + edit(cells[1:])))
            else:
                out.append(line)
        return "\n".join(out) + "\n"
    return apply


def _table_column(column, edit):
    def apply(text):
        out, header = [], None
        for line in text.splitlines():
            if line.startswith("#") or not line.strip():
                out.append(line)
                continue
            cells = line.split(",")
            if header is None:
                header = cells
            else:
                k = header.index(column)
                cells[k] = repr(edit(float(cells[k])))
            out.append(",".join(cells))
        return "\n".join(out) + "\n"
    return apply


def _car(tmp_path, toml_edit=lambda t: t, **file_edits):
    text = _absolute(SHIPPED)
    for name, edit in file_edits.items():
        name = name.replace("__", ".")
        (tmp_path / name).write_text(edit((MAPS_DIR / name).read_text()))
        text = text.replace(f'"{MAPS_DIR / name}"', f'"{tmp_path / name}"')
    path = tmp_path / "my_car.toml"
    path.write_text(toml_edit(text))
    return path


def _scaled(factor):
    return _grid_values(lambda cells: [repr(float(c) * factor) for c in cells])


ENGINE = "engine_cng_1600_co2__csv"
CASES = [
    # (id, edits, the file the message names, the place, a regex of the reason)
    ("CO2 in kg/s (0.08 g/km before)", {ENGINE: _scaled(1e-3)}, "engine_cng_1600_co2.csv",
     r"speed \d+ rpm, torque [\d.]+ N m", r"imply a brake efficiency of 342 .*no engine exceeds 0.5.*about 977 times too "
                                          r"small for the power: a map in kg/s"),
    ("CO2 divided by 3.6 (22.31 g/km before)", {ENGINE: _scaled(1 / 3.6)}, "engine_cng_1600_co2.csv",
     r"speed \d+ rpm, torque [\d.]+ N m", r"brake efficiency of 1.23 .*kg/h and g/s differ by 3.6"),
    ("CO2 divided by 10 (8.03 g/km before)", {ENGINE: _scaled(0.1)}, "engine_cng_1600_co2.csv",
     r"speed \d+ rpm, torque [\d.]+ N m", r"brake efficiency of 3.42 "),
    ("CO2 in g/h", {ENGINE: _scaled(3600.0)}, "engine_cng_1600_co2.csv", r"speed \d+ rpm, torque [\d.]+ N m",
     r"CO2 flow [\d.]+ g/s is beyond 1000 g/s"),
    ("CO2 three times too large", {ENGINE: _scaled(3.0)}, "engine_cng_1600_co2.csv", r"speed \d+ rpm, torque [\d.]+ N m",
     r"the map's best point has a brake efficiency of 0.114.*about 3.07 times too large"),
    ("CO2 falling as the torque rises (16.11 g/km before)", {ENGINE: _grid_values(lambda cells: cells[::-1])},
     "engine_cng_1600_co2.csv", r"speed 500 rpm, torque 0 -> 13.1368 N m",
     r"the CO2 flow falls from 1.458 to 1.325 g/s while the torque rises: more work from less fuel"),
    ("a capacity in mAh", {"battery_nimh6_module__csv": lambda t: t.replace("# capacity_ah: 6.0", "# capacity_ah: 6000")},
     "battery_nimh6_module.csv", r"metadata 'capacity_ah'", r"6000 Ah a cell .*milliampere-hours\? \(6000 mAh is 6 Ah\)"),
    ("a 1e-13 ohm battery", {"battery_nimh6_module__csv": _table_column("r_discharge_ohm", lambda r: 1e-13)},
     "battery_nimh6_module.csv", r"column 'r_discharge_ohm', SoC 0", r"1.67e-14 Ohm a cell .*a resistance in another unit"),
    ("a resistance in milliohms", {"battery_nimh6_module__csv": _table_column("r_charge_ohm", lambda r: r * 1000)},
     "battery_nimh6_module.csv", r"column 'r_charge_ohm', SoC 0", r"3.92 Ohm a cell .*milliohms\?"),
    ("a module voltage in kV", {"battery_nimh6_module__csv": _table_column("u_internal_v", lambda u: u / 1000)},
     "battery_nimh6_module.csv", r"column 'u_internal_v', SoC 0", r"0.007237 V for 6 cell\(s\) in series is 0.00121 V a cell"),
    ("a module whose cells are not declared", {"battery_nimh6_module__csv": lambda t: t.replace("# cells_in_series: 6\n", "")},
     "battery_nimh6_module.csv", "header", r"missing metadata line '# cells_in_series: <n>'"),
    ("a fuel map without its CO2 per MJ (failed in compare after 203 s)",
     {"engine_cng_1600_fuel__csv": lambda t: re.sub(r"# (co2_g_per_mj|fuel_lhv_mj_per_kg): .*\n", "", t)},
     "engine_cng_1600_fuel.csv", "header", r"missing metadata line '# co2_g_per_mj: <value>'.*add '# fuel_lhv_mj_per_kg"),
    ("a CO2 map without its CO2 per MJ", {ENGINE: lambda t: t.replace("# co2_g_per_mj: 56.0\n", "")},
     "engine_cng_1600_co2.csv", "header", r"missing metadata line '# co2_g_per_mj: <value>'"),
]


def _fuel_map_toml(text):
    return text.replace(f'"{MAPS_DIR / "engine_cng_1600_co2.csv"}"', '"engine_cng_1600_fuel.csv"').replace(
        "[engine]\n", "[engine]\nco2_g_per_g_fuel = 2.688\n")


@pytest.mark.parametrize("edits,name,place,reason", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_an_impossible_map_exits_2_on_load_naming_the_file_the_point_and_the_likely_cause(tmp_path, capsys, edits, name,
                                                                                         place, reason):
    toml_edit = _fuel_map_toml if "engine_cng_1600_fuel__csv" in edits else (lambda t: t)
    vehicle = _car(tmp_path, toml_edit, **edits)
    if "engine_cng_1600_fuel__csv" in edits:  # beside the vehicle file, where it names the fuel map
        assert (tmp_path / "engine_cng_1600_fuel.csv").exists()
    out = tmp_path / "result.json"
    code = cli_main(["optimize", "--vehicle", str(vehicle), "--json", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert re.search(re.escape(name) + ": " + place + ": .*" + reason, err), err
    assert not out.exists()


def test_the_shipped_engines_imply_the_brake_efficiency_of_a_1990s_si_engine():
    for vehicle in ("hybrid_wagon_cng", "conventional_wagon_gasoline", MAPS_DIR / "examples" / "saturn_p2.toml"):
        e = Vehicle.load(vehicle).engine
        w, t = np.meshgrid(e.speed_radps, e.torque_nm, indexing="ij")
        eta = np.where(w * t > 0, w * t / (e.co2_g_per_s / e.co2_g_per_mj * 1e6), np.nan)
        assert 0.30 < np.nanmax(eta) < 0.36 <= MAX_BRAKE_EFFICIENCY  # FC_SI95's best point, 0.342
        assert np.all(np.diff(e.co2_g_per_s, axis=1) >= 0)


def test_an_engine_built_in_python_meets_the_same_rules(hybrid):
    import dataclasses

    e = hybrid.engine
    check_engine(e, "engine")
    with pytest.raises(InputError, match=r"mine: speed \d+ rpm, torque [\d.]+ N m: .*brake efficiency of 3.42"):
        check_engine(dataclasses.replace(e, co2_g_per_s=e.co2_g_per_s / 10), "mine")
    with pytest.raises(InputError, match=r"mine: co2_g_per_mj: None: .*ECMS needs the fuel's CO2 per energy"):
        check_engine(dataclasses.replace(e, co2_g_per_mj=None), "mine")


# --- the keys that were blamed on the wrong thing ----------------------------------------------------------
KEY_CASES = [
    ("an inverter efficiency of 1e-6", lambda t: t.replace("\npower_scale = 1.0", "\npower_scale = 1.0\ninverter_efficiency = 1e-6"),
     r"\[motor\] inverter_efficiency: 1e-06 is not in \[0.5, 1\] \[-\]: an inverter passes 0.9-0.99 of the power"),
    ("an engine minimum speed of 19999 rpm", lambda t: t.replace("[engine]\n", "[engine]\nmin_speed_rpm = 19999\n").replace(
        "standstill_charging = true", "standstill_charging = false"),
     r"\[engine\] min_speed_rpm: 19999 rpm is at or above the engine's maximum speed 6000 rpm .*could never run coupled"),
    ("a standstill charging speed beyond the engine's", lambda t: t.replace("standstill_charging_speed_rpm = 2500.0",
                                                                            "standstill_charging_speed_rpm = 9000.0"),
     r"\[hybrid\] standstill_charging_speed_rpm: 9000 rpm is beyond the engine's maximum speed 6000 rpm"),
]


@pytest.mark.parametrize("edit,reason", [c[1:] for c in KEY_CASES], ids=[c[0] for c in KEY_CASES])
def test_a_key_of_an_impossible_size_is_named_for_what_it_is(tmp_path, capsys, edit, reason):
    vehicle = _car(tmp_path, edit)
    assert cli_main(["optimize", "--vehicle", str(vehicle)]) == 2
    err = capsys.readouterr().err.strip()
    assert re.search(r"my_car\.toml: " + reason, err), err


# --- every extrapolation used is named in the result's assumptions ------------------------------------------
def _gearbox(tmp_path, rule):
    grid = tmp_path / "gearbox.csv"  # the speed axis in rad/s, labelled rpm: it ends at 628 "rpm"
    speeds = np.array([0.0, 100.0, 300.0, 628.0])
    grid.write_text("# values: efficiency\nspeed_rpm\\torque_nm,0,100,300\n"
                    + "\n".join(f"{s:g},0.9,0.92,0.93" for s in speeds) + "\n")
    text = _absolute(SHIPPED).replace("efficiency = 0.92 ", f'efficiency_map = "{grid}"\n'
                                      + (f'map_extrapolation = "{rule}"\n' if rule else "") + "# ")
    path = tmp_path / f"gearbox_{rule}.toml"
    path.write_text(text)
    return path


def test_a_gearbox_map_with_its_speeds_in_rad_per_s_is_refused_by_default_and_a_clamp_is_named_in_the_result(tmp_path):
    with pytest.raises(InputError, match=r"gearbox.csv: NEDC\[780-1000\], step \d+ .*gear \d: \d+ rpm, [\d.]+ N m is beyond the map "
                                         r"\(0 to 628 rpm, 0 to 300 N m\)"):
        optimize(Vehicle.load(_gearbox(tmp_path, None)), _short_cycle(), error_estimate=False)
    r = optimize(Vehicle.load(_gearbox(tmp_path, "clamp")), _short_cycle(), error_estimate=False)
    named = [a for a in r.assumptions if "gearbox efficiency map gearbox.csv" in a]
    assert len(named) == 1 and re.search(r"extended by the rule 'clamp' .* at \d+ of \d+ operating points \(up to \d+ rpm", named[0])
    plain = optimize(Vehicle.load(), _short_cycle(), error_estimate=False)
    assert not [a for a in plain.assumptions if a.startswith("Data:")]


def test_an_engine_map_extended_on_load_is_named_in_the_result(tmp_path):
    text = (MAPS_DIR / "engine_cng_1600_co2.csv").read_text()
    lines = text.splitlines()
    cut = [ln for ln in lines if not ln.startswith("5000,") and not ln.startswith("5500,") and not ln.startswith("6000,")]
    path = _car(tmp_path, lambda t: t.replace("[engine]\n", '[engine]\nmap_extrapolation = "linear"\n'),
                **{ENGINE: lambda _: "\n".join(cut) + "\n"})
    r = optimize(Vehicle.load(path), _short_cycle(), error_estimate=False)
    assert any(a.startswith("Data: the engine map (engine_cng_1600) extended beyond its own points: speed 6000 rpm (linear)")
               for a in r.assumptions), r.assumptions


def _short_cycle():
    return DriveCycle.load("NEDC").slice(780, 1000)


# --- motor and gearbox efficiencies: checked as before -----------------------------------------------------
def test_a_motor_or_gearbox_efficiency_above_one_is_refused_naming_the_point(tmp_path):
    motor = tmp_path / "motor_pm49_efficiency.csv"
    text = (MAPS_DIR / "motor_pm49_efficiency.csv").read_text().splitlines()
    k = next(i for i, line in enumerate(text) if line.startswith("3000,"))
    cells = text[k].split(",")
    cells[3] = "1.05"
    text[k] = ",".join(cells)
    motor.write_text("\n".join(text) + "\n")
    path = _car(tmp_path, lambda t: t.replace(f'"{MAPS_DIR / "motor_pm49_current.csv"}"', f'"{motor}"'))
    with pytest.raises(InputError, match=r"motor_pm49_efficiency.csv: speed 3000 rpm, torque -?[\d.]+ N m: efficiency 1.05 is "
                                         r"not in \(0, 1\]"):
        Vehicle.load(path)
    gearbox = tmp_path / "gearbox.csv"
    gearbox.write_text("# values: efficiency\nspeed_rpm\\torque_nm,0,300\n0,0.9,0.9\n7000,0.9,1.01\n")
    path = _car(tmp_path, lambda t: t.replace("efficiency = 0.92 ", f'efficiency_map = "{gearbox}"\n# '))
    with pytest.raises(InputError, match=r"gearbox.csv: speed 7000 rpm, torque 300 N m: efficiency 1.01 is not in \(0, 1\]"):
        Vehicle.load(path)


# --- real measured maps: noise at low load, and rectangles filled above the full-load curve --------------
def _cell(speed_rpm: str, column: int, value: float):
    """An edit of one cell of the engine map (column 1 is the first torque, 0 N m)."""
    def apply(text):
        out = []
        for line in text.splitlines():
            if line.startswith(speed_rpm + ","):
                cells = line.split(",")
                cells[column] = repr(value)
                line = ",".join(cells)
            out.append(line)
        return "\n".join(out) + "\n"
    return apply


def test_a_measured_map_with_a_dip_of_noise_at_low_load_is_accepted_and_the_dip_is_named_in_the_result(tmp_path):
    # 1500 rpm: 0.5466 g/s at 0 N m, 0.8447 at 13.1 N m; the second measured 2 % below the first
    # (0.011 g/s, 0.28 % of the row's 3.8 g/s range): refused before as "more work from less fuel"
    path = _car(tmp_path, **{ENGINE: _cell("1500", 2, 0.546588 * 0.98)})
    r = optimize(Vehicle.load(path), _short_cycle(), error_estimate=False, with_reference=False)
    named = [a for a in r.assumptions if "falling slightly as the torque rises" in a]
    assert len(named) == 1 and re.search(r"at 1 point\(s\), taken as measurement noise \(at most 0.0109 g/s, 0.28 % of its "
                                         r"speed's range, at 1500 rpm and 13.1 N m\)", named[0]), named
    plain = optimize(Vehicle.load(), _short_cycle(), error_estimate=False, with_reference=False)
    assert not [a for a in plain.assumptions if "falling slightly" in a]


def test_a_dip_deeper_than_noise_is_refused_naming_the_higher_flow_at_the_lower_torque(tmp_path):
    # 0.1 g/s below the 0 N m point: 2.6 % of the 1500 rpm row's range
    path = _car(tmp_path, **{ENGINE: _cell("1500", 2, 0.546588 - 0.1)})
    with pytest.raises(InputError, match=r"engine_cng_1600_co2.csv: speed 1500 rpm, torque 0 -> 13.1368 N m: the CO2 flow falls "
                                         r"from 0.5466 to 0.4466 g/s while the torque rises: more work from less fuel \(1 such "
                                         r"points, more than 2 % of the row's range"):
        Vehicle.load(path)


def test_cells_of_a_rectangular_map_above_the_full_load_curve_are_not_judged_but_the_one_interpolated_from_is(tmp_path):
    # 500 rpm: full load 94.6 N m (113.0 at 1000 rpm); a filler of 0.2 g/s at 144.5 N m is never read
    path = _car(tmp_path, **{ENGINE: _cell("500", 12, 0.2)})
    assert Vehicle.load(path).engine.co2_g_per_s[0, -1] == 0.2
    # ... but 118.2 N m is: interpolation up to the full-load torque between 500 and 1000 rpm reads it
    path = _car(tmp_path, **{ENGINE: _cell("500", 10, 0.5)})
    with pytest.raises(InputError, match=r"engine_cng_1600_co2.csv: speed 500 rpm, torque 105.095 -> 118.232 N m: the CO2 flow "
                                         r"falls from 1.193 to 0.5 g/s"):
        Vehicle.load(path)


def test_a_battery_built_in_python_with_its_voltage_in_kilovolts_is_named_with_the_packs_own_voltage(hybrid):
    import dataclasses

    from workbench.models.components import check_battery

    b = hybrid.battery  # 40 modules of 6 cells: 289.5 V at SoC 0
    with pytest.raises(InputError, match=r"mine: column 'u_internal_v', SoC 0: 0.2895 V for 240 cell\(s\) in series is 0.00121 V "
                                         r"a cell; .*kilovolts or millivolts\?"):
        check_battery(dataclasses.replace(b, u_internal_v=b.u_internal_v / 1000), "mine")


def test_the_required_torques_of_a_vehicle_whose_co2_map_is_broken_in_python_read_no_co2_and_optimize_names_it(hybrid):
    import dataclasses

    from workbench import required_torques

    broken = dataclasses.replace(hybrid, engine=dataclasses.replace(hybrid.engine, co2_g_per_s=np.ones(3)))
    assert required_torques(broken, _short_cycle(), 1.0).notes == ()  # the torques need no CO2 map
    with pytest.raises(InputError, match=r"engine engine_cng_1600: co2_g_per_s: shape \(3,\)"):
        optimize(broken, _short_cycle(), error_estimate=False, with_reference=False)


def test_an_inverter_of_impossible_efficiency_is_refused_in_python_as_in_a_file(hybrid):
    # with_inverter(1e-6) took a millionth of the generated current: "the motor and the battery can exchange 2 A"
    for eta in (1e-6, 0.3, 1.2, float("nan")):
        with pytest.raises(InputError, match=r"motor_pm49: inverter_efficiency: .* is not in \[0.5, 1\]: an inverter "
                                             r"passes 0.9-0.99"):
            hybrid.motor.with_inverter(eta)
    assert hybrid.motor.with_inverter(0.95).current_a.max() == pytest.approx(hybrid.motor.current_a.max() / 0.95)
