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

The charge-sustaining end (the default, ``final_soc = "sustain"``) is soft: a first backward pass
with the hard end (V_n = 0 at or above the target, inf below) gives the marginal price of charge,
lambda = -dV_0/dSoC at the initial SoC; a second pass ends on V_n = lambda (target - SoC) over
SOFT_END_LEVELS levels below the target (0 above it, inf below the band). The hard end made V near
the end a step function of the SoC; interpolated between levels, it let the forward pass arrive a
fraction of a level short and buy the rest with a burst of standstill charging (issue 26: the
last step on 6 of 10 cycles, up to +0.12 g/km). The result may end up to the band below the
target; its headline g/km is the CO2 with the charge it lacks priced at lambda (the rule of
workbench.solvers.base.soc_corrected_co2_g), the raw CO2 and the deficit are shown beside it. A
target, a window or a free end the user gives stays hard: the final SoC at or above the target (a
fraction of a level of extra charge may remain, which the result shows).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..errors import InfeasibleError, InputError
from ..models.battery_model import block_count, blocks_between, level_step_limits, most_soc_rate_per_s, widest_blocks
from . import kernels
from ..units import KM_PER_M
from .base import (Problem, Solver, Trajectory, backward_chunks, check_table_memory, check_work, final_boundary_value, final_target, final_values,
                   study_objective_g, soc_corrected_co2_g, soft_end_applies, soft_end_lowest_soc, soft_final_values)
