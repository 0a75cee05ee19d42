"""The entry point: a vehicle, a cycle and settings in, the optimal operation out (paper chs. 3-5),
with its discretisation error estimate and checked by a forward replay of its decisions."""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import Future
from dataclasses import replace

import numpy as np

from ..errors import InfeasibleError, InputError, ReplayError
from ..models.conventional import vehicle_reference
from ..models.cycle import DriveCycle
from ..models.longitudinal import check_driveable, required_torques
from ..models.powertrain import prescribe_gears, windows
from ..models.transitions import count_transitions
from ..models.vehicle import DEFAULT_VEHICLE, Vehicle, ensure_valid
from ..units import KM_PER_M
from . import jit, kernels, resolution
from .base import Problem, final_ceiling, final_target, fuel_price_eur_per_g_co2, study_objective_g, trajectory_co2_g
from .registry import solver
from .result import OptimizationResult, build_result
from .settings import Settings, with_overrides

SOC_REPLAY_TOLERANCE = 1e-5   # |SoC replayed - SoC of the result|: a tenth of a level at the paper's grid
CO2_REPLAY_TOLERANCE = 1e-9   # relative
MAX_LEVELS = 200_000
MAX_STEPS = 2_000_000  # time steps of one problem (a 278 h route at 0.5 s; --step 1e-4 on the NEDC would be 11.8 million)


def load_vehicle(vehicle: Vehicle | str | None) -> Vehicle:
    """A vehicle object, or the vehicle file of a name or path; a vehicle built or changed in
    Python is checked by the rules of a vehicle file (models.vehicle.ensure_valid)."""
    if isinstance(vehicle, Vehicle):
        return ensure_valid(vehicle)
    return Vehicle.load(DEFAULT_VEHICLE if vehicle is None else vehicle)  # '' is an error, not the default


def load_cycle(cycle: DriveCycle | str) -> DriveCycle:
    if isinstance(cycle, DriveCycle):
        return cycle
    if not isinstance(cycle, (str, os.PathLike)):
        raise InputError("cycle", "cycle", f"{cycle!r} is neither a DriveCycle nor a cycle name or file")
    return DriveCycle.load(cycle)


def prepare(vehicle: Vehicle | str | None = None, cycle: DriveCycle | str = "NEDC", settings: Settings | None = None,
            check: bool = True, **overrides) -> Problem:
    """The problem every solver and the simulator work on: validated settings with the SoC
    resolution fixed (see :mod:`.resolution`), the required torques (eqs. 2.1-2.5) and the power
    train's windows (ch. 4). With ``check`` (a problem for a DP solver) a vehicle whose battery has
    a second state is refused (:func:`refuse_a_second_state`) and every step must be drivable; the
    simulator prepares without ``check``."""
    vehicle = load_vehicle(vehicle)
    if check:
        refuse_a_second_state(vehicle)  # Solver.solve(prepare(...)) as well as optimize()
    cycle = load_cycle(cycle)
    if settings is not None and not isinstance(settings, Settings):
        raise InputError("settings", "settings", f"{type(settings).__name__} is not a workbench.Settings")
    settings = with_overrides(settings, overrides)
    settings.validate()
    steps = cycle.duration_s / settings.step_s
    if steps > MAX_STEPS:
        raise InputError("settings", "step_s", f"{settings.step_s:g} s makes {steps:,.0f} steps of {cycle.name} "
                         f"({cycle.duration_s:g} s); at most {MAX_STEPS:,} (use a longer step or a part of the cycle)")
    settings = replace(settings, method=settings.chosen_method)
    settings = replace(settings, transitions=method_transitions(settings))
    if not vehicle.is_hybrid:
        raise InputError(vehicle.path or vehicle.name, "vehicle", "has no motor and battery, so there is nothing to optimise: "
                         "name it as the [reference] vehicle of a hybrid (its CO2 is then printed beside the hybrid's), or "
                         "use workbench.models.conventional.conventional_co2 in Python")
    bat = vehicle.battery
    if settings.soc_min < bat.soc[0] - 1e-12 or settings.soc_max > bat.soc[-1] + 1e-12:
        raise InputError(vehicle.path or vehicle.name, "[battery] file",
                         f"the battery table ({bat.name}) covers SoC {bat.soc[0]:g}-{bat.soc[-1]:g}, not the SoC window "
                         f"{settings.soc_min:g}-{settings.soc_max:g}: extend the table, narrow the window, or set "
                         "[battery] table_extrapolation = 'clamp' or 'linear'")
    settings = resolution.resolve(settings, vehicle, solver(settings.method))
    if settings.soc_levels > MAX_LEVELS:
        raise InputError("settings", "soc_levels", f"{settings.soc_levels} levels are more than {MAX_LEVELS}; use a larger "
                         "level_current_a, a coarser step or a narrower window")
    req = required_torques(vehicle, cycle, settings.step_s, settings.kinematics)
    win = windows(vehicle, req)
    if settings.prescribed_gears:
        if vehicle.is_series:
            raise InputError("settings", "prescribed_gears", "a series hybrid has no gears to prescribe: its columns are "
                             "the genset's speeds, which the optimum chooses")
        if cycle.gear is None:
            raise InputError(cycle.name, "gear", "the cycle prescribes no gears (no gear column): prescribed_gears needs them")
        c = cycle if cycle.is_regular and abs(cycle.step_s - settings.step_s) < 1e-12 else cycle.resample(settings.step_s)
        win = prescribe_gears(win, c.gear[:-1], cycle.name, req.time_s, where=req.where)
    if check:  # a step where no column allows any mode cannot be driven
        check_driveable(vehicle, req, cycle.name, bad=np.nonzero(~win.allowed.any(axis=(1, 2)))[0])
    return Problem(vehicle, cycle, settings, req, win)


