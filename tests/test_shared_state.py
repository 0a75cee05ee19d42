"""Nothing shared that a user can poison (issue 25, point 5): loaded arrays are read-only, every
cache is keyed by the content of every file it depends on, and a vehicle built or changed in Python
meets the rules of a vehicle file when it is optimised, simulated or swept."""

import dataclasses
import os
import re
import shutil

import numpy as np
import pytest

from workbench import DriveCycle, Settings, Vehicle, optimize
from workbench.control import simulate
from workbench.control.strategies import RuleBased
from workbench.errors import InputError
from workbench.shipped import MAPS_DIR


def test_a_loaded_vehicles_arrays_are_read_only_so_no_later_load_is_changed():
    v = Vehicle.load()
    before = v.engine.co2_g_per_s.sum()
    for array in (v.engine.co2_g_per_s, v.engine.torque_nm, v.motor.current_a, v.battery.u_internal_v,
                  v.battery.r_charge_ohm, v.gear_ratios, v.driveline_efficiency):
        with pytest.raises(ValueError, match="read-only"):
            array[:] *= 0.5  # the notebook line that halved the CO2 of every later load of the session
    assert Vehicle.load().engine.co2_g_per_s.sum() == before
    import pickle

    shipped = pickle.loads(pickle.dumps(v))  # as a Dask worker receives it
    with pytest.raises(ValueError, match="read-only"):
        shipped.battery.soc[0] = 0.5
    mine = np.array([3.0, 2.0, 1.0])
    w = dataclasses.replace(v, gear_ratios=mine, driveline_efficiency=np.full(3, 0.9))
    mine[0] = 9.0  # the caller's own array stays the caller's, and the vehicle keeps its copy
    assert w.gear_ratios[0] == 3.0


def _touch_same(path, text):
    """Rewrite a file with text of the same length and give it back its modification time."""
    st = path.stat()
    assert len(text.encode()) == st.st_size
    path.write_text(text)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))


def test_an_edited_map_is_read_again_even_with_the_same_size_and_time(tmp_path):
    for name in ("battery_nimh6_module.csv", "hybrid_wagon_cng.toml"):
        shutil.copy(MAPS_DIR / name, tmp_path / name)
    text = (tmp_path / "hybrid_wagon_cng.toml").read_text()
    text = re.sub(r'^(map|full_load|limits) = "([^"]+)"', lambda m: f'{m[1]} = "{MAPS_DIR / m[2]}"', text, flags=re.M)
    (tmp_path / "hybrid_wagon_cng.toml").write_text(text)
    first = Vehicle.load(tmp_path / "hybrid_wagon_cng.toml").battery.capacity_as
    table = tmp_path / "battery_nimh6_module.csv"
    _touch_same(table, table.read_text().replace("# capacity_ah: 6.0", "# capacity_ah: 7.0"))
    assert Vehicle.load(tmp_path / "hybrid_wagon_cng.toml").battery.capacity_as == pytest.approx(first * 7 / 6)


def test_the_sweeps_reference_key_follows_an_edited_map_of_the_reference_car(tmp_path):
    from workbench.studies.design import task_key

    for name in ("engine_gasoline_1600_co2.csv", "conventional_wagon_gasoline.toml"):
        shutil.copy(MAPS_DIR / name, tmp_path / name)
    text = (tmp_path / "conventional_wagon_gasoline.toml").read_text()
    (tmp_path / "conventional_wagon_gasoline.toml").write_text(text.replace('full_load = "', f'full_load = "{MAPS_DIR}/'))
    hybrid = Vehicle.load()
    hybrid = dataclasses.replace(hybrid, reference=str(tmp_path / "conventional_wagon_gasoline.toml"))
    cycle, settings = DriveCycle.load("NEDC"), Settings()
    before = task_key(hybrid, cycle, settings)
    assert task_key(hybrid, cycle, settings) == before
    engine_map = tmp_path / "engine_gasoline_1600_co2.csv"
    lines = engine_map.read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith("3000,"))
    cells = lines[k].split(",")
    cells[5] = cells[5][:-1] + ("1" if cells[5][-1] != "1" else "2")  # one digit of one cell, same length
    lines[k] = ",".join(cells)
    _touch_same(engine_map, "\n".join(lines) + "\n")
    assert task_key(hybrid, cycle, settings) != before  # the stored reference results are not reused


SHORT = dict(error_estimate=False, with_reference=False)


