"""Engine starts and gear shifts paid in the simulator and priced by the strategies (issue 26,
point 1; workbench.models.transitions TR.1-TR.5): a drive pays each one's pulse from the battery
at the start of its step, as the DP's forward pass and its replay do."""

import dataclasses

import numpy as np
import pytest

from workbench import Vehicle
from workbench.control.predictive import Predictive
from workbench.control.simulator import Command, Simulator, Strategy, simulate
from workbench.control.strategies import ECMS, RuleBased
from workbench.models.cycle import DriveCycle
from workbench.models.powertrain import Mode
from workbench.solvers.optimize import prepare, replay_decisions
from workbench.solvers.settings import Settings

PHYSICS, FREE = Settings(transitions="physics"), Settings(transitions="free")
STEP_S = 0.5
SPEED_MPS = 10.0   # 36 km/h: gear 3 turns the engine at 1664 rpm, gear 4 at 1182 rpm (idle 800 rpm)
U_I_V = 300.0      # a flat pack: U_i and R_i the same at every SoC
R_I_OHM = 0.3


def flat_pack(vehicle):
    """The vehicle with a pack whose U_i and R_i do not depend on the SoC: a power draws the same
    current at every SoC, so two drives of the same commands differ in SoC by their pulses alone."""
    b = vehicle.battery
    ones = np.ones_like(np.asarray(b.u_internal_v, float))
    return dataclasses.replace(vehicle, battery=dataclasses.replace(
        b, u_internal_v=U_I_V * ones, r_charge_ohm=R_I_OHM * ones, r_discharge_ohm=R_I_OHM * ones))


class Script(Strategy):
    """Gear 3 electric for two steps, the engine started in gear 3 (engine alone), kept two steps,
    a shift to gear 4 with the engine running, gear 4 to the end: one start, one shift."""

    name = "one start, one shift"
    plan = [(3, Mode.ELECTRIC), (3, Mode.ELECTRIC), (3, Mode.ENGINE_ALONE), (3, Mode.ENGINE_ALONE),
            (4, Mode.ENGINE_ALONE), (4, Mode.ENGINE_ALONE), (4, Mode.ENGINE_ALONE)]

    def control(self, view, sim):
        gear, mode = self.plan[view.step]
        te = float(sim.windows.required_torque_nm[view.step, gear - 1, Mode.ELECTRIC]) if mode == Mode.ELECTRIC else 0.0
        return Command(gear, te, mode == Mode.ENGINE_ALONE, mode)


@pytest.fixture(scope="module")
def steady():
    n = len(Script.plan)
    return DriveCycle(STEP_S * np.arange(n + 1), np.full(n + 1, SPEED_MPS), np.zeros(n + 1), name="steady 36 km/h")


@pytest.fixture(scope="module")
def flat(hybrid):
    return flat_pack(hybrid)


def pulse_of_by_hand(vehicle, sim, t, gear, mechanical_j):
    """TR.4 and TR.5 by hand: the motor gives ``mechanical_j`` within the step at its speed in
    ``gear`` (torque E / (w_m dt), within its limits here), the battery the extra power that
    torque draws over the same time (eq. 2.6: the windows' battery power of the torque, hybrid,
    against the motor without current, whose no-load losses the pulse pays); its charge E_b / U_i, the coulombic efficiency where it charges (eq. 2.8).
    Returns (E_b [J], the SoC it moves)."""
    c = gear - 1
    w_m = SPEED_MPS / vehicle.wheel_radius_m * vehicle.gear_ratios[c] * vehicle.motor_ratio  # eq. 2.5
    torque = mechanical_j / (w_m * STEP_S)
    assert vehicle.motor.min_torque_nm(w_m) < torque < vehicle.motor.max_torque_nm(w_m)
    rows, cols, modes = np.array([t]), np.array([c]), np.array([int(Mode.HYBRID)])
    off = np.array([int(Mode.ENGINE_ALONE)])
    dp_w = float(sim.windows.battery_power_w(rows, cols, off, np.array([0.0]))[0]
                 - sim.windows.battery_power_w(rows, cols, modes, np.array([torque]))[0])
    e_b = mechanical_j * dp_w / (torque * w_m)
    charge_as = -e_b / U_I_V
    eta = vehicle.battery.coulombic_efficiency if charge_as > 0 else 1.0
    return e_b, eta * charge_as / vehicle.battery.capacity_as


