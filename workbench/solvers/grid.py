"""The grid method that DPM and DynaProg users know.

The motor torque on a control grid within each mode's window (``torque_points`` points; one
point where the torque is fixed), the next SoC off the state grid, the cost-to-go interpolated
linearly between grid points; the forward pass re-optimises at the actual SoC. The windows of
every mode come from :mod:`workbench.models.powertrain`.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from ..errors import InfeasibleError
from ..models.powertrain import CONTINUOUS_MODES, Mode
from . import kernels
from ..models.battery_model import socs_after_pulses
from ..models.transitions import count_transitions, slot_of
from .base import Problem, Solver, Trajectory, backward_chunks, check_table_memory, check_work, final_boundary_value, final_target, final_values
from .diagnostics import dead_grid_steps, diagnose_grid, raise_dead_step, raise_unreachable_window

GEAR_MODES = (Mode.HYBRID, Mode.RECUPERATION, Mode.ELECTRIC, Mode.ENGINE_ALONE, Mode.FRICTION_BRAKING)
NEUTRAL_MODES = (Mode.STANDSTILL_CHARGING, Mode.STANDSTILL_OFF)
MOVING_NEUTRAL_MODES = (Mode.RECUPERATION, Mode.ELECTRIC, Mode.FRICTION_BRAKING)


def grid_controls(problem: Problem):
    """The controls of every step: per column, ``torque_points`` points across each continuous
    window and one point for each fixed-torque mode (continuous modes first, then the fixed ones:
    the order decides ties).

    Returns (kernels.GridControls, column (n, C), mode (n, C), motor torque (n, C))."""
    win, settings, dt = problem.windows, problem.settings, problem.required.step_s
    n = win.n_steps
    nu = settings.torque_points
    layout = []  # (column, mode, slots)
    # a P3 or P4 drives and brakes in neutral too (the motor turns with the wheels)
    neutral_modes = NEUTRAL_MODES + (MOVING_NEUTRAL_MODES if win.vehicle.motor_on_wheels else ())
    for c in range(win.n_gears + 1):
        for m in (neutral_modes if c == win.neutral else GEAR_MODES):
            layout.append((c, m, nu if CONTINUOUS_MODES[m] else 1))
    C = sum(k for _, _, k in layout)
    te = np.zeros((n, C))
    column = np.zeros((n, C), np.int64)
    mode = np.zeros((n, C), np.int64)
    valid = np.zeros((n, C), bool)
    frac = np.linspace(0.0, 1.0, nu)
    base = 0
    for c, m, k in layout:
        cols = slice(base, base + k)
        ok = win.allowed[:, c, m]
        lo, hi = win.motor_lo_nm[:, c, m], win.motor_hi_nm[:, c, m]
        column[:, cols] = c
        mode[:, cols] = m
        valid[:, cols] = ok[:, None]
        if k > 1:
            te[:, cols] = lo[:, None] + frac[None, :] * (hi - lo)[:, None]
        else:  # electric driving at the required torque, or the motor without current
            te[:, base] = win.sampled_torques(lo, hi, m, 1)[:, 0]
        base += k
    rows, cols = np.nonzero(valid)  # the power train evaluated where a mode is allowed only (a third of the entries)
    at = (rows, column[rows, cols], mode[rows, cols], te[rows, cols])
    p_batt, co2 = np.zeros((n, C)), np.zeros((n, C))
    p_batt[rows, cols] = win.battery_power_w(*at)
    co2[rows, cols] = win.co2_rate_g_per_s(*at) * dt
    valid &= problem.vehicle.battery.power_within(p_batt)
    return kernels.GridControls(co2, p_batt, valid), column, mode, te


class GridSolver(Solver):
    name = "grid"
    label = "grid (DPM-style, interpolated cost-to-go)"
    work_rate_per_s = 6e6
    study_settings = ("torque_points",)  # its resolution study halves the torque points too
    compiled_kernels = ("grid_backward", "grid_forward", "grid_backward_slots", "grid_forward_slots", "_grid_value",
                        "replay_soc")
    colour = "#2ca02c"
    transitions = ("physics", "free")  # the slot of the step before as a state: solve_with_slots
    convergence_levels = (100, 200, 400)
    study_work_factor = 1.0
    assumptions = (
        "Grid method: the motor torque takes torque_points values across each mode's window; the cost-to-go is "
        "interpolated linearly in SoC; the lowest feasible SoC of every step (the boundary line: the most charging "
        "control just reaches the next step's) bounds the infeasible region, and the cell it cuts is interpolated to "
        "the boundary point (DPM's boundary-line method); the forward pass re-optimises at the actual SoC with "
        "U_i(SoC) and R_i(SoC).",
    )

    @classmethod
    def planned_transitions_per_state(cls, settings, vehicle) -> float:
        """Every torque point of every gear and neutral."""
        return settings.torque_points * (vehicle.n_gears + 1)

    @classmethod
    def default_levels(cls, settings, vehicle) -> int:
        from .resolution import GRID_LEVELS_PER_UNIT_SOC

        return max(int(round(GRID_LEVELS_PER_UNIT_SOC * (settings.soc_max - settings.soc_min))), 10)

    @classmethod
    def coarser(cls, settings):
        from dataclasses import replace

        return replace(settings, soc_levels=max(settings.soc_levels // 2, 2), torque_points=max(settings.torque_points // 2 + 1, 2))

    @classmethod
    def finer_controls(cls, settings):
        """Twice the torque intervals (2 n - 1 points: the old ones and one between each two), the
        same levels. Each coarser solve of the study keeps every second torque point of the one
        before (21, 11, 6 points: every 0.05, 0.1, 0.2 of the window), so where the optimum sits
        on a point all three share they agree while the control grid is far from the continuous
        decision: on the contract's tiny problems 2 % above the brute force with an error bar of 0."""
        from dataclasses import replace

        return replace(settings, torque_points=2 * settings.torque_points - 1)

    def solve(self, problem: Problem, say) -> Trajectory:
        if problem.settings.transitions != "free":
            return self.solve_with_slots(problem, say)
        bat = problem.vehicle.battery
        req, settings = problem.required, problem.settings
        dt = req.step_s
        soc_grid = problem.soc_grid
        controls, column, mode, te = grid_controls(problem)
        n, C = controls.cost_g.shape
        check_table_memory(problem, (n + 1) * len(soc_grid) * 8, "the stored cost-to-go")
        check_work(problem, float(controls.valid.sum()) * len(soc_grid), f"{problem.cycle.name}: the backward recursion", say, "grid")
        values = np.empty((n + 1, len(soc_grid)))
        target = final_target(problem)
        end = soc_grid[0] if target is None else max(target, soc_grid[0])
        values[n] = final_values(problem, soc_grid)  # at or above the target (and within a final window)
        boundary = kernels.Boundary(np.full(n + 1, np.nan), np.full(n + 1, np.nan), np.full(n + 1, -1, np.int64))
        boundary.soc_lo[n] = end
        boundary.value_lo[n] = final_boundary_value(problem, end, soc_grid[0])
        model = bat.model
        t0 = time.perf_counter()
        evaluated = 0
        for t_start, t_end in backward_chunks(problem, say):
            evaluated += kernels.grid_backward(controls, soc_grid, model, dt, values, boundary, t_start, t_end)
        say(f"backward recursion: {evaluated:,} state x control evaluations in {time.perf_counter() - t0:.2f} s")
        s_start = float(settings.initial_soc)  # the forward pass starts at the initial SoC, on a level or not
        if not np.isfinite(kernels._grid_value(values[0], float(soc_grid[0]), float(settings.delta_soc), s_start,
                                               boundary.soc_lo[0], boundary.value_lo[0])):
            raise_dead_step(problem, dead_grid_steps(problem, controls))
            raise_unreachable_window(problem, s_start)
            diagnose_grid(problem, boundary, s_start, target)
        choice = np.empty(n, np.int64)
        soc_path = np.empty(n + 1)
        done = kernels.grid_forward(s_start, controls, soc_grid, model, dt, values, boundary, choice, soc_path)
        if done < n:
            raise InfeasibleError(f"{problem.cycle.name}: the forward pass found no feasible control at step {done} "
                                  f"(t = {req.time_s[done]:g} s, SoC {soc_path[done]:.5f}): refine the SoC grid", step=done)
        rows = np.arange(n)
        p = controls.battery_power_w[rows, choice]
        co2 = controls.cost_g[rows, choice]
        return Trajectory(column=column[rows, choice], mode=mode[rows, choice], motor_torque_nm=te[rows, choice],
                          battery_current_a=bat.current_from_power_a(soc_path[:-1], p), battery_power_w=p, soc=soc_path,
                          co2_g=co2, objective_g=float(co2.sum()),
                          counts={"state_control_evaluations": int(evaluated), "controls_per_step": C})

    def backward_with_slots(self, problem: Problem, say) -> "SlotRecursion":
        """The backward recursion of :meth:`solve_with_slots` (kernels.grid_backward_slots), with the
        controls it was taken over and its boundary line for each slot (kernels.SlotBoundary)."""
        bat = problem.vehicle.battery
        req = problem.required
        dt = req.step_s
        soc_grid = problem.soc_grid
        x = len(soc_grid)
        controls, column, mode, te = grid_controls(problem)
        n, C = controls.cost_g.shape
        slots = control_slots(problem, controls, column, mode)
        S = slots.allowed.shape[1]
        check_table_memory(problem, (n + 1) * x * S * 8, "the stored cost-to-go")
        check_work(problem, float(controls.valid.sum()) * x + n * x * S * S / 4,
                   f"{problem.cycle.name}: the backward recursion", say, "grid")
        values = np.empty((n + 1, S, x))
        target = final_target(problem)
        end = soc_grid[0] if target is None else max(target, soc_grid[0])
        values[n] = final_values(problem, soc_grid)[None, :]
        lines = kernels.SlotBoundary(np.full((n + 1, S), np.nan), np.full((n + 1, S), np.nan))  # one line per slot
        lines.soc[n], lines.value[n] = end, final_boundary_value(problem, end, soc_grid[0])
        model = bat.model
        t0 = time.perf_counter()
        evaluated = 0
        for t_start, t_end in backward_chunks(problem, say):
            evaluated += kernels.grid_backward_slots(controls, slots, soc_grid, model, dt, values, lines, t_start, t_end)
        say(f"backward recursion (the slot of the step before as a state: {S} slots): {evaluated:,} state x control "
            f"evaluations in {time.perf_counter() - t0:.2f} s")
        return SlotRecursion(controls, column, mode, te, slots, values, lines, evaluated)

    def solve_with_slots(self, problem: Problem, say) -> Trajectory:
        """:meth:`solve` with starts and shifts priced (settings.transitions "physics"): the slot of
        the step before as a state (kernels.grid_backward_slots, grid_forward_slots)."""
        bat = problem.vehicle.battery
        req, settings = problem.required, problem.settings
        dt = req.step_s
        soc_grid = problem.soc_grid
        model = bat.model
        target = final_target(problem)
        controls, column, mode, te, slots, values, lines, evaluated = self.backward_with_slots(problem, say)
        n, C = controls.cost_g.shape
        S = slots.allowed.shape[1]
        s_start = float(settings.initial_soc)
        if not np.isfinite(kernels._grid_value(values[0, slots.initial], float(soc_grid[0]), float(settings.delta_soc),
                                               s_start, lines.soc[0, slots.initial], lines.value[0, slots.initial])):
            raise_dead_step(problem, dead_grid_steps(problem, controls))
            raise_unreachable_window(problem, s_start)
            diagnose_grid(problem, shared_boundary_line(problem, controls), s_start, target)
        choice = np.empty(n, np.int64)
        soc_path = np.empty(n + 1)
        done = kernels.grid_forward_slots(s_start, controls, slots, soc_grid, model, dt, values, lines, choice, soc_path)
        if done < n:
            raise InfeasibleError(f"{problem.cycle.name}: the forward pass found no feasible control at step {done} "
                                  f"(t = {req.time_s[done]:g} s, SoC {soc_path[done]:.5f}): refine the SoC grid", step=done)
        rows = np.arange(n)
        p = controls.battery_power_w[rows, choice]
        co2 = controls.cost_g[rows, choice]
        col, mo = column[rows, choice], mode[rows, choice]
        pulse = count_transitions(problem.transitions, col, mo).battery_j
        soc_from = np.empty(n)
        socs_after_pulses(model, soc_path, np.ascontiguousarray(pulse, dtype=float), soc_from)
        return Trajectory(column=col, mode=mo, motor_torque_nm=te[rows, choice],
                          battery_current_a=bat.current_from_power_a(soc_from, p), battery_power_w=p, soc=soc_path,
                          co2_g=co2, objective_g=float(co2.sum()),
                          counts={"state_control_evaluations": int(evaluated), "controls_per_step": C, "slots": S})