def method_transitions(settings: Settings) -> str:
    """The transitions a problem's method prices: the settings' (checked against what the method
    can take: ``Solver.transitions``), or the method's default.

    Raises
    ------
    InputError
        The method cannot price them so (the exact method lands every transition on a level, and
        a start's or a shift's pulse moves the SoC by a fraction of one)."""
    known = solver(settings.method).transitions
    if settings.transitions is None:
        return known[0]
    if settings.transitions not in known:
        raise InputError("settings", "transitions", f"{settings.transitions!r}: the {settings.method} method can take only "
                         f"{list(known)} (its levels cannot hold the fraction of a level a start's or a shift's energy moves "
                         "the SoC by); use method 'mixed' or 'grid' for starts and shifts priced by physics")
    return settings.transitions


def refuse_a_second_state(vehicle: Vehicle) -> None:
    """InputError for a battery with a state besides the SoC (``[battery] model = "rc"``: the
    polarisation voltage U_1): the DP methods hold one state, and a result of its steady-state
    reduction would be another pack's optimum under this vehicle's name (docs/architecture.md: what
    a second state costs the DP). The message names the two ways on.

    Parameters
    ----------
    vehicle : Vehicle

    Raises
    ------
    InputError
        The vehicle's battery has a second state.
    """
    bat = vehicle.battery
    if bat is not None and bat.has_polarisation_state:
        raise InputError(vehicle.path or vehicle.name, "[battery] model",
                         f"{bat.resistance_model!r} adds a second state, the polarisation voltage U_1 (eqs. RC.1-RC.3), "
                         "which the DP methods (one state: the SoC) cannot hold: solve its steady-state reduction, the "
                         "Rint pack with R_0 + R_1 (in Python optimize(vehicle.with_steady_state_battery(), ...)), or "
                         "drive the RC pack with a strategy (workbench compare: the strategies on the RC pack, the DP "
                         "columns on its reduction, said so)")


def _solve(problem: Problem, say, started: float) -> OptimizationResult:
    method = solver(problem.settings.method)()
    trajectory = method.solve(problem, say)
    result = build_result(problem, trajectory, problem.settings.method, method.assumptions, time.perf_counter() - started)
    result.counts["level_current_a"] = resolution.level_current_a(problem.settings, problem.vehicle.battery)
    check_replay(problem, result)
    return result


