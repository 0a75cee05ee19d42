"""The entry point: a vehicle, a cycle and settings in, the optimal operation out (paper chs. 3-5)."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from ..errors import InputError
from ..models.conventional import reference_co2
from ..models.cycle import DriveCycle
from ..models.longitudinal import check_driveable, required_torques
from ..models.powertrain import battery_step, windows
from ..models.vehicle import DEFAULT_VEHICLE, Vehicle
from .base import Problem
from .registry import solver
from .result import OptimizationResult, build_result
from .settings import Settings


def load_vehicle(vehicle: Vehicle | str | None) -> Vehicle:
    return vehicle if isinstance(vehicle, Vehicle) else Vehicle.load(vehicle or DEFAULT_VEHICLE)


def load_cycle(cycle: DriveCycle | str) -> DriveCycle:
    return cycle if isinstance(cycle, DriveCycle) else DriveCycle.load(cycle)


def prepare(vehicle: Vehicle | str | None = None, cycle: DriveCycle | str = "NEDC", settings: Settings | None = None,
            check: bool = True, **overrides) -> Problem:
    """The problem every solver and the simulator work on: validated settings, the required
    torques (eqs. 2.1-2.5) and the power train's windows (ch. 4)."""
    vehicle = load_vehicle(vehicle)
    cycle = load_cycle(cycle)
    settings = replace(settings or Settings(), **overrides)
    settings.validate()
    if not vehicle.is_hybrid:
        raise InputError(vehicle.path or vehicle.name, "vehicle", "has no motor and battery: use conventional_co2()")
    if settings.recuperation_share is not None:
        vehicle = replace(vehicle, recuperation_share=settings.recuperation_share)
    req = required_torques(vehicle, cycle, settings.step_s)
    if check:
        check_driveable(vehicle, req, cycle.name)
    return Problem(vehicle, cycle, settings, req, windows(vehicle, req))


def optimize(vehicle: Vehicle | str | None = None, cycle: DriveCycle | str = "NEDC", settings: Settings | None = None,
             progress=None, with_reference: bool = True, **overrides) -> OptimizationResult:
    """Minimum-CO2 operation of a parallel hybrid over a cycle.

    ``overrides`` are Settings fields (``optimize(cycle="WLTC_3b", soc_levels=500)``).
    ``progress``: a callable taking a text line, for long runs.
    """
    started = time.perf_counter()
    problem = prepare(vehicle, cycle, settings, **overrides)
    method = solver(problem.settings.method)()
    say = progress or (lambda line: None)
    s = problem.settings
    say(f"{problem.cycle.name}: {problem.required.n_steps} steps of {problem.required.step_s:g} s, "
        f"{s.soc_levels + 1} SoC levels, method {s.method}")
    trajectory = method.solve(problem, say)
    result = build_result(problem, trajectory, s.method, method.assumptions, time.perf_counter() - started)
    if with_reference:
        result.reference = reference_co2(problem.cycle, s.step_s)
    return result


def replay(vehicle: Vehicle, cycle: DriveCycle, result: OptimizationResult) -> dict:
    """Run the result's decisions forward through the models.

    The motor current comes from the current map (eq. 2.6), the battery current from eq. 2.10
    at the SoC reached so far (exact U_i(SoC), R_i(SoC)), SoC from eq. 2.8, CO2 from the engine
    map. Returns the SoC trajectory and the CO2; they match the DP's to its battery resolution.
    """
    problem = prepare(vehicle, cycle, result.settings, check=False)
    win = problem.windows
    n = problem.required.n_steps
    dt = problem.required.step_s
    column = np.where(result.gear > 0, result.gear - 1, win.neutral)
    rows = np.arange(n)
    power = win.battery_power_w(rows, column, result.mode, result.motor_torque_nm)
    soc = np.empty(n + 1)
    soc[0] = result.soc[0]
    for t in range(n):
        _, soc[t + 1], _ = battery_step(problem.vehicle.battery, soc[t], power[t], dt)
    co2 = win.co2_rate_g_per_s(rows, column, result.mode, result.motor_torque_nm)
    return {"soc": soc, "co2_g_per_s": co2, "co2_g": float(co2.sum() * dt), "distance_m": problem.required.distance_m}
