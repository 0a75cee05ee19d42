"""The contract suites (workbench.contracts) on every registered method and strategy, and that
they find what they are for: planted bugs in the power train's rules, strategies that read the
future, break a limit or are not deterministic."""

import dataclasses
import re
import importlib

import numpy as np
import pytest

from workbench import contracts as C
from workbench.control import Command, RuleBased, Strategy
from workbench.control.registry import strategies, strategy
from workbench.control.strategies import ECMS, within_limits
from workbench.models import powertrain as pt
from workbench.models.longitudinal import required_torques
from workbench.solvers.registry import methods

# Contract failures found by the suite in the shipped methods and not fixed in this branch (the
# solvers are being rewritten in another one): the test of that method is an expected failure
# while these, and only these, checks fail; a failure of any other check fails the test.
KNOWN_FAILURES: dict[str, tuple[str, ...]] = {}


def unexpected(method, error: C.ContractError) -> list[str]:
    known = KNOWN_FAILURES.get(method, ())
    return [f for f in error.failures if not f.startswith(known)]


@pytest.mark.parametrize("method", methods())
def test_every_registered_method_keeps_the_solver_contract(method):
    try:
        figures = C.check_solver(method)
    except C.ContractError as e:
        assert not unexpected(method, e), str(e)
        pytest.xfail(f"known contract failures of '{method}': {e.failures}")
    assert method not in KNOWN_FAILURES, f"'{method}' keeps its contract now: drop it from KNOWN_FAILURES"
    for label in C.TINY_CYCLES:
        f = figures[label]
        assert f["co2_g"] - f["error_bar_g"] <= f["brute_force_co2_g"] * (1 + C.BRUTE_FORCE_TOLERANCE)


def test_a_charge_limit_below_a_windows_charging_end_clips_the_mixed_methods_boundary_line_instead_of_refusing(hybrid):
    """The shipped hybrid from SoC 0.6000 to >= 0.6002 in 2 s, its only charging at standstill,
    whose window ends at 85.8 A: with a charge limit of 30 A or 80 A the mixed method's boundary
    line skipped that end (beyond the limit) instead of clipping the window to the limit, found no
    charging at standstill and refused the problem that the exact and the grid method solve. The
    clipped decision is one of the mixed method's own (its level steps go up to the limit), and
    its optimum needs less than 30 A: the same result as at 90 A, where the end is within."""
    from workbench import optimize
    from workbench.solvers.settings import Settings

    cycle = C.tiny_cycle((0, 0, 1.0, 0.5, 1.0))

    def solve(method, limit_a):
        v = dataclasses.replace(hybrid, battery=dataclasses.replace(hybrid.battery, max_charge_current_a=limit_a))
        s = Settings(method=method, step_s=C.TINY_STEP_S, soc_min=0.59, soc_max=0.61, soc_levels=1000, final_soc=0.6002,
                     transitions="free")  # the exact method's model (a start's pulse would need more than 30 A)
        return optimize(v, cycle, s, error_estimate=False, with_reference=False)

    free = solve("mixed", 90.0)
    assert free.soc[-1] >= 0.6002 - 1e-9 and free.battery_current_a.max() < 30.0
    for limit_a in (30.0, 80.0):
        r = solve("mixed", limit_a)
        assert r.co2_g == pytest.approx(free.co2_g, rel=1e-12) and r.soc[-1] >= 0.6002 - 1e-9
        exact, grid = solve("exact", limit_a), solve("grid", limit_a)
        assert r.co2_g <= grid.co2_g and r.co2_g == pytest.approx(exact.co2_g, abs=1e-3)  # 1.1404, 1.1421, 1.1402 g


