"""The paper's method (ch. 4): the state is the SoC level, a decision a column, a mode and a level step.

The battery current of a step of k levels is exact, I = k dSoC / (C_bat dt) (eq. 4.1, with
C_bat = 1/capacity, see Battery); its terminal power follows from eqs. 2.7 and 2.9, the motor's
electrical power is what the battery gives minus the auxiliaries, the motor torque comes from the
current map inverted at the step's speed (eq. 2.6), the engine gives the rest; its CO2 comes from
the map. The recursion runs backward (cost-to-go), so the stored decision table gives the optimal
continuation from every step and level. The windows of every mode come from
:mod:`workbench.models.powertrain`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import InfeasibleError, InputError
from ..models.drive_model import battery_current_scale_a
from ..models.powertrain import electrics_of
from ..models.battery_model import (block_count, blocks_between, block_currents_from_powers_a, block_powers_from_currents_w,
                                    current_for_soc_change_a)
from . import kernels
from .base import (Problem, Solver, Trajectory, backward_chunks, check_table_memory, check_work, final_target, final_values, grid_term_g,
                   table_memory_limit_bytes)
from .diagnostics import diagnose_exact


@dataclass
class DecisionTables:
    """Compact decision tables of the exact method: the optimal continuation from any state.

    ``policy[t, i]`` is the optimal level step from level i at step t (int16; NO_STEP where no
    feasible continuation exists); ``column``, ``motor_torque_nm`` and ``mode`` per (step,
    voltage block, level step) give the rest of the decision.
    """

    policy: np.ndarray
    k_lo: int
    block_of_level: np.ndarray
    column: np.ndarray
    motor_torque_nm: np.ndarray
    mode: np.ndarray
    cost_g: np.ndarray
    soc_grid: np.ndarray
    gear_count: int = 0
    final_value: np.ndarray | None = None  # V_n: 0 at the allowed end levels, inf elsewhere

    def cost_to_go(self) -> np.ndarray:
        """The cost-to-go V_t(i) [g CO2] of every step t (0..n) and level i: the CO2 of the optimal
        continuation from level i at step t to the end (inf where none exists), rebuilt from the
        decision table backwards, V_t(i) = c_t(i, k*) + V_{t+1}(i + k*). V_n is 0 where the end
        is allowed; V_0 at the initial level is the optimum."""
        n, x = self.policy.shape
        value = np.full((n + 1, x), np.inf)
        value[n] = 0.0 if self.final_value is None else self.final_value
        levels = np.arange(x)
        kk_all = self.policy.astype(np.int64)
        for t in range(n - 1, -1, -1):
            k = kk_all[t]
            ok = k != kernels.NO_STEP
            i, kk = levels[ok], k[ok]
            cost = self.cost_g[t, self.block_of_level[i], kk - self.k_lo]
            value[t, i] = cost + value[t + 1, i + kk]
        return value

    def continuation(self, step: int, soc: float):
        """The optimal path from (step, the nearest level) to the end, without solving again: a
        DataFrame with one row per step (step, soc_start, soc_end, level_end, gear, motor torque, CO2)."""
        if not 0 <= step < self.policy.shape[0]:
            raise ValueError(f"step {step} is outside the cycle's 0..{self.policy.shape[0] - 1}")
        i = int(np.argmin(np.abs(self.soc_grid - soc)))
        levels, gears, torques, co2 = [i], [], [], []
        for t in range(step, self.policy.shape[0]):
            k = int(self.policy[t, i])
            if k == kernels.NO_STEP:
                raise InfeasibleError(f"no feasible continuation from step {t}, SoC {self.soc_grid[i]:.5f}", step=t)
            b = self.block_of_level[i]
            kk = k - self.k_lo
            c = int(self.column[t, b, kk])
            gears.append(c + 1 if 0 <= c < self.gear_count else 0)
            torques.append(float(self.motor_torque_nm[t, b, kk]))
            co2.append(float(self.cost_g[t, b, kk]))
            i += k
            levels.append(i)
        import pandas as pd

        lv = np.array(levels)
        return pd.DataFrame({"step": np.arange(step, step + len(gears)), "soc_start": self.soc_grid[lv[:-1]],
                             "soc_end": self.soc_grid[lv[1:]], "level_end": lv[1:], "gear": np.array(gears, np.int64),
                             "motor_torque_nm": np.array(torques), "co2_g": np.array(co2)})


def battery_blocks(battery, soc_grid, blocks):
    """The levels' voltage blocks (workbench.models.battery_model.voltage_blocks)."""
    from ..models.battery_model import voltage_blocks

    return voltage_blocks(battery, soc_grid, blocks)