def test_one_start_and_one_shift_cost_the_soc_exactly_their_two_pulses(flat, steady):
    """The same commands driven with free and with physics transitions, on a pack with a flat U_i
    and R_i: every step draws the same current, and the SoC differs by nothing before the start,
    by the start's pulse from its step on and by both pulses from the shift's step on. The pulses
    by hand: the start in gear 3 spins the engine from rest to w_3 = v / r i_3 with clutch1
    slipping, J_e w_3^2 (TR.1); the upshift to gear 4 with the engine running brings the gearbox
    input and the engine from w_3 to w_4, 1/2 (J_in + J_e)(w_4^2 - w_3^2) < 0 (TR.3), taken back
    by the motor; the battery's share of each through the motor and inverter (TR.4), drawn from
    U_i (TR.5)."""
    free = simulate(flat, steady, Script(), FREE, with_reference=False)
    physics = simulate(flat, steady, Script(), PHYSICS, with_reference=False)
    np.testing.assert_array_equal(free.gear, physics.gear)
    np.testing.assert_array_equal(free.battery_current_a, physics.battery_current_a)

    j_e, j_in = flat.engine.inertia_kg_m2, flat.decoupled_inertia_kg_m2
    w3, w4 = (SPEED_MPS / flat.wheel_radius_m * flat.gear_ratios[g - 1] for g in (3, 4))  # eq. 2.5
    assert w4 > flat.engine.idle_speed_radps  # the engine turns at the gearbox input's speed in both
    start_j = j_e * w3 ** 2                                      # TR.1
    shift_j = 0.5 * (j_in + j_e) * (w4 ** 2 - w3 ** 2)           # TR.3
    sim = Simulator(flat, steady, PHYSICS)
    start_b, start_soc = pulse_of_by_hand(flat, sim, 2, 3, start_j)
    shift_b, shift_soc = pulse_of_by_hand(flat, sim, 4, 4, shift_j)
    assert start_b > start_j > 0 > shift_j > shift_b / 0.7 and start_soc < 0 < shift_soc  # 79 % back, no-load losses paid

    expected = np.zeros(len(free.soc))
    expected[3:] += start_soc
    expected[5:] += shift_soc
    np.testing.assert_allclose(physics.soc - free.soc, expected, rtol=0, atol=1e-15)
    counts = physics.counts
    assert (counts["transition_starts"], counts["transition_shifts"]) == (1, 1)
    assert counts["start_energy_j"] == pytest.approx(start_j, rel=1e-12)
    assert counts["shift_energy_j"] == pytest.approx(shift_j, rel=1e-12)
    assert counts["transition_battery_paid_j"] == pytest.approx(start_b + shift_b, rel=1e-9)
    # free transitions: the same starts and shifts counted, their energy shown, nothing paid
    assert free.counts["transition_battery_j"] == pytest.approx(start_b + shift_b, rel=1e-9)
    assert free.counts["transition_battery_paid_j"] == 0.0 and free.counts["transitions"] == "free"


def test_the_simulator_tells_a_strategy_what_a_start_or_a_shift_costs_now(flat, steady):
    """The view of each step gives the slot of the previous command and the pulse of a change
    from it to every slot of the step; a command's evaluation takes it from the SoC first."""
    seen = []

    class Looking(Script):
        def control(self, view, sim):
            seen.append((view.previous_slot, view.transition_battery_j.copy()))
            return super().control(view, sim)

    r = simulate(flat, steady, Looking(), PHYSICS, with_reference=False)
    G = flat.n_gears
    assert seen[0][0] == 2 * G                      # the trip starts in neutral, the engine at rest
    assert [p for p, _ in seen[1:]] == [4, 4, 5, 5, 7, 7]  # gear 3 (column 2) off, on; gear 4 on
    sim = Simulator(flat, steady, PHYSICS)
    assert seen[2][1][5] == pytest.approx(sim.transitions.battery_j[2, 4, 5], rel=0) and seen[2][1][5] > 0
    assert seen[3][1][5] == 0.0 and seen[4][1][7] < 0   # staying costs nothing; the upshift gives back
    e = sim.evaluate(2, Command(3, 0.0, True, Mode.ENGINE_ALONE), 0.6, previous_slot=4)
    assert e["transition_battery_j"] == seen[2][1][5]
    assert e["soc_after_transition"] == pytest.approx(0.6 - seen[2][1][5] / (U_I_V * flat.battery.capacity_as), rel=1e-14)
    assert e["soc_next"] == pytest.approx(e["soc_after_transition"] + r.battery_current_a[2] * STEP_S / flat.battery.capacity_as,
                                          rel=1e-14)