def optimize(vehicle: Vehicle | str | None = None, cycle: DriveCycle | str = "NEDC", settings: Settings | None = None,
             progress=None, with_reference: bool = True, converge_g_per_km: float | None = None,
             **overrides) -> OptimizationResult:
    """Minimum-CO2 operation of a parallel hybrid over a cycle.

    ``overrides`` are Settings fields (``optimize(cycle="WLTC_3b", soc_levels=500)``).
    ``progress``: a callable taking a text line, for long runs. ``converge_g_per_km``: refine the
    SoC resolution (doubling the levels) until the error estimate is below this.

    The result's ``error_estimate_g_per_km`` is the larger of the two changes of the optimum when
    the resolution is halved twice (see :func:`estimate_error`); its SoC and CO2 are checked by a
    forward replay of its decisions (``soc_final_replayed``), and a result that does not replay is
    an error, never a result.

    Parameters
    ----------
    vehicle : Vehicle or str, optional
        The hybrid, or the name or path of its vehicle file (default: the shipped natural-gas
        hybrid wagon).
    cycle : DriveCycle or str
        The cycle, or the name or path of a cycle file.
    settings : Settings, optional
        The solver's options and the problem posed (default: ``Settings()``).
    progress : callable, optional
        Takes a line of text: what the run does, for long runs.
    with_reference : bool
        Attach the CO2 of the conventional car the vehicle file names (``result.reference``).
    converge_g_per_km : float, optional
        Refine (double the levels) until the error estimate is at most this [g/km] (or the level
        limit MAX_LEVELS is reached).
    **overrides
        Settings fields that replace those of ``settings``.

    Returns
    -------
    OptimizationResult
        The least-CO2 operation, its CO2 [g/km] with the error estimate, and the replayed final SoC.

    Raises
    ------
    InputError
        A vehicle or cycle that cannot be loaded, a conventional vehicle, bad settings or an
        unknown override, a problem beyond the time, memory, step or level limits, a cycle no gear
        can drive, or a non-positive ``converge_g_per_km`` or a ``progress`` that is not callable.
    InfeasibleError
        No operation keeps the battery's limits, the SoC window and the end condition (the
        message names the step and the constraint).
    ReplayError
        The result's decisions do not replay through the model (never returned as a result).
    """
    started = time.perf_counter()
    if converge_g_per_km is not None and (isinstance(converge_g_per_km, bool) or not isinstance(converge_g_per_km, (int, float))
                                          or not (0 < converge_g_per_km < float("inf"))):
        raise InputError("settings", "converge_g_per_km", f"{converge_g_per_km!r} is not a positive finite tolerance [g/km]")
    if progress is not None and not callable(progress):
        raise InputError("settings", "progress", f"{progress!r} is not a callable taking a line of text")
    problem = prepare(vehicle, cycle, settings, **overrides)  # refuses a battery with a second state first
    say = progress or (lambda line: None)
    s = problem.settings
    say(f"{problem.cycle.name}: {problem.required.n_steps} steps of {problem.required.step_s:g} s, {s.soc_levels + 1} SoC "
        f"levels ({resolution.level_current_a(s, problem.vehicle.battery):.2f} A per level), method {s.method}")
    jit.announce_compilation((s.method,), progress)
    if converge_g_per_km is not None and s.objective == "money":
        raise InputError("settings", "converge_g_per_km", "a tolerance in g CO2/km has no meaning where the objective is "
                         "money (fuel_price_eur_per_kg): refine with soc_levels or level_current_a, and read the cost's "
                         "error bar (cost_error_estimate_eur_per_100km)")
    estimating = s.error_estimate or converge_g_per_km is not None
    coarse = coarse_solves_beside(problem) if estimating else None  # in a second thread where cores allow
    result = _solve(problem, say, started)
    if estimating:
        problem, result = estimate_error(problem, result, say, started, coarse)
        while (converge_g_per_km is not None and result.error_estimate_g_per_km is not None
               and result.error_estimate_g_per_km > converge_g_per_km):
            finer = replace(problem.settings, soc_levels=2 * problem.settings.soc_levels)
            if control_sets_bound(result):  # a control grid is refined with the levels where its error is the larger
                finer = solver(finer.method).finer_controls(finer) or finer
            if finer.soc_levels > MAX_LEVELS:
                say(f"stopped refining at {problem.settings.soc_levels} levels (the limit is {MAX_LEVELS})")
                break
            previous = result
            problem = replace(problem, settings=finer)
            say(f"refining: {finer.soc_levels + 1} levels (estimate {previous.error_estimate_g_per_km:.4f} g/km > "
                f"{converge_g_per_km:g})")
            result = _solve(problem, say, started)
            result.resolution_study = [_study_row(result), *previous.resolution_study[:2]]
            _set_estimate(result, control_grid_rows(problem))
    result.runtime_s = time.perf_counter() - started
    if with_reference:
        result.reference = vehicle_reference(problem.vehicle, problem.cycle, s.step_s, s.kinematics)
    return result