from .diagnostics import raise_dead_step, raise_unreachable_end, raise_unreachable_window
from .exact import STAGE_RANGE_BYTES, battery_blocks, kernel_drive, level_steps, stage_costs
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
    offset: np.ndarray | None = None  # (n+1,) the level of column 0 of each stored row (a corridor's band); None: 0

    def row_soc0(self, t: int) -> float:
        """The SoC of column 0 of the stored row ``values[t]``."""
        return self.soc0 if self.offset is None else self.soc0 + int(self.offset[t]) * self.delta_soc

    def at(self, t: int, soc) -> np.ndarray:
        """V_t at any SoC, for an array: kernels._grid_value vectorised (linear between levels, inf
        outside the grid and below the boundary line; in the cell the boundary cuts, linear from
        the boundary point to the feasible node above)."""
        b_soc, b_value = float(self.boundary.soc_lo[t]), float(self.boundary.value_lo[t])
        row = self.values[t]
        x = row.shape[0]
        s0 = self.row_soc0(t)
        s = np.atleast_1d(np.asarray(soc, float))
        y = (s - s0) / self.delta_soc
        j = np.clip(np.floor(y).astype(np.int64), 0, x - 2)
        a = y - j
        lo, hi = row[j], row[j + 1]
        with np.errstate(invalid="ignore"):
            v = np.where(a < 1e-9, lo, np.where(a > 1 - 1e-9, hi, lo + a * (hi - lo)))
        v = np.where(np.isfinite(lo) | (a < 1e-9), v, np.where(a > 1 - 1e-9, hi, np.inf))
        v = np.where(np.isfinite(hi) | (a > 1 - 1e-9), v, np.where(a < 1e-9, lo, np.inf))
        v = np.where((y < -1e-9) | (y > x - 1 + 1e-9), np.inf, v)
        if not np.isnan(b_value):  # the cell the boundary line cuts
            node = s0 + (j + 1) * self.delta_soc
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
        plan = kernels.PlanValues(self.values[t], kernels.SocAxis(self.row_soc0(t), self.delta_soc), float(self.boundary.soc_lo[t]),
                                  float(self.boundary.value_lo[t]))
        return int(kernels.best_candidate_on_plan(co2_g_per_s, battery_power_w, float(soc), float(step_s), battery,
                                                  kernels.SocWindow(*map(float, window)), plan))

    def at_reference(self, t: int, soc) -> np.ndarray:
        """The same, one kernel call per SoC (what :meth:`at` is tested against)."""
        b_soc, b_value = float(self.boundary.soc_lo[t]), float(self.boundary.value_lo[t])
        row = self.values[t]
        return np.array([kernels._grid_value(row, self.row_soc0(t), self.delta_soc, float(s), b_soc, b_value)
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
    # (n,) the block column 0 of step t's tables holds (a corridor stores only its band's blocks); None: 0
    block_first: np.ndarray | None = None

    def levels_of_stored_blocks(self) -> np.ndarray:
        """(n, B stored): the levels of the block each column of step t's tables holds (0 beyond
        the blocks): what the work estimates weigh each table's level steps by."""
        counts = np.bincount(self.block_of_level)
        cols = self.first_blocks()[:, None] + np.arange(self.cost.shape[1])[None, :]
        return np.where(cols < counts.shape[0], counts[np.minimum(cols, counts.shape[0] - 1)], 0)

    def first_blocks(self, part=slice(None)) -> np.ndarray:
        """``block_first`` of the steps ``part`` (zeros where every block is stored)."""
        if self.block_first is None:
            return np.zeros(self.cost[part].shape[0], np.int64)
        return np.ascontiguousarray(self.block_first[part])

    def undriveable_steps(self) -> np.ndarray:
        """(n,) True where no decision of the step is feasible from any SoC level."""
        return undriveable_steps(self.cost, self.fixed)


def fixed_decisions(problem: Problem, blocks, levels, segments=None, stored_blocks=None):
    """kernels.FixedDecisions at this resolution (the level step of each decision from each
    voltage block: eq. 2.10 with the block's U_i, R_i, eq. 4.1 inverted), and per decision its
    column, mode and motor torque (n, F). ``segments`` (:func:`stored_blocks`): only the blocks of
    each segment of steps, from column 0 (NaN beyond them)."""
    valid, column, mode, torque, power, cost = problem.windows.extreme_decisions  # resolution independent
    count = valid.sum(axis=1)
    if segments is None:
        step = np.empty((valid.shape[0], block_count(blocks), valid.shape[1]))
        kernels.fixed_level_steps(count, power, blocks, levels, step)
    else:
        step = np.full((valid.shape[0], stored_blocks, valid.shape[1]), np.nan)
        for a, b, lo, hi in segments:
            part = np.empty((b - a, hi - lo, valid.shape[1]))
            kernels.fixed_level_steps(count[a:b], np.ascontiguousarray(power[a:b]), blocks_between(blocks, lo, hi), levels, part)
            step[a:b, :hi - lo] = part
    return kernels.FixedDecisions(count, cost, power, step), column, mode, torque


#: the steps of a segment whose stage tables hold one range of voltage blocks (a corridor's)
BLOCK_SEGMENT_STEPS = 64


def stored_blocks(block_of_level, corridor, n: int):
    """The voltage blocks a corridor's stage tables hold: per segment of BLOCK_SEGMENT_STEPS steps
    (a, b) the blocks lo..hi-1 of every level its band holds at those steps, as [(a, b, lo, hi)];
    None without a corridor (every block, every step)."""
    if corridor is None:
        return None
    first, last = corridor
    out = []
    for a in range(0, n, BLOCK_SEGMENT_STEPS):
        b = min(n, a + BLOCK_SEGMENT_STEPS)
        i_lo = int(np.min(first[a:b]))
        i_hi = max(int(np.max(last[a:b])), i_lo + 1)
        out.append((a, b, int(block_of_level[i_lo]), int(block_of_level[min(i_hi, len(block_of_level)) - 1]) + 1))
    return out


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
    rest = tuple(range(1, cost.ndim))  # (n, B, K), or (n, B, S, K) with the slots
    return ~np.isfinite(cost).any(axis=rest) & ~np.isfinite(fixed.level_step).any(axis=(1, 2))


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


#: the band below the charge-sustaining target the soft end prices [SoC levels] (see the module's
#: docstring). Measured on the 9 drivable shipped cycles at the default levels, bands of 1, 2, 3, 4, 6
#: and 10 levels: 6 is the least with no standstill charging in the last step on any of them (4
#: leaves it on the WLTC 3a, 3 on the WLTC 3b, 2 on the HWFET); the optima end 1.5-4.6 levels short,
#: inside the band, and the corrected g/km moves by at most 0.003 between 6 and 10 levels
SOFT_END_LEVELS = 6.0
#: the half-width of the central difference of V_0 that gives the price of charge [SoC levels]
PRICE_SPAN_LEVELS = 5


def marginal_price_g_per_soc(ahead: "CostToGo", soc: float, span_levels: float) -> float | None:
    """The marginal price of charge at the start, lambda = -dV_0/dSoC at ``soc`` [g CO2 per unit of
    SoC]: the central difference of the cost-to-go V_0 over +-``span_levels`` levels, one-sided
    where one side is infeasible or outside the grid.

    Parameters
    ----------
    ahead : CostToGo
        A backward pass (with the hard end).
    soc : float
        The initial SoC.
    span_levels : float
        The half-width of the difference [SoC levels].

    Returns
    -------
    float or None
        lambda [g/unit SoC]; None where V_0 is finite on neither side.
    """
    h = span_levels * ahead.delta_soc
    lo, mid, hi = ahead.at(0, np.array([soc - h, soc, soc + h]))
    if np.isfinite(lo) and np.isfinite(hi):
        return float((lo - hi) / (2 * h))
    if np.isfinite(mid) and np.isfinite(hi):
        return float((mid - hi) / h)
    if np.isfinite(lo) and np.isfinite(mid):
        return float((lo - mid) / h)
    return None


class MixedSolver(Solver):
    name = "mixed"
    substeps = 1    # continuous decisions every 1/substeps of a level in the backward pass (V interpolated between)
    sublevels = 16  # the forward pass also tries landings 1/16 of a level apart around the best level (V interpolated)
    label = "mixed (exact levels for continuous decisions, interpolated for fixed ones)"
    work_rate_per_s = 20e6
    compiled_kernels = ("exact_stage_costs", "fixed_level_steps", "boundary_line", "mixed_backward", "mixed_forward",
                        "mixed_backward_slots", "mixed_forward_slots",
                        "_grid_value", "replay_soc")
    colour = "#1f77b4"
    transitions = ("physics", "free")  # the slot of the step before as a state: solve_with_slots
    # the soft charge-sustaining end may leave the final SoC up to its band below the target (priced)
    final_soc_tolerance_levels = SOFT_END_LEVELS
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
        "R_i(SoC), so the trajectory is a forward simulation of the model. The final SoC ends at or above the target "
        "where the user gives a target, a window or a free end. Charge-sustaining (the default), the end is soft: up to "
        f"{SOFT_END_LEVELS:g} SoC levels below the initial SoC, the charge the end lacks priced at the marginal price of "
        "charge (the slope of the cost-to-go at the initial SoC, from a first pass with the hard end); the g/km shown "
        "is the CO2 with that price added (SoC-corrected), the raw CO2 and the deficit beside it.",
    )

    def tables(self, problem: Problem, say=None, slots: int = 1) -> "StageTablesOfProblem":
        """Everything the backward recursion reads that does not depend on the end condition: the
        stage costs of the continuous decisions and the fixed decisions of every step, per voltage
        block (and the extreme decisions the boundary line follows). Computed once per problem; a
        receding-horizon controller with a deterministic preview slices them for every plan
        (workbench.control.predictive), so each plan costs only its recursion."""
        say = say or (lambda line: None)
        memo = self.__dict__.get("_tables_memo")  # solve_in_corridor: the solves of one corridor share its tables
        if memo is not None and memo[0] is problem and memo[1] == slots and memo[2] is self.corridor:
            return memo[3]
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
        stored = x if self.corridor is None else int(max(np.max(self.corridor[1] - self.corridor[0]), 2))  # a corridor's band
        segments = stored_blocks(block_of_level, self.corridor, n)  # a corridor: only the blocks of its band
        B_stored = B if segments is None else int(max(hi - lo for _, _, lo, hi in segments))
        check_table_memory(problem, (n * B_stored * K * 8 + (n + 1) * stored * 8) * slots + STAGE_RANGE_BYTES,
                           "the stage costs and the stored cost-to-go")
        t0 = time.perf_counter()
        cost, n_eval = stage_costs(problem, blocks, sub, slots, segments=segments, stored_blocks=B_stored)  # (n, B, S, K)
        fixed, f_column, f_mode, f_torque = fixed_decisions(problem, blocks, levels, segments, B_stored)
        block_first = np.zeros(n, np.int64)
        for a, b, lo, _ in segments or ():
            block_first[a:b] = lo
        say(f"stage costs: {n_eval:,} continuous decisions and {int(fixed.count.sum()):,} fixed ones in "
            f"{time.perf_counter() - t0:.2f} s")
        valid, _, _, _, power, fixed_cost = win.extreme_decisions
        n_, b_, s_, k_ = cost.shape
        if slots == 1:
            cost = cost.reshape(n_, b_, k_)  # a view: the slot axis has one entry
            span = finite_span(cost)
        else:  # (n, B, S, K): each slot's level steps in a row, and each slot's span
            span = finite_span(cost.reshape(n_, b_ * s_, k_)).reshape(n_, b_, s_, 2)
        tables = StageTablesOfProblem(block_of_level, sub, cost, span, fixed, f_column, f_mode, f_torque,
                                      kernels.GridControls(fixed_cost, power, valid), bat.model, int(n_eval),
                                      kernel_drive(problem), limits, blocks, slots, block_first)
        if memo is not None:
            self._tables_memo = (problem, slots, self.corridor, tables)
        return tables

    def backward(self, problem: Problem, say=None, terminal_value_g=None, tables: "StageTablesOfProblem | None" = None,
                 start: int = 0, end: int | None = None, reachable_from: tuple[float, int] | None = None,
                 terminal_boundary: tuple[float, float] | None = None) -> "CostToGo":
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
        the band is that of the full recursion. ``terminal_boundary=(soc, value)`` with
        ``terminal_value_g``: the lowest SoC the end allows and V_n there (the boundary line starts
        from it, as from the target of the hard end; without it, from the grid's first level)."""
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
            levels_of_block = tb.levels_of_stored_blocks()
            transitions = float(((tb.span[..., 1] - tb.span[..., 0]) * levels_of_block).sum() + tb.fixed.count.sum() * x)
            check_work(problem, transitions, f"{problem.cycle.name}: the backward recursion", say)
        t1 = time.perf_counter()
        part = slice(start, end)
        cost, span = tb.cost[part], tb.span[part]
        fixed = kernels.FixedDecisions(tb.fixed.count[part], tb.fixed.cost_g[part], tb.fixed.battery_power_w[part],
                                       tb.fixed.level_step[part])
        extremes = kernels.GridControls(tb.extremes.cost_g[part], tb.extremes.battery_power_w[part], tb.extremes.valid[part])
        drive = drive_steps(tb.drive, part)
        offset, width = self._storage(m, n, start, x)
        packed = self._compressed(m, n, start)
        values = np.empty((m + 1, width))
        boundary = kernels.Boundary(np.full(m + 1, np.nan), np.full(m + 1, np.nan), np.full(m + 1, -1, np.int64))
        if terminal_value_g is None:
            target = final_target(problem)
            end_soc = soc_grid[0] if target is None else max(target, soc_grid[0])
            values[m] = self._stored_row(final_values(problem, soc_grid), offset[m], width, packed)  # at or above the target
            boundary.value_lo[m] = final_boundary_value(problem, end_soc, soc_grid[0])
        else:
            target, end_soc = None, soc_grid[0]
            values[m] = self._stored_row(np.asarray(terminal_value_g, float), offset[m], width, packed)
            if terminal_boundary is not None:
                end_soc, boundary.value_lo[m] = float(terminal_boundary[0]), float(terminal_boundary[1])
        boundary.soc_lo[m] = end_soc
        kernels.boundary_line(extremes, drive, tb.battery, req.step_s, boundary, float(soc_grid[0]), float(soc_grid[-1]))
        first, last = reach_band(tb.battery, req.step_s, x, m, soc_grid, float(settings.delta_soc), reachable_from)
        if start == 0:
            first, last = self._corridor_band(first, last, m, n)
        steps = kernels.ContinuousSteps(cost, span, tb.block_of_level, tb.sub.k_lo, self.substeps, tb.limits,
                                        tb.first_blocks(part))
        axis = kernels.SocAxis(float(soc_grid[0]), float(settings.delta_soc))
        band = kernels.Band(first, last, offset)
        evaluated = 0
        ranges = backward_chunks(problem, say) if m == n else [(0, m)]
        for t_start, t_end in ranges:
            evaluated += kernels.mixed_backward(steps, fixed, values, extremes, drive, tb.battery, req.step_s, axis,
                                                boundary, band, t_start, t_end)
        say(f"backward recursion: {evaluated:,} transitions in {time.perf_counter() - t1:.2f} s")
        return CostToGo(values, boundary, float(soc_grid[0]), float(settings.delta_soc), cost, fixed, tb.f_column[part],
                        tb.f_mode[part], tb.f_torque[part], tb.battery, target, evaluated, tb.stage_evaluations,
                        offset if packed else None)

    #: the levels first[t] <= i < last[t] a whole backward pass computes at each step (the SoC
    #: corridor of :meth:`solve_in_corridor`); None: every level
    corridor = None

    def solve(self, problem: Problem, say) -> Trajectory:
        if problem.settings.corridor_soc is not None:
            return self.solve_in_corridor(problem, say)
        return self.solve_once(problem, say)

    #: the corridor is accepted where twice its width lowers the objective by at most this fraction
    #: of it (the change, per km, is added to the result's error bar: counts['corridor_gap_g_per_km']).
    #: A charge-depleting optimum is flat along the SoC path (charge is worth about the grid's price
    #: all along the trip), so wider corridors keep finding marginally better paths: on the Vail
    #: route +-0.08 against +-0.16 of SoC differ by 0.008 %.
    CORRIDOR_TOLERANCE = 1e-4

    def solve_in_corridor(self, problem: Problem, say) -> Trajectory:
        """Coarse to fine (``settings.corridor_soc`` = w): the problem at a quarter of its levels
        (half where a quarter is refused), starts and shifts free, places the corridor; then the
        problem at its own levels with the backward pass computing only the levels within w of the
        coarse optimum's SoC at each step (the cost-to-go elsewhere infinite: the corridor is a
        constraint of the fine solve). A fine optimum that comes within two levels of the
        corridor's edge (where the edge is not the window's) may be held by it: the corridor is
        widened (w doubled) and solved again. One that lies inside is checked against the corridor
        of twice the width and accepted where that gives the same optimum (to 1e-9 of it): an
        optimum that keeps off the edge can still be only the best path inside the corridor (the DP
        is not convex); "the same" is to :attr:`CORRIDOR_TOLERANCE` of it, the change going into the
        error bar. Past the window, the full recursion. The result is the wider solve's;
        ``counts['corridor_soc']`` the narrower width that gave the same.

        The work of the fine passes is that of the corridor's levels, not the window's: for a large
        pack a band of a few per cent of the window. Only the band is stored (``Band.offset``: row
        t of the cost-to-go holds the corridor's levels of step t), so the memory is the band's too."""
        from dataclasses import replace

        s = problem.settings
        quiet = lambda line: None  # noqa: E731
        coarse, factor = None, None
        # the coarse solve places the corridor: with the problem's own transitions where its tables
        # fit (starts and shifts priced move the SoC path: electric first rather than blended), else
        # with starts and shifts free (one slot: a fraction of the memory)
        tries = [(f, tr) for f in (4, 2) for tr in dict.fromkeys((s.transitions, "free"))]
        for factor, transitions in tries:
            cs = replace(s, soc_levels=max(s.soc_levels // factor, 2), corridor_soc=None, transitions=transitions)
            try:
                coarse = MixedSolver().solve_once(replace(problem, settings=cs), quiet)
                break
            except (InfeasibleError, InputError):
                continue
        if coarse is None:
            say("corridor: the coarse solves are refused; the full recursion")
            tr = self.solve_once(problem, say)
            tr.counts["corridor"] = "none: the coarse solves at a quarter and half the levels were refused"
            return tr
        n = problem.required.n_steps
        grid = problem.soc_grid
        x, s0, ds = len(grid), float(grid[0]), float(s.delta_soc)
        self._tables_memo = (None, None, None, None)  # the fine solves below share the tables (problem, slots, corridor, tables)
        w, widened = float(s.corridor_soc), 0
        path = np.asarray(coarse.soc, float)  # (n+1,): the corridor of every stored row, the end's too
        before = None  # (w, trajectory, objective, mean levels) of the last corridor that held no optimum at its edge
        while w < s.soc_max - s.soc_min:
            first = np.clip(np.floor((path - w - s0) / ds - 1e-9), 0, x).astype(np.int64)
            last = np.clip(np.ceil((path + w - s0) / ds + 1e-9) + 1, 0, x).astype(np.int64)
            self.corridor = (first, last)
            try:
                tr = self.solve_once(problem, say)
            except InfeasibleError:
                tr = None
            held = tr is None
            if tr is not None:
                lv = (np.asarray(tr.soc) - s0) / ds
                held = bool((((first > 0) & (lv < first + 2.0)) | ((last < x) & (lv > last - 3.0))).any())
            if held:
                before = None
            else:
                j = study_objective_g(problem, tr)
                if before is not None and before[2] - j <= self.CORRIDOR_TOLERANCE * max(1.0, abs(j)):
                    gap = max(before[2] - j, 0.0) / (problem.required.distance_m * KM_PER_M)
                    tr.counts.update({"corridor_soc": before[0], "corridor_widened": widened - 1,
                                      "corridor_coarse_levels": int(x // factor), "corridor_coarse_transitions": transitions,
                                      "corridor_mean_levels": before[3], "corridor_checked_levels": float(np.mean(last - first)),
                                      "corridor_gap_g_per_km": gap})
                    say(f"corridor: +-{before[0]:.4g} of SoC around the optimum at {x // factor} levels gives the optimum "
                        f"of twice its width to {gap:.2g} g/km (added to the error bar)")
                    return tr
                before = (w, tr, j, float(np.mean(last - first)))
                say(f"corridor: +-{w:.4g} of SoC gives {j:.6f} g; checking it against twice the width")
            if held:
                say(f"corridor: +-{w:.4g} of SoC holds the optimum at its edge; widened")
            w, widened = 2 * w, widened + 1
        self.corridor = None
        tr = self.solve_once(problem, say)
        tr.counts.update({"corridor_soc": None, "corridor_widened": widened, "corridor": "widened to the whole window"})
        return tr

    def _corridor_band(self, first, last, m: int, n: int):
        """The reach band intersected with the corridor, for a whole backward pass (m == n)."""
        if self.corridor is None or m != n:
            return first, last
        return np.maximum(first, self.corridor[0][:n]), np.minimum(last, self.corridor[1][:n])

    def _storage(self, m: int, n: int, start: int, x: int):
        """The stored rows of a backward pass: (offset (m+1,), width). Every level (offset 0, width
        x), or in a corridor only its band: row t holds levels corridor_first[t] .. + width - 1."""
        if not self._compressed(m, n, start):
            return np.zeros(m + 1, np.int64), x
        first, last = self.corridor
        return np.ascontiguousarray(first, dtype=np.int64), int(max(int(np.max(last - first)), 2))

    def _compressed(self, m: int, n: int, start: int) -> bool:
        """Whether a backward pass stores only the corridor's band (a whole pass in a corridor)."""
        return self.corridor is not None and m == n and start == 0

    def _stored_row(self, row, offset: int, width: int, compressed: bool):
        """A whole row of levels as stored from ``offset`` (inf beyond the grid and beyond the
        corridor's band at the end)."""
        row = np.asarray(row, float)
        if not compressed:
            return row
        out = np.full(width, np.inf)
        seg = row[offset:offset + width]
        out[:seg.shape[0]] = seg
        end = int(self.corridor[1][-1]) - offset
        out[max(end, 0):] = np.inf
        return out

    def solve_once(self, problem: Problem, say) -> Trajectory:
        """The mixed method's solve over the whole window (or :attr:`corridor`): the backward
        pass (with the soft end's second pass), the forward pass."""
        if problem.settings.transitions != "free":
            return self.solve_with_slots(problem, say)
        settings, req = problem.settings, problem.required
        n = req.n_steps
        soc_grid = problem.soc_grid
        tb = self.tables(problem, say)  # once: both passes read them
        hard = self.backward(problem, say, tables=tb)
        values, boundary, cost, fixed = hard.values, hard.boundary, hard.cost, hard.fixed
        target = hard.target
        s_start = float(settings.initial_soc)  # the forward pass starts at the initial SoC, on a level or not
        if not np.isfinite(hard.at(0, s_start)[0]):
            if hard.offset is not None:  # a corridor's band: the coarse-to-fine solve widens it
                raise InfeasibleError(f"{problem.cycle.name}: no feasible operation inside the SoC corridor")
            raise_dead_step(problem, np.nonzero(undriveable_steps(cost, fixed))[0])
            raise_unreachable_window(problem, s_start)
            raise_unreachable_end(problem, np.isfinite(values), s_start, target)
        ahead, price, evaluated = self._soft_end(problem, hard, tb, s_start, say)
        values, boundary = ahead.values, ahead.boundary
        f_column, f_mode, f_torque = ahead.fixed_column, ahead.fixed_mode, ahead.fixed_torque
        battery, n_eval = ahead.battery, ahead.stage_evaluations
        K, B = cost.shape[2], cost.shape[1]
        out = kernels.Choice(np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n), np.empty(n), np.empty(n), np.empty(n),
                             np.empty(n + 1))
        offset = ahead.offset if ahead.offset is not None else np.zeros(n + 1, np.int64)
        done = kernels.mixed_forward(s_start, kernels.SocAxis(float(soc_grid[0]), float(settings.delta_soc)), values,
                                     kernel_drive(problem), fixed, kernels.FixedChoices(f_column, f_mode, f_torque), battery,
                                     req.step_s, self.sublevels, boundary, out, offset)
        if done < n:
            raise InfeasibleError(f"{problem.cycle.name}: the forward pass found no feasible decision at step {done} "
                                  f"(t = {req.time_s[done]:g} s, SoC {out.soc[done]:.5f}) although the backward pass "
                                  f"did; refine the SoC levels", step=done)
        counts = {"stage_evaluations": int(n_eval), "transitions_evaluated": int(evaluated),
                  "level_steps_per_time_step": K, "voltage_blocks": B, "fixed_decisions": int(fixed.count.sum()),
                  "backward_value_g": float(kernels._grid_value(values[0], ahead.row_soc0(0), float(settings.delta_soc),
                                                                s_start, boundary.soc_lo[0], boundary.value_lo[0]))}
        correction = 0.0
        if price is not None:
            final = float(out.soc[-1])
            # the charge the end lacks, priced (the surplus above the target, as with the hard end, is not credited)
            correction = soc_corrected_co2_g(0.0, price, min(final, target), target)
            counts.update({"end_price_g_per_soc": price, "end_band_levels": SOFT_END_LEVELS,
                           "soc_deficit": max(target - final, 0.0), "end_correction_g": correction})
        raw = float(out.cost_g.sum())
        return Trajectory(column=out.column, mode=out.mode, motor_torque_nm=out.motor_torque_nm,
                          battery_current_a=out.battery_current_a, battery_power_w=out.battery_power_w, soc=out.soc,
                          co2_g=out.cost_g, objective_g=raw + correction, counts=counts, end_correction_g=correction)

    def _soft_end(self, problem: Problem, hard: "CostToGo", tb: "StageTablesOfProblem", s_start: float, say):
        """The cost-to-go the forward pass follows: for the charge-sustaining end, a second backward
        pass on the soft terminal value (base.soft_final_values) at the marginal price of charge of
        the hard pass ``hard`` at ``s_start``; else (a target, window or free end the user gives,
        or no positive price) ``hard`` itself. Returns (CostToGo, price [g/unit SoC] or None,
        transitions evaluated by both passes)."""
        if not soft_end_applies(problem.settings) or hard.target is None:
            return hard, None, hard.evaluated
        price = marginal_price_g_per_soc(hard, s_start, PRICE_SPAN_LEVELS)
        if price is None or not price > 0:  # charge worth nothing here: the hard end
            say("soft end: no positive price of charge at the initial SoC; the end stays hard")
            return hard, None, hard.evaluated
        terminal = soft_final_values(problem, problem.soc_grid, price, SOFT_END_LEVELS)
        lowest = soft_end_lowest_soc(problem, SOFT_END_LEVELS)  # the boundary line starts there (as from the hard target)
        soft = self.backward(problem, say, terminal_value_g=terminal, tables=tb,
                             terminal_boundary=(lowest, price * (hard.target - lowest)))
        if not np.isfinite(soft.at(0, s_start)[0]):  # cannot be (the soft end is the looser), but never a worse end
            return hard, None, hard.evaluated
        say(f"soft end: charge priced at {price:.4g} g per unit SoC over {SOFT_END_LEVELS:g} levels below the target")
        return soft, price, hard.evaluated + soft.evaluated

    # ---- starts and shifts priced by physics (issue 26): the slot of the step before as a state ----
    def backward_with_slots(self, problem: Problem, say=None, tables: "StageTablesOfProblem | None" = None,
                            terminal_value_g=None, terminal_boundary: tuple[float, float] | None = None):
        """The backward pass on (slot of the step before, SoC level): kernels.mixed_backward_slots.
        ``tables`` (:meth:`tables` with the slots), ``terminal_value_g`` and ``terminal_boundary``:
        as :meth:`backward` (one terminal value per level, the same for every slot). Returns
        (values (n+1, S, X), boundary, slots (kernels.Slots), tables, transitions evaluated)."""
        say = say or (lambda line: None)
        req = problem.required
        n = req.n_steps
        soc_grid = problem.soc_grid
        x = len(soc_grid)
        energies = problem.transitions
        S = energies.n_slots
        tb = tables if tables is not None else self.tables(problem, say, slots=S)
        levels_of_block = tb.levels_of_stored_blocks()
        transitions = float(((tb.span[..., 1] - tb.span[..., 0]) * levels_of_block[:, :, None]).sum()
                            + tb.fixed.count.sum() * x + n * x * S * S / 4)
        check_work(problem, transitions, f"{problem.cycle.name}: the backward recursion", say)
        t1 = time.perf_counter()
        slots = slots_of_steps(problem, slice(0, n))
        offset, width = self._storage(n, n, 0, x)
        packed = self._compressed(n, n, 0)
        values = np.empty((n + 1, S, width))
        boundary = slot_terminal(problem, values, slots, terminal_value_g, terminal_boundary,
                                 store=lambda row: self._stored_row(row, offset[n], width, packed))
        kernels.boundary_line(tb.extremes, tb.drive, tb.battery, req.step_s, boundary, float(soc_grid[0]),
                              float(soc_grid[-1]))
        first, last = reach_band(tb.battery, req.step_s, x, n, soc_grid, float(problem.settings.delta_soc), None)
        first, last = self._corridor_band(first, last, n, n)
        steps = kernels.ContinuousSteps(tb.cost, tb.span, tb.block_of_level, tb.sub.k_lo, self.substeps, tb.limits,
                                        tb.first_blocks())
        axis = kernels.SocAxis(float(soc_grid[0]), float(problem.settings.delta_soc))
        evaluated = 0
        for t_start, t_end in backward_chunks(problem, say):
            evaluated += kernels.mixed_backward_slots(steps, tb.fixed, slots, values, tb.extremes, tb.drive, tb.battery,
                                                      tb.blocks, req.step_s, axis, boundary,
                                                      kernels.Band(first, last, offset), (t_start, t_end))
        say(f"backward recursion (the slot of the step before as a state: {S} slots): {evaluated:,} transitions in "
            f"{time.perf_counter() - t1:.2f} s")
        return values, boundary, slots, tb, evaluated

    def solve_with_slots(self, problem: Problem, say) -> Trajectory:
        """:meth:`solve` with starts and shifts priced (settings.transitions "physics"); the soft
        charge-sustaining end as there (:meth:`_soft_end`), its price from V_0 of the slot the
        trip starts in."""
        settings, req = problem.settings, problem.required
        n = req.n_steps
        soc_grid = problem.soc_grid
        tb = self.tables(problem, say, slots=problem.transitions.n_slots)  # once: both passes read them
        values, boundary, slots, tb, evaluated = self.backward_with_slots(problem, say, tables=tb)
        s_start = float(settings.initial_soc)
        axis = kernels.SocAxis(float(soc_grid[0]), float(settings.delta_soc))
        offset = self._storage(n, n, 0, len(soc_grid))[0]  # the stored rows' first levels (0 without a corridor)
        packed = self._compressed(n, n, 0)
        hard = SlotCostToGo(values, boundary, slots, float(soc_grid[0]), float(settings.delta_soc), final_target(problem),
                            offset if packed else None)
        if not np.isfinite(hard.at(0, s_start)[0]):
            if packed:  # a corridor's band: the coarse-to-fine solve widens it
                raise InfeasibleError(f"{problem.cycle.name}: no feasible operation inside the SoC corridor")
            raise_dead_step(problem, np.nonzero(undriveable_steps(tb.cost.min(axis=2), tb.fixed))[0])
            raise_unreachable_window(problem, s_start)
            raise_unreachable_end(problem, np.isfinite(values.min(axis=1)), s_start, final_target(problem))
        price, target = None, hard.target
        if soft_end_applies(settings) and target is not None:
            price = marginal_price_g_per_soc(hard, s_start, PRICE_SPAN_LEVELS)
            if price is None or not price > 0:
                say("soft end: no positive price of charge at the initial SoC; the end stays hard")
                price = None
        if price is not None:
            lowest = soft_end_lowest_soc(problem, SOFT_END_LEVELS)
            soft = self.backward_with_slots(problem, say, tables=tb,
                                            terminal_value_g=soft_final_values(problem, soc_grid, price, SOFT_END_LEVELS),
                                            terminal_boundary=(lowest, price * (target - lowest)))
            ahead = SlotCostToGo(soft[0], soft[1], soft[2], hard.soc0, hard.delta_soc, None, hard.offset)
            if np.isfinite(ahead.at(0, s_start)[0]):
                say(f"soft end: charge priced at {price:.4g} g per unit SoC over {SOFT_END_LEVELS:g} levels below the target")
                values, boundary, slots, hard = soft[0], soft[1], soft[2], ahead
                evaluated += soft[4]
            else:
                price = None
        v0 = float(hard.at(0, s_start)[0])
        out = kernels.Choice(np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n), np.empty(n), np.empty(n), np.empty(n),
                             np.empty(n + 1))
        done = kernels.mixed_forward_slots(s_start, axis, values, tb.drive, tb.fixed,
                                           kernels.FixedChoices(tb.f_column, tb.f_mode, tb.f_torque), slots, tb.battery,
                                           req.step_s, self.sublevels, boundary, out, offset)
        if done < n:
            raise InfeasibleError(f"{problem.cycle.name}: the forward pass found no feasible decision at step {done} "
                                  f"(t = {req.time_s[done]:g} s, SoC {out.soc[done]:.5f}) although the backward pass "
                                  f"did; refine the SoC levels", step=done)
        counts = {"stage_evaluations": int(tb.stage_evaluations), "transitions_evaluated": int(evaluated),
                  "level_steps_per_time_step": tb.cost.shape[3], "voltage_blocks": tb.cost.shape[1],
                  "fixed_decisions": int(tb.fixed.count.sum()), "slots": int(slots.allowed.shape[1]),
                  "backward_value_g": v0}
        correction = 0.0
        if price is not None:
            final = float(out.soc[-1])
            correction = soc_corrected_co2_g(0.0, price, min(final, target), target)
            counts.update({"end_price_g_per_soc": price, "end_band_levels": SOFT_END_LEVELS,
                           "soc_deficit": max(target - final, 0.0), "end_correction_g": correction})
        raw = float(out.cost_g.sum())
        return Trajectory(column=out.column, mode=out.mode, motor_torque_nm=out.motor_torque_nm,
                          battery_current_a=out.battery_current_a, battery_power_w=out.battery_power_w, soc=out.soc,
                          co2_g=out.cost_g, objective_g=raw + correction, counts=counts, end_correction_g=correction)


    def plan_with_slots(self, problem, tables, start: int, end: int, terminal, soc: float, lead: int):
        """A windowed plan with the slot of the step before as a state: the mixed method's
        backward recursion on (slot, SoC level) (``kernels.mixed_backward_slots``, as
        ``MixedSolver.backward_with_slots`` runs it on a whole problem) over steps start..end-1 of
        the stage tables by slot (``tables``, computed once for the predicted cycle), with the
        terminal value ``terminal`` (None: the problem's end condition) at ``end``. The recursion
        runs from step start - 1 (its slots are those of the step being decided) without computing
        that step; ``reachable_from = (soc, lead)`` as :meth:`backward`'s. Returns one CostToGo per
        slot s (the slot of step start - 1), row j = V_{start+j} (a receding-horizon controller's
        plans: workbench.control.predictive)."""
        a = start - 1  # the step being decided: its slot is the state of V_start
        part = slice(a, end)
        m = end - a
        grid = problem.soc_grid
        x = len(grid)
        tb = tables
        energies = problem.transitions
        S = energies.n_slots
        dt = problem.required.step_s
        slots = slots_of_steps(problem, part)
        fixed = kernels.FixedDecisions(tb.fixed.count[part], tb.fixed.cost_g[part], tb.fixed.battery_power_w[part],
                                       tb.fixed.level_step[part])
        extremes = kernels.GridControls(tb.extremes.cost_g[part], tb.extremes.battery_power_w[part], tb.extremes.valid[part])
        drive = drive_steps(tb.drive, part)
        values = np.empty((m + 1, S, x))
        boundary = slot_terminal(problem, values, slots, terminal, None)
        kernels.boundary_line(extremes, drive, tb.battery, dt, boundary, float(grid[0]), float(grid[-1]))
        first, last = reach_band(tb.battery, dt, x, m, grid, float(problem.settings.delta_soc), (soc, lead))
        steps = kernels.ContinuousSteps(tb.cost[part], tb.span[part], tb.block_of_level, tb.sub.k_lo, 1, tb.limits,
                                        tb.first_blocks(part))
        axis = kernels.SocAxis(float(grid[0]), float(problem.settings.delta_soc))
        evaluated = kernels.mixed_backward_slots(steps, fixed, slots, values, extremes, drive, tb.battery, tb.blocks, dt,
                                                 axis, boundary, kernels.Band(first, last, np.zeros(m + 1, np.int64)), (1, m))
        below = kernels.Boundary(boundary.soc_lo[1:], boundary.value_lo[1:], boundary.control[1:])
        return self.plans_of_slots(values[1:], below, slots.boundary_value[1:], problem, tb, evaluated)

    @staticmethod
    def plans_of_slots(values, boundary, boundary_value, problem, tables, evaluated) -> list:
        """One CostToGo per slot of a backward pass on (slot of the step before, SoC level): values
        (m+1, S, X), the boundary line (m+1,) and its value per slot (m+1, S)."""
        grid = problem.soc_grid
        return [CostToGo(np.ascontiguousarray(values[:, sp]),
                         kernels.Boundary(boundary.soc_lo, np.ascontiguousarray(boundary_value[:, sp]), boundary.control),
                         float(grid[0]), float(problem.settings.delta_soc), None, None, None, None, None, tables.battery,
                         None, int(evaluated), int(tables.stage_evaluations))
                for sp in range(values.shape[1])]


def slots_of_steps(problem: Problem, part: slice) -> "kernels.Slots":
    """kernels.Slots of the steps ``part`` of a problem: the slot of each fixed (and extreme)
    decision, the slots each step allows, the pulses of its transitions
    (workbench.models.transitions); boundary values to be filled (NaN)."""
    energies = problem.transitions
    valid, column, mode = problem.windows.extreme_decisions[:3]
    valid = valid[part]
    fixed_slot = np.ascontiguousarray(slot_of(column[part], mode[part]), dtype=np.int64)
    allowed = np.zeros((valid.shape[0], energies.n_slots), bool)
    rows, cols = np.nonzero(valid)
    allowed[rows, fixed_slot[rows, cols]] = True
    return kernels.Slots(np.ascontiguousarray(energies.battery_j[part]), allowed, fixed_slot,
                         np.full((valid.shape[0] + 1, energies.n_slots), np.nan), int(energies.initial_slot))


def slot_terminal(problem: Problem, values, slots, terminal_value_g=None, terminal_boundary=None,
                  store=None) -> "kernels.Boundary":
    """The end of a backward pass with slots: the last row of ``values`` (m+1, S, X) is the
    problem's end condition (final_values) or ``terminal_value_g`` (one value per level, every
    slot alike), and a Boundary whose last point is the target (or ``terminal_boundary``, or the
    grid's first level) with its value, for every slot (``slots.boundary_value``). ``store``: the
    row as stored (a corridor's band, ``MixedSolver._stored_row``); None: every level."""
    store = store or (lambda row: row)
    m = values.shape[0] - 1
    grid = problem.soc_grid
    boundary = kernels.Boundary(np.full(m + 1, np.nan), np.full(m + 1, np.nan), np.full(m + 1, -1, np.int64))
    if terminal_value_g is None:
        target = final_target(problem)
        end_soc = grid[0] if target is None else max(target, grid[0])
        values[m] = store(final_values(problem, grid))[None, :]
        boundary.value_lo[m] = final_boundary_value(problem, end_soc, grid[0])
    else:
        end_soc = grid[0]
        values[m] = store(np.asarray(terminal_value_g, float))[None, :]
        if terminal_boundary is not None:
            end_soc, boundary.value_lo[m] = float(terminal_boundary[0]), float(terminal_boundary[1])
    slots.boundary_value[m] = boundary.value_lo[m]
    boundary.soc_lo[m] = end_soc
    return boundary

@dataclass
class SlotCostToGo:
    """The cost-to-go of the mixed method with the slot of the step before as a state, seen from
    the slot the trip starts in: ``at(t, soc)`` is V_t(initial slot, soc) (what the soft end's price
    reads at t = 0; :func:`marginal_price_g_per_soc`)."""

    values: np.ndarray        # (n+1, S, X)
    boundary: object          # kernels.Boundary
    slots: object             # kernels.Slots
    soc0: float
    delta_soc: float
    target: float | None
    offset: np.ndarray | None = None  # (n+1,) the level of column 0 of each stored row (a corridor's band); None: 0

    def at(self, t: int, soc) -> np.ndarray:
        """V_t of the initial slot at each SoC of ``soc`` (kernels._grid_value, with its boundary point)."""
        p = self.slots.initial
        s0 = self.soc0 if self.offset is None else self.soc0 + int(self.offset[t]) * self.delta_soc
        return np.array([kernels._grid_value(self.values[t, p], s0, self.delta_soc, float(s),
                                             float(self.boundary.soc_lo[t]), float(self.slots.boundary_value[t, p]))
                         for s in np.atleast_1d(soc)])
