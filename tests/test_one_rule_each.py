"""One rule of the physics, one place: outside workbench/models/ no module computes a battery
current, a SoC step, a limit, a CO2 flow or an engine torque, or reads the battery's internal
voltage or resistance (issue 21); the maps' lookups the kernels and the Python components share
give numpy's bilinear interpolation bit for bit."""

import ast
import re
from pathlib import Path

import numpy as np
import pytest

import workbench
from workbench.models import components, machine_model

PACKAGE = Path(workbench.__file__).resolve().parent

#: what the physics looks like when it is written again (the searches of issue 21's closing note)
SIGNS = {
    "a SoC step of eq. 2.8": r"\bsoc_rate_per_s\(",
    "the battery's internal voltage or resistance (eq. 2.7)": r"u_internal\(|u_internal_v|r_charge_ohm|r_discharge_ohm",
    "eq. 2.8's capacity or coulombic efficiency": r"coulombic_efficiency|capacity_as",
    "a root of eq. 2.10": r"sqrt",
    "the torque split through the motor's ratio (eq. 4.2)": r"motor_ratio \*|/ ratio\b",
    "a lookup in the CO2 or the current map": r"interp_row|bilinear\(|current_row_a\(|\.co2_g_per_s\[|np\.interp\([^)]*(co2|current_a)",
    "the battery's current or power limits": r"\bat\.max_|max_(dis)?charge_(current|power)",
}
#: (file, function) where a sign is no second coding, and why; a whole file: function None
ALLOWED = {
    ("contracts.py", None): "the contract suite's independent brute force: the physics coded a second time on purpose",
    ("viz/plots.py", "battery_figure"): "draws the battery's U_i(SoC) curve from the model (Battery.u_internal)",
    ("control/predictive.py", "_predicted_part"): "the preview's noise grows with the square root of the look-ahead: no physics",
    ("learn/model.py", "train"): "the network's initial weights (1/sqrt of a layer's width) and Adam's step: no physics",
    ("solvers/diagnostics.py", "boost_reason"): "prints the pack's discharge limit at the top of the window "
                                                "(Battery.max_discharge_current_at) in the message: no limit computed",
    ("solvers/diagnostics.py", "battery_limit_of_column"): "prints the limit a decision breaks (Battery.max_*_current_at, "
                                                           "max_*_power_w); whether it breaks one, and which, is "
                                                           "Battery.within_limits / current_within, its margin Battery.current_margin_a",
}


def _functions(tree):
    """(first line, last line, name) of every function of a module."""
    return [(n.lineno, n.end_lineno, n.name) for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]


def _enclosing(functions, line):
    inside = [f for f in functions if f[0] <= line <= f[1]]
    return min(inside, key=lambda f: f[1] - f[0])[2] if inside else None


def second_codings():
    """Every line outside models/ that bears a sign of the physics, with the sign and its function."""
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel.startswith("models/") or (rel, None) in ALLOWED:
            continue
        text = path.read_text()
        functions = _functions(ast.parse(text))
        for number, line in enumerate(text.splitlines(), 1):
            code = line.split("#", 1)[0]
            for what, sign in SIGNS.items():
                if re.search(sign, code):
                    where = _enclosing(functions, number)
                    if (rel, where) not in ALLOWED:
                        found.append(f"{rel}:{number} ({where}): {what}: {line.strip()}")
    return found


def test_no_module_outside_the_models_codes_a_rule_of_the_physics_again():
    """The searches of issue 21 (SoC step, U_i/R_i, capacity and efficiency, the root of eq. 2.10,
    the split through the ratio, the maps' lookups, the current and power limits) find nothing outside models/ but the contract
    suite's deliberate second coding and the named exceptions."""
    found = second_codings()
    assert not found, "\n".join(found)


def test_every_allowed_exception_still_exists():
    """An exception that no longer bears a sign is removed from the list, so the list cannot grow stale."""
    for (rel, function), why in ALLOWED.items():
        path = PACKAGE / rel
        assert path.exists(), rel
        if function is None:
            continue
        text = path.read_text()
        functions = _functions(ast.parse(text))
        assert any(name == function for *_, name in functions), (rel, function)
        lines = [line.split("#", 1)[0] for number, line in enumerate(text.splitlines(), 1)
                 if _enclosing(functions, number) == function]
        assert any(re.search(sign, line) for line in lines for sign in SIGNS.values()), (rel, function, why)


def test_the_kernels_look_up_the_maps_through_the_models_rules():
    """The kernels call machine_model's lookups (the ones Engine.co2_rate_g_per_s and
    Motor.current_a_at call), not a row interpolation of their own."""
    import workbench.solvers.kernels as kernels

    tree = ast.parse(Path(kernels.__file__).read_text())
    called = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    assert {"co2_fuelled_g_per_s", "motor_current_a", "motor_torque_from_current_nm"} <= called
    assert not {"_interp_row", "interp_row", "interp"} & called


@pytest.fixture(scope="module")
def points():
    rng = np.random.default_rng(21)
    return rng, 400


def test_the_compiled_motor_lookup_is_numpy_s_bilinear_bit_for_bit(hybrid, points):
    """Motor.current_a_at (the kernels' rule) gives components.bilinear's numbers exactly, inside
    the map, on its grid lines, at its edges and beyond them (clamped), and NaN for NaN."""
    rng, n = points
    m = hybrid.motor
    w = np.concatenate([rng.uniform(-10, m.speed_radps[-1] * 1.1, n), m.speed_radps, [m.speed_radps[-1], 0.0]])
    t = np.concatenate([rng.uniform(m.torque_nm[0] * 1.1, m.torque_nm[-1] * 1.1, n), rng.choice(m.torque_nm, len(m.speed_radps)),
                        [m.torque_nm[-1], m.torque_nm[0]]])
    expected = components.bilinear(m.speed_radps, m.torque_nm, m.current_a, w, t)
    got = m.current_a_at(w, t)
    assert np.array_equal(got, expected)
    assert np.isnan(m.current_a_at(np.nan, 10.0)) and np.isnan(m.current_a_at(100.0, np.nan))


