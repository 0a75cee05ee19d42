"""A corpus of bad vehicle files, as a new user writes them: each gives exit 2 from the CLI with
one line naming the file, the [section] key and the reason, and writes no result file. The
cases come from issue 11 (typos dropped silently, NaN and booleans taken for numbers, counts
truncated, impossible values accepted, tracebacks) and from the schema's own rules."""

import re

import pytest

from workbench.cli import main as cli_main
from workbench.shipped import MAPS_DIR

SHIPPED = (MAPS_DIR / "hybrid_wagon_cng.toml").read_text()


def _absolute_component_paths(text: str) -> str:
    """The component files are found beside the shipped vehicle: point to them absolutely."""
    return re.sub(r'^(map|full_load|limits|file) = "([^"]+)"', lambda m: f'{m[1]} = "{MAPS_DIR / m[2]}"', text, flags=re.M)


def _sub(old, new):
    def edit(text):
        assert old in text, old
        return text.replace(old, new, 1)
    return edit


def _add(section, line):
    return _sub(f"[{section}]\n", f"[{section}]\n{line}\n")


# (case id, edit of the shipped file, the place the message must name, a regex of the reason)
CASES = [
    # typos: never dropped
    ("typo in a key", _sub("modules_in_series = 40", "modules_in_serie = 40"), r"\[battery\] modules_in_serie",
     r"unknown key; did you mean 'modules_in_series'"),
    ("typo in a limit", _sub("max_discharge_current_a", "max_discharge_curent_a"), r"\[battery\] max_discharge_curent_a",
     r"did you mean 'max_discharge_current_a'"),
    ("typo in a section", _sub("[hybrid]", "[hybird]"), r"\[hybird\]", r"unknown section; did you mean 'hybrid'"),
    ("typo in the mass", _sub("mass_kg = 1633.0", "mas_kg = 1633.0"), r"\[body\] mas_kg", r"did you mean 'mass_kg'"),
    ("a key before any section", lambda t: "mass_kg = 1633.0\n" + t, r"mass_kg", r"unknown key.*belongs to no section"),
    ("an unknown key without a near miss", _add("body", "colour = \"red\""), r"\[body\] colour", r"unknown key \(the keys of"),
    # not numbers, not finite, not whole
    ("NaN driveline efficiency", _sub("efficiency = 0.92", "efficiency = nan"), r"\[driveline\] efficiency", r"not a finite number"),
    ("NaN wheel inertia", _sub("inertia_kg_m2 = 0.815", "inertia_kg_m2 = nan"), r"\[wheels\] inertia_kg_m2", r"not a finite number"),
    ("infinite mass", _sub("mass_kg = 1633.0", "mass_kg = inf"), r"\[body\] mass_kg", r"not a finite number"),
    ("a boolean mass", _sub("mass_kg = 1633.0", "mass_kg = true"), r"\[body\] mass_kg", r"True is not a number \[kg\]"),
    ("a text mass", _sub("mass_kg = 1633.0", 'mass_kg = "1633"'), r"\[body\] mass_kg", r"'1633' is not a number"),
    ("a fractional module count", _sub("modules_in_series = 40", "modules_in_series = 40.9"),
     r"\[battery\] modules_in_series", r"40.9 is not a whole number"),
    ("zero modules", _sub("modules_in_series = 40", "modules_in_series = 0"), r"\[battery\] modules_in_series", r"not in \[1, [^ ]+"),
    ("negative strings", _add("battery", "strings_in_parallel = -2"), r"\[battery\] strings_in_parallel", r"not in \[1, [^ ]+"),
    ("a text module count", _sub("modules_in_series = 40", 'modules_in_series = "forty"'),
     r"\[battery\] modules_in_series", r"is not a number"),
    ("a NaN gear ratio", _sub("gear_ratios = [3.25, 1.81,", "gear_ratios = [3.25, nan,"), r"\[driveline\] gear_ratios\[1\]",
     r"not a finite number"),
    ("an empty gearbox", _sub("gear_ratios = [3.25, 1.81, 1.21, 0.86, 0.64]", "gear_ratios = []"), r"\[driveline\] gear_ratios",
     r"non-empty list"),
    ("a gear ratio that is a text", _sub("gear_ratios = [3.25,", 'gear_ratios = ["3.25",'), r"\[driveline\] gear_ratios\[0\]",
     r"not a number"),
    # impossible values
    ("negative wheel inertia", _sub("inertia_kg_m2 = 0.815", "inertia_kg_m2 = -0.8"), r"\[wheels\] inertia_kg_m2",
     r"not in \[0, [^ ]+ \[kg m\^2\]"),
    ("negative clutch inertia", _sub("clutch_inertia_kg_m2 = 0.0", "clutch_inertia_kg_m2 = -1.0"),
     r"\[driveline\] clutch_inertia_kg_m2", r"not in \[0, [^ ]+"),
    ("zero wheel radius", _sub("radius_m = 0.282", "radius_m = 0.0"), r"\[wheels\] radius_m", r"not in \(0, [^ ]+"),
    ("negative drag", _sub("drag_coefficient = 0.33", "drag_coefficient = -0.33"), r"\[body\] drag_coefficient", r"not in \(0, [^ ]+"),
    ("negative auxiliary power (a free generator)", _sub("auxiliary_power_w = 0.0", "auxiliary_power_w = -500.0"),
     r"\[battery\] auxiliary_power_w", r"not in \[0, [^ ]+ \[W\]"),
    ("negative standstill charging speed", _sub("standstill_charging_speed_rpm = 2500.0", "standstill_charging_speed_rpm = -2500.0"),
     r"\[hybrid\] standstill_charging_speed_rpm", r"not in \(0, [^ ]+"),
    ("an efficiency above one", _sub("efficiency = 0.92", "efficiency = 1.2"), r"\[driveline\] efficiency", r"not in \(0, 1\]"),
    ("one efficiency too many", _sub("efficiency = 0.92", "efficiency = [0.9, 0.9, 0.9, 0.9, 0.9, 0.9]"),
     r"\[driveline\] efficiency", r"6 values for 5 gears"),
    ("a coulombic efficiency of 5", _add("battery", "coulombic_efficiency = 5.0"), r"\[battery\] coulombic_efficiency",
     r"not in \(0, 1\]"),
    ("a recuperation share above one", _sub("recuperation_share = 0.3333333333333333", "recuperation_share = 1.5"),
     r"\[hybrid\] recuperation_share", r"not in \[0, 1\]"),
    ("a negative motor ratio", _sub("ratio = 1.0 ", "ratio = -1.0 "), r"\[motor\] ratio", r"not in \(0, [^ ]+"),
    ("a zero final drive", _sub("final_drive_ratio = 4.06", "final_drive_ratio = 0"), r"\[driveline\] final_drive_ratio",
     r"not in \(0, [^ ]+"),
    ("a zero current limit", _sub("max_charge_current_a = 100.0", "max_charge_current_a = 0.0"),
     r"\[battery\] max_charge_current_a", r"not in \(0, [^ ]+ \[A\]"),
    ("a negative road load", lambda t: re.sub(r"drag_coefficient.*\nfrontal_area_m2.*\nrolling_resistance.*\n",
                                              "road_load_f0_n = 100.0\nroad_load_f1_n_per_mps = -20.0\n", t, count=1),
     r"\[body\] road_load_f1_n_per_mps", r"negative at 70 m/s"),
    ("road load and physical coefficients both", _add("body", "road_load_f0_n = 100.0"), r"\[body\]", r"not both"),
    # missing and malformed structure
    ("no mass", _sub("mass_kg = 1633.0\n", ""), r"\[body\] mass_kg", r"missing"),
    ("no wheels section", _sub("[wheels]\nradius_m = 0.282\n", "[tyres]\nradius_m = 0.282\n"), r"\[tyres\]", r"unknown section"),
    ("a motor without a battery", lambda t: t[:t.index("[battery]")] + t[t.index("[hybrid]"):], r"\[motor\]/\[battery\]",
     r"needs both"),
    ("an empty file name", _sub('map = "', 'map = "" # '), r"\[engine\] map", r"is not a file name"),
    ("a source that is a number", _add("sources", "mass_kg_2 = 3"), r"\[sources\] mass_kg_2", r"not a text"),
    ("a section given as a value", lambda t: "hybrid = 3\n" + t.replace("[hybrid]\n", "[hybrid_x]\n"), r"hybrid",
     r"unknown key; did you mean 'hybrid'"),
    # found in this session's review of what was still silent
    ("an efficiency beside the map that replaces it", _add("driveline", 'efficiency_map = "x.csv"'),
     r"\[driveline\] efficiency", r"is given beside efficiency_map, which replaces it"),
    ("standstill charging below idle", _sub("standstill_charging_speed_rpm = 2500.0", "standstill_charging_speed_rpm = 500.0"),
     r"\[hybrid\] standstill_charging_speed_rpm", r"500 rpm is below the engine's idle speed 800 rpm"),
    ("a braking rule that is not one", _add("driveline", 'braking_rule = "none"'), r"\[driveline\] braking_rule",
     r"'none' is not one of \['losses', 'lossless'\]"),
    ("a reference car that does not exist", _sub('vehicle = "conventional_wagon_gasoline"', 'vehicle = "my_old_car"'),
     r"\[reference\] vehicle", r"'my_old_car' is no shipped vehicle"),
]


