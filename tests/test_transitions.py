"""Engine starts and gear shifts priced by physics (issue 26 point 1; workbench.models.transitions).

The energies of TR.1-TR.3 against the hand formulas, TR.4's battery energy against the motor's
efficiency, the replay's SoC against the pulses it is given (TR.5), and the DP methods: a steady
speed where the paper's free transitions let the optimum chatter between gears and engine states,
which priced starts and shifts stop; the free optimum pays nothing, the priced one pays every
start and shift it makes.
"""

import numpy as np
import pytest

from workbench.errors import InputError
from workbench.models import DriveCycle
from workbench.models.battery_model import battery_at, soc_after_pulse
from workbench.models.powertrain import Mode
from workbench.models.transitions import count_transitions, slot_energies, slot_of
from workbench.solvers import kernels
from workbench.solvers.optimize import optimize, prepare


@pytest.fixture(scope="module")
def nedc():
    return prepare(None, "NEDC")


def test_a_start_in_a_gear_costs_the_engine_inertia_times_the_input_speed_squared(nedc):
    """TR.1: clutch1 closes against the turning input shaft: the driveline gives J_e w_in^2 (half
    the engine's kinetic energy, half the slip)."""
    win, tr = nedc.windows, nedc.transitions
    j_e = nedc.vehicle.engine.inertia_kg_m2
    t = int(np.argmax(nedc.required.speed_mps))  # the fastest step: every gear turns
    for c in range(win.n_gears):
        off, on = 2 * c, 2 * c + 1
        assert tr.mechanical_j[t, off, on] == pytest.approx(j_e * win.gearbox_speed_radps[t, c] ** 2, rel=1e-12)
        assert tr.start_j[t, off, on] == tr.mechanical_j[t, off, on]
        assert tr.mechanical_j[t, on, off] == 0.0  # a stop gives nothing back
        assert tr.mechanical_j[t, on, on] == 0.0 and tr.mechanical_j[t, off, off] == 0.0


def test_a_start_at_standstill_spins_engine_and_rotor_to_the_charging_speed(nedc):
    """TR.2: clutch2 open, the motor spins itself and the engine from rest: 1/2 (J_e + J_in) w_ch^2."""
    v, tr, G = nedc.vehicle, nedc.transitions, nedc.windows.n_gears
    t = int(np.argmax(nedc.required.standstill))
    w = v.standstill_charging_speed_radps
    assert tr.mechanical_j[t, 2 * G, 2 * G + 1] == pytest.approx(
        0.5 * (v.engine.inertia_kg_m2 + v.decoupled_inertia_kg_m2) * w ** 2, rel=1e-12)


def test_a_shift_changes_the_input_shafts_kinetic_energy(nedc):
    """TR.3: 1/2 J_in (w_s^2 - w_p^2), with the engine's share where it runs in both slots;
    a downshift costs, an upshift gives back; neutral to a gear is no shift."""
    win, tr, v = nedc.windows, nedc.transitions, nedc.vehicle
    j_in, j_e = v.decoupled_inertia_kg_m2, v.engine.inertia_kg_m2
    t = int(np.argmax(nedc.required.speed_mps))
    w, we = win.gearbox_speed_radps[t], win.engine_speed_radps[t]
    down = 0.5 * j_in * (w[1] ** 2 - w[4] ** 2)  # 5th -> 2nd
    assert down > 0
    assert tr.mechanical_j[t, 2 * 4, 2 * 1] == pytest.approx(down, rel=1e-12)
    assert tr.mechanical_j[t, 2 * 1, 2 * 4] == pytest.approx(-down, rel=1e-12)
    both = down + 0.5 * j_e * (we[1] ** 2 - we[4] ** 2)
    assert tr.mechanical_j[t, 2 * 4 + 1, 2 * 1 + 1] == pytest.approx(both, rel=1e-12)
    # engine started at the shift: the start (TR.1 at the new gear's speed) plus the rotor's share
    assert tr.mechanical_j[t, 2 * 4, 2 * 1 + 1] == pytest.approx(down + j_e * w[1] ** 2, rel=1e-12)
    G = win.n_gears
    assert tr.mechanical_j[t, 2 * G, 2 * 1] == 0.0 and tr.mechanical_j[t, 2 * 1, 2 * G] == 0.0