def level_steps(problem: Problem) -> kernels.LevelSteps:
    """The level steps a time step can make: bounded by the battery's current limits and by twice
    the largest current the motor can draw or give (eq. 4.1)."""
    vehicle, settings, dt = problem.vehicle, problem.settings, problem.required.step_s
    bat = vehicle.battery
    di_dis = -current_for_soc_change_a(bat.model, -settings.delta_soc, dt)  # eq. 4.1: one level down
    di_chg = current_for_soc_change_a(bat.model, settings.delta_soc, dt)    # one level up (the coulombic efficiency)
    currents = problem.windows.motor_rows.current_a
    elec = electrics_of(vehicle)
    i_motor_max = battery_current_scale_a(bat, elec, np.nanmax(currents))   # at the lowest U_i, with the auxiliaries
    i_motor_min = battery_current_scale_a(bat, elec, np.nanmin(currents))   # (negative: charging)
    i_dis = min(bat.peak_discharge_current_a, 2.0 * i_motor_max)  # SoC-dependent limits: each block's own in the kernel
    i_chg = min(bat.peak_charge_current_a, 2.0 * max(-i_motor_min, 1.0))
    k_lo = -int(math.floor(i_dis / di_dis + 1e-9))
    k_hi = int(math.floor(i_chg / di_chg + 1e-9))
    if k_lo == 0 or k_hi == 0:
        raise InputError("settings", "soc_levels", f"one SoC level per step is a current of {di_dis:.1f} A (eq. 4.1: "
                         f"{settings.soc_levels} levels over [{settings.soc_min}, {settings.soc_max}] of "
                         f"{bat.capacity_ah:.1f} Ah in {dt:g} s), more than the {min(i_dis, i_chg):.1f} A the motor and "
                         "the battery can exchange: the battery could not be used. Use more levels or a smaller level_current_a")
    if k_hi - k_lo > 30000:
        raise InputError("settings", "soc_levels", f"{settings.soc_levels} levels give {k_hi - k_lo} level steps per time step; use fewer")
    return kernels.LevelSteps(k_lo, k_hi, di_dis, di_chg)


def stage_tables(problem: Problem, blocks, levels, slots: int, fixed_on_levels: bool):
    """kernels.StageTables of every step, voltage block and level step (and slot), filled by
    kernels.exact_stage_costs in ranges of steps of about a tenth of a second each, so that Ctrl-C
    is seen between them; returns (tables, evaluations)."""
    req = problem.required
    n, B, K = req.n_steps, block_count(blocks), levels.k_hi - levels.k_lo + 1
    stage = _empty_stage_tables((n, B, K, slots))
    n_eval = 0
    drive = kernel_drive(problem)
    for t_start, t_end in _stage_ranges(0, n, B * K * (req.n_gears + 1)):
        n_eval += kernels.exact_stage_costs(drive, blocks, levels, req.step_s, fixed_on_levels, stage, t_start, t_end, 0)
    return stage, n_eval


def stage_costs(problem: Problem, blocks, levels, slots: int, segments=None, stored_blocks: int | None = None):
    """The least stage cost of every step, voltage block, slot and level step (n, B, S, K) for
    the mixed method, which keeps only the cost (its forward pass evaluates decisions anew at the
    actual SoC): kernels.exact_stage_costs fills a range of steps at a time and the range's costs
    are copied out, so the memory is the costs' (8 bytes an entry) and not the whole tables' (20).
    ``segments`` [(a, b, lo, hi)] (a corridor of the mixed method: ``mixed.stored_blocks``): steps
    a..b-1 hold only blocks lo..hi-1, from column 0 (``stored_blocks`` columns; inf beyond).
    Returns (costs, evaluations)."""
    req = problem.required
    n, B, K = req.n_steps, block_count(blocks), levels.k_hi - levels.k_lo + 1
    width = B if segments is None else stored_blocks
    cost = np.full((n, width, slots, K), np.inf)
    n_eval = 0
    drive = kernel_drive(problem)
    for a, b, lo, hi in segments if segments is not None else [(0, n, 0, B)]:
        part = blocks_between(blocks, lo, hi) if segments is not None else blocks
        for t_start, t_end in _stage_ranges(a, b, (hi - lo) * K * (req.n_gears + 1), (hi - lo) * K * slots * 28):
            stage = _empty_stage_tables((t_end - t_start, hi - lo, K, slots))
            n_eval += kernels.exact_stage_costs(drive, part, levels, req.step_s, False, stage, t_start, t_end, t_start)
            cost[t_start:t_end, :hi - lo] = stage.cost_g.transpose(0, 1, 3, 2)
    return cost, n_eval