def test_the_grid_methods_error_bar_sees_its_control_grid_where_its_coarser_solves_agree():
    """On the tiny "town" problem the grid method's study (1000 x 21, 500 x 11, 250 x 6) gives one
    optimum three times, 1.903 g, an error bar of 0 while the brute force finds 1.864 g: each
    coarser solve keeps every second torque point of the one before, and the optimum sits on a
    point all three share. A solve
    with twice the torque intervals at the same levels (41 points, 1.877 g) is now in the bar."""
    from workbench import optimize

    v, s, cycle = C.tiny_vehicle(), C.tiny_settings(method="grid"), C.tiny_cycle(C.TINY_CYCLES["town"])
    r = optimize(v, cycle, s, with_reference=False)
    j = [row["co2_g_per_km"] for row in r.resolution_study]
    assert [row["torque_points"] for row in r.resolution_study] == [21, 11, 6] and j[0] == j[1] == j[2]
    bf = C.brute_force(v, cycle, s, (s.initial_soc, s.soc_max))
    assert r.co2_g - C._error_bar_g(r) <= bf.co2_g < r.co2_g
    assert r.counts["finer_control_grid"]["torque_points"] == 41
    assert r.counts["finer_control_grid"]["co2_g_per_km"] < r.co2_g_per_km


def test_a_refused_finer_control_grid_solve_is_said_in_the_result_not_dropped(monkeypatch):
    """Where the grid method's solve at the finer control grid is refused (here: its estimated time
    beyond the time limit), the bound is the resolution study's alone, which can be 0 while the
    result is 2 % high (the town case above): the result says so in its error-estimate note.

    The refusal is the point, not a large solve: a time limit of 3 s (WORKBENCH_TIME_LIMIT_MIN)
    lets the main and the coarser solves through (at most 0.03 s estimated) and refuses the finer
    control grid of 10^4 torque points (about 7e7 transitions, 11 s estimated) before it is
    solved; 10^7 points under the default 60 min built some GB of control tables first (80 s)."""
    import dataclasses as dc

    from workbench import optimize
    from workbench.solvers.base import TIME_LIMIT_ENV
    from workbench.solvers.registry import solver

    grid = solver("grid")
    monkeypatch.setenv(TIME_LIMIT_ENV, "0.05")
    monkeypatch.setattr(grid, "finer_controls", classmethod(lambda cls, settings: dc.replace(settings, torque_points=10**4)))
    v, s, cycle = C.tiny_vehicle(), C.tiny_settings(method="grid"), C.tiny_cycle(C.TINY_CYCLES["town"])
    r = optimize(v, cycle, s, with_reference=False)
    assert r.error_estimate_g_per_km is not None  # the main solve and its resolution study went through
    assert "finer_control_grid" not in r.counts
    assert re.search(r"leaves out the control grid's error.*refused \(1000 levels x 10000 torque points: .*estimated at up to",
                     r.counts["error_estimate_note"])


def test_converge_refines_the_grid_methods_control_grid_only_where_its_change_sets_the_bound():
    """--converge on the grid method: the torque points double with the levels only where the
    finer control grid's change is what sets the bound (each such refinement is about 4 times the
    work); where the resolution study sets it, the levels alone are refined."""
    from workbench.solvers.optimize import control_sets_bound

    class R:  # a result as _set_estimate leaves it
        def __init__(self, j, j_finer):
            self.objective_g_per_km, self.resolution_study = j[0], [{"objective_g_per_km": x} for x in j]
            self.counts = {"finer_control_grid": {"objective_g_per_km": j_finer}}

    assert control_sets_bound(R([1.903, 1.903, 1.903], 1.877))      # the town case: the study agrees with itself
    assert not control_sets_bound(R([80.24, 80.28, 80.43], 80.23))  # the study's change is the larger
    r = R([80.24, 80.28, 80.43], 80.23)
    r.counts = {}
    assert not control_sets_bound(r)                                # no control grid (a level method)