def _study_row(result) -> dict:
    row = {"soc_levels": result.settings.soc_levels, "level_current_a": result.counts["level_current_a"],
           "co2_g_per_km": result.co2_g_per_km, "objective_g_per_km": result.objective_g_per_km}
    if result.cost_eur_per_100km is not None:
        row["cost_eur_per_100km"] = result.cost_eur_per_100km
    return {**row, **_torque_points(result.settings)}


def row_objective(row: dict) -> float:
    """What a resolution-study row says the DP minimised [g/km]: its ``objective_g_per_km`` (its
    ``co2_g_per_km`` in a row stored before the objective could be money, where they were one)."""
    return row["objective_g_per_km"] if "objective_g_per_km" in row else row["co2_g_per_km"]


def _objective_columns(problem: Problem, trajectory) -> dict:
    """A study row's figures of ``trajectory``: its headline CO2 [g/km], the objective the rows
    compare [g/km] (equal unless the objective is money) and, where it is, the cost [EUR/100 km]."""
    km = problem.required.distance_m * KM_PER_M
    row = {"co2_g_per_km": trajectory_co2_g(problem, trajectory) / km,
           "objective_g_per_km": study_objective_g(problem, trajectory) / km}
    rate = fuel_price_eur_per_g_co2(problem.vehicle, problem.settings)
    if rate is not None:
        row["cost_eur_per_100km"] = row["objective_g_per_km"] * rate * 100.0
    return row


def _torque_points(settings) -> dict:
    """The settings a study row shows besides the levels, where the method coarsens them too
    (``Solver.study_settings``: the grid method halves its motor-torque points with the levels,
    GridSolver.coarser)."""
    return {key: getattr(settings, key) for key in solver(settings.method).study_settings}


def _set_estimate(result, control=()):
    """The error estimate from the resolution study (:func:`error_bound`) and, for a method with a
    control grid of its own, the same factor on the change a finer control grid makes at the same
    levels (``control``: its row, from :func:`control_grid_rows`), the larger of the two; the
    control row goes into ``counts['finer_control_grid']``. A corridor's optimum (the mixed
    method's ``corridor_soc``) adds the change its last doubling made (``corridor_gap_g_per_km``)."""
    j = [row_objective(row) for row in result.resolution_study]
    result.error_estimate_g_per_km = error_bound(j) if len(j) >= 3 else None
    gap = result.counts.get("corridor_gap_g_per_km")  # a corridor accepted to a tolerance: its last change
    if gap and result.error_estimate_g_per_km is not None:
        result.error_estimate_g_per_km += gap
    for row in control:
        if "refused" in row:
            earlier = result.counts.get("error_estimate_note")
            result.counts["error_estimate_note"] = (f"{earlier}; " if earlier else "") + (
                "the error estimate leaves out the control grid's error: the solve with the finer control grid was "
                f"refused ({row['refused']}); the bound is the resolution study's alone, which can be 0 while the "
                "control grid is far from the continuous decision")
            continue
        result.counts["finer_control_grid"] = {k: v for k, v in row.items() if k != "finer_controls"}
        if result.error_estimate_g_per_km is not None:
            result.error_estimate_g_per_km = max(result.error_estimate_g_per_km,
                                                 ERROR_BAR_FACTOR * abs(result.objective_g_per_km - row_objective(row)))