def _empty_stage_tables(shape) -> kernels.StageTables:
    return kernels.StageTables(np.full(shape, np.inf), np.full(shape, kernels.NO_COLUMN, np.int16), np.zeros(shape),
                               np.zeros(shape, np.int8), np.zeros(shape, bool))


def _stage_ranges(a: int, b: int, work_per_step: int, bytes_per_step: int | None = None):
    """Ranges of the steps a..b-1 of about STAGE_WORK_PER_RANGE evaluations each (at least 16
    steps), and with ``bytes_per_step`` (a range's own tables) of at most STAGE_RANGE_BYTES (at
    least one step)."""
    size = max(16, int(STAGE_WORK_PER_RANGE // max(1, work_per_step)))
    if bytes_per_step is not None:
        size = max(1, min(size, int(STAGE_RANGE_BYTES // max(1, bytes_per_step))))
    return [(t, min(b, t + size)) for t in range(a, b, size)]


STAGE_WORK_PER_RANGE = 2e7  # (block x level step x column) evaluations per kernel call: about 0.1 s
STAGE_RANGE_BYTES = 64 * 2**20  # the tables of one range of stage_costs (then copied out: the costs only)


def electrics(vehicle) -> kernels.Electrics:
    """The vehicle's motor, inverter, auxiliaries and coupling as the kernels take them."""
    return electrics_of(vehicle)


def kernel_drive(problem: Problem) -> kernels.Drive:
    """The power train of the problem's every step as the kernels take it (kernels.Drive)."""
    win = problem.windows
    return kernels.Drive(win.kernel_windows(), win.motor_rows, win.engine_rows, electrics(problem.vehicle))


def check_fixed_current_rounding(problem, rounded, mode, level_steps_taken, block, blocks, levels) -> None:
    """Refuse an exact-method path whose level rounding of a fixed current moves its SoC away from
    the battery's by more than the replay tolerance.

    With the machines off (standstill, the engine driving alone, the friction brakes braking) the
    battery feeds only the auxiliaries: a fixed current I_aux (eq. 2.10 for -P_aux) that is x_aux
    = I_aux / dI levels of dI = delta_soc Q / dt (eq. 4.1). The level table takes it as the
    nearest whole level, so each such step changes the tracked SoC by (k - x_aux) delta_soc more
    than the battery's. No rounding balances energy there: with the machines off nothing draws or
    gives the difference (a level below would feed the auxiliaries more than they take, a level
    above feed them for free), so where the drift exceeds the replay tolerance the path is refused
    with the numbers, before the replay would find it.

    Raises
    ------
    InputError
        naming the auxiliaries' current, the level current, the rounding, the steps and the drift,
        and suggesting the mixed method.
    """
    from ..models.powertrain import MOTOR_ENERGISED, STANDSTILL_MODES
    from .optimize import SOC_REPLAY_TOLERANCE

    aux = problem.vehicle.auxiliary_power_w
    off = np.asarray(rounded, bool) & ~MOTOR_ENERGISED[np.asarray(mode)]
    if aux <= 0 or not off.any():
        return
    block = np.asarray(block, np.int64)
    i_aux = np.empty(block.shape[0])  # eq. 2.10, negative: discharging
    block_currents_from_powers_a(blocks, block, np.full(block.shape[0], -float(aux)), i_aux)
    x_aux = i_aux / levels.discharge_current_a
    delta_soc = problem.settings.delta_soc
    drift = np.cumsum(np.where(off, (level_steps_taken - x_aux) * delta_soc, 0.0))
    worst = int(np.argmax(np.abs(drift)))
    if abs(drift[worst]) <= SOC_REPLAY_TOLERANCE:
        return
    s, bat = problem.settings, problem.vehicle.battery
    k = np.nonzero(off)[0]
    standstill = int(np.sum(STANDSTILL_MODES[np.asarray(mode)[k]]))
    j = int(k[0])
    taken = int(level_steps_taken[j])
    raise InputError("settings", "method 'exact'", (
        f"the {aux:g} W of auxiliaries draw {-i_aux[j]:.2f} A from the battery where the machines are off, "
        f"{-x_aux[j]:.3f} of a SoC level per step ({levels.discharge_current_a:.2f} A, eq. 4.1: {s.soc_levels} levels over "
        f"[{s.soc_min}, {s.soc_max}] of {bat.capacity_ah:.1f} Ah in {s.step_s:g} s); the exact method takes such a "
        f"fixed current as the nearest whole level ({taken} level{'s' if abs(taken) != 1 else ''}, "
        f"{-taken * levels.discharge_current_a:.2f} A), which its optimal path does in {k.size} steps ({standstill} at "
        f"standstill, first step {j}), so the SoC it tracks is {drift[worst]:+.5f} off the battery's by step {worst} "
        f"(the replay allows {SOC_REPLAY_TOLERANCE:g}). No whole level balances the energy there: with the machines off "
        "nothing draws or gives the difference. Use method 'mixed', which takes fixed currents exactly"))


class ExactSolver(Solver):
    name = "exact"
    label = "exact levels (the paper's method)"
    supports_driveability = True
    # the paper's method lands every transition on a level; a start's or a shift's pulse moves the
    # SoC by a fraction of levels (TR.5), which its levels cannot hold: starts and shifts free, as in the paper
    transitions = ("free",)
    work_rate_per_s = 100e6
    final_soc_tolerance_levels = 0.5  # it rounds to levels: half a level
    compiled_kernels = ("exact_stage_costs", "backward", "replay_soc")
    colour = "#d62728"
    convergence_levels = (250, 500, 1000, 2000)
    study_work_factor = 2.0
    replay_hint = ("the exact-level method takes U_i and R_i at the centre of each voltage block: use more "
                   "voltage_blocks (as many as levels is exact) or method 'mixed'")
    assumptions = (
        "Level-rounding rule (exact method): the exact current of electric driving lies between two levels (its torque "
        "is fixed), so the next level on the discharge side is used and the friction brakes absorb the motor's excess "
        "torque. The motor torque recorded is the one the level's exact current gives, so the replay is exact; the "
        "result counts these steps and the energy the brakes take for it. With machines off and auxiliaries drawing "
        "current, the nearest level is used and the result counts it; a path on which that moves the SoC by more than the "
        "replay tolerance is refused, naming the currents (no whole level balances the energy there).",
        "Battery SoC-dependence: the internal voltage and resistance of a transition are taken at the centre of the "
        "source level's voltage block, and SoC-dependent current limits as the least over the block's levels, a "
        "conservative rule the error estimate does not see (voltage_blocks blocks over the window; as many blocks as "
        "levels is exact per level).",
    )

    def solve(self, problem: Problem, say) -> Trajectory:
        settings, req = problem.settings, problem.required
        n = req.n_steps
        soc_grid = problem.soc_grid
        problem.check_initial_on_a_level()
        i0 = problem.initial_level
        block_of_level, blocks = battery_blocks(problem.vehicle.battery, soc_grid, settings.blocks)
        levels = level_steps(problem)
        B, K = int(block_of_level[-1]) + 1, levels.k_hi - levels.k_lo + 1
        S = 2 * (req.n_gears + 1) if settings.is_augmented else 1
        check_table_memory(problem, n * B * K * S * 20, "the stage tables")
        t0 = time.perf_counter()
        stage, n_eval = stage_tables(problem, blocks, levels, S, True)
        t1 = time.perf_counter()
        say(f"stage costs: {n_eval:,} column x mode x level-step evaluations in {t1 - t0:.2f} s")
        # the recursion's work: every finite transition from every level and timer state, the
        # slots' pairs, and a twentieth for the infinite entries it skips
        T_states = int(math.ceil(settings.min_shift_interval_s / req.step_s - 1e-9)) + 1
        levels_of_block = np.bincount(block_of_level, minlength=B)
        finite = np.isfinite(stage.cost_g).sum(axis=(2, 3))  # (n, B)
        check_work(problem, float(T_states * ((finite * levels_of_block).sum() + len(soc_grid) * n * (S * S + K * S / 20))),
                   f"{problem.cycle.name}: the backward recursion", say, "exact")
        target = final_target(problem)
        v_final = np.full(len(soc_grid), np.inf)
        if isinstance(settings.final_soc, (tuple, list)):  # a final window: every level inside it (the one rule)
            v_final = final_values(problem, soc_grid)
        elif target is None:
            v_final[:] = final_values(problem, soc_grid)
        else:  # the final level: the first at or above the target ('sustain': the initial level)
            k = int(np.argmax(soc_grid >= target - 1e-9))
            v_final[k] = grid_term_g(problem.vehicle, settings, soc_grid[k])
        # one backward recursion for both: the plain DP has one slot (S = 1) and no shift timer; the
        # augmented DP carries the previous gear and engine state (and the steps since a shift)
        min_gap = int(math.ceil(settings.min_shift_interval_s / req.step_s - 1e-9))
        T = min_gap + 1
        x = len(soc_grid)
        table_bytes = n * x * S * T * 4
        if table_bytes > table_memory_limit_bytes():
            raise InputError("settings", "min_shift_interval_s / soc_levels",
                             f"the augmented decision tables would take {table_bytes / 2**30:.1f} GiB; use fewer levels or a shorter interval")
        best_slot = np.empty((n, x, S, T), np.int16)
        best_k = np.empty((n, x, S, T), np.int16)
        no_shift = (req.wheel_torque_nm < 0) if settings.no_shift_when_braking else np.zeros(n, bool)
        drive = kernels.Driveability(float(settings.shift_penalty_g), float(settings.start_penalty_g), no_shift, min_gap)
        v0 = np.repeat(v_final[:, None, None], S, axis=1).repeat(T, axis=2)
        evaluated = 0
        for t_start, t_end in backward_chunks(problem, say):
            evaluated += kernels.backward(stage.cost_g, block_of_level, levels.k_lo, v0, drive, best_slot, best_k, t_start, t_end)
        extra = f" ({S} gear/engine slots x {T} shift timers)" if settings.is_augmented else ""
        say(f"backward recursion{extra}: {evaluated:,} transitions in {time.perf_counter() - t1:.2f} s")
        start_slot = S - 2 if S > 1 else 0  # no gear, engine off
        if not np.isfinite(v0[i0, start_slot, min_gap]):
            diagnose_exact(problem, stage.cost_g.min(axis=3), block_of_level, levels.k_lo, target)
        lv = np.empty(n + 1, np.int64)
        slots = np.empty(n, np.int64)
        ks = np.empty(n, np.int64)
        lv[0] = i0
        prev, tau = start_slot, min_gap
        G = S // 2 - 1  # -1 for the plain DP: no shifts to track
        for t in range(n):
            s_ = int(best_slot[t, lv[t], prev, tau])
            shift = prev // 2 < G and s_ // 2 < G and s_ // 2 != prev // 2
            tau = min(1, min_gap) if shift else min(tau + 1, min_gap)
            slots[t] = s_
            ks[t] = best_k[t, lv[t], s_, tau]
            lv[t + 1] = lv[t] + ks[t]
            prev = s_
        blk = block_of_level[lv[:-1]]
        kk = ks - levels.k_lo
        rows = np.arange(n)
        tables = None
        if S == 1:  # the continuation from any state needs no more than the level-step table
            tables = DecisionTables(best_k[:, :, 0, 0], levels.k_lo, block_of_level, stage.column[..., 0],
                                    stage.motor_torque_nm[..., 0], stage.mode[..., 0], stage.cost_g[..., 0], soc_grid,
                                    req.n_gears, v_final)
        current = np.where(ks > 0, ks * levels.charge_current_a, ks * levels.discharge_current_a)
        power = np.empty(n)  # the DP's battery model: the pack in the source level's block (eqs. 2.7, 2.9)
        block_powers_from_currents_w(blocks, np.ascontiguousarray(blk, np.int64), np.ascontiguousarray(current, float), power)
        counts = {"stage_evaluations": int(n_eval), "transitions_evaluated": int(evaluated),
                  "level_steps_per_time_step": K, "voltage_blocks": B}
        if settings.is_augmented:
            counts.update({"state_slots": S, "shift_timer_states": T,
                           "objective_with_penalties_g": float(v0[i0, start_slot, min_gap])})
        pick = (rows, blk, kk, slots)
        check_fixed_current_rounding(problem, stage.rounded[pick], stage.mode[pick], ks, blk, blocks, levels)
        return Trajectory(column=stage.column[pick].astype(np.int64), mode=stage.mode[pick].astype(np.int64),
                          motor_torque_nm=stage.motor_torque_nm[pick], battery_current_a=current, battery_power_w=power,
                          soc=soc_grid[lv], co2_g=stage.cost_g[pick], objective_g=float(v0[i0, start_slot, min_gap]),
                          counts=counts, rounded=stage.rounded[pick], decision_tables=tables)