def test_the_battery_gives_more_than_the_mechanical_energy_and_takes_back_less(nedc):
    """TR.4: through the motor's losses, E_b > E for E > 0 and E_b > E for E < 0 (and the
    ratio is the motor map's: at least 1, below 1/0.6 for the energies of a start or shift at
    speed, larger for the tiny ones near standstill where the motor is slow; 1 where it turns
    too slowly to give 1 W)."""
    tr = nedc.transitions
    e, b = tr.mechanical_j, tr.battery_j
    pos, neg = e > 1.0, e < -1.0
    assert pos.any() and neg.any()
    assert np.all(b[pos] >= e[pos] * (1 - 1e-6))
    large = e > 500.0
    assert np.all(b[large] < e[large] / 0.6) and np.all(b[large] > 1.01 * e[large])
    assert np.all(b[neg] >= e[neg] - 1e-9 * np.abs(e[neg]))  # no more comes back than the shaft gives up
    assert np.all(b[e < -500.0] < 0)  # ... but an upshift at speed does charge
    assert np.all(b[np.abs(e) == 0] == 0)


def test_free_transitions_cost_nothing(nedc):
    free = nedc.transitions_of("free")
    assert not free.mechanical_j.any() and not free.battery_j.any()


def test_a_pulse_lowers_the_soc_by_its_charge_at_the_internal_voltage(nedc):
    """TR.5: SoC - E / (U_i Q); a negative pulse charges with the coulombic efficiency."""
    bat = nedc.vehicle.battery
    m = bat.model
    at = battery_at(m, 0.6)
    e = 5000.0
    assert soc_after_pulse(at, m, 0.6, e) == pytest.approx(0.6 - e / at.u_internal_v / m.capacity_as, rel=1e-12)
    assert soc_after_pulse(at, m, 0.6, -e) == pytest.approx(
        0.6 + m.coulombic_efficiency * e / at.u_internal_v / m.capacity_as, rel=1e-12)
    assert soc_after_pulse(at, m, 0.6, 0.0) == 0.6


def test_the_replay_subtracts_each_pulse_at_the_start_of_its_step(nedc):
    """A constant battery power with one pulse: the SoC path is the pulse-free one shifted by the
    pulse's charge from that step on (to the second order of U_i(SoC))."""
    m = nedc.vehicle.battery.model
    n = 20
    power = np.full(n, -2000.0)
    pulse = np.zeros(n)
    pulse[7] = 3000.0
    soc, cur = np.empty(n + 1), np.empty(n)
    soc0, cur0 = np.empty(n + 1), np.empty(n)
    kernels.replay_soc(0.6, power, pulse, m, 0.5, soc, cur)
    kernels.replay_soc(0.6, power, np.zeros(n), m, 0.5, soc0, cur0)
    np.testing.assert_array_equal(soc[:8], soc0[:8])
    drop = 3000.0 / battery_at(m, soc0[7]).u_internal_v / m.capacity_as
    np.testing.assert_allclose(soc0[8:] - soc[8:], drop, rtol=1e-3)


def steady(speed_kmh: float, hold_s: float, name: str) -> DriveCycle:
    """Standstill, a ramp to ``speed_kmh`` in 10 s, the speed held, a ramp down, standstill."""
    v = speed_kmh / 3.6
    t = np.array([0.0, 2.0, 12.0, 12.0 + hold_s, 22.0 + hold_s, 24.0 + hold_s])
    s = np.array([0.0, 0.0, v, v, 0.0, 0.0])
    grid = np.arange(0.0, t[-1] + 1e-9, 1.0)
    return DriveCycle(grid, np.interp(grid, t, s), name=name)


@pytest.fixture(scope="module")
def cruise():
    return steady(70.0, 120.0, "70 km/h for 2 min")


@pytest.fixture(scope="module")
def cruise_results(cruise):
    out = {}
    for method in ("mixed", "grid"):
        for kind in ("free", "physics"):
            out[method, kind] = optimize(None, cruise, method=method, transitions=kind, error_estimate=False,
                                         with_reference=False, soc_levels=200)
    return out


@pytest.mark.parametrize("method", ["mixed", "grid"])
def test_priced_starts_and_shifts_stop_the_chatter_at_a_steady_speed(cruise_results, method):
    """Free, the optimum alternates between engine states and gears at a steady 70 km/h (the
    audit of issue 26); priced, it starts the engine a few times and shifts a few times."""
    free, paid = cruise_results[method, "free"], cruise_results[method, "physics"]
    assert free.engine_starts + free.gear_shifts >= 10
    assert paid.engine_starts <= 4 and paid.gear_shifts <= 10
    assert paid.engine_starts + paid.gear_shifts < (free.engine_starts + free.gear_shifts) / 2