def test_converge_on_the_town_case_refines_the_torque_grid_there_and_only_the_levels_where_told_the_study_binds(monkeypatch):
    """The loop of --converge takes control_sets_bound's answer: on the tiny town case (the study
    agrees with itself, the finer control grid does not) the torque points grow beyond 21; with
    the answer forced to "the study binds" they stay 21 while the levels double."""
    from workbench import optimize

    opt = importlib.import_module("workbench.solvers.optimize")
    v, s, cycle = C.tiny_vehicle(), C.tiny_settings(method="grid"), C.tiny_cycle(C.TINY_CYCLES["town"])
    first = optimize(v, cycle, s, with_reference=False)
    tol = 0.9 * first.error_estimate_g_per_km
    refined = optimize(v, cycle, s, with_reference=False, converge_g_per_km=tol)
    assert refined.settings.torque_points > 21 and refined.settings.soc_levels > 1000
    monkeypatch.setattr(opt, "control_sets_bound", lambda result: False)
    levels_only = optimize(v, cycle, s, with_reference=False, converge_g_per_km=tol)
    assert levels_only.settings.torque_points == 21 and levels_only.settings.soc_levels > 1000


@pytest.mark.parametrize("name", strategies())
def test_every_registered_strategy_keeps_the_strategy_contract(name):
    figures = C.check_strategy(strategy(name))
    assert figures  # every example was driven
    lo, hi = C.TINY_SOC_WINDOW
    for f in figures.values():
        assert lo <= f["soc_final"] <= hi and f["co2_g"] > 0


# --- the independent physics is the model's ---------------------------------------------------------
def rc_hybrid():
    """The shipped hybrid with a first-order RC pack (R_1 = 0.5 Ohm, tau = 20 s, eqs. RC.1-RC.3)."""
    from workbench import Vehicle

    v = Vehicle.load()
    return dataclasses.replace(v, battery=dataclasses.replace(v.battery, resistance_model="rc",
                                                              polarisation_resistance_ohm=0.5,
                                                              polarisation_time_constant_s=20.0))


@pytest.mark.parametrize("name", strategies())
def test_every_registered_strategy_keeps_the_strategy_contract_on_an_rc_pack(name):
    """The strategy contract with an RC pack: causality, limits (the drive replayed through the
    RC pack integrated a second time, contracts.rc_battery_step) and determinism hold; the SoC
    correction is not checked (no DP optimum of the RC pack) and says so."""
    figures = C.check_strategy(strategy(name), vehicle=rc_hybrid())
    assert figures
    for f in figures.values():
        assert f["soc_correction"].startswith("not checked: an RC pack has no DP optimum")


def test_the_strategy_contract_on_an_rc_pack_finds_a_simulator_that_forgets_the_polarisation(monkeypatch):
    """A planted bug: the pack over a step taken as the steady-state reduction (U_1 forgotten);
    the independent RC replay disagrees with the drive and the contract names it."""
    from workbench.models.components import Battery

    monkeypatch.setattr(Battery, "over_step", lambda self, polarisation_v, step_s: self.steady_state())
    with pytest.raises(C.ContractError, match="are not the independent replay's"):
        C.check_strategy(RuleBased, vehicle=rc_hybrid())


@pytest.mark.parametrize("label", list(C.TINY_CYCLES))
def test_the_brute_forces_physics_is_the_power_trains_on_every_decision_it_tries(label):
    """Two codings of one model: the brute force's (workbench.contracts.decision_physics, from the
    component models) and the power train's windows (models.powertrain), decision by decision."""
    v = C.tiny_vehicle()
    cycle = C.tiny_cycle(C.TINY_CYCLES[label])
    req = required_torques(v, cycle, C.TINY_STEP_S)
    win = pt.windows(v, req)
    tried = 0
    for t in range(req.n_steps):
        for d in C.step_decisions(v, req, t):
            column = d.gear - 1 if d.gear > 0 else win.neutral
            assert win.within_rules(t, column, d.mode, d.motor_torque_nm), (t, d)
            assert float(win.battery_power_w(t, column, d.mode, d.motor_torque_nm)) == pytest.approx(d.battery_power_w, rel=1e-9, abs=1e-6)
            assert float(win.co2_rate_g_per_s(t, column, d.mode, d.motor_torque_nm)) == pytest.approx(d.co2_g_per_s, rel=1e-9, abs=1e-12)
            tried += 1
        # and every window the power train allows has its decisions in the enumeration
        modes = {(d.gear, d.mode) for d in C.step_decisions(v, req, t)}
        for c, m in zip(*np.nonzero(win.allowed[t])):
            assert (int(c) + 1 if c < win.n_gears else 0, int(m)) in modes, (t, c, pt.Mode(m).name)
    assert tried > 30


