"""Issue 26, point 4: a step that no gear can take names, for every gear, the limit that binds there
(the engine's or the motor's speed, the torque both machines give at that speed, the battery's
current or power), with its numbers, as the battery case did for its best gear."""

import re

import numpy as np
import pytest

from workbench import DriveCycle, InfeasibleError, InputError, optimize, required_torques
from workbench.models.conventional import conventional_co2
from workbench.models.design import variant
from workbench.shipped import MAPS_DIR
from conftest import constant_cycle, method_names

RPM = 60 / (2 * np.pi)
NUMBER = r"(-?\d+(?:\.\d+)?)"
SPEED = re.compile(rf"would turn at {NUMBER} rpm, above its {NUMBER} rpm")
TORQUE = re.compile(rf"needs {NUMBER} N m at {NUMBER} rpm, where the engine gives {NUMBER} N m and the motor {NUMBER} N m, "
                    rf"{NUMBER} N m together")
MOTOR_ALONE = re.compile(rf"the motor alone gives {NUMBER} of the {NUMBER} N m needed")
CURRENT = re.compile(rf"takes {NUMBER} A from the battery at SoC {NUMBER}, where it allows {NUMBER} A")
POWER = re.compile(rf"needs {NUMBER} kW from the battery, more than it can deliver at SoC {NUMBER} \({NUMBER} kW, eq. 2.10\)")
CONVENTIONAL = re.compile(rf"needs {NUMBER} N m, the engine gives {NUMBER} N m at {NUMBER} rpm")


def gear_clauses(message: str, n_gears: int) -> dict:
    """'gear g: <limit>' for g = 1..n_gears, in order, each exactly once."""
    found = re.findall(r"gear (\d): (.*?)(?=; gear \d: |$)", message.split("by gear: ")[-1].split("drive it: ")[-1])
    assert [int(g) for g, _ in found] == list(range(1, n_gears + 1)), message
    return {int(g): text for g, text in found}


def assert_binding(text: str) -> str:
    """The clause's numbers show its limit binding; the kind of limit."""
    if m := SPEED.search(text):
        assert float(m[1]) > float(m[2]), text
        if alone := MOTOR_ALONE.search(text):
            assert float(alone[1]) < float(alone[2]), text
        return "speed"
    if m := TORQUE.search(text):
        need, engine, motor, both = float(m[1]), float(m[3]), float(m[4]), float(m[5])
        assert both == pytest.approx(engine + motor, abs=0.11) and need > both, text
        return "torque"
    if m := CURRENT.search(text):
        assert float(m[1]) > float(m[3]), text
        return "current"
    if m := POWER.search(text):
        assert float(m[1]) > float(m[3]) > 0, text
        return "power"
    if m := CONVENTIONAL.search(text):
        assert float(m[1]) > float(m[2]), text
        return "torque"
    raise AssertionError(f"no binding limit with numbers in {text!r}")


def _columns(path):
    lines = [line for line in path.read_text().splitlines() if line.strip() and not line.startswith("#")]
    names = lines[0].split(",")
    rows = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    return {name: rows[:, j] for j, name in enumerate(names)}


def test_a_constructed_too_steep_acceleration_names_every_gears_speed_or_torque_limit_with_its_numbers(hybrid):
    # 10 -> 20 m/s in 0.5 s: 20 m/s^2 at 54 km/h. Gear 1 would spin the engine beyond its 6000 rpm,
    # gears 2-5 need more torque than engine and motor give together at their speeds.
    cycle = constant_cycle([10.0, 20.0, 20.0])
    with pytest.raises(InputError) as caught:
        optimize(hybrid, cycle, error_estimate=False, with_reference=False)
    message = str(caught.value)
    assert "test: step 0 (t = 0 s, 54.0 km/h, 20.00 m/s^2, grade 0.0 %): no gear can drive it" in message
    clauses = gear_clauses(message, 5)
    req = required_torques(hybrid, cycle, 0.5)
    w = req.speed_radps[0]
    assert w[0] * RPM > 6000 and f"gear 1: the engine would turn at {w[0] * RPM:.0f} rpm, above its 6000 rpm" in message
    # the engine's full load from the shipped file itself, the motor's from its limits file
    full, limits = _columns(MAPS_DIR / "engine_cng_1600_full_load.csv"), _columns(MAPS_DIR / "motor_pm49_limits.csv")
    for g in range(2, 6):
        rpm = w[g - 1] * RPM
        engine = np.interp(max(rpm, 800.0), full["speed_rpm"], full["max_torque_nm"])
        motor = np.interp(rpm, limits["speed_rpm"], limits["max_torque_nm"])
        m = TORQUE.search(clauses[g])
        assert m, clauses[g]
        assert float(m[1]) == pytest.approx(req.torque_nm[0, g - 1], abs=0.05)
        assert float(m[2]) == pytest.approx(rpm, abs=0.5)
        assert float(m[3]) == pytest.approx(engine, abs=0.05) and float(m[4]) == pytest.approx(motor, abs=0.05)
        assert assert_binding(clauses[g]) == "torque"