class SlotRecursion(NamedTuple):
    """What the grid method's backward recursion with slots leaves (:meth:`GridSolver.backward_with_slots`)."""

    controls: "kernels.GridControls"
    column: np.ndarray           # (n, C) each control's column
    mode: np.ndarray             # (n, C) each control's mode
    motor_torque_nm: np.ndarray  # (n, C) each control's motor torque
    slots: "kernels.Slots"
    values: np.ndarray           # (n+1, S, X) the cost-to-go by the slot of the step before
    lines: "kernels.SlotBoundary"  # one boundary line for each slot
    evaluated: int


def shared_boundary_line(problem: Problem, controls) -> "kernels.Boundary":
    """One boundary line for all slots, pulses aside (kernels.boundary_line: no cost-to-go needed):
    what :func:`diagnose_grid` reads to say where a grid problem fails."""
    n, soc_grid = controls.cost_g.shape[0], problem.soc_grid
    target = final_target(problem)
    boundary = kernels.Boundary(np.full(n + 1, np.nan), np.full(n + 1, np.nan), np.full(n + 1, -1, np.int64))
    boundary.soc_lo[n] = soc_grid[0] if target is None else max(target, soc_grid[0])
    kernels.boundary_line(controls, None, problem.vehicle.battery.model, problem.required.step_s, boundary,
                          float(soc_grid[0]), float(soc_grid[-1]))
    return boundary


def control_slots(problem: Problem, controls, column, mode) -> "kernels.Slots":
    """kernels.Slots of the grid's controls: each control's slot (workbench.models.transitions),
    the slots each step allows, the pulses of the problem's transitions."""
    energies = problem.transitions
    n, S = controls.cost_g.shape[0], energies.n_slots
    slot = np.ascontiguousarray(slot_of(column, mode), dtype=np.int64)
    allowed = np.zeros((n, S), bool)
    rows, cols = np.nonzero(controls.valid)
    allowed[rows, slot[rows, cols]] = True
    return kernels.Slots(np.ascontiguousarray(energies.battery_j), allowed, slot, np.full((n + 1, S), np.nan),
                         int(energies.initial_slot))