def control_sets_bound(result) -> bool:
    """Whether the change a finer control grid makes (``counts['finer_control_grid']``) sets the
    result's error bound, rather than its resolution study: ``--converge`` then refines the control
    grid with the levels (each refinement about 4 times the work), else the levels alone.

    Parameters
    ----------
    result : OptimizationResult
        A result with its error estimate.

    Returns
    -------
    bool
        True where ERROR_BAR_FACTOR |J - J_finer controls| exceeds the resolution study's bound.
    """
    row = result.counts.get("finer_control_grid")
    j = [row_objective(r) for r in result.resolution_study]
    if row is None or len(j) < 3:
        return False
    return ERROR_BAR_FACTOR * abs(result.objective_g_per_km - row_objective(row)) > error_bound(j)


# the factor on the larger change of the resolution study, calibrated on the corpus of
# benchmarks/bench_error_bar.py (9 cycles x 14 problem variants against solves at 16 times the
# levels, 124 cases): 1 covered 88.7 % of them, 2 covered 96.0 %, 2.5 covers 97.6 %
ERROR_BAR_FACTOR = 2.5  # what the bound means, in words: workbench.solvers.result.ERROR_BAR_TEXT


def error_bound(j) -> float:
    """The discretisation error bound of J(h) from a resolution study [J(h), J(2h), J(4h)] (g/km),

        e = ERROR_BAR_FACTOR * max(|J(h) - J(2h)|, |J(2h) - J(4h)|).

    One-sided: every result is a feasible operation of the continuous model (its decisions replay
    to its own SoC and CO2), so J(h) is never below the converged optimum J*, and J* lies in
    [J(h) - e, J(h)]. The optimum is flat and not convex (different gear and mode sequences cost
    nearly the same), so J changes unevenly with the resolution, and a change can be small by
    chance: the larger of two changes alone covered J(h) - J* in 88 % of the corpus of
    benchmarks/bench_error_bar.py (the worst 21 times over), the factor 2.5 in 97.6 % (121 of 124).
    The three misses are on Artemis urban (1.5, 1.6 and 8.6 times the bar), whose low speeds make
    one level a large torque step: the coarse solves are all too coarse to use the load-point
    shift there, so they agree while the finer ones gain.

    Parameters
    ----------
    j : sequence of float
        g CO2/km at the result's resolution and at twice and four times coarser, finest first.

    Returns
    -------
    float
        e [g CO2/km], at least 0.
    """
    return ERROR_BAR_FACTOR * max(abs(a - b) for a, b in zip(j, j[1:3]))