def test_a_vehicle_changed_in_python_meets_the_rules_of_a_vehicle_file_in_optimize_simulate_and_sweep(hybrid):
    from workbench import sweep

    light = dataclasses.replace(hybrid, mass_kg=-5.0)  # gave 13.19 g/km
    cycle = DriveCycle.load("NEDC").slice(0, 200)
    pattern = r"'Hybrid wagon.*' \(built or changed in Python\): \[body\] mass_kg: -5.0 is not in \[50, 1e\+06\] \[kg\]"
    with pytest.raises(InputError, match=pattern):
        optimize(light, cycle, **SHORT)
    with pytest.raises(InputError, match=pattern):
        simulate(light, cycle, RuleBased(), with_reference=False)
    with pytest.raises(InputError, match=pattern):
        sweep(light, [cycle], progress=False)
    for change, match in (({"recuperation_share": 1.5}, r"\[hybrid\] recuperation_share: 1.5 is not in \[0, 1\]"),
                          ({"driveline_efficiency": np.full(5, 1.2)}, r"\[driveline\] efficiency: .*one efficiency in \(0, 1\]"),
                          ({"motor_ratio": 0.0}, r"\[motor\] ratio: 0.0 is not in \(0, 100\]"),
                          ({"engine": dataclasses.replace(hybrid.engine, co2_g_per_s=hybrid.engine.co2_g_per_s / 10)},
                           r"engine engine_cng_1600: speed \d+ rpm, torque [\d.]+ N m: .*brake efficiency of 3.42"),
                          ({"battery": dataclasses.replace(hybrid.battery, capacity_as=hybrid.battery.capacity_as * 1000)},
                           r"battery battery_nimh6_module: capacity_as: 6000 Ah a cell"),
                          ({"reference": "hybrid_wagon_cng"}, r"\[reference\] vehicle: names the vehicle itself"),
                          ({"reference": str(MAPS_DIR / "examples" / "saturn_p2.toml")},
                           r"\[reference\] vehicle: names saturn_p2.toml, a hybrid")):
        with pytest.raises(InputError, match=match):
            optimize(dataclasses.replace(hybrid, **change), cycle, **SHORT)
    two_gears = dataclasses.replace(hybrid, gear_ratios=hybrid.gear_ratios[2:4], driveline_efficiency=hybrid.driveline_efficiency[2:4])
    assert optimize(two_gears, cycle, **SHORT).co2_g_per_km > 0  # a valid change passes


def test_the_reference_car_follows_a_map_put_beside_its_file_that_now_shadows_the_shipped_one(tmp_path):
    from workbench.models.vehicle import reference_vehicle

    reference = tmp_path / "old_car.toml"
    shutil.copy(MAPS_DIR / "conventional_wagon_gasoline.toml", reference)  # names its maps: found in maps/ at first
    before = reference_vehicle(str(reference)).engine.co2_g_per_s.sum()
    text = (MAPS_DIR / "engine_gasoline_1600_co2.csv").read_text()
    lines = [",".join([c[0]] + [repr(float(x) * 1.1) for x in c[1:]]) if line[:1].isdigit() else line
             for line in text.splitlines() for c in [line.split(",")]]
    (tmp_path / "engine_gasoline_1600_co2.csv").write_text("\n".join(lines) + "\n")  # now beside the file: it is the one used
    assert Vehicle.load(reference).engine.co2_g_per_s.sum() == pytest.approx(1.1 * before)
    assert reference_vehicle(str(reference)).engine.co2_g_per_s.sum() == pytest.approx(1.1 * before)


def test_a_conventional_car_changed_in_python_meets_the_rules_of_a_vehicle_file_in_conventional_co2_and_reference_co2():
    from workbench import conventional_co2, reference_co2

    light = dataclasses.replace(Vehicle.load("conventional_wagon_gasoline"), mass_kg=-5.0)  # gave 79.64 g/km, a saving against it
    cycle = DriveCycle.load("NEDC")
    pattern = r"'Conventional wagon.*' \(built or changed in Python\): \[body\] mass_kg: -5.0 is not in \[50, 1e\+06\] \[kg\]"
    with pytest.raises(InputError, match=pattern):
        conventional_co2(light, cycle, 0.5)
    with pytest.raises(InputError, match=pattern):
        reference_co2(cycle, 0.5, light)


def test_a_shared_array_cannot_be_unlocked_and_a_read_only_view_of_the_callers_array_is_copied():
    v = Vehicle.load()
    with pytest.raises(ValueError, match="WRITEABLE"):
        v.engine.co2_g_per_s.flags.writeable = True  # and then halve the CO2 of every later load
    with pytest.raises(ValueError, match="WRITEABLE"):
        DriveCycle.load("NEDC").speed_mps.flags.writeable = True
    mine = np.array([0.0, 1.0, 2.0, 2.0])
    view = mine[:]
    view.flags.writeable = False  # read-only for the cycle, yet the caller still writes through `mine`
    c = DriveCycle(np.arange(4.0), view, name="mine")
    ratios = v.gear_ratios.copy()
    ro = ratios[:]
    ro.flags.writeable = False
    w = dataclasses.replace(v, gear_ratios=ro)
    mine[:] = 9.0
    ratios[:] = 1.0
    assert c.speed_mps.tolist() == [0.0, 1.0, 2.0, 2.0] and w.gear_ratios[0] == v.gear_ratios[0]
    import pickle

    shipped = pickle.loads(pickle.dumps(v))  # as a Dask worker receives it
    with pytest.raises(ValueError, match="WRITEABLE"):
        shipped.engine.co2_g_per_s.flags.writeable = True