@pytest.mark.parametrize("cut_off", components.FUEL_CUT_OFF_RULES)
def test_the_compiled_co2_lookup_is_numpy_s_bilinear_bit_for_bit(hybrid, points, cut_off):
    """Engine.co2_rate_g_per_s (the kernels' rule) gives the numpy bilinear map's numbers exactly
    at a torque >= 0; below 0 nothing, or with fuel_cut_off = 'drag_torque' the map's low-load
    line continued to zero at -T_drag (to 1e-12: the order of operations differs); NaN for NaN."""
    import dataclasses

    rng, n = points
    e = dataclasses.replace(hybrid.engine, fuel_cut_off=cut_off)
    w = rng.uniform(e.speed_radps[0], e.speed_radps[-1], n)
    t = rng.uniform(-1.2 * e.drag_torque_nm.max() - 1, e.torque_nm[-1], n)
    fuelled = components.bilinear(e.speed_radps, e.torque_nm, e.co2_g_per_s, w, np.maximum(t, 0))
    if cut_off == "drag_torque":  # the map's low-load line continued to zero at -T_drag (the cubic Hermite in
        drag = e.drag_nm(w)       # u = 1 + T / T_drag of machine_model.dragged_co2_g_per_s), written again in numpy
        d = np.where(drag > 0, drag, 1.0)
        first = float(e.torque_nm[e.torque_nm > 0][0])
        m0 = components.bilinear(e.speed_radps, e.torque_nm, e.co2_g_per_s, w, 0.0)
        slope = (components.bilinear(e.speed_radps, e.torque_nm, e.co2_g_per_s, w, first) - m0) / first
        end_slope = np.maximum(2.0 * m0 / d - slope, 0.0)
        u = np.clip(1.0 + t / d, 0.0, 1.0)
        m = (u ** 3 - 2 * u ** 2 + u) * d * end_slope + (3 * u ** 2 - 2 * u ** 3) * m0 + (u ** 3 - u ** 2) * d * slope
        dragged = np.where((drag > 0) & (t > -d), np.maximum(m, 0.0), 0.0)
        expected = np.where(t < 0, dragged, fuelled)
        assert np.allclose(e.co2_rate_g_per_s(w, t), expected, rtol=1e-12, atol=1e-15)
    else:
        expected = np.where(t < 0, 0.0, fuelled)
        assert np.array_equal(e.co2_rate_g_per_s(w, t), expected)
    assert np.isnan(e.co2_rate_g_per_s(200.0, np.nan))


def test_the_inverse_current_map_returns_the_torque_of_a_current_on_the_kernels_row(hybrid):
    """Eq. 2.6 inverted (the kernels' rule, on the row they use) gives back the torque whose current
    was asked, at every torque between the limits, and NaN beyond them."""
    m = hybrid.motor
    for w in (50.0, 300.0, 700.0):
        lo, hi = float(m.min_torque_nm(w)), float(m.max_torque_nm(w))
        t = np.linspace(lo, hi, 41)
        back = m.torque_from_current_nm(np.full_like(t, w), m.current_a_at(np.full_like(t, w), t))
        np.testing.assert_allclose(back, t, rtol=0, atol=1e-9)
        assert np.isnan(m.torque_from_current_nm(w, float(m.current_a_at(w, hi)) + 1.0))


def test_the_current_scale_is_the_motor_s_power_over_the_pack_s_lowest_internal_voltage(hybrid):
    """The level current's scale (resolution) and the level steps' bounds (exact) take the battery
    current of a motor current from the drive model's rule: (I_m U_meas + P_aux) / min U_i."""
    from workbench.models.drive_model import battery_current_scale_a
    from workbench.models.powertrain import electrics_of
    from workbench.solvers.resolution import motor_battery_current_a

    v = hybrid
    u_min = float(np.min(v.battery.u_internal(v.battery.soc)))
    for i_m in (-150.0, 0.0, 200.0):
        expected = (i_m * v.motor.u_meas_v + v.auxiliary_power_w) / u_min
        assert battery_current_scale_a(v.battery, electrics_of(v), i_m) == pytest.approx(expected, rel=1e-14)
    w = np.linspace(0.0, v.motor.max_speed_radps, 200)
    i_map = max(np.max(v.motor.current_a_at(w, v.motor.max_torque_nm(w))), np.max(-v.motor.current_a_at(w, v.motor.min_torque_nm(w))))
    assert motor_battery_current_a(v) == pytest.approx((i_map * v.motor.u_meas_v + v.auxiliary_power_w) / u_min, rel=1e-14)


def test_a_nan_in_the_compiled_map_rules_gives_nan_not_a_limit_or_zero(hybrid):
    """NaN in, NaN out: the motor's torque for a NaN current was the row's last torque (its
    motoring limit, 164.3 N m at 300 rad/s: every comparison with NaN is false), and the dragged
    engine's CO2 at a NaN speed was 0 g/s."""
    import dataclasses

    assert np.isnan(hybrid.motor.torque_from_current_nm(300.0, np.nan)).all()
    e = dataclasses.replace(hybrid.engine, fuel_cut_off="drag_torque")
    assert np.isnan(e.co2_rate_g_per_s(np.nan, -5.0))
    assert np.isnan(e.dragged_co2_g_per_s(np.nan, -5.0))
    assert e.co2_rate_g_per_s(200.0, -5.0) > 0  # a number where the inputs are numbers