def estimate_error(problem: Problem, result: OptimizationResult, say=None, started: float | None = None,
                   coarse: Future | None = None):
    """The discretisation error estimate of a result: the same method at half and at a quarter of
    the resolution (``Solver.coarser``) and :func:`error_bound` of the three optima. The coarser
    solves share the problem and cost about a third of the main one.

    Where a coarser resolution cannot be solved (its level current beyond what the battery can
    take, or infeasible), the study goes the other way: the result is solved again at twice (and,
    if needed, four times) the resolution, which becomes the result, and the study is
    [J(h/2), J(h), J(2h)] or [J(h/4), J(h/2), J(h)]; the result's ``counts['error_estimate_note']``
    says so. Only where that too is impossible (beyond the level limit) the estimate is None,
    with the reason in the note.

    Returns
    -------
    (Problem, OptimizationResult)
        The problem and the result the estimate belongs to (the refined ones after a refinement),
        with ``resolution_study`` and ``error_estimate_g_per_km`` set.
    """
    if coarse is not None and getattr(coarse, "control_grid_only", False):  # the coarser rows are this thread's
        coarser, refused = coarse_solves(problem, control_grid=False)
        control_rows = coarse.result()
        coarser = coarser + (control_rows if refused is None else [])
    else:
        coarser, refused = coarse.result() if coarse is not None else coarse_solves(problem)
    control = [row for row in coarser if row.get("finer_controls")]  # at the result's levels (control_grid_rows)
    coarser = [row for row in coarser if not row.get("finer_controls")]
    rows = [_study_row(result), *coarser]
    while refused is not None and len(rows) < 3:  # refine instead: the finer result replaces this one
        finer = replace(problem.settings, soc_levels=2 * problem.settings.soc_levels)
        if finer.soc_levels > MAX_LEVELS:
            result.resolution_study = rows
            result.error_estimate_g_per_km = None
            result.counts["error_estimate_note"] = (f"no error estimate: a coarser resolution is refused ({refused}) and a "
                                                    f"finer one is beyond the limit of {MAX_LEVELS} levels")
            if say:
                say(result.counts["error_estimate_note"])
            return problem, result
        if say:
            say(f"error estimate: a coarser resolution is refused ({refused}); refining to {finer.soc_levels + 1} levels instead")
        problem = replace(problem, settings=finer)
        result = _solve(problem, say or (lambda line: None), started if started is not None else time.perf_counter())
        rows = [_study_row(result), *rows]
        result.counts["error_estimate_note"] = (f"estimated from finer resolutions: a coarser one is refused ({refused}); "
                                                f"the result is the finest solve")
        control = control_grid_rows(problem)  # the control grid at the levels of the result it now is
    result.resolution_study = rows[:3]
    _set_estimate(result, control)
    if say:
        say("error estimate: " + ", ".join(f"{r['soc_levels']} levels"
                                           + (f" x {r['torque_points']} torque points" if "torque_points" in r else "")
                                           + f" {r['co2_g_per_km']:.4f}" for r in result.resolution_study
                                           + [r for r in control if "refused" not in r])
            + f" g/km -> the converged optimum lies at most {result.error_estimate_g_per_km:.4f} g/km below")
    return problem, result


def coarse_solves(problem: Problem, control_grid: bool = True) -> tuple[list, str | None]:
    """The coarser rows of the resolution study (see :func:`estimate_error`): the problem's method
    at half and at a quarter of its resolution, and (``control_grid``) its finer control grid's
    row (:func:`control_grid_rows`). (rows, None), or (the rows so far, why not) where a coarser
    resolution cannot be solved."""
    cls = solver(problem.settings.method)
    settings = problem.settings
    km = problem.required.distance_m * KM_PER_M
    rows = []
    for _ in range(2):
        settings = cls.coarser(settings)
        try:
            coarse = cls().solve(replace(problem, settings=settings), lambda line: None)
        except (InfeasibleError, InputError) as e:
            return rows, f"{settings.soc_levels} levels: {e}"
        rows.append({"soc_levels": settings.soc_levels,
                     "level_current_a": resolution.level_current_a(settings, problem.vehicle.battery),
                     **_objective_columns(problem, coarse), **_torque_points(settings)})
    return rows + (control_grid_rows(problem) if control_grid else []), None


def control_grid_rows(problem: Problem) -> list:
    """For a method with a control grid of its own (``Solver.finer_controls``), the row of the
    same problem at the same levels with the finer control grid, marked ``finer_controls``
    (:func:`_set_estimate`); [] for the others, or where that solve is refused."""
    cls = solver(problem.settings.method)
    settings = cls.finer_controls(problem.settings)
    if settings is None:
        return []
    try:
        finer = cls().solve(replace(problem, settings=settings), lambda line: None)
    except (InfeasibleError, InputError) as e:  # the bound then lacks the control grid's error: said, not dropped
        return [{"finer_controls": True, "refused": f"{settings.soc_levels} levels x {settings.torque_points} torque "
                                                     f"points: {e}"}]
    return [{"soc_levels": settings.soc_levels, "level_current_a": resolution.level_current_a(settings, problem.vehicle.battery),
             **_objective_columns(problem, finer), **_torque_points(settings), "finer_controls": True}]