@pytest.mark.parametrize("method", ["mixed", "grid"])
def test_the_priced_optimum_pays_every_start_and_shift_it_makes(cruise, cruise_results, method):
    """The priced result's SoC is the replay with its pulses (check_replay passed in optimize),
    and the free result pays none. (The priced optimum may cost less CO2 than the free one: an
    upshift gives the input shaft's kinetic energy back to the battery, which the free model,
    having paid it in the gear's acceleration, throws away.)"""
    paid, free = cruise_results[method, "physics"], cruise_results[method, "free"]
    problem = prepare(None, cruise, method=method, soc_levels=200)
    win = problem.windows
    rows = np.arange(problem.required.n_steps)
    for r, pays in ((paid, True), (free, False)):
        column = np.where(r.gear > 0, r.gear - 1, win.neutral)
        power = win.battery_power_w(rows, column, r.mode, r.motor_torque_nm)
        moved = count_transitions(problem.transitions, column, r.mode)
        m = problem.vehicle.battery.model
        soc, cur = np.empty(len(rows) + 1), np.empty(len(rows))
        kernels.replay_soc(float(r.soc[0]), power, moved.battery_j if pays else np.zeros(len(rows)), m, problem.required.step_s,
                           soc, cur)
        np.testing.assert_allclose(soc, r.soc, atol=1e-12)
        assert r.counts["transitions_paid"] is pays
        assert r.counts["engine_starts_from_rest"] == moved.starts
        assert (moved.battery_j != 0).any()


def test_the_exact_method_refuses_priced_transitions_and_takes_free_ones_by_default():
    with pytest.raises(InputError, match="transitions.*exact method can take only"):
        prepare(None, "NEDC", method="exact", transitions="physics")
    assert prepare(None, "NEDC", method="exact").settings.transitions == "free"
    assert prepare(None, "NEDC").settings.transitions == "physics"
    with pytest.raises(InputError, match="transitions"):
        prepare(None, "NEDC", transitions="fre")


def test_slots_are_column_and_engine_state():
    G = 5
    assert slot_of(np.array([0, 4, G]), np.array([Mode.ELECTRIC, Mode.HYBRID, Mode.STANDSTILL_CHARGING])).tolist() == [0, 9, 11]
    assert slot_of(np.array([2]), np.array([Mode.RECUPERATION])).tolist() == [4]


@pytest.mark.parametrize("method", ["mixed", "grid"])
def test_the_recursion_with_slots_and_no_pulses_is_the_free_one(method):
    """The slots' recursion (the previous slot a state, the pulses between) with every pulse zero
    is the plain DP: the same cost-to-go at the start on the NEDC (the contract suites check the
    free recursion against a brute force; this ties the slots' to it). The mixed method's forward
    pass with slots tries the landings between levels of the two best windows of every slot, not
    of the step: its decisions may be a little cheaper (0.003 % here), never dearer."""
    from workbench.models.transitions import TransitionEnergies

    from workbench.solvers.registry import solver

    plain = prepare(None, "NEDC", method=method, transitions="free", error_estimate=False, soc_levels=200)
    free = solver(method)().solve(plain, lambda line: None)
    problem = prepare(None, "NEDC", method=method, transitions="physics", error_estimate=False, soc_levels=200)
    zero = np.zeros_like(problem.transitions.battery_j)
    problem.shared[("transitions", "physics")] = TransitionEnergies(zero, zero, problem.windows.n_gears, False, zero)
    trajectory = solver(method)().solve(problem, lambda line: None)
    assert trajectory.counts["slots"] == 2 * (problem.windows.n_gears + 1)
    if method == "mixed":
        assert trajectory.counts["backward_value_g"] == pytest.approx(free.counts["backward_value_g"], rel=1e-13)
        assert trajectory.counts["end_price_g_per_soc"] == pytest.approx(free.counts["end_price_g_per_soc"], rel=1e-13)
        assert free.objective_g * (1 - 1e-4) < trajectory.objective_g <= free.objective_g + 1e-9
    else:
        assert trajectory.objective_g == pytest.approx(free.objective_g, rel=1e-12)