def test_the_brute_force_is_not_above_any_solver_on_the_tiny_problems_and_lands_on_the_target():
    v, s = C.tiny_vehicle(), C.tiny_settings()
    from workbench import optimize

    for label, speeds in C.TINY_CYCLES.items():
        cycle = C.tiny_cycle(speeds)
        bf = C.brute_force(v, cycle, s, (s.initial_soc, s.soc_max))
        coarse = C.brute_force(v, cycle, s, (s.initial_soc, s.soc_max), landing=False)
        assert bf.soc_final == pytest.approx(s.initial_soc, abs=1e-9)  # it lands: the end condition binds
        assert bf.co2_g <= coarse.co2_g
        r = optimize(v, cycle, s, method="exact", error_estimate=False, with_reference=False)
        assert bf.co2_g <= r.co2_g * (1 + C.BRUTE_FORCE_TOLERANCE), label


# --- planted bugs ----------------------------------------------------------------------------------
def _planted(bug):
    real = pt.windows

    def windows(vehicle, req):
        w = real(vehicle, req)
        allowed, lo, hi = w.allowed.copy(), w.motor_lo_nm.copy(), w.motor_hi_nm.copy()
        R = pt.Mode.RECUPERATION
        if bug.startswith("skip gear "):
            allowed[:, int(bug.split()[-1]) - 1, :] = False
        elif bug == "recuperation with the wrong sign":
            lo[..., R], hi[..., R] = 0.0, -w.motor_lo_nm[..., R]
        elif bug == "recuperation beyond its share":
            lo[..., R] = np.where(allowed[..., R], w.motor_min_torque_nm, 0.0)
        elif bug == "no standstill charging":
            allowed[:, :, pt.Mode.STANDSTILL_CHARGING] = False
        elif bug == "hybrid window one motor-torque step narrower":
            H = pt.Mode.HYBRID
            hi[..., H] = np.where(allowed[..., H], np.maximum(lo[..., H], hi[..., H] - 5.0), 0.0)
        return dataclasses.replace(w, allowed=allowed, motor_lo_nm=lo, motor_hi_nm=hi)

    return windows


# where a planted bug hides behind a known failure of the method (the same check fails with and without it)
NOT_FOUND: dict[tuple[str, str], str] = {}  # (grid, skip gear 3) is found since its bar sees its control grid


@pytest.mark.parametrize("bug", ["skip gear 1", "skip gear 2", "skip gear 3", "recuperation with the wrong sign",
                                 "recuperation beyond its share", "no standstill charging"])
@pytest.mark.parametrize("method", methods())
def test_the_solver_contract_finds_a_planted_bug_in_the_power_train_rules(monkeypatch, method, bug):
    if (method, bug) in NOT_FOUND:
        pytest.xfail(NOT_FOUND[method, bug])
    monkeypatch.setattr(importlib.import_module("workbench.solvers.optimize"), "windows", _planted(bug))
    with pytest.raises(C.ContractError) as e:
        C.check_solver(method)
    assert unexpected(method, e.value), f"only the known failures: {e.value}"


# --- strategies that break the contract ------------------------------------------------------------
class ReadsTheNextStep(RuleBased):
    name = "reads the next step"

    def control(self, view, sim):
        if view.step + 1 < sim.req.n_steps and sim.windows.allowed[view.step + 1].any():
            pass
        return super().control(view, sim)