@pytest.mark.parametrize("make", [lambda: ECMS(2.5), lambda: ECMS(adaptive=True), RuleBased,
                                  lambda: Predictive(horizon_s=10.0, price_g_per_soc=1000.0, points=9)],
                         ids=["ECMS", "A-ECMS", "rule-based", "predictive"])
def test_a_simulated_drive_with_physics_transitions_replays_with_its_pulses(hybrid, nedc, make):
    """Every shipped strategy on the first urban part of the NEDC: the result's decisions replayed
    through the continuous model with the pulses of their starts and shifts
    (solvers.optimize.replay_decisions, as check_replay does) give its SoC to 1e-12, and it paid
    something (the replay without the pulses is off by their charge)."""
    urban = nedc.slice(0, 195)
    r = simulate(hybrid, urban, make(), PHYSICS, with_reference=False)
    rp = replay_decisions(prepare(hybrid, urban, PHYSICS, check=False), r)
    assert rp["first_limit_broken"] is None
    np.testing.assert_allclose(rp["soc"], r.soc, rtol=0, atol=1e-12)
    unpaid = replay_decisions(prepare(hybrid, urban, FREE, check=False), r)
    assert np.max(np.abs(unpaid["soc"] - r.soc)) > 1e-4
    assert r.counts["transition_starts"] > 0 and r.counts["transition_battery_paid_j"] > 0


def test_ecms_pricing_the_starts_starts_the_engine_far_less_often_on_the_nedc(hybrid, nedc):
    """ECMS (s = 2.5) on the NEDC: with free starts it starts the engine 173 times (measured), with
    each start's pulse in its price 26 times; at least twice fewer is asserted. Driving the free
    decisions' pattern and paying it (what the simulator did before the strategies priced the
    pulses) costs more CO2 than pricing them."""
    free = simulate(hybrid, nedc, ECMS(2.5), FREE, with_reference=False)
    physics = simulate(hybrid, nedc, ECMS(2.5), PHYSICS, with_reference=False)
    assert physics.engine_starts <= free.engine_starts / 2
    assert physics.counts["transition_battery_paid_j"] < 0.5 * free.counts["transition_battery_j"]


def test_with_free_transitions_nothing_is_paid_and_the_charge_is_the_currents_alone(hybrid, nedc):
    """The paper's assumption: every view's pulses are 0 and each step's SoC change is eq. 2.8 of
    its current alone, to the last bit."""
    pulses = []

    class Watching(RuleBased):
        def control(self, view, sim):
            pulses.append(np.abs(view.transition_battery_j).max())
            return super().control(view, sim)

    r = simulate(hybrid, nedc, Watching(), FREE, with_reference=False)
    assert max(pulses) == 0.0 and r.counts["transition_battery_paid_j"] == 0.0
    np.testing.assert_array_equal(r.soc[1:], hybrid.battery.soc_after(r.soc[:-1], r.battery_current_a, STEP_S))


def test_the_predictive_controller_s_compiled_decisions_with_pulses_are_its_reference_decisions(hybrid, nedc):
    """With physics transitions the compiled decision (the best of each slot from the SoC after its
    pulse) equals the Python reference (every candidate from its own SoC after the pulse) step by
    step on the first urban part of the NEDC."""
    urban = nedc.slice(0, 195)
    compiled = simulate(hybrid, urban, Predictive(horizon_s=10.0, price_g_per_soc=1000.0, points=9), PHYSICS,
                        with_reference=False)
    reference = Predictive(horizon_s=10.0, price_g_per_soc=1000.0, points=9)
    reference.reference_decisions = True
    python = simulate(hybrid, urban, reference, PHYSICS, with_reference=False)
    np.testing.assert_array_equal(compiled.gear, python.gear)
    np.testing.assert_array_equal(compiled.mode, python.mode)
    np.testing.assert_allclose(compiled.motor_torque_nm, python.motor_torque_nm, rtol=0, atol=1e-9)