@pytest.mark.parametrize("method", method_names())
def test_us06_names_its_step_at_299_s_and_the_limit_of_every_gear_speed_current_power_and_torque(hybrid, method):
    us06 = DriveCycle.load("US06").part(280.0, 320.0)  # the shipped car's first step no gear takes, 299 s
    with pytest.raises(InfeasibleError) as caught:
        optimize(hybrid, us06, method=method, error_estimate=False, with_reference=False)
    message = str(caught.value)
    assert re.search(r"US06.*: step \d+ \(t = 299 s, 117.2 km/h, 1.25 m/s\^2, grade 0.0 %\): no gear and mode", message)
    clauses = gear_clauses(message, 5)
    kinds = [assert_binding(clauses[g]) for g in range(1, 6)]
    assert kinds == ["speed", "speed", "current", "power", "torque"], message
    assert "gear 1: the motor would turn at 14542 rpm, above its 8500 rpm, and the engine above its 6000 rpm" in message
    assert "gear 3: hybrid with 33.3 N m from the motor takes 104.3 A from the battery at SoC 0.65, where it allows 100 A" in message


@pytest.mark.parametrize("changes, kinds", [
    ({"battery.strings_in_parallel": 2}, ["speed", "current", "torque", "torque", "torque"]),
    ({"motor.power_scale": 2.0}, ["power", "current", "power", "power", "power"]),  # gear 1 electric (engine > 6000 rpm)
    ({"motor.power_scale": 0.5}, ["speed", "torque", "torque", "torque", "torque"]),
])
def test_the_us06_variants_that_cannot_drive_it_say_per_gear_which_limit_binds(hybrid, changes, kinds):
    with pytest.raises((InfeasibleError, InputError)) as caught:
        optimize(variant(hybrid, changes), "US06", error_estimate=False, with_reference=False)
    message = str(caught.value)
    assert re.search(r"US06.*step \d+ \(t = [\d.]+ s, [\d.]+ km/h", message)
    clauses = gear_clauses(message, 5)
    assert [assert_binding(clauses[g]) for g in range(1, 6)] == kinds, message


def test_the_conventional_car_on_us06_names_every_gears_torque_at_its_speed(conventional):
    with pytest.raises(InputError) as caught:
        conventional_co2(conventional, DriveCycle.load("US06"), 0.5, "best")
    message = str(caught.value)
    assert "US06: step 20 (t = 10 s, 12.8 km/h, 3.53 m/s^2, grade 0.0 %): no gear of the conventional car can drive it" in message
    clauses = gear_clauses(message, 5)
    assert [assert_binding(clauses[g]) for g in range(1, 6)] == ["torque"] * 5
    assert "gear 1: needs 146.8 N m, the engine gives 125.3 N m at 1593 rpm" in message


def test_a_prescribed_gear_the_conventional_car_cannot_hold_names_the_torque_it_needs_and_the_engine_gives(conventional):
    steep = DriveCycle(np.arange(4.0), np.array([10.0, 15.0, 20.0, 20.0]), gear=np.full(4, 5), name="steep")
    with pytest.raises(InputError) as caught:
        conventional_co2(conventional, steep, 1.0, "prescribed")
    message = str(caught.value)
    assert message.startswith("steep: step 0 (t = 0 s): the prescribed gear 5 cannot drive it: gear 5: needs ")
    assert assert_binding(message.split("gear 5: ")[-1]) == "torque"


def test_a_prescribed_gear_the_hybrid_cannot_hold_names_the_torque_both_machines_give(hybrid):
    speeds = [0, 3, 6, 9, 12, 15, 18, 21, 21, 21, 15, 8, 0]  # 3 m/s^2 in 5th gear from rest
    cycle = DriveCycle(np.arange(len(speeds), dtype=float), np.array(speeds, float), gear=np.full(len(speeds), 5), name="geared")
    with pytest.raises(InfeasibleError) as caught:
        optimize(hybrid, cycle, step_s=1.0, prescribed_gears=True, with_reference=False, error_estimate=False)
    message = str(caught.value)
    assert re.match(r"geared: step \d+ \(t = \d+ s\): the prescribed gear 5 cannot drive it: needs ", message), message
    assert assert_binding(message.split("cannot drive it: ")[1]) == "torque"