SIDE_BY_SIDE_MAX_STATES = 5e7  # steps x levels: a larger problem solves its coarser ones after it (memory)


def coarse_solves_beside(problem: Problem) -> Future | None:
    """:func:`coarse_solves` started in a second thread, to run beside the main solve (the kernels
    release the GIL), where this process may use more than one core (workbench.solvers.jit.threads)
    and the problem is not so large that the tables of both at once matter; None otherwise (they
    are then solved after it). The numbers are those of the solves one after the other; the
    thread draws no progress bars and is not waited for at exit (an interrupted run ends at
    once). Returns a Future of (rows, note); for a method with a control grid of its own (the grid
    method), a Future of its finer control grid's row alone (``future.control_grid_only``): that
    solve takes twice the main one's work, the coarser ones a third of it, so they are solved
    after the main solve in the caller's thread (Vail route, 150 levels x 21 points: 13.7 -> 10.7 s)."""
    from .. import progress
    from .jit import threads

    if threads() < 2 or problem.required.n_steps * (problem.settings.soc_levels + 1) > SIDE_BY_SIDE_MAX_STATES:
        return None
    problem.windows.extreme_decisions  # computed once, here, not by both threads at a time
    future = Future()
    future.control_grid_only = solver(problem.settings.method).finer_controls(problem.settings) is not None

    def run():
        try:
            with progress.silenced():
                future.set_result(control_grid_rows(problem) if future.control_grid_only else coarse_solves(problem))
        except BaseException as e:  # handed to the caller, which raises it as the solves in turn would
            future.set_exception(e)

    threading.Thread(target=run, name="workbench: coarser solves of the error estimate", daemon=True).start()
    return future


def replay_decisions(problem: Problem, result: OptimizationResult) -> dict:
    """Run a result's decisions forward through the continuous model: battery power from the
    power train (eq. 2.6 and the auxiliaries), current and SoC from eqs. 2.10 and 2.8 at the SoC
    reached so far, CO2 from the engine map."""
    win = problem.windows
    n = problem.required.n_steps
    dt = problem.required.step_s
    column = np.where(result.gear > 0, result.gear - 1, win.neutral)
    rows = np.arange(n)
    power = win.battery_power_w(rows, column, result.mode, result.motor_torque_nm)
    bat = problem.vehicle.battery
    soc = np.empty(n + 1)
    current = np.empty(n)
    pulse = count_transitions(problem.transitions, column, result.mode).battery_j  # TR.4, TR.5
    first_bad = kernels.replay_soc(float(result.soc[0]), power, pulse, bat.model, dt, soc, current)
    co2 = win.co2_rate_g_per_s(rows, column, result.mode, result.motor_torque_nm)
    return {"soc": soc, "battery_current_a": current, "co2_g_per_s": co2, "co2_g": float(co2.sum() * dt),
            "distance_m": problem.required.distance_m, "first_limit_broken": None if first_bad == n else int(first_bad)}


