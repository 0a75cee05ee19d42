"""The default method: exact SoC levels where the control is continuous, an interpolated
cost-to-go where the motor torque is fixed.

The paper's exact-level method (:mod:`.exact`) lands every transition on a level: a decision
whose battery current is fixed (electric driving at the required torque, the motor without
current and the auxiliaries drawing) must be rounded to a level, which wastes energy in the
friction brakes and makes the answer depend on the grid by several per cent. Here:

* continuous decisions (the hybrid mode's load-point shift or boost, recuperation, standstill
  charging) take every level step k their window allows, with the exact current of eq. 4.1 and
  the motor torque from the current map inverted (eq. 2.6), as in the paper;
* fixed decisions keep their exact battery current (eq. 2.10); the SoC they reach lies between
  levels, and the cost-to-go there is interpolated linearly (as DPM does for every decision);
* the forward pass starts at the initial SoC (a level or not) and re-optimises at the actual SoC with the
  tabulated U_i(SoC), R_i(SoC): continuous decisions are solved back to land exactly on a level,
  fixed decisions move the SoC by their exact current. The trajectory is therefore a forward
  simulation of the continuous model: its SoC and CO2 replay exactly.

The end condition is one-sided: the final SoC at or above the target (a fraction of a level of
extra charge may remain, which the result shows).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..errors import InfeasibleError
from ..models.battery_model import block_count, level_step_limits, most_soc_rate_per_s, widest_blocks
from . import kernels
from .base import Problem, Solver, Trajectory, backward_chunks, check_table_memory, check_work, final_target, final_values
from .diagnostics import raise_dead_step, raise_unreachable_end, raise_unreachable_window
from .exact import battery_blocks, kernel_drive, level_steps, stage_tables
from ..models.transitions import slot_of

@dataclass
class CostToGo:
    """The result of the mixed method's backward pass: ``values[t]`` the cost-to-go [g] on the SoC
    grid at the start of step t, and the boundary line below which the end cannot be reached."""

    values: np.ndarray
    boundary: object          # kernels.Boundary
    soc0: float
    delta_soc: float
    cost: np.ndarray          # the stage costs of the continuous decisions (n, B, K)
    fixed: object             # kernels.FixedDecisions
    fixed_column: np.ndarray
    fixed_mode: np.ndarray
    fixed_torque: np.ndarray
    battery: object           # the pack (workbench.models.battery_model.BatteryModel)
    target: float | None
    evaluated: int
    stage_evaluations: int

    def at(self, t: int, soc) -> np.ndarray:
        """V_t at any SoC, for an array: kernels._grid_value vectorised (linear between levels, inf
        outside the grid and below the boundary line; in the cell the boundary cuts, linear from
        the boundary point to the feasible node above)."""
        b_soc, b_value = float(self.boundary.soc_lo[t]), float(self.boundary.value_lo[t])
        row = self.values[t]
        x = row.shape[0]
        s = np.atleast_1d(np.asarray(soc, float))
        y = (s - self.soc0) / self.delta_soc
        j = np.clip(np.floor(y).astype(np.int64), 0, x - 2)
        a = y - j
        lo, hi = row[j], row[j + 1]
        with np.errstate(invalid="ignore"):
            v = np.where(a < 1e-9, lo, np.where(a > 1 - 1e-9, hi, lo + a * (hi - lo)))
        v = np.where(np.isfinite(lo) | (a < 1e-9), v, np.where(a > 1 - 1e-9, hi, np.inf))
        v = np.where(np.isfinite(hi) | (a > 1 - 1e-9), v, np.where(a < 1e-9, lo, np.inf))
        v = np.where((y < -1e-9) | (y > x - 1 + 1e-9), np.inf, v)
        if not np.isnan(b_value):  # the cell the boundary line cuts
            node = self.soc0 + (j + 1) * self.delta_soc
            cut = ~np.isfinite(v) & ~np.isfinite(lo) & np.isfinite(hi) & (y >= -1e-9) & (y <= x - 1 + 1e-9)
            with np.errstate(invalid="ignore", divide="ignore"):
                inside = np.where(node - b_soc < 1e-12, hi, b_value + (s - b_soc) / (node - b_soc) * (hi - b_value))
            inside = np.where(np.isnan(inside), np.inf, inside)  # a boundary point of infinite value: inf, not NaN
            v = np.where(cut, inside, v)
        return np.where(s < b_soc - 1e-12, np.inf, v)

    def best_decision(self, t: int, co2_g_per_s, battery_power_w, soc: float, step_s: float, battery, window) -> int:
        """The candidate of a step (CO2 rate [g/s] and battery terminal power [W] of each decision)
        with the least CO2 dt + V_t(SoC after it) among those the pack (``battery``, a
        BatteryModel) allows from ``soc`` whose next SoC stays in ``window`` (lo, hi): the compiled
        kernels.best_candidate_on_plan, the same numbers as :meth:`at`; -1 if none is finite. Row
        ``t`` of this cost-to-go is the V of the SoC after the decision (the terminal-value
        interface of workbench.solvers.values)."""
        plan = kernels.PlanValues(self.values[t], kernels.SocAxis(self.soc0, self.delta_soc), float(self.boundary.soc_lo[t]),
                                  float(self.boundary.value_lo[t]))
        return int(kernels.best_candidate_on_plan(co2_g_per_s, battery_power_w, float(soc), float(step_s), battery,
                                                  kernels.SocWindow(*map(float, window)), plan))

    def at_reference(self, t: int, soc) -> np.ndarray:
        """The same, one kernel call per SoC (what :meth:`at` is tested against)."""
        b_soc, b_value = float(self.boundary.soc_lo[t]), float(self.boundary.value_lo[t])
        row = self.values[t]
        return np.array([kernels._grid_value(row, self.soc0, self.delta_soc, float(s), b_soc, b_value)
                         for s in np.atleast_1d(soc)])


@dataclass(frozen=True)
class StageTablesOfProblem:
    """What :meth:`MixedSolver.tables` computes once per problem (every array over its steps)."""

    block_of_level: np.ndarray
    sub: object               # kernels.LevelSteps of the continuous decisions
    cost: np.ndarray          # (n, B, K)
    span: np.ndarray          # (n, B, 2)
    fixed: object             # kernels.FixedDecisions
    f_column: np.ndarray
    f_mode: np.ndarray
    f_torque: np.ndarray
    extremes: object          # kernels.GridControls of the window ends (the boundary line)
    battery: object           # the pack (BatteryModel)
    stage_evaluations: int
    drive: object             # kernels.Drive: the windows (clipped to the charge limits on the boundary line)
    limits: object            # kernels.LevelLimits: the current limits of every level
    blocks: object = None     # BatteryBlocks: the pack in each voltage block
    slots: int = 1            # 1: the cheapest decision per level step; S: the cheapest per slot (cost (n, B, K, S))

    def undriveable_steps(self) -> np.ndarray:
        """(n,) True where no decision of the step is feasible from any SoC level."""
        return undriveable_steps(self.cost, self.fixed)


def fixed_decisions(problem: Problem, blocks, levels):
    """kernels.FixedDecisions at this resolution (the level step of each decision from each
    voltage block: eq. 2.10 with the block's U_i, R_i, eq. 4.1 inverted), and per decision its
    column, mode and motor torque (n, F)."""
    valid, column, mode, torque, power, cost = problem.windows.extreme_decisions  # resolution independent
    count = valid.sum(axis=1)
    step = np.empty((valid.shape[0], block_count(blocks), valid.shape[1]))
    kernels.fixed_level_steps(count, power, blocks, levels, step)
    return kernels.FixedDecisions(count, cost, power, step), column, mode, torque


def level_limits(battery, soc_grid, block_of_level, blocks, sub, levels):
    """The current limits of every SoC level for the mixed recursion, and the voltage blocks
    whose tables hold every decision a level of the block allows.

    SoC-dependent limits (the battery table's current columns) hold at the SoC a step starts from
    (the forward pass, the grid method, the replay). The level methods' blocks take one limit per
    block, the least over its levels (battery_model.voltage_blocks): conservative, and a bias no
    level refinement removes (issue 26: 0.02 g/km on the NEDC with limits 8-40 A over SoC 0.5-0.7,
    twice the converged error estimate). Here the blocks' stage tables go up to the *largest*
    limit over the block's levels, and each level keeps to its own limits in the recursion
    (kernels.LevelLimits: the battery's rule battery_model.level_steps_within, the one
    kernels.exact_stage_costs applies per block, and battery_model.level_step_bounds for the fixed
    decisions). Constant limits: the blocks as they are, no level bound.

    Returns
    -------
    (BatteryBlocks, kernels.LevelLimits)
    """
    x = len(soc_grid)
    if not battery.soc_dependent_limits:
        wide = np.full(x, np.iinfo(np.int32).max, np.int64)
        return blocks, kernels.LevelLimits(-wide, wide, np.full(x, -np.inf), np.full(x, np.inf))
    soc = np.ascontiguousarray(soc_grid, dtype=float)
    k_min, k_max, x_min, x_max = np.empty(x, np.int64), np.empty(x, np.int64), np.empty(x), np.empty(x)
    # the continuous decisions' level steps (1/substeps of a level) and the fixed decisions' real-valued
    # ones (whole levels) within each level's own current limits: one rule, one tolerance
    level_step_limits(battery.model, soc, sub.discharge_current_a, sub.charge_current_a, sub.k_lo, sub.k_hi,
                      k_min, k_max, np.empty(x), np.empty(x))
    level_step_limits(battery.model, soc, levels.discharge_current_a, levels.charge_current_a, levels.k_lo, levels.k_hi,
                      np.empty(x, np.int64), np.empty(x, np.int64), x_min, x_max)
    return widest_blocks(battery, soc_grid, block_of_level, blocks), kernels.LevelLimits(k_min, k_max, x_min, x_max)


def finite_span(cost):
    """(n, B, 2): the first and one past the last level-step index with a finite cost."""
    finite = np.isfinite(cost)
    K = cost.shape[2]
    first = np.where(finite.any(axis=2), np.argmax(finite, axis=2), 0)
    last = np.where(finite.any(axis=2), K - np.argmax(finite[:, :, ::-1], axis=2), 0)
    return np.stack([first, last], axis=2).astype(np.int64)


def undriveable_steps(cost, fixed) -> np.ndarray:
    """(n,) True where no decision of the step is feasible from any SoC level: no finite
    continuous cost and no fixed decision within the pack's limits."""
    return ~np.isfinite(cost).any(axis=(1, 2)) & ~np.isfinite(fixed.level_step).any(axis=(1, 2))


def drive_steps(drive, part: slice):
    """kernels.Drive of the steps ``part`` only (views: every array of the windows and of the maps'
    rows is over the steps; the maps themselves and the electrics are not)."""
    win, motor, engine = drive.win, drive.motor, drive.engine
    return kernels.Drive(type(win)(*(a[part] for a in win)),
                         motor._replace(**{f: getattr(motor, f)[part] for f in motor._fields if f != "map"}),
                         engine._replace(**{f: getattr(engine, f)[part] for f in engine._fields if f != "map"}), drive.elec)


def reach_band(battery, step_s: float, x: int, m: int, soc_grid, delta_soc: float, reachable_from):
    """The levels first[j] <= i < last[j] the recursion computes at each of its m steps: all of
    them, or (``reachable_from = (soc, lead)``) those a SoC can be at after j + lead steps from
    ``soc``, the pack's largest current flowing in every step (eq. 2.8), with the cell around it."""
    first, last = np.zeros(m, np.int64), np.full(m, x, np.int64)
    if reachable_from is None:
        return first, last
    soc, lead = reachable_from
    per_step = most_soc_rate_per_s(battery) * step_s / delta_soc  # levels per step, at most (eq. 2.8)
    if not np.isfinite(per_step) or per_step > x:
        return first, last
    # the band grows by whole levels: a decision moving up to per_step (a real number of levels)
    # from the band's edge lands in a cell whose far node is floor(per_step) + 1 levels out
    grow = np.floor(per_step) + 1.0
    centre = (float(soc) - float(soc_grid[0])) / delta_soc
    radius = (np.arange(m) + int(lead)) * grow
    first[:] = np.clip(np.floor(centre - radius - 1e-9), 0, x)
    last[:] = np.clip(np.ceil(centre + radius + 1e-9) + 1, 0, x)
    return first, last


class MixedSolver(Solver):
    name = "mixed"
    substeps = 1    # continuous decisions every 1/substeps of a level in the backward pass (V interpolated between)
    sublevels = 16  # the forward pass also tries landings 1/16 of a level apart around the best level (V interpolated)
    label = "mixed (exact levels for continuous decisions, interpolated for fixed ones)"
    work_rate_per_s = 20e6
    compiled_kernels = ("exact_stage_costs", "fixed_level_steps", "boundary_line", "mixed_backward", "mixed_forward",
                        "_grid_value", "replay_soc")
    colour = "#1f77b4"
    convergence_levels = (135, 270, 540, 1080)
    # the planner times this method rather than counting it: the level steps a (step, level) takes
    # are on average those of the motor's largest battery current (half the range from full charge
    # to full discharge; measured 20-29 on the NEDC at 0.2-1.5 of the motor and 1-4 strings), at
    # 100e6 transitions a second, plus its tables, 2e-4 s a step. Measured with the test suite
    # running beside it on 2 cores (NEDC, 1-4 strings, 0.2-1.5 of the motor): the figure was 1.1-2.9
    # times the time taken. Its time guard (work_rate_per_s) keeps a busier machine's rate: it
    # refuses, where the planner plans.
    study_work_factor = 1.5
    planning_rate_per_s = 100e6
    planning_s_per_step = 2e-4

    @classmethod
    def planned_transitions_per_state(cls, settings, vehicle) -> float:
        """Half the level steps from the motor's largest battery current on charge to it on discharge (eq. 4.1)."""
        from . import resolution

        bat = vehicle.battery
        i_motor = resolution.motor_battery_current_a(vehicle)
        return (min(bat.peak_discharge_current_a, i_motor) + min(bat.peak_charge_current_a, i_motor)) / (
            2 * resolution.level_current_a(settings, bat)) + 1
    assumptions = (
        "Mixed method: continuous decisions take exact level steps (eq. 4.1); decisions with a fixed battery power "
        "(electric driving at the required torque, the motor without current) keep their exact current and the "
        "cost-to-go is interpolated linearly between levels; in the backward pass U_i and R_i are those of the "
        "source level's voltage block (the current limits those of the source level), the forward pass re-optimises at the actual SoC with the tabulated U_i(SoC), "
        "R_i(SoC), so the trajectory is a forward simulation of the model. The final SoC ends at or above the target.",
    )

    def tables(self, problem: Problem, say=None, slots: int = 1) -> "StageTablesOfProblem":
        """Everything the backward recursion reads that does not depend on the end condition: the
        stage costs of the continuous decisions and the fixed decisions of every step, per voltage
        block (and the extreme decisions the boundary line follows). Computed once per problem; a
        receding-horizon controller with a deterministic preview slices them for every plan
        (workbench.control.predictive), so each plan costs only its recursion."""
        say = say or (lambda line: None)
        settings, req, win = problem.settings, problem.required, problem.windows
        bat = problem.vehicle.battery
        n = req.n_steps
        soc_grid = problem.soc_grid
        x = len(soc_grid)
        block_of_level, blocks = battery_blocks(bat, soc_grid, settings.blocks)
        levels = level_steps(problem)
        R = self.substeps  # continuous decisions every 1/R of a level in the backward pass
        sub = kernels.LevelSteps(R * levels.k_lo, R * levels.k_hi, levels.discharge_current_a / R, levels.charge_current_a / R)
        blocks, limits = level_limits(bat, soc_grid, block_of_level, blocks, sub, levels)
        B, K = int(block_of_level[-1]) + 1, sub.k_hi - sub.k_lo + 1
        check_table_memory(problem, (n * B * K * 20 + (n + 1) * x * 8) * slots, "the stage costs and the stored cost-to-go")
        t0 = time.perf_counter()
        stage, n_eval = stage_tables(problem, blocks, sub, slots, False)
        fixed, f_column, f_mode, f_torque = fixed_decisions(problem, blocks, levels)
        say(f"stage costs: {n_eval:,} continuous decisions and {int(fixed.count.sum()):,} fixed ones in "
            f"{time.perf_counter() - t0:.2f} s")
        valid, _, _, _, power, fixed_cost = win.extreme_decisions
        if slots == 1:
            cost = stage.cost_g[..., 0]
            span = finite_span(cost)
        else:  # (n, B, S, K): each slot's level steps in a row, and each slot's span
            cost = np.ascontiguousarray(stage.cost_g.transpose(0, 1, 3, 2))
            n_, b_, s_, k_ = cost.shape
            span = finite_span(cost.reshape(n_, b_ * s_, k_)).reshape(n_, b_, s_, 2)
        del stage
        return StageTablesOfProblem(block_of_level, sub, cost, span, fixed, f_column, f_mode, f_torque,
                                    kernels.GridControls(fixed_cost, power, valid), bat.model, int(n_eval),
                                    kernel_drive(problem), limits, blocks, slots)

    def backward(self, problem: Problem, say=None, terminal_value_g=None, tables: "StageTablesOfProblem | None" = None,
                 start: int = 0, end: int | None = None, reachable_from: tuple[float, int] | None = None) -> "CostToGo":
        """The backward pass alone: the cost-to-go V_t on the SoC grid of every step (and the
        boundary line of the lowest SoC that can still reach the end). ``terminal_value_g`` (one
        value per SoC level) replaces the end condition: a receding-horizon controller prices the
        charge left at its horizon's end with it (workbench.control.predictive). ``tables`` (from
        :meth:`tables` of this problem) and ``start``, ``end``: the recursion over steps
        start..end-1 only, from tables computed once; V_0 of the result is then V_start.
        ``reachable_from=(soc, lead)``: V is wanted only at the SoCs the battery can reach in
        ``lead`` steps (and one more per step of the window) from ``soc``; the recursion computes
        those levels alone and leaves inf elsewhere. A level of the band needs the next step's
        values only within one step's reach of it, which the next band holds, so every value of
        the band is that of the full recursion."""
        say = say or (lambda line: None)
        settings, req = problem.settings, problem.required
        n = req.n_steps
        end = n if end is None else int(end)
        if not 0 <= start < end <= n:
            raise ValueError(f"steps {start}..{end} are not inside the problem's 0..{n}")
        m = end - start
        soc_grid = problem.soc_grid
        x = len(soc_grid)
        tb = tables if tables is not None else self.tables(problem, say)
        if m == n:  # a whole solve: its recursion's length, said or refused before it starts
            levels_of_block = np.bincount(tb.block_of_level, minlength=tb.cost.shape[1])
            transitions = float(((tb.span[..., 1] - tb.span[..., 0]) * levels_of_block).sum() + tb.fixed.count.sum() * x)
            check_work(problem, transitions, f"{problem.cycle.name}: the backward recursion", say)
        t1 = time.perf_counter()
        part = slice(start, end)
        cost, span = tb.cost[part], tb.span[part]
        fixed = kernels.FixedDecisions(tb.fixed.count[part], tb.fixed.cost_g[part], tb.fixed.battery_power_w[part],
                                       tb.fixed.level_step[part])
        extremes = kernels.GridControls(tb.extremes.cost_g[part], tb.extremes.battery_power_w[part], tb.extremes.valid[part])
        drive = drive_steps(tb.drive, part)
        values = np.empty((m + 1, x))
        boundary = kernels.Boundary(np.full(m + 1, np.nan), np.full(m + 1, np.nan), np.full(m + 1, -1, np.int64))
        if terminal_value_g is None:
            target = final_target(problem)
            end_soc = soc_grid[0] if target is None else max(target, soc_grid[0])
            values[m] = final_values(problem, soc_grid)  # at or above the target (and within a final window)
            boundary.value_lo[m] = 0.0 if end_soc > soc_grid[0] else np.nan
        else:
            target, end_soc = None, soc_grid[0]
            values[m] = np.asarray(terminal_value_g, float)
        boundary.soc_lo[m] = end_soc
        kernels.boundary_line(extremes, drive, tb.battery, req.step_s, boundary, float(soc_grid[0]), float(soc_grid[-1]))
        first, last = reach_band(tb.battery, req.step_s, x, m, soc_grid, float(settings.delta_soc), reachable_from)
        steps = kernels.ContinuousSteps(cost, span, tb.block_of_level, tb.sub.k_lo, self.substeps, tb.limits)
        axis = kernels.SocAxis(float(soc_grid[0]), float(settings.delta_soc))
        band = kernels.Band(first, last)
        evaluated = 0
        ranges = backward_chunks(problem, say) if m == n else [(0, m)]
        for t_start, t_end in ranges:
            evaluated += kernels.mixed_backward(steps, fixed, values, extremes, drive, tb.battery, req.step_s, axis,
                                                boundary, band, t_start, t_end)
        say(f"backward recursion: {evaluated:,} transitions in {time.perf_counter() - t1:.2f} s")
        return CostToGo(values, boundary, float(soc_grid[0]), float(settings.delta_soc), cost, fixed, tb.f_column[part],
                        tb.f_mode[part], tb.f_torque[part], tb.battery, target, evaluated, tb.stage_evaluations)

    def solve(self, problem: Problem, say) -> Trajectory:
        if problem.settings.transitions != "free":
            return self.solve_with_slots(problem, say)
        settings, req = problem.settings, problem.required
        n = req.n_steps
        soc_grid = problem.soc_grid
        ahead = self.backward(problem, say)
        values, boundary, cost, fixed = ahead.values, ahead.boundary, ahead.cost, ahead.fixed
        f_column, f_mode, f_torque = ahead.fixed_column, ahead.fixed_mode, ahead.fixed_torque
        battery, target, evaluated, n_eval = ahead.battery, ahead.target, ahead.evaluated, ahead.stage_evaluations
        K, B = cost.shape[2], cost.shape[1]
        s_start = float(settings.initial_soc)  # the forward pass starts at the initial SoC, on a level or not
        if not np.isfinite(kernels._grid_value(values[0], float(soc_grid[0]), float(settings.delta_soc), s_start,
                                               boundary.soc_lo[0], boundary.value_lo[0])):
            raise_dead_step(problem, np.nonzero(undriveable_steps(cost, fixed))[0])
            raise_unreachable_window(problem, s_start)
            raise_unreachable_end(problem, np.isfinite(values), s_start, target)
        out = kernels.Choice(np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n), np.empty(n), np.empty(n), np.empty(n),
                             np.empty(n + 1))
        done = kernels.mixed_forward(s_start, kernels.SocAxis(float(soc_grid[0]), float(settings.delta_soc)), values,
                                     kernel_drive(problem), fixed, kernels.FixedChoices(f_column, f_mode, f_torque), battery,
                                     req.step_s, self.sublevels, boundary, out)
        if done < n:
            raise InfeasibleError(f"{problem.cycle.name}: the forward pass found no feasible decision at step {done} "
                                  f"(t = {req.time_s[done]:g} s, SoC {out.soc[done]:.5f}) although the backward pass "
                                  f"did; refine the SoC levels", step=done)
        counts = {"stage_evaluations": int(n_eval), "transitions_evaluated": int(evaluated),
                  "level_steps_per_time_step": K, "voltage_blocks": B, "fixed_decisions": int(fixed.count.sum()),
                  "backward_value_g": float(kernels._grid_value(values[0], float(soc_grid[0]), float(settings.delta_soc),
                                                                s_start, boundary.soc_lo[0], boundary.value_lo[0]))}
        return Trajectory(column=out.column, mode=out.mode, motor_torque_nm=out.motor_torque_nm,
                          battery_current_a=out.battery_current_a, battery_power_w=out.battery_power_w, soc=out.soc,
                          co2_g=out.cost_g, objective_g=float(out.cost_g.sum()), counts=counts)

    # ---- starts and shifts priced by physics (issue 26): the slot of the step before as a state ----
    def backward_with_slots(self, problem: Problem, say=None):
        """The backward pass on (slot of the step before, SoC level): kernels.mixed_backward_slots.
        Returns (values (n+1, S, X), boundary, slots (kernels.Slots), tables)."""
        say = say or (lambda line: None)
        req = problem.required
        n = req.n_steps
        soc_grid = problem.soc_grid
        x = len(soc_grid)
        energies = problem.transitions
        S = energies.n_slots
        tb = self.tables(problem, say, slots=S)
        levels_of_block = np.bincount(tb.block_of_level, minlength=tb.cost.shape[1])
        transitions = float(((tb.span[..., 1] - tb.span[..., 0]) * levels_of_block[None, :, None]).sum()
                            + tb.fixed.count.sum() * x + n * x * S * S / 4)
        check_work(problem, transitions, f"{problem.cycle.name}: the backward recursion (with starts and shifts)", say)
        t1 = time.perf_counter()
        valid, column, mode = problem.windows.extreme_decisions[:3]
        fixed_slot = np.ascontiguousarray(slot_of(column, mode), dtype=np.int64)
        allowed = np.zeros((n, S), bool)
        for f in range(valid.shape[1]):
            allowed[np.arange(n)[valid[:, f]], fixed_slot[valid[:, f], f]] = True
        slots = kernels.Slots(np.ascontiguousarray(energies.battery_j), allowed, fixed_slot, np.full((n + 1, S), np.nan),
                              int(energies.initial_slot))
        values = np.empty((n + 1, S, x))
        boundary = kernels.Boundary(np.full(n + 1, np.nan), np.full(n + 1, np.nan), np.full(n + 1, -1, np.int64))
        target = final_target(problem)
        end_soc = soc_grid[0] if target is None else max(target, soc_grid[0])
        values[n] = final_values(problem, soc_grid)[None, :]
        boundary.value_lo[n] = 0.0 if end_soc > soc_grid[0] else np.nan
        slots.boundary_value[n] = boundary.value_lo[n]
        boundary.soc_lo[n] = end_soc
        kernels.boundary_line(tb.extremes, tb.drive, tb.battery, req.step_s, boundary, float(soc_grid[0]),
                              float(soc_grid[-1]))
        first, last = reach_band(tb.battery, req.step_s, x, n, soc_grid, float(problem.settings.delta_soc), None)
        steps = kernels.ContinuousSteps(tb.cost, tb.span, tb.block_of_level, tb.sub.k_lo, self.substeps, tb.limits)
        axis = kernels.SocAxis(float(soc_grid[0]), float(problem.settings.delta_soc))
        evaluated = 0
        for t_start, t_end in backward_chunks(problem, say):
            evaluated += kernels.mixed_backward_slots(steps, tb.fixed, slots, values, tb.extremes, tb.drive, tb.battery,
                                                      tb.blocks, req.step_s, axis, boundary, kernels.Band(first, last),
                                                      t_start, t_end)
        say(f"backward recursion (the slot of the step before as a state: {S} slots): {evaluated:,} transitions in "
            f"{time.perf_counter() - t1:.2f} s")
        return values, boundary, slots, tb, evaluated

    def solve_with_slots(self, problem: Problem, say) -> Trajectory:
        """:meth:`solve` with starts and shifts priced (settings.transitions "physics")."""
        settings, req = problem.settings, problem.required
        n = req.n_steps
        soc_grid = problem.soc_grid
        values, boundary, slots, tb, evaluated = self.backward_with_slots(problem, say)
        s_start = float(settings.initial_soc)
        axis = kernels.SocAxis(float(soc_grid[0]), float(settings.delta_soc))
        v0 = kernels._grid_value(values[0, slots.initial], axis.first, axis.step, s_start, boundary.soc_lo[0],
                                 slots.boundary_value[0, slots.initial])
        if not np.isfinite(v0):
            raise_dead_step(problem, np.nonzero(undriveable_steps(tb.cost.min(axis=2), tb.fixed))[0])
            raise_unreachable_window(problem, s_start)
            raise_unreachable_end(problem, np.isfinite(values.min(axis=1)), s_start, final_target(problem))
        out = kernels.Choice(np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n), np.empty(n), np.empty(n), np.empty(n),
                             np.empty(n + 1))
        done = kernels.mixed_forward_slots(s_start, axis, values, tb.drive, tb.fixed,
                                           kernels.FixedChoices(tb.f_column, tb.f_mode, tb.f_torque), slots, tb.battery,
                                           req.step_s, self.sublevels, boundary, out)
        if done < n:
            raise InfeasibleError(f"{problem.cycle.name}: the forward pass found no feasible decision at step {done} "
                                  f"(t = {req.time_s[done]:g} s, SoC {out.soc[done]:.5f}) although the backward pass "
                                  f"did; refine the SoC levels", step=done)
        counts = {"stage_evaluations": int(tb.stage_evaluations), "transitions_evaluated": int(evaluated),
                  "level_steps_per_time_step": tb.cost.shape[3], "voltage_blocks": tb.cost.shape[1],
                  "fixed_decisions": int(tb.fixed.count.sum()), "slots": int(slots.allowed.shape[1]),
                  "backward_value_g": float(v0)}
        return Trajectory(column=out.column, mode=out.mode, motor_torque_nm=out.motor_torque_nm,
                          battery_current_a=out.battery_current_a, battery_power_w=out.battery_power_w, soc=out.soc,
                          co2_g=out.cost_g, objective_g=float(out.cost_g.sum()), counts=counts)