class ReachesAroundTheView(ECMS):
    """Equivalence factor from the mean speed of the rest of the cycle, read past the causal view."""

    def __init__(self):
        super().__init__(2.5, points=9, name="reaches around the view")

    @classmethod
    def examples(cls, vehicle, cycle, settings):
        return [cls()]

    def control(self, view, sim):
        ahead = sim._sim.req.speed_mps[view.step:]  # noqa: SLF001 - the cheat under test
        self.s0 = 1.0 + 0.5 * float(np.mean(ahead))
        return super().control(view, sim)


class ReadsTheRoute(RuleBased):
    name = "reads the route"

    def reset(self, sim):
        self.top_speed_mps = float(np.max(sim.cycle.speed_mps))


class Random(RuleBased):
    name = "random"

    def control(self, view, sim):
        cmd = super().control(view, sim)
        rng = np.random.default_rng()
        if view.standstill or rng.random() < 0.5:
            return cmd
        return within_limits(sim, view, Command(cmd.gear, cmd.motor_torque_nm * rng.uniform(0.5, 1.0), cmd.engine_on,
                                                cmd.mode))


class OverTheLimit(Strategy):
    name = "over the limit"

    def control(self, view, sim):
        if view.standstill:
            return Command(0, 0.0, False)
        g = int(np.nonzero(view.driveable)[0][0])
        return Command(g + 1, float(sim.windows.motor_hi_nm[view.step, g, pt.Mode.HYBRID]) + 50.0, True, pt.Mode.HYBRID)


@pytest.mark.parametrize("cls, check", [(ReadsTheNextStep, "causality: strategy 'reads the next step' read the power "
                                                           "train's windows.allowed of step"),
                                        (ReachesAroundTheView, "causality: it decides step"),
                                        (ReadsTheRoute, "causality: strategy 'reads the route' read the route"),
                                        (Random, "determinism"),
                                        (OverTheLimit, "limits: the drive fails")])
def test_a_strategy_that_breaks_a_rule_fails_the_strategy_contract_on_it(cls, check):
    with pytest.raises(C.ContractError) as e:
        C.check_strategy(cls)
    assert any(check in f for f in e.value.failures), str(e.value)


class NeedsArguments(RuleBased):
    def __init__(self, threshold_kmh):
        super().__init__(ev_speed_kmh=threshold_kmh)


def test_a_strategy_that_cannot_be_built_without_arguments_is_told_to_give_examples():
    with pytest.raises(C.ContractError, match=r"examples: NeedsArguments.examples\(vehicle, cycle, settings\) builds no "
                                              r"instance \(TypeError"):
        C.check_strategy(NeedsArguments)


def test_the_causal_view_gives_the_present_and_the_past(hybrid):
    from workbench.control.simulator import CausalityError, CausalSimulator, Simulator

    sim = Simulator(hybrid, C.tiny_cycle((0.0, 1.0, 2.0, 3.0)))
    view = CausalSimulator(sim, RuleBased())
    view._clock.present = 1
    np.testing.assert_array_equal(view.windows.allowed[:2], sim.windows.allowed[:2])
    assert view.req.speed_mps[1] == sim.req.speed_mps[1] and view.req.n_steps == 3
    assert view.windows.candidate_table(5).at(1)[0].size == sim.windows.candidate_table(5).at(1)[0].size
    for read in (lambda: view.windows.allowed[2], lambda: view.req.speed_mps[-1], lambda: np.asarray(view.windows.motor_lo_nm),
                 lambda: view.windows.battery_power_w(2, 0, pt.Mode.HYBRID, 0.0), lambda: view.windows.candidate_table(5).at(2),
                 lambda: view.evaluate(2, Command(1, 0.0, True), 0.6), lambda: view.req.distance_m, lambda: view.problem):
        with pytest.raises(CausalityError, match="a causal strategy"):
            read()
