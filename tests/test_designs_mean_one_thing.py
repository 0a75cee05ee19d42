"""Designs mean one thing (issue 25, point 6): a vehicle file's sizes and a variant of the same keys
are the same vehicle with the same result, the mass following the sizes in both; a reference that
is a hybrid, the vehicle itself or a chain of references is refused, and a broken reference when
the vehicle is loaded, before anything is solved."""

import re

import pytest

from workbench import DriveCycle, Vehicle, optimize
from workbench.errors import InputError
from workbench.models.design import fingerprint, variant
from workbench.shipped import MAPS_DIR

SHIPPED = (MAPS_DIR / "hybrid_wagon_cng.toml").read_text()
MOTOR_KG_PER_KW, MODULE_KG = 1.224, 0.998


def _absolute(text: str) -> str:
    return re.sub(r'^(map|full_load|limits|file) = "([^"]+)"', lambda m: f'{m[1]} = "{MAPS_DIR / m[2]}"', text, flags=re.M)


def _file(tmp_path, edit, name="my_car.toml"):
    path = tmp_path / name
    path.write_text(edit(_absolute(SHIPPED)))
    return path


def test_a_mass_given_beside_a_size_still_lets_the_doubled_motor_weigh(hybrid):
    motor_kw = hybrid.motor.max_power_w / 1e3
    two = variant(hybrid, {"body.mass_kg": 1633.0, "motor.power_scale": 2.0})  # the doubled motor had no mass
    assert two.mass_kg == pytest.approx(1633.0 + MOTOR_KG_PER_KW * motor_kw)
    heavier = variant(hybrid, {"body.mass_kg": 1700.0, "motor.power_scale": 1.0})
    assert heavier.mass_kg == 1700.0


def test_a_file_edited_to_some_sizes_is_the_variant_of_the_same_keys(tmp_path, hybrid):
    changes = {"motor.power_scale": 1.2, "battery.modules_in_series": 50}
    edited = Vehicle.load(_file(tmp_path, lambda t: t.replace("\npower_scale = 1.0", "\npower_scale = 1.2").replace(
        "modules_in_series = 40", "modules_in_series = 50")))
    varied = variant(Vehicle.load(_absolute_copy(tmp_path)), changes)
    expected = 1633.0 + MOTOR_KG_PER_KW * 0.2 * hybrid.motor.max_power_w / 1e3 + MODULE_KG * 10  # the file kept 1633 kg before
    assert edited.mass_kg == pytest.approx(expected) and varied.mass_kg == pytest.approx(expected)
    assert fingerprint(edited, with_name=False) == fingerprint(varied, with_name=False)
    cycle = DriveCycle.load("NEDC").slice(780, 1000)
    a = optimize(edited, cycle, error_estimate=False, with_reference=False)
    b = optimize(varied, cycle, error_estimate=False, with_reference=False)
    assert a.co2_g_per_km == b.co2_g_per_km  # 78.11 and 78.57 g/km before, on the NEDC


def _absolute_copy(tmp_path):
    path = tmp_path / "base.toml"
    path.write_text(_absolute(SHIPPED))
    return path


@pytest.mark.parametrize("edit,match", [
    (lambda t: t.replace("mass_at_battery_modules = 40\n", ""),
     r"\[body\] mass_at_battery_modules: missing: \[battery\] module_mass_kg is given, so the vehicle's mass follows"),
    (lambda t: t.replace("module_mass_kg = 0.998\n", "").replace("modules_in_series = 40", "modules_in_series = 50"),
     r"\[battery\] module_mass_kg: missing: \[body\] mass_kg is stated at a number of battery modules of 40, and this "
     r"file has 50"),
], ids=["a mass per unit without the size it is stated at", "a size away from its stated size without a mass per unit"])
def test_a_mass_that_cannot_follow_its_sizes_is_named(tmp_path, edit, match):
    with pytest.raises(InputError, match=r"my_car.toml: " + match):
        Vehicle.load(_file(tmp_path, edit))


def _reference(tmp_path, target: str):
    return _file(tmp_path, lambda t: t.replace('vehicle = "conventional_wagon_gasoline"', f'vehicle = "{target}"'))


def test_a_reference_that_is_a_hybrid_the_vehicle_itself_or_names_a_reference_is_refused_on_load(tmp_path):
    with pytest.raises(InputError, match=r"my_car.toml: \[reference\] vehicle: names hybrid_wagon_cng.toml, a hybrid"):
        Vehicle.load(_reference(tmp_path, "hybrid_wagon_cng"))
    with pytest.raises(InputError, match=r"my_car.toml: \[reference\] vehicle: names the vehicle itself"):
        Vehicle.load(_reference(tmp_path, "my_car.toml"))
    conv = (MAPS_DIR / "conventional_wagon_gasoline.toml").read_text()
    conv = _absolute(conv) + '\n[reference]\nvehicle = "my_car.toml"\n'  # a circle: my_car -> old_car -> my_car
    (tmp_path / "old_car.toml").write_text(conv)
    with pytest.raises(InputError, match=r"my_car.toml: \[reference\] vehicle: names old_car.toml, which names a reference of "
                                         r"its own"):
        Vehicle.load(_reference(tmp_path, "old_car.toml"))
    with pytest.raises(InputError, match=r"old_car.toml: \[reference\] vehicle: a conventional car .* names none itself"):
        Vehicle.load(tmp_path / "old_car.toml")


def test_a_broken_reference_is_refused_when_the_hybrid_is_loaded_before_anything_is_solved(tmp_path):
    conv = _absolute((MAPS_DIR / "conventional_wagon_gasoline.toml").read_text()).replace("mass_kg = 1508.0", "mass_kg = -1")
    (tmp_path / "old_car.toml").write_text(conv)
    with pytest.raises(InputError, match=r"my_car.toml: \[reference\] vehicle: the reference car is broken: .*old_car.toml: "
                                         r"\[body\] mass_kg: -1 is not in \[50"):
        Vehicle.load(_reference(tmp_path, "old_car.toml"))