@pytest.mark.parametrize("edit,place,reason", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_a_bad_vehicle_file_exits_2_naming_file_place_and_reason_and_writes_nothing(tmp_path, capsys, edit, place, reason):
    vehicle = tmp_path / "my_car.toml"
    vehicle.write_text(edit(_absolute_component_paths(SHIPPED)))
    out = tmp_path / "result.json"
    code = cli_main(["optimize", "--vehicle", str(vehicle), "--json", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert re.search(r"my_car\.toml: " + place + ": .*" + reason, err), err
    assert not out.exists()


def test_the_corpus_starts_from_a_valid_file(tmp_path, capsys):
    vehicle = tmp_path / "my_car.toml"
    vehicle.write_text(_absolute_component_paths(SHIPPED))
    assert cli_main(["optimize", "--vehicle", str(vehicle), "--quiet"]) == 0
    assert "80.2" in capsys.readouterr().out


# ------------------------------------------------------------------------------------------
# Bad component maps: the units and metadata lines are checked
# ------------------------------------------------------------------------------------------
MAP_CASES = [
    ("a fuel map given as the CO2 map", "engine_cng_1600_co2.csv", "# values: co2_g_per_s", "# values: fuel_g_per_s",
     r"metadata 'values': 'fuel_g_per_s': a fuel map needs the fuel's CO2 per gram: give \[engine\] co2_g_per_g_fuel"),
    ("CO2 in kg/s", "engine_cng_1600_co2.csv", "# values: co2_g_per_s", "# values: co2_kg_per_s",
     r"metadata 'values': 'co2_kg_per_s': the engine map gives the CO2 flow"),
    ("no values line", "engine_cng_1600_co2.csv", "# values: co2_g_per_s\n", "", r"metadata 'values': missing"),
    ("CO2 per MJ that is not one", "engine_cng_1600_co2.csv", "# co2_g_per_mj: 56.0", "# co2_g_per_mj: 5600",
     r"metadata 'co2_g_per_mj': 5600 is not in \(0, 150\]"),
    ("a NaN idle speed", "engine_cng_1600_full_load.csv", "# idle_speed_rpm: 800", "# idle_speed_rpm: nan",
     r"metadata 'idle_speed_rpm': 'nan' is not a finite number"),
    ("a negative engine inertia", "engine_cng_1600_full_load.csv", "# inertia_kg_m2: 0.1", "# inertia_kg_m2: -0.1",
     r"metadata 'inertia_kg_m2': -0.1 is not in \[0, [^ ]+ \[kg m\^2\]"),
    ("the measuring voltage in kV", "motor_pm49_current.csv", "# u_meas_v: 288.0", "# u_meas_v: 0.288",
     r"metadata 'u_meas_v': 0.288 V is not a DC-bus voltage .* \(volts, not kilovolts\)"),
    ("a motor inertia that is text", "motor_pm49_limits.csv", "# inertia_kg_m2: 0.0507", "# inertia_kg_m2: heavy",
     r"metadata 'inertia_kg_m2': 'heavy' is not a number"),
    ("a zero capacity", "battery_nimh6_module.csv", "# capacity_ah: 6.0", "# capacity_ah: 0",
     r"metadata 'capacity_ah': 0 is not in \(0, [^ ]+ \[Ah\]"),
    ("a coulombic efficiency of 5", "battery_nimh6_module.csv", "# capacity_ah: 6.0",
     "# capacity_ah: 6.0\n# coulombic_efficiency: 5", r"metadata 'coulombic_efficiency': 5 is not in \(0, 1\]"),
    ("a metadata key given twice", "battery_nimh6_module.csv", "# capacity_ah: 6.0",
     "# capacity_ah: 6.0\n# capacity_ah: 60", r"line \d+: metadata 'capacity_ah' is given twice, as '6.0' and '60'"),
    ("a column given twice", "battery_nimh6_module.csv", "soc,u_internal_v,r_discharge_ohm,r_charge_ohm",
     "soc,u_internal_v,r_discharge_ohm,r_discharge_ohm", r"line \d+ \(header\): column 'r_discharge_ohm' is given twice"),
    ("a negative full-load torque", "engine_cng_1600_full_load.csv", "\n500,", "\n500,-", r"speed 500 rpm: full-load torque -"),
]


@pytest.mark.parametrize("name,old,new,reason", [c[1:] for c in MAP_CASES], ids=[c[0] for c in MAP_CASES])
def test_a_bad_component_map_exits_2_naming_the_map_and_the_metadata(tmp_path, capsys, name, old, new, reason):
    text = (MAPS_DIR / name).read_text()
    assert old in text, old
    (tmp_path / name).write_text(text.replace(old, new, 1))
    vehicle = tmp_path / "my_car.toml"
    toml = _absolute_component_paths(SHIPPED).replace(f'"{MAPS_DIR / name}"', f'"{tmp_path / name}"')
    vehicle.write_text(toml)
    out = tmp_path / "result.json"
    code = cli_main(["optimize", "--vehicle", str(vehicle), "--json", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert re.search(re.escape(name) + ": " + reason, err), err
    assert not out.exists()


def _one_row(text):
    lines, out, kept = text.splitlines(), [], False
    for line in lines:
        if line.startswith("#") or line.startswith("speed_rpm"):
            out.append(line)
        elif not kept:
            out.append(line)
            kept = True
    return "\n".join(out) + "\n"


def test_a_single_row_engine_map_is_named_not_blamed_on_the_battery(tmp_path, capsys):
    (tmp_path / "engine_cng_1600_co2.csv").write_text(_one_row((MAPS_DIR / "engine_cng_1600_co2.csv").read_text()))
    vehicle = tmp_path / "my_car.toml"
    vehicle.write_text(_absolute_component_paths(SHIPPED).replace(f'"{MAPS_DIR / "engine_cng_1600_co2.csv"}"',
                                                                  f'"{tmp_path / "engine_cng_1600_co2.csv"}"'))
    assert cli_main(["optimize", "--vehicle", str(vehicle)]) == 2
    assert re.search(r"engine_cng_1600_co2.csv: grid: 1 speed_rpm value\(s\) x 12 torque_nm value\(s\): a map needs at least "
                     r"two of each", capsys.readouterr().err)


def test_an_engine_map_that_stops_below_the_full_load_speeds_is_named(tmp_path, capsys):
    text = (MAPS_DIR / "engine_cng_1600_co2.csv").read_text().splitlines()
    data = [k for k, line in enumerate(text) if line[:1].isdigit()]
    (tmp_path / "engine_cng_1600_co2.csv").write_text("\n".join(text[: data[4] + 1]) + "\n")   # 500 ... 2500 rpm only
    vehicle = tmp_path / "my_car.toml"
    vehicle.write_text(_absolute_component_paths(SHIPPED).replace(f'"{MAPS_DIR / "engine_cng_1600_co2.csv"}"',
                                                                  f'"{tmp_path / "engine_cng_1600_co2.csv"}"'))
    assert cli_main(["optimize", "--vehicle", str(vehicle)]) == 2
    assert re.search(r"speed axis: covers 500 to 2500 rpm, but the power train needs 6000 rpm \(from the idle speed to the "
                     r"last speed of engine_cng_1600_full_load.csv\): extend the map, or set \[engine\] map_extrapolation",
                     capsys.readouterr().err)


@pytest.mark.parametrize("option,name", [("--vehicle", "car.toml"), ("--cycle", "cycle.csv")])
def test_a_binary_file_is_named_not_a_unicode_traceback(tmp_path, capsys, option, name):
    p = tmp_path / name
    p.write_bytes(bytes(range(128, 256)) * 3)
    assert cli_main(["optimize", option, str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert re.search(re.escape(name) + r": byte \d+: is not UTF-8 text", err) and len(err.splitlines()) == 1, err


def test_a_battery_table_that_does_not_cover_the_soc_window_is_named_not_clamped(tmp_path, capsys):
    text = (MAPS_DIR / "battery_nimh6_module.csv").read_text()
    lines = [ln for ln in text.splitlines() if ln.startswith(("#", "soc")) or float(ln.split(",")[0]) >= 0.6]
    (tmp_path / "battery_nimh6_module.csv").write_text("\n".join(lines) + "\n")
    vehicle = tmp_path / "my_car.toml"
    vehicle.write_text(_absolute_component_paths(SHIPPED).replace(f'"{MAPS_DIR / "battery_nimh6_module.csv"}"',
                                                                  f'"{tmp_path / "battery_nimh6_module.csv"}"'))
    code = cli_main(["optimize", "--vehicle", str(vehicle)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert re.search(r"my_car.toml: \[battery\] file: the battery table .* covers SoC 0.6-1, not the SoC window 0.55-0.65", err), err


def test_a_conventional_prescribed_schedule_in_neutral_while_moving_is_named():
    import numpy as np

    from workbench import DriveCycle, InputError, Vehicle, conventional_co2

    c = DriveCycle(np.arange(6.0), np.array([0, 3, 6, 6, 3, 0.0]), gear=np.array([1, 1, 0, 2, 1, 0]), name="coast")
    with pytest.raises(InputError, match=r"step 2 .*prescribed gear is 0 \(neutral\) while the vehicle moves"):
        conventional_co2(Vehicle.load("conventional_wagon_gasoline"), c, 1.0, "prescribed")