def check_replay(problem: Problem, result: OptimizationResult):
    """ReplayError unless the result's decisions keep every rule of the power train, the battery's
    limits, the SoC window and the end condition, and replay to its own SoC and CO2; records
    ``soc_final_replayed`` and the largest SoC deviation in the result's counts."""
    win, req, s = problem.windows, problem.required, problem.settings
    where = f"{problem.cycle.name}, method {result.method}"
    rows = np.arange(req.n_steps)
    column = np.where(result.gear > 0, result.gear - 1, win.neutral)
    broken = np.nonzero(~win.within_rules(rows, column, result.mode, result.motor_torque_nm))[0]
    if broken.size:
        t = int(broken[0])
        reason = win.explain(t, int(column[t]), int(result.mode[t]), float(result.motor_torque_nm[t])) or "a broken rule"
        raise ReplayError(f"{where}: step {t} (t = {req.time_s[t]:g} s): {reason} ({broken.size} such steps)")
    rp = replay_decisions(problem, result)
    dev = float(np.max(np.abs(rp["soc"] - result.soc)))
    result.counts["soc_final_replayed"] = float(rp["soc"][-1])
    result.counts["soc_replay_max_deviation"] = dev
    co2_dev = abs(rp["co2_g"] - result.co2_g) / max(abs(result.co2_g), 1e-9)
    if rp["first_limit_broken"] is not None:
        t = rp["first_limit_broken"]
        raise ReplayError(f"{where}: replayed forward, step {t} (t = {req.time_s[t]:g} s) breaks the battery's "
                          f"current limits at SoC {rp['soc'][t]:.5f}")
    bat = problem.vehicle.battery
    power = win.battery_power_w(rows, column, result.mode, result.motor_torque_nm)
    over = np.nonzero(~bat.power_within(power))[0]
    if over.size:
        t = int(over[0])
        raise ReplayError(f"{where}: step {t} (t = {req.time_s[t]:g} s): battery power {power[t] / 1000:.1f} kW beyond its limits")
    if dev > SOC_REPLAY_TOLERANCE or co2_dev > CO2_REPLAY_TOLERANCE:
        t = int(np.argmax(np.abs(rp["soc"] - result.soc) > SOC_REPLAY_TOLERANCE))
        if problem.vehicle.auxiliary_power_w > 0 and result.counts.get("rounded_to_level_steps"):
            hint = (f"; the exact-level method rounded {result.counts['rounded_to_level_steps']} fixed currents to a level "
                    "(with auxiliaries drawing, its levels cannot hold the SoC): use method 'mixed'")
        else:
            hint = f"; {solver(result.method).replay_hint}" if solver(result.method).replay_hint else ""
        raise ReplayError(f"{where}: the result does not replay: its SoC {result.soc[-1]:.5f} at the end, replayed "
                          f"{rp['soc'][-1]:.5f} (first apart by more than {SOC_REPLAY_TOLERANCE:g} at step {t}); CO2 "
                          f"{result.co2_g:.2f} g, replayed {rp['co2_g']:.2f} g{hint}")
    soc = rp["soc"]
    outside = np.nonzero((soc < s.soc_min - SOC_REPLAY_TOLERANCE) | (soc > s.soc_max + SOC_REPLAY_TOLERANCE))[0]
    if outside.size:
        t = int(outside[0])
        raise ReplayError(f"{where}: replayed forward, the SoC leaves the window [{s.soc_min}, {s.soc_max}] after step "
                          f"{t - 1}: {soc[t]:.5f}")
    target = final_target(problem)
    tol = max(SOC_REPLAY_TOLERANCE, solver(result.method).final_soc_tolerance_levels * s.delta_soc)
    if target is not None and soc[-1] < target - tol:
        raise ReplayError(f"{where}: replayed forward, the final SoC {soc[-1]:.5f} misses the target {target:.5f}")
    if isinstance(s.final_soc, (tuple, list)) and soc[-1] > final_ceiling(problem) + tol:
        raise ReplayError(f"{where}: replayed forward, the final SoC {soc[-1]:.5f} lies above the final window "
                          f"{list(s.final_soc)}")
    return rp


def replay(vehicle: Vehicle, cycle: DriveCycle, result: OptimizationResult) -> dict:
    """Run the result's decisions forward through the models (see :func:`replay_decisions`).

    Battery power from the power train (eq. 2.6 and the auxiliaries), the current and SoC from
    eqs. 2.10 and 2.8 at the SoC reached so far, the CO2 from the engine map.

    Parameters
    ----------
    vehicle : Vehicle
        The vehicle the result was computed for.
    cycle : DriveCycle
        Its cycle.
    result : OptimizationResult
        Its gear, mode and motor torque of every step, its settings and initial SoC are used.

    Returns
    -------
    dict
        ``soc`` (every sample, shape (n + 1,)), ``battery_current_a`` [A] and ``co2_g_per_s``
        [g/s] per step, ``co2_g`` [g], ``distance_m`` [m], and ``first_limit_broken`` (the first
        step whose current breaks the battery's limits, or None).
    """
    return replay_decisions(prepare(vehicle, cycle, result.settings, check=False), result)