def test_the_predictive_plans_reach_every_soc_a_candidate_reaches_after_its_pulse(hybrid, nedc):
    """A plan is computed only on the levels the SoC can reach (reachable_from): with physics
    transitions the controller widens that band by as many steps of the pack's fastest SoC change as
    the largest pulse moves the SoC (reach_lead). On the EUDC, from every slot the step before
    allows and SoCs across the window, some candidate's pulse and step move the SoC beyond one
    step's band (so the widening is needed) and none beyond the widened band."""
    from workbench.control.strategies import feasible_candidates
    from workbench.models.battery_model import most_soc_rate_per_s
    from workbench.models.powertrain import ENGINE_FUELLED

    eudc = nedc.part(780, 1180)
    sim = Simulator(hybrid, eudc, PHYSICS)
    st = Predictive(horizon_s=20.0, price_g_per_soc=1000.0)
    st.reset(sim)
    free = Predictive(horizon_s=20.0, price_g_per_soc=1000.0)
    free.reset(Simulator(hybrid, eudc, FREE))
    assert free.reach_lead == 1 and st.reach_lead > 1
    ds = sim.settings.delta_soc
    band_per_step = (np.floor(float(most_soc_rate_per_s(hybrid.battery.model)) * STEP_S / ds) + 1) * ds  # reach_band's growth
    largest = 0.0
    for t in range(1, sim.req.n_steps, 4):
        slots = {2 * c + int(ENGINE_FUELLED[m]) for c, m in zip(*np.nonzero(sim.windows.allowed[t - 1]))}
        for before in slots:
            for soc in (0.56, 0.6, 0.64):
                *_, soc_next, ok = feasible_candidates(sim, sim.view(t, soc, 0, previous_slot=before), 41)
                if ok.any():
                    largest = max(largest, float(np.abs(soc_next[ok] - soc).max()))
    assert band_per_step < largest <= st.reach_lead * band_per_step, (largest, band_per_step, st.reach_lead)


def test_the_whole_nedc_known_recovers_the_dp_with_its_starts_and_shifts(hybrid, nedc):
    """A perfect preview of the whole cycle with physics transitions plans once with the slot of
    the step before as a state (the DP's backward pass) and prices each candidate against its
    slot's cost-to-go from the SoC after its pulse: within the DP's error estimate of its optimum
    (80.447 against 80.425 +0/-0.48 g/km, measured), with as many starts. A plan without the slot
    (what a finite horizon still uses) drives 83.79 g/km."""
    from workbench import optimize
    from workbench.control import soc_correction_factor

    dp = optimize(hybrid, nedc, PHYSICS)
    price = soc_correction_factor(hybrid, nedc, PHYSICS)
    r = simulate(hybrid, nedc, Predictive(horizon_s=1e9, price_g_per_soc=price), PHYSICS, with_reference=False)
    corrected = (r.co2_g - price * (r.soc[-1] - r.soc[0])) / (r.distance_m / 1000)
    assert abs(corrected - dp.co2_g_per_km) <= dp.error_estimate_g_per_km
    assert abs(r.soc[-1] - r.soc[0]) < 1e-3 and abs(r.engine_starts - dp.engine_starts) <= 2


def test_a_20_s_preview_plans_with_its_starts_and_shifts_and_drives_closer_to_the_dp(hybrid, nedc):
    """With physics transitions the predictive controller's windowed plans hold the slot of the
    step before as a state (the DP's recursion over the horizon, plan_with_slots): on the EUDC at
    20 s, 86.18 g/km SoC-corrected with 10 starts against 89.55 with 54 for plans that ignore the
    pulses (measured; the DP 85.28 with 5). Asserted: a gain of 2 g/km and half the starts."""
    eudc = nedc.part(780, 1180)

    def corrected(r):
        return (r.co2_g - 1070.0 * (r.soc[-1] - r.soc[0])) / (r.distance_m / 1000)

    with_slots, without = (simulate(hybrid, eudc, Predictive(horizon_s=20.0, price_g_per_soc=1070.0, plan_with_slots=k),
                                    PHYSICS, with_reference=False) for k in (True, False))
    assert corrected(with_slots) < corrected(without) - 2.0
    assert with_slots.engine_starts <= without.engine_starts / 2
