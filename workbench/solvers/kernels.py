"""Numba kernels of the dynamic programs. Plain arrays and scalars in, preallocated arrays out.

No validation happens here: the solver modules prepare and check every input. Inputs come in
named groups (NamedTuples) so that two arrays or two numbers of the same type cannot be swapped
unseen, and no kernel takes more than 13 arguments (tests/test_kernels.py); the windows of every
step, column and mode come from :mod:`workbench.models.powertrain`. No rule of the physics is
written here: a battery current, a SoC step or a limit comes from
:mod:`workbench.models.battery_model`, asked of the pack at a SoC (``BatteryAt``: the kernels never
read its voltage or resistance); a motor current, its inverse and a CO2 flow from
:mod:`workbench.models.machine_model` (the maps' lookups the Python ``Motor`` and ``Engine`` call),
the split and the inverter from :mod:`workbench.models.drive_model`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..models.battery_model import (BatteryBlocks, battery_at, block_at, block_count, pack_at_levels, current_for_soc_change_a,
                                    current_from_power_a, current_within, level_steps_within, most_charge_current_a,
                                    most_discharge_current_a, most_discharge_within_limits_a, power_from_current_w,
                                    power_within, soc_after, soc_after_pulse, soc_change, soc_rate_per_s, within_limits)
from ..models.drive_model import (Electrics, battery_power_from_motor_w, engine_torque_from_split_nm,
                                  engine_torque_within_nm, motor_current_from_battery_a)
from ..models.machine_model import co2_fuelled_g_per_s, motor_current_a, motor_torque_from_current_nm
from ..models.powertrain import CONTINUOUS_MODES, ENGINE_FUELLED, MOTOR_ENERGISED, Mode
from .jit import kernel

__all__ = ["BatteryBlocks", "Electrics"]  # re-exported: the battery's voltage blocks, the drive's electrics

INF = np.inf
ELECTRIC = int(Mode.ELECTRIC)
NO_COLUMN = -1          # an empty entry of a stage table
NO_STEP = -32768        # an infeasible entry of a policy table


class LevelSteps(NamedTuple):
    """The level steps k_lo..k_hi of one time step and the battery current of one level (eq. 4.1)."""

    k_lo: int
    k_hi: int
    discharge_current_a: float   # current of one level down
    charge_current_a: float      # current of one level up (more, by the coulombic efficiency)


class Drive(NamedTuple):
    """The power train of every step as the kernels take it: the windows (KernelWindows), the
    motor's current map along each step's speed (MotorRows), the engine's CO2 map along each
    step's engine speed (EngineRows) and the electrics (Electrics)."""

    win: object
    motor: object
    engine: object
    elec: Electrics


class SocAxis(NamedTuple):
    """The SoC levels: the first and the step between two (the cost-to-go is stored on them)."""

    first: float
    step: float


class StageTables(NamedTuple):
    """Outputs of the exact stage costs, each (n, B, K, S): the cheapest decision per step, SoC
    block, level step and slot."""

    cost_g: np.ndarray        # inf where nothing is feasible
    column: np.ndarray        # int16
    motor_torque_nm: np.ndarray
    mode: np.ndarray          # int8, a workbench.models.powertrain.Mode
    rounded: np.ndarray       # bool: the transition used the level-rounding rule


class Driveability(NamedTuple):
    shift_penalty_g: float
    start_penalty_g: float
    no_shift: np.ndarray      # (n,) bool: no shift in this step
    min_gap: int              # steps between two shifts (0: no constraint)


class GridControls(NamedTuple):
    """The controls of every step for the grid method, each (n, C)."""

    cost_g: np.ndarray
    battery_power_w: np.ndarray
    valid: np.ndarray


@kernel
def _level_current(k, levels):
    return k * levels.charge_current_a if k > 0 else k * levels.discharge_current_a


@kernel
def _level_of_current(i, levels):
    """Real-valued level step whose current is i (eq. 4.1 solved for the SoC change)."""
    return i / levels.charge_current_a if i > 0 else i / levels.discharge_current_a


@kernel
def _keep(out, t, b, kk, cost, column, te, mode, rounded):
    """Keep the cheapest decision per (step, block, level step) and slot. With one slot (the plain
    DP) that is the cheapest over columns and modes; with (G+1) x 2 slots (the DP augmented by the
    previous gear and engine state) the cheapest per gear (G: none) and engine on/off."""
    slot = 0
    if out.cost_g.shape[3] > 1:
        slot = 2 * column + (1 if ENGINE_FUELLED[mode] else 0)
    if cost < out.cost_g[t, b, kk, slot]:
        out.cost_g[t, b, kk, slot] = cost
        out.column[t, b, kk, slot] = column
        out.motor_torque_nm[t, b, kk, slot] = te
        out.mode[t, b, kk, slot] = mode
        out.rounded[t, b, kk, slot] = rounded


@kernel(inline=True)
def _window_currents(t, c, m, at, drive):
    """Battery currents at the two ends of a mode's motor-torque window: (at the upper torque, at
    the lower torque); the lower torque charges more. NaN where the pack cannot deliver."""
    win, motor, elec = drive.win, drive.motor, drive.elec
    i, a = motor.cell[t, c], motor.weight[t, c]
    off = motor.offset_a[t, c]  # a series hybrid's motor beside its generator; 0 otherwise
    i_hi = current_from_power_a(at, battery_power_from_motor_w(elec, motor_current_a(motor.map, i, a, win.motor_hi_nm[t, c, m]) + off))
    i_lo = current_from_power_a(at, battery_power_from_motor_w(elec, motor_current_a(motor.map, i, a, win.motor_lo_nm[t, c, m]) + off))
    return i_hi, i_lo


@kernel(inline=True)
def _transition(t, c, m, at, ik, drive, dt):
    """CO2 [g] and motor torque of an energised mode whose battery current is exactly ik (eqs.
    2.7, 2.9: the terminal power; 2.6 inverted: the motor torque; the engine gives the rest, within
    its window). (inf, nan) where the decision breaks a limit."""
    win, motor, engine, elec = drive.win, drive.motor, drive.engine, drive.elec
    if ik < most_discharge_current_a(at):
        return INF, np.nan  # beyond the pack's maximum power: eq. 2.10 has no such root
    pb = power_from_current_w(at, ik)
    if not power_within(at, pb):
        return INF, np.nan
    te = motor_torque_from_current_nm(motor.torque_nm[t, c], motor.current_a[t, c], motor.count[t, c],
                                      motor_current_from_battery_a(elec, pb))
    if np.isnan(te):
        return INF, np.nan
    if not ENGINE_FUELLED[m]:
        return 0.0, te
    tce = engine_torque_within_nm(engine_torque_from_split_nm(win.gain[t, c, 0], win.gain[t, c, 1], win.required_nm[t, c, m], te),
                                  win.engine_max_nm[t, c])
    if np.isnan(tce):
        return INF, np.nan  # beyond the window: the engine would have to absorb torque, or give more than full load
    return co2_fuelled_g_per_s(engine.map, engine.cell[t, c], engine.weight[t, c], tce) * dt, te


@kernel
def exact_stage_costs(drive, blocks, levels, dt, fixed_on_levels, out, t_start, t_end, t_out):
    """Stage cost of every (step, voltage block, level step) for the level methods (ch. 4).

    ``drive`` (Drive): the allowed modes and motor-torque windows of every step, column and mode,
    the current map along each step's speed, the CO2 map along each step's engine speed;
    ``blocks`` (BatteryBlocks) the pack in each voltage block. A level step k has the exact
    battery current of eq. 4.1; its terminal power (eqs. 2.7, 2.9) less the auxiliaries is the
    motor's electrical power, the motor torque follows from the current map inverted (eq. 2.6),
    the engine gives the rest, within the window.

    Modes whose battery current is fixed (the motor without current: the battery feeds only the
    auxiliaries; electric driving at the required torque) go into the level table only if
    ``fixed_on_levels`` (the paper's method): the motor without current takes the nearest level
    (``rounded`` where that is not exact), electric driving the level of least discharge within
    its window (the friction brakes take the motor's excess torque). Writes ``out`` (StageTables,
    cost prefilled with inf). Steps t_start..t_end-1 only (the caller goes through the cycle in
    ranges, so that Ctrl-C is seen between them), step t written to row t - ``t_out`` of ``out``
    (0: ``out`` holds every step; t_start: ``out`` holds just the range). Returns the number of
    (column, mode, level step) evaluations.
    """
    win, engine, elec = drive.win, drive.engine, drive.elec
    n, n_cols, n_modes = win.allowed.shape
    n_blk = block_count(blocks)
    k_lo, k_hi = levels.k_lo, levels.k_hi
    n_eval = 0
    for t in range(t_start, t_end):
        for b in range(n_blk):
            at = block_at(blocks, b)
            # the level steps the block's current limits allow (eq. 4.1), within the global range
            kb_lo, kb_hi = level_steps_within(at, levels.discharge_current_a, levels.charge_current_a, k_lo, k_hi)
            # the motor without current: the battery feeds the auxiliaries only
            x_off = _level_of_current(current_from_power_a(at, battery_power_from_motor_w(elec, 0.0)), levels)
            k_off = int(np.round(x_off))
            off_rounded = abs(x_off - k_off) >= 1e-9
            for c in range(n_cols):
                for m in range(n_modes):
                    if not win.allowed[t, c, m]:
                        continue
                    fixed = not CONTINUOUS_MODES[m]
                    if fixed and not fixed_on_levels:
                        continue
                    if not MOTOR_ENERGISED[m]:
                        if kb_lo <= k_off <= kb_hi:
                            cost = 0.0
                            if ENGINE_FUELLED[m]:
                                cost = co2_fuelled_g_per_s(engine.map, engine.cell[t, c], engine.weight[t, c],
                                                           win.required_nm[t, c, m]) * dt
                            n_eval += 1
                            _keep(out, t - t_out, b, k_off - k_lo, cost, c, 0.0, m, off_rounded)
                        continue
                    i_hi, i_lo = _window_currents(t, c, m, at, drive)
                    if np.isnan(i_lo):
                        continue
                    x_hi = _level_of_current(i_hi, levels) if not np.isnan(i_hi) else k_lo - 1.0
                    x_lo = _level_of_current(i_lo, levels)
                    ka = max(int(np.ceil(x_hi - 1e-9)), kb_lo)
                    kb = min(int(np.floor(x_lo + 1e-9)), kb_hi)
                    if m == ELECTRIC:
                        ka = max(ka, kb)  # more discharge than the least would only feed the friction brakes
                    for k in range(ka, kb + 1):
                        cost, te = _transition(t, c, m, at, _level_current(k, levels), drive, dt)
                        if np.isnan(te):
                            continue
                        n_eval += 1
                        _keep(out, t - t_out, b, k - k_lo, cost, c, te, m, m == ELECTRIC and abs(x_lo - k) >= 1e-9)
    return n_eval


@kernel
def reachable_levels(cost, block_of_level, k_lo, start, reach):
    """Forward reachability from level ``start``: reach (n+1, X) bool; cost (n, B, K)."""
    n, _, kn = cost.shape
    x = reach.shape[1]
    reach[0, start] = True
    for t in range(n):
        for i in range(x):
            if not reach[t, i]:
                continue
            b = block_of_level[i]
            for kk in range(kn):
                if cost[t, b, kk] < INF:
                    j = i + k_lo + kk
                    if 0 <= j < x:
                        reach[t + 1, j] = True


@kernel(inline=True)
def _backward_state(t, i, cost, block_of_level, k_lo, v_next, drive, inner, v, best_slot, best_k):
    """One state of :func:`backward`: V_t(i, p, tau) for every previous slot p and timer tau."""
    _, _, kn, ns = cost.shape
    x = v_next.shape[0]
    ng = ns // 2 - 1
    min_gap = drive.min_gap
    nt = min_gap + 1
    b = block_of_level[i]
    evaluated = 0
    for s in range(ns):
        for tau2 in range(nt):
            best = INF
            bk = NO_STEP
            for kk in range(kn):
                c = cost[t, b, kk, s]
                if c == INF:
                    continue
                j = i + k_lo + kk
                if j < 0 or j >= x:
                    continue
                evaluated += 1
                total = c + v_next[j, s, tau2]
                if total < best:
                    best = total
                    bk = k_lo + kk
            inner[s, tau2] = best
            best_k[t, i, s, tau2] = bk
    for p in range(ns):
        gp = p // 2
        ep = p % 2
        for tau in range(nt):
            best = INF
            bs = -1
            for s in range(ns):
                g = s // 2
                if gp < ng and g < ng and g != gp:
                    if drive.no_shift[t] or tau < min_gap:
                        continue
                    val = inner[s, min(1, min_gap)] + drive.shift_penalty_g
                else:
                    val = inner[s, min(tau + 1, min_gap)]
                if val == INF:
                    continue
                if s % 2 == 1 and ep == 0:
                    val += drive.start_penalty_g
                if val < best:
                    best = val
                    bs = s
            v[i, p, tau] = best
            best_slot[t, i, p, tau] = bs
    return evaluated


@kernel
def backward(cost, block_of_level, k_lo, v_next, drive, best_slot, best_k, t_start, t_end):
    """Backward recursion of the exact method on (SoC level, previous slot, steps since the last shift).

    With one slot (S = 1) and min_gap = 0 this is the plain DP of the paper,
    V_t(i) = min_k c_t(b(i), k) + V_{t+1}(i + k); the slots and the timer add driveability.

    slot = 2 * gear + engine_on (gear G: none). With tau the steps since the last shift (capped at
    min_gap): V_t(i, p, tau) = min_s [ P(p, s) + min_k ( c_t(b(i), k, s) + V_{t+1}(i + k, s, tau') ) ],
    where a shift (p and s real gears that differ) costs shift_penalty_g, is forbidden where
    no_shift[t] or while tau < min_gap, and sets tau' = min(1, min_gap) (the step of the shift is the
    new gear's first); otherwise tau' = min(tau + 1, min_gap). A gear so holds at least min_gap steps.
    An engine start (s runs the engine, p did not) costs start_penalty_g. The inner minimum does
    not depend on p, which keeps the work at K S T + S^2 T per state (T = min_gap + 1). Runs the
    steps t_end-1 down to t_start (long routes report progress in chunks). cost (n, B, K, S);
    v_next (X, S, T) holds V_{t_end} on entry and V_{t_start} on return; writes best_slot
    (n, X, S, T) int16 (for each p, tau; -1 where nothing is feasible) and best_k (n, X, S, T)
    int16 (for each s, tau'; NO_STEP). Returns the number of transitions evaluated.
    """
    ns = cost.shape[3]
    x = v_next.shape[0]
    nt = drive.min_gap + 1
    v = np.empty((x, ns, nt))
    inner = np.empty((ns, nt))  # scratch: the inner minimum of one state
    evaluated = 0
    for t in range(t_end - 1, t_start - 1, -1):
        for i in range(x):
            evaluated += _backward_state(t, i, cost, block_of_level, k_lo, v_next, drive, inner, v, best_slot, best_k)
        for i in range(x):  # element by element: a slice assignment compiles numba's shape-error formatting (5 s)
            for s in range(ns):
                for tau in range(nt):
                    v_next[i, s, tau] = v[i, s, tau]
    return evaluated


# =============================================================================================
# The grid method (DPM / DynaProg style)
# =============================================================================================
class Boundary(NamedTuple):
    """The lower boundary line of the feasible SoC (DPM's boundary-line method for one state):
    soc_lo[t] is the lowest SoC from which the end condition can still be met, value_lo[t] the
    cost-to-go there (NaN where the boundary is the window's lower edge, a grid node), control[t]
    the decision that keeps to it (-1: none; see _most_charge_of for the mixed method's). (n+1,)."""

    soc_lo: np.ndarray
    value_lo: np.ndarray
    control: np.ndarray


@kernel
def _grid_value(v_next, s0, ds, s_next, b_soc, b_value):
    """V at s_next: linear between grid nodes (:func:`_interp_value`); inf below the boundary line
    b_soc; in the cell the boundary cuts, linear between the boundary point (b_soc, b_value) and
    the feasible node above, so that the infeasible region never grows by interpolation."""
    if s_next < b_soc - 1e-12:
        return INF
    f = (s_next - s0) / ds
    v = _interp_value(v_next, f)
    if v < INF or np.isnan(b_value) or f < -1e-9 or f > v_next.shape[0] - 1 + 1e-9:
        return v
    j = min(max(int(np.floor(f)), 0), v_next.shape[0] - 2)
    if v_next[j] < INF or v_next[j + 1] == INF:
        return INF
    s_node = s0 + (j + 1) * ds
    if s_node - b_soc < 1e-12:
        return v_next[j + 1]
    if b_value == INF:  # a boundary point that cannot reach the end either: inf (the formula would give NaN)
        return INF
    return b_value + (s_next - b_soc) / (s_node - b_soc) * (v_next[j + 1] - b_value)


@kernel(inline=True)
def _grid_value_fast(values, row, s0, ds, s_next, b_soc, b_value):
    """:func:`_grid_value` of ``values[row]`` (a row of a 2-D table), inlined into the grid method's
    loops, with the common case first: inside the grid, above the boundary, between two finite
    nodes (the same formula as :func:`_interp_value`). The row is indexed, not sliced: a slice a
    call made the backward recursion with slots 1.3-1.6 times slower (Vail route, 150 levels x 21
    points: 5.8-6.5 s against 3.7-4.6 s)."""
    f = (s_next - s0) / ds
    if f >= 0.0 and s_next >= b_soc - 1e-12:
        j = int(f)
        if j < values.shape[1] - 1:
            lo, hi = values[row, j], values[row, j + 1]
            if lo < INF and hi < INF:
                return lo + (f - j) * (hi - lo)
    return _grid_value(values[row], s0, ds, s_next, b_soc, b_value)


@kernel
def _grid_best(t, soc, controls, model, dt, v_next, axis, b_soc, b_value, slot=-1, control_slot=None):
    """The cheapest control of step t from ``soc`` against V_{t+1} (with the boundary point):
    (total, control, evaluations); (inf, -1, n) if none is feasible. ``slot`` >= 0: only the
    controls of that slot (``control_slot`` (n, C) int64, workbench.models.transitions; None: all)."""
    at = battery_at(model, soc)
    nc = controls.cost_g.shape[1]
    best = INF
    best_c = -1
    n_eval = 0
    for c in range(nc):
        if not controls.valid[t, c]:
            continue
        if control_slot is not None:
            if control_slot[t, c] != slot:
                continue
        ib = current_from_power_a(at, controls.battery_power_w[t, c])
        if not current_within(at, ib):
            continue
        n_eval += 1
        vv = _grid_value(v_next, axis.first, axis.step, soc_after(model, soc, ib, dt), b_soc, b_value)
        if vv == INF:
            continue
        total = controls.cost_g[t, c] + vv
        if total < best:
            best = total
            best_c = c
    return best, best_c, n_eval


@kernel
def _most_charge(t, soc, controls, model, dt):
    """The largest SoC change any control of step t makes from soc, and the cheapest control
    that makes it: (dsoc, control); (-inf, -1) if none is feasible."""
    at = battery_at(model, soc)
    best = -INF
    best_c = -1
    for c in range(controls.cost_g.shape[1]):
        if not controls.valid[t, c]:
            continue
        ib = current_from_power_a(at, controls.battery_power_w[t, c])
        if not current_within(at, ib):
            continue
        d = soc_change(model, ib, dt)
        if d > best + 1e-15 or (abs(d - best) <= 1e-15 and controls.cost_g[t, c] < controls.cost_g[t, best_c]):
            best = d
            best_c = c
    return best, best_c


@kernel(inline=True)
def _clipped_charging_end(t, c, m, at, drive, dt):
    """The mixed method's most charging decision of the continuous window (column c, mode m) of
    step t where the window's charging end is beyond the pack's charge limits (current or power)
    at ``at``: the window clipped to the limit. It is a decision of the mixed method (its level
    steps and its forward pass go up to the limit; the grid method's discrete controls have no
    such point, so :func:`_most_charge` skips the end). Its current is the limit's, its motor
    torque the current map inverted (eq. 2.6), its CO2 that of the engine giving the rest
    (:func:`_transition`). (current [A], CO2 [g]); (nan, inf) where the end is within the limits
    (then it is one of the extreme decisions itself) or no current of the window is."""
    i_hi, i_lo = _window_currents(t, c, m, at, drive)
    if np.isnan(i_lo) or within_limits(at, i_lo, power_from_current_w(at, i_lo)):
        return np.nan, INF
    ik = most_charge_current_a(at)  # the charging current the limits allow at this SoC
    if ik > i_lo or (not np.isnan(i_hi) and ik < i_hi):
        return np.nan, INF  # beyond the end on the other side (a discharge limit), or the whole window beyond the limit
    cost, te = _transition(t, c, m, at, ik, drive, dt)
    if np.isnan(te):
        return np.nan, INF
    return ik, cost


@kernel
def _most_charge_of(t, soc, controls, drive, model, dt):
    """:func:`_most_charge`; with ``drive`` (a Drive, the mixed method) also every continuous
    window clipped to the charge limits at ``soc`` (:func:`_clipped_charging_end`), numbered
    C + c M + m after the C controls (M modes); with ``drive`` None (the grid method) the
    controls alone."""
    best, best_c = _most_charge(t, soc, controls, model, dt)
    if drive is not None:
        nc = controls.cost_g.shape[1]
        _, n_cols, n_modes = drive.win.allowed.shape
        best_cost = controls.cost_g[t, best_c] if best_c >= 0 else INF
        at = battery_at(model, soc)
        for c in range(n_cols):
            for m in range(n_modes):
                if not drive.win.allowed[t, c, m] or not CONTINUOUS_MODES[m]:
                    continue
                ik, cost = _clipped_charging_end(t, c, m, at, drive, dt)
                if np.isnan(ik):
                    continue
                d = soc_change(model, ik, dt)
                if d > best + 1e-15 or (abs(d - best) <= 1e-15 and cost < best_cost):
                    best, best_c, best_cost = d, nc + c * n_modes + m, cost
    return best, best_c


@kernel
def _boundary_decision(t, soc, decision, controls, drive, model, dt):
    """The battery current [A] and CO2 [g] of the boundary line's ``decision`` from ``soc``: a
    control of ``controls``, or (the mixed method, ``drive`` given) a window clipped to the
    charge limit (:func:`_most_charge_of`)."""
    if drive is not None:
        nc = controls.cost_g.shape[1]
        if decision >= nc:
            n_modes = drive.win.allowed.shape[2]
            return _clipped_charging_end(t, (decision - nc) // n_modes, (decision - nc) % n_modes, battery_at(model, soc),
                                         drive, dt)
    return current_from_power_a(battery_at(model, soc), controls.battery_power_w[t, decision]), controls.cost_g[t, decision]


@kernel
def _boundary_soc(t, controls, drive, model, dt, boundary, s0, s_top):
    """The boundary line's SoC at step t (see grid_backward): the lowest SoC from which the most
    charging decision of ``controls`` (GridControls: costs, battery powers, validity, (n, C); for
    the mixed method, ``drive`` given, also its windows clipped to the limits: _most_charge_of)
    still reaches the boundary of step t+1, s + ds_max(s) = soc_lo[t+1], by fixed-point
    iteration; inf where no SoC of the window gets there, the window's lower edge where all do.
    Writes soc_lo[t] and the deciding control (-1: none needed or none possible)."""
    target = boundary.soc_lo[t + 1]
    s_b = target
    d_max, c_max = _most_charge_of(t, s_b, controls, drive, model, dt)
    for _ in range(8):  # fixed point of s_b = target - ds_max(s_b); ds_max changes slowly with s
        if c_max < 0:
            break
        s_new = target - d_max
        if s_new <= s0 + 1e-12 or abs(s_new - s_b) < 1e-13:  # the window's edge, or converged
            s_b = s_new
            break
        s_b = s_new
        d_max, c_max = _most_charge_of(t, s_b, controls, drive, model, dt)
    if c_max < 0 or s_b > s_top + 1e-12:
        boundary.soc_lo[t] = INF
        boundary.control[t] = -1
    elif s_b <= s0 + 1e-12:
        boundary.soc_lo[t] = s0
        boundary.control[t] = -1
    else:
        boundary.soc_lo[t] = s_b
        boundary.control[t] = c_max


@kernel
def boundary_line(controls, drive, model, dt, boundary, s0, s_top):
    """The boundary line's SoC for every step, from the end backwards (it needs no cost-to-go);
    ``drive``: see :func:`_most_charge_of`."""
    for t in range(controls.cost_g.shape[0] - 1, -1, -1):
        _boundary_soc(t, controls, drive, model, dt, boundary, s0, s_top)


@kernel
def _boundary_value(t, controls, drive, model, dt, v_next, boundary, axis):
    """The cost-to-go on the boundary line at step t: the deciding decision's cost and V_{t+1} where
    it lands (NaN where the boundary is the window's lower edge, a grid node)."""
    c_max = boundary.control[t]
    if c_max < 0:
        boundary.value_lo[t] = np.nan
        return
    s_b = boundary.soc_lo[t]
    ib, cost = _boundary_decision(t, s_b, c_max, controls, drive, model, dt)
    s_land = soc_after(model, s_b, ib, dt)
    boundary.value_lo[t] = cost + _grid_value(v_next, axis.first, axis.step,
                                                                  max(s_land, boundary.soc_lo[t + 1]),
                                                                  boundary.soc_lo[t + 1], boundary.value_lo[t + 1])


@kernel
def grid_backward(controls, soc_grid, model, dt, values, boundary, t_start, t_end):
    """DPM-style backward recursion with the control on a grid and linear interpolation of V,
    with the boundary line of the feasible region.

    ``controls`` (GridControls): CO2 [g], battery terminal power [W] and validity of every
    control of a step, state independent (the 'split model'). Per state the battery current
    follows eq. 2.10 from the pack at the state's SoC (``model``, a BatteryModel), the next SoC
    eq. 2.8. The boundary (Boundary, filled from t_end down) is the lowest SoC from which the most
    charging control still reaches the boundary of the next step: s_lo(t) + ds_max(s_lo(t)) =
    s_lo(t+1) (solved by fixed-point iteration); nodes below it are infeasible, the cell it cuts
    is interpolated to the boundary point. ``values`` (n+1, X) holds V_{t_end} on entry and V_t
    for t_start <= t < t_end on return. Returns the evaluation count.
    """
    x = soc_grid.shape[0]
    axis = SocAxis(soc_grid[0], soc_grid[1] - soc_grid[0])
    evaluated = 0
    for t in range(t_end - 1, t_start - 1, -1):
        _boundary_soc(t, controls, None, model, dt, boundary, axis.first, soc_grid[x - 1])
        _boundary_value(t, controls, None, model, dt, values[t + 1], boundary, axis)
        for i in range(x):
            if soc_grid[i] < boundary.soc_lo[t] - 1e-12:
                values[t, i] = INF
                continue
            best, best_c, ne = _grid_best(t, soc_grid[i], controls, model, dt, values[t + 1], axis,
                                          boundary.soc_lo[t + 1], boundary.value_lo[t + 1])
            evaluated += ne
            values[t, i] = best
    return evaluated


@kernel
def grid_forward(soc_start, controls, soc_grid, model, dt, values, boundary, choice, soc_path):
    """Forward pass at the actual (off-grid) SoC: the best control against the stored V_{t+1}."""
    n = controls.cost_g.shape[0]
    axis = SocAxis(soc_grid[0], soc_grid[1] - soc_grid[0])
    soc = soc_start
    soc_path[0] = soc
    for t in range(n):
        best, best_c, ne = _grid_best(t, soc, controls, model, dt, values[t + 1], axis, boundary.soc_lo[t + 1],
                                      boundary.value_lo[t + 1])
        choice[t] = best_c
        if best_c < 0:
            return t
        ib = current_from_power_a(battery_at(model, soc), controls.battery_power_w[t, best_c])
        soc = soc_after(model, soc, ib, dt)
        soc_path[t + 1] = soc
    return n


class SlotBoundary(NamedTuple):
    """The grid method's boundary line for each slot (DPM's boundary-line method, one line per
    slot of the step before): soc[t, p] is the lowest SoC from which the end condition can still be
    met at step t coming from slot p, value[t, p] the cost-to-go there (NaN where the line is on the
    window's lower edge, a grid node). One line for all slots (:class:`Boundary`) would let the
    feasible region of each slot shrink by a cell wherever a start's or a shift's pulse (TR.5)
    moves the SoC into the cell below a slot's lowest feasible node: on a long charge-depleting
    trip that ends at the window's bottom (the Vail route, 150 levels) the region shrank by a node
    every few dozen steps until no SoC was feasible. (n+1, S)."""

    soc: np.ndarray
    value: np.ndarray


@kernel
def _most_charge_in_slot(c_cost, c_power, c_slot, m, slot, soc, model, dt):
    """:func:`_most_charge` among the step's valid controls (c_cost, c_power, c_slot: the first m,
    gathered by :func:`grid_backward_slots`) of one slot: (dsoc, index k); (-inf, -1) if none."""
    at = battery_at(model, soc)
    best = -INF
    best_k = -1
    for k in range(m):
        if c_slot[k] != slot:
            continue
        ib = current_from_power_a(at, c_power[k])
        if not current_within(at, ib):
            continue
        d = soc_change(model, ib, dt)
        if d > best + 1e-15 or (abs(d - best) <= 1e-15 and c_cost[k] < c_cost[best_k]):
            best = d
            best_k = k
    return best, best_k


@kernel
def _slot_q_boundary(c_cost, c_power, c_slot, m, slot, model, dt, v_next, target, target_value, axis, q_row):
    """The boundary point of Q_t(slot, .) (the step taken in ``slot``; ``q_row`` its values on the
    nodes; the step's valid controls the first m of c_cost, c_power, c_slot): inside the cell
    below its lowest finite node, the SoC from which the slot's most charging control still
    reaches ``target`` = the boundary of V_{t+1}(slot), by fixed-point iteration as in
    :func:`_boundary_soc`, and the cost there. (soc, value); (inf, nan) where no node is feasible;
    (the lowest feasible node, nan) where the line is on it (the window's edge, or the cell below
    cannot be reached: the pack's limits change with SoC, so a control the node allows may be
    refused lower down)."""
    s0, ds = axis.first, axis.step
    j = -1
    for i in range(q_row.shape[0]):
        if q_row[i] < INF:
            j = i
            break
    if j < 0:
        return INF, np.nan
    s_j = s0 + j * ds
    if j == 0 or target == INF:
        return s_j, np.nan
    d, k = _most_charge_in_slot(c_cost, c_power, c_slot, m, slot, s_j, model, dt)
    if k < 0:
        return s_j, np.nan
    s_b = target - d
    for _ in range(8):
        if s_b >= s_j - 1e-12 or s_b <= s_j - ds + 1e-12:
            return s_j, np.nan
        d, k = _most_charge_in_slot(c_cost, c_power, c_slot, m, slot, s_b, model, dt)
        if k < 0:
            return s_j, np.nan
        s_new = target - d
        if abs(s_new - s_b) < 1e-13:
            break
        s_b = s_new
    if s_b >= s_j - 1e-12 or s_b <= s_j - ds + 1e-12:
        return s_j, np.nan
    d, k = _most_charge_in_slot(c_cost, c_power, c_slot, m, slot, s_b, model, dt)  # the control at the point itself
    if k < 0:
        return s_j, np.nan
    ib = current_from_power_a(battery_at(model, s_b), c_power[k])
    land = soc_after(model, s_b, ib, dt)
    value = c_cost[k] + _grid_value(v_next, s0, ds, max(land, target), target, target_value)
    if value == INF:
        return s_j, np.nan
    return s_b, value


@kernel
def _soc_before_pulse(model, soc_after_it, energy_j):
    """The SoC from which a pulse of ``energy_j`` (TR.5: :func:`soc_after_pulse`) ends at
    ``soc_after_it``, by fixed-point iteration (the pulse's SoC change varies with U_i slowly)."""
    if energy_j == 0.0:
        return soc_after_it
    x = soc_after_it
    for _ in range(6):
        x_new = soc_after_it + (x - soc_after_pulse(battery_at(model, x), model, x, energy_j))
        if abs(x_new - x) < 1e-14:
            return x_new
        x = x_new
    return x


@kernel
def grid_backward_slots(controls, slots, soc_grid, model, dt, values, lines, t_start, t_end):
    """:func:`grid_backward` on (slot of the step before, SoC): V_t(p, i) = min_s Q_t(s, SoC_i
    after the pulse of p -> s) (TR.5 at the node's U_i), Q_t(s, i) the cheapest control of slot s
    from node i against V_{t+1} of slot s, interpolated off the nodes, with a boundary line for each slot
    (``lines``, :class:`SlotBoundary`: the lowest SoC of V_t(p, .) is the least over the slots s
    of the SoC whose pulse p -> s ends on the boundary of Q_t(s, .), :func:`_slot_q_boundary`).
    One line for all slots (pulses aside, :func:`boundary_line`) is not a lower bound of the
    slots' lines where a pulse charges the pack (an upshift's, TR.4): no node is skipped by it, and
    it is drawn for the diagnostics only, after a failure. ``slots.fixed_slot`` is the slot of
    every control; values (n+1, S, X)."""
    ns, x = values.shape[1], values.shape[2]
    axis = SocAxis(soc_grid[0], soc_grid[1] - soc_grid[0])
    s0, s_top = soc_grid[0], soc_grid[x - 1]
    q = np.empty((ns, x))
    qb_soc = np.empty(ns)
    qb_val = np.empty(ns)
    active = np.empty(ns, np.bool_)
    nodes = pack_at_levels(model, soc_grid)  # the pack at every node, once
    nc = controls.cost_g.shape[1]
    c_cost, c_power, c_slot = np.empty(nc), np.empty(nc), np.empty(nc, np.int64)  # the step's valid controls
    evaluated = 0
    for t in range(t_end - 1, t_start - 1, -1):
        m = 0
        for c in range(nc):
            if controls.valid[t, c]:
                c_cost[m], c_power[m], c_slot[m] = controls.cost_g[t, c], controls.battery_power_w[t, c], slots.fixed_slot[t, c]
                m += 1
        v_next, b_soc, b_value = values[t + 1], lines.soc[t + 1], lines.value[t + 1]
        for i in range(x):  # Q_t(s, i): the cheapest control of each slot s against V_{t+1} of its slot
            for sp in range(ns):
                q[sp, i] = INF
            at = block_at(nodes, i)
            for k in range(m):
                ib = current_from_power_a(at, c_power[k])
                if not current_within(at, ib):
                    continue
                evaluated += 1
                sp = c_slot[k]
                vv = _grid_value_fast(v_next, sp, s0, axis.step, soc_after(model, soc_grid[i], ib, dt), b_soc[sp],
                                      b_value[sp])
                if vv < INF and c_cost[k] + vv < q[sp, i]:
                    q[sp, i] = c_cost[k] + vv
        for sp in range(ns):
            qb_soc[sp], qb_val[sp] = INF, np.nan
            if slots.allowed[t, sp]:
                qb_soc[sp], qb_val[sp] = _slot_q_boundary(c_cost, c_power, c_slot, m, sp, model, dt, values[t + 1, sp],
                                                          lines.soc[t + 1, sp], lines.value[t + 1, sp], axis, q[sp])
        for p in range(ns):
            lines.soc[t, p], lines.value[t, p] = INF, np.nan
            active[p] = not ((t > 0 and not slots.allowed[t - 1, p]) or (t == 0 and p != slots.initial))
            if not active[p]:
                continue
            for sp in range(ns):  # the lowest SoC from which some slot's boundary is reached after the pulse
                if qb_soc[sp] == INF:
                    continue
                e = slots.pulse_j[t, p, sp]
                xb = _soc_before_pulse(model, qb_soc[sp], e)
                if xb > s_top + 1e-12 or xb >= lines.soc[t, p]:
                    continue
                if xb <= s0 + 1e-12:
                    lines.soc[t, p], lines.value[t, p] = s0, np.nan
                else:
                    lines.soc[t, p] = xb
                    lines.value[t, p] = _grid_value(q[sp], s0, axis.step, qb_soc[sp], qb_soc[sp], qb_val[sp])
        for i in range(x):
            at = block_at(nodes, i)
            for p in range(ns):
                best = INF
                if active[p]:
                    for sp in range(ns):
                        if not slots.allowed[t, sp]:
                            continue
                        e = slots.pulse_j[t, p, sp]
                        if e == 0.0:
                            v = q[sp, i]
                        else:
                            v = _grid_value_fast(q, sp, s0, axis.step, soc_after_pulse(at, model, soc_grid[i], e),
                                                 qb_soc[sp], qb_val[sp])
                        if v < best:
                            best = v
                values[t, p, i] = best
    return evaluated


@kernel
def grid_forward_slots(soc_start, controls, slots, soc_grid, model, dt, values, lines, choice, soc_path):
    """:func:`grid_forward` with the previous slot: for every slot the step allows, the pulse of
    the change first (TR.5), then the slot's cheapest control against V_{t+1} of that slot.
    soc_path[t + 1] is the SoC after the pulse and the step."""
    n = controls.cost_g.shape[0]
    ns = values.shape[1]
    axis = SocAxis(soc_grid[0], soc_grid[1] - soc_grid[0])
    soc = soc_start
    soc_path[0] = soc
    p = slots.initial
    for t in range(n):
        best, best_c, b_from = INF, -1, soc
        at_now = battery_at(model, soc)
        for sp in range(ns):
            if not slots.allowed[t, sp]:
                continue
            s_e = soc_after_pulse(at_now, model, soc, slots.pulse_j[t, p, sp])
            total, c, ne = _grid_best(t, s_e, controls, model, dt, values[t + 1, sp], axis, lines.soc[t + 1, sp],
                                      lines.value[t + 1, sp], sp, slots.fixed_slot)
            if c >= 0 and total < best:
                best, best_c, b_from = total, c, s_e
        choice[t] = best_c
        if best_c < 0:
            return t
        ib = current_from_power_a(battery_at(model, b_from), controls.battery_power_w[t, best_c])
        soc = soc_after(model, b_from, ib, dt)
        soc_path[t + 1] = soc
        p = slots.fixed_slot[t, best_c]
    return n


# =============================================================================================
# The mixed method: exact levels where the control is continuous, interpolation where it is fixed
# =============================================================================================
class FixedDecisions(NamedTuple):
    """The decisions of a step whose battery power is fixed (electric driving at the required
    torque, the motor without current, the ends of the windows), each (n, F) unless stated; the
    valid ones of a step come first."""

    count: np.ndarray          # (n,) valid decisions of the step
    cost_g: np.ndarray
    battery_power_w: np.ndarray
    level_step: np.ndarray     # (n, B, F) the real-valued level step from each voltage block (NaN: beyond a limit)


class Choice(NamedTuple):
    """Outputs of the mixed method's forward pass, each (n,) (soc (n+1,))."""

    column: np.ndarray
    mode: np.ndarray
    motor_torque_nm: np.ndarray
    battery_current_a: np.ndarray
    battery_power_w: np.ndarray
    cost_g: np.ndarray
    soc: np.ndarray


class FixedChoices(NamedTuple):
    """What each fixed decision of FixedDecisions is, each (n, F): its column, mode and motor torque."""

    column: np.ndarray
    mode: np.ndarray
    motor_torque_nm: np.ndarray


class LevelLimits(NamedTuple):
    """The pack's current limits at every SoC level (X,), for the mixed method: the level steps
    (in 1/substeps of a level) a continuous decision may take, k_min..k_max, and the real-valued
    level steps x_min..x_max a fixed decision may take (eq. 4.1 for the limit currents)."""

    k_min: np.ndarray          # int64
    k_max: np.ndarray          # int64
    x_min: np.ndarray
    x_max: np.ndarray


class ContinuousSteps(NamedTuple):
    """The mixed method's continuous decisions: cost (n, B, K) in level steps of 1/substeps of a
    level from k_lo, the range of its finite entries k_span (n, B, 2), the voltage block of
    every level (X,) and the current limits of every level (LevelLimits: the table of a block
    holds every step a level of the block allows, each level keeps to its own). ``block_first``
    (n,): the block that column 0 of step t's tables holds (a corridor stores only the blocks of
    its band; 0 where every block is stored). The fixed decisions' level steps (n, B, F) are
    stored the same way."""

    cost: np.ndarray
    k_span: np.ndarray
    block_of_level: np.ndarray
    k_lo: int
    substeps: int
    limits: LevelLimits
    block_first: np.ndarray


class Band(NamedTuple):
    """The levels first[t] <= i < end[t] a backward pass computes at each of its steps, (m,), and
    the level ``offset[t]`` that column 0 of the stored row t of the cost-to-go holds, (m+1,): 0
    where every level is stored; a corridor stores only its band (row j is level offset[t] + j,
    inf beyond the row)."""

    first: np.ndarray
    end: np.ndarray
    offset: np.ndarray


class PlanValues(NamedTuple):
    """A cost-to-go row V_{t+1} on the SoC levels with its boundary point (Boundary)."""

    values: np.ndarray
    axis: SocAxis
    boundary_soc: float
    boundary_value: float


class SocWindow(NamedTuple):
    """The SoC window a step must stay in."""

    lo: float
    hi: float


@kernel
def _interp_value(v, y):
    """V at the real-valued level index y (linear); inf outside the grid or next to an inf node."""
    x = v.shape[0]
    if y < -1e-9 or y > x - 1 + 1e-9:
        return INF
    j = int(np.floor(y))
    if j > x - 2:
        j = x - 2
    if j < 0:
        j = 0
    a = y - j
    if a < 1e-9:
        return v[j]
    if a > 1.0 - 1e-9:
        return v[j + 1]
    if v[j] == INF or v[j + 1] == INF:
        return INF
    return v[j] + a * (v[j + 1] - v[j])


@kernel
def _candidate_soc_next(power_w, soc, dt, model, window, out):
    """The SoC after each candidate of a causal controller's step (its battery terminal power):
    eq. 2.10 from the pack at the SoC now, eq. 2.8; NaN where the pack's current or power limits
    at that SoC are broken or the next SoC leaves the window."""
    at = battery_at(model, soc)
    for k in range(power_w.shape[0]):
        p = power_w[k]
        ib = current_from_power_a(at, p)
        out[k] = np.nan
        if not within_limits(at, ib, p):
            continue
        s_next = soc_after(model, soc, ib, dt)
        if s_next < window.lo or s_next > window.hi:
            continue
        out[k] = s_next


@kernel
def _least_stage_cost(co2_g_per_s, dt, s_next, v_next):
    """The index of the candidate with the least CO2 dt + V(SoC after it) among those whose next
    SoC is not NaN (:func:`_candidate_soc_next`), ``v_next`` V at those SoCs; -1 if none is finite."""
    best = INF
    k_best = -1
    for k in range(co2_g_per_s.shape[0]):
        if np.isnan(s_next[k]):
            continue
        j = co2_g_per_s[k] * dt + v_next[k]
        if j < best:
            best = j
            k_best = k
    return k_best


@kernel
def best_candidate_on_plan(co2_g_per_s, power_w, soc, dt, model, window, plan):
    """A causal controller's decision against a plan's cost-to-go: the index of the candidate (CO2
    rate and battery power of each decision of the step) with the least CO2 dt + V(SoC after it)
    among those :func:`_candidate_soc_next` allows, V the plan's row (PlanValues: linear between
    levels, with its boundary point); -1 if none is finite. The same numbers, in the same order
    of operations, as workbench.control.strategies.feasible_candidates and CostToGo.at."""
    s_next = np.empty(power_w.shape[0])
    _candidate_soc_next(power_w, soc, dt, model, window, s_next)
    v = np.full(power_w.shape[0], INF)
    for k in range(power_w.shape[0]):
        if not np.isnan(s_next[k]):
            v[k] = _grid_value(plan.values, plan.axis.first, plan.axis.step, s_next[k], plan.boundary_soc,
                               plan.boundary_value)
    return _least_stage_cost(co2_g_per_s, dt, s_next, v)


@kernel
def best_candidate_priced(co2_g_per_s, power_w, soc, dt, model, window, price_g, target_soc):
    """As :func:`best_candidate_on_plan`, V the price line price_g (target_soc - SoC)."""
    s_next = np.empty(power_w.shape[0])
    _candidate_soc_next(power_w, soc, dt, model, window, s_next)
    v = np.empty(power_w.shape[0])
    for k in range(power_w.shape[0]):
        v[k] = price_g * (target_soc - s_next[k])
    return _least_stage_cost(co2_g_per_s, dt, s_next, v)


@kernel
def best_candidate_in_end_window(co2_g_per_s, power_w, soc, dt, model, window, end):
    """As :func:`best_candidate_on_plan`, V 0 inside the end window ``end`` (SocWindow) and inf
    outside (the last step)."""
    s_next = np.empty(power_w.shape[0])
    _candidate_soc_next(power_w, soc, dt, model, window, s_next)
    v = np.empty(power_w.shape[0])
    for k in range(power_w.shape[0]):
        v[k] = 0.0 if end.lo - 1e-9 <= s_next[k] <= end.hi + 1e-9 else INF
    return _least_stage_cost(co2_g_per_s, dt, s_next, v)


@kernel
def _mixed_states(t, i_first, i_end, steps, fixed, v_next, v_now, axis, boundary, o_now, o_next):
    nf = fixed.count[t]
    cost, k_span, block_of_level, k_lo, substeps = steps.cost, steps.k_span, steps.block_of_level, steps.k_lo, steps.substeps
    x = block_of_level.shape[0]  # the grid's levels (a stored row may hold only a band of them)
    w_next = v_next.shape[0]
    limits = steps.limits
    s0, ds = axis.first, axis.step
    s0_next = s0 + o_next * ds  # the SoC of column 0 of the stored row V_{t+1}
    b_soc, b_value = boundary.soc_lo[t + 1], boundary.value_lo[t + 1]
    evaluated = 0
    for i in range(i_first, i_end):
        if s0 + i * ds < boundary.soc_lo[t] - 1e-12:  # below the boundary line: the end cannot be met
            v_now[i - o_now] = INF
            continue
        b = block_of_level[i] - steps.block_first[t]  # the block's column in step t's stored tables
        best = INF
        base = i * substeps + k_lo  # the landing of level step kk, in 1/substeps of a level
        kk_first = max(k_span[t, b, 0], -base, limits.k_min[i] - k_lo)  # within the grid and this level's limits
        kk_end = min(k_span[t, b, 1], (x - 1) * substeps - base + 1, limits.k_max[i] - k_lo + 1)
        for kk in range(kk_first, kk_end):
            c = cost[t, b, kk]
            if c == INF:
                continue
            evaluated += 1
            y = base + kk
            if y % substeps == 0:
                j = y // substeps - o_next
                if j < 0 or j >= w_next:  # beyond the stored band: inf
                    continue
                total = c + v_next[j]
            else:
                total = c + _grid_value(v_next, s0_next, ds, s0 + y / substeps * ds, b_soc, b_value)
            if total < best:
                best = total
        for f in range(nf):
            dx = fixed.level_step[t, b, f]
            if np.isnan(dx) or dx < limits.x_min[i] or dx > limits.x_max[i]:
                continue
            evaluated += 1
            total = fixed.cost_g[t, f] + _grid_value(v_next, s0_next, ds, s0 + (i + dx) * ds, b_soc, b_value)
            if total < best:
                best = total
        v_now[i - o_now] = best
    return evaluated


@kernel
def mixed_backward(steps, fixed, values, extremes, drive, model, dt, axis, boundary, band, t_start, t_end):
    """Backward recursion of the mixed method: V_t(i) = min( min_k c_t(b(i), k) + V_{t+1}(i + k),
    min_f c_t(f) + V_{t+1}(i + x_f(b(i))) ), the second term interpolated linearly in the level
    index (x_f real: a fixed battery power moves the SoC by a fraction of levels). ``steps``
    (ContinuousSteps) holds only the continuous modes, in level steps of 1/substeps of a level
    (those between levels land on an interpolated V as well). As in the grid method, the boundary
    line of the feasible SoC (Boundary, from the most charging of the ``extremes``, GridControls
    of the window ends, and of the windows clipped to the charge limits, ``drive``, the pack
    ``model``: boundary_line) bounds the infeasible region, and the cell it cuts is
    interpolated to the boundary point. ``values`` (n+1, X) holds V_{t_end} on entry and V_t for
    t_start <= t < t_end on return. Only the levels band.first[t] <= i < band.end[t] of step t
    are computed (a band the caller knows to hold every SoC it will ask for: a receding-horizon
    plan needs only the levels its start can reach); the others are set to inf. Returns the
    transitions evaluated."""
    evaluated = 0
    for t in range(t_end - 1, t_start - 1, -1):
        i0, i1 = band.first[t], band.end[t]
        o_now, o_next = band.offset[t], band.offset[t + 1]
        for j in range(i0 - o_now):  # element by element: a slice assignment compiles more code
            values[t, j] = INF
        for j in range(i1 - o_now, values.shape[1]):
            values[t, j] = INF
        axis_next = SocAxis(axis.first + o_next * axis.step, axis.step)  # the stored row V_{t+1}'s own
        _boundary_value(t, extremes, drive, model, dt, values[t + 1], boundary, axis_next)  # its SoC: boundary_line
        evaluated += _mixed_states(t, i0, i1, steps, fixed, values[t + 1], values[t], axis, boundary, o_now, o_next)
    return evaluated


@kernel(inline=True)
def _landing(t, c, m, at, y, v_land, s, axis, model, current_range, drive, dt):
    """A continuous decision from SoC s that lands on the real-valued level index y: its current
    (eq. 2.8 solved for I, within current_range = (i_hi, i_lo)), cost and motor torque; (total
    cost with V, te, current, cost)."""
    ik = current_for_soc_change_a(model, axis.first + y * axis.step - s, dt)
    ik = min(max(ik, current_range[0]), current_range[1])
    cost, te = _transition(t, c, m, at, ik, drive, dt)
    if np.isnan(te):
        return INF, te, ik, cost
    return cost + v_land, te, ik, cost


@kernel(inline=True)
def _forward_candidates(t, s, at, slot, plan, drive, fixed, fixed_choice, fixed_slot, model, dt, sublevels, scratch):
    """The best decision of step t from SoC ``s`` (the pack ``at`` there) against V_{t+1} = the
    ``plan`` (PlanValues: its row, axis and boundary point): (a) every continuous decision that lands
    exactly on a level j, its battery current (s_j - s) Q / dt solved back to a motor torque
    (eq. 2.6 inverted), against V_{t+1}(j); (b) every fixed decision, its exact current (eq.
    2.10), against V_{t+1} interpolated; (c) landings 1/sublevels of a level apart around the best
    level of the two best windows. Only the decisions of ``slot`` (2 column + engine running;
    -1: all; ``fixed_slot`` (n, F) the fixed decisions'). ``scratch`` = (w_total, w_col, w_mode,
    w_j, w_range). Returns (total, column, mode, motor torque, current, CO2); column -1: none."""
    win = drive.win
    v_next, axis, b_soc, b_value = plan.values, plan.axis, plan.boundary_soc, plan.boundary_value
    soc_min, delta_soc = axis.first, axis.step
    _, n_cols, n_modes = win.allowed.shape
    x = v_next.shape[0]
    w_total, w_col, w_mode, w_j, w_range = scratch
    i_most_charge, i_most_discharge = most_charge_current_a(at), most_discharge_within_limits_a(at)
    best = INF
    b_col, b_mode, b_te, b_i, b_cost = -1, -1, 0.0, 0.0, 0.0
    for f in range(fixed.count[t]):
        if slot >= 0 and fixed_slot[t, f] != slot:
            continue
        ib = current_from_power_a(at, fixed.battery_power_w[t, f])
        if not current_within(at, ib):
            continue
        s_next = soc_after(model, s, ib, dt)
        total = fixed.cost_g[t, f] + _grid_value(v_next, soc_min, delta_soc, s_next, b_soc, b_value)
        if total < best:
            best = total
            b_col, b_mode, b_te, b_i, b_cost = (fixed_choice.column[t, f], fixed_choice.mode[t, f],
                                                fixed_choice.motor_torque_nm[t, f], ib, fixed.cost_g[t, f])
    n_win = 0
    for c in range(n_cols):
        for m in range(n_modes):
            if not win.allowed[t, c, m] or not CONTINUOUS_MODES[m]:
                continue
            if slot >= 0 and 2 * c + (1 if ENGINE_FUELLED[m] else 0) != slot:
                continue
            i_hi, i_lo = _window_currents(t, c, m, at, drive)
            if np.isnan(i_lo):
                continue
            if np.isnan(i_hi) or i_hi < i_most_discharge:  # the window clipped to the pack's limits
                i_hi = i_most_discharge
            if i_lo > i_most_charge:
                i_lo = i_most_charge
            if i_hi > i_lo:
                continue
            # every level the window can land on (exact V)
            y_lo = (soc_after(model, s, i_hi, dt) - soc_min) / delta_soc
            y_hi = (soc_after(model, s, i_lo, dt) - soc_min) / delta_soc
            j_first = max(int(np.ceil(y_lo - 1e-9)), 0)
            j_last = min(int(np.floor(y_hi + 1e-9)), x - 1)
            best_here = INF
            j_best = -1
            for j in range(j_first, j_last + 1):
                if v_next[j] == INF:
                    continue
                total, te, ik, cost = _landing(t, c, m, at, float(j), v_next[j], s, axis, model, (i_hi, i_lo), drive, dt)
                if total < best_here:
                    best_here = total
                    j_best = j
                if total < best:
                    best = total
                    b_col, b_mode, b_te, b_i, b_cost = c, m, te, ik, cost
            if j_best >= 0:
                w_total[n_win], w_col[n_win], w_mode[n_win], w_j[n_win] = best_here, c, m, j_best
                w_range[n_win, 0], w_range[n_win, 1], w_range[n_win, 2], w_range[n_win, 3] = i_hi, i_lo, y_lo, y_hi
                n_win += 1
    # between levels (V interpolated): every 1/sublevels of a level around the best level of
    # the two best windows, the continuous optimum the levels alone cannot reach
    for rank in range(min(2, n_win) if sublevels > 1 else 0):
        k_win = 0
        for w in range(1, n_win):
            if w_total[w] < w_total[k_win]:
                k_win = w
        c, m, j_best = w_col[k_win], w_mode[k_win], w_j[k_win]
        i_hi, i_lo, y_lo, y_hi = w_range[k_win, 0], w_range[k_win, 1], w_range[k_win, 2], w_range[k_win, 3]
        w_total[k_win] = INF
        for q_sub in range(-sublevels + 1, sublevels):
            if q_sub == 0:
                continue
            y = j_best + q_sub / sublevels
            if y < y_lo or y > y_hi:
                continue
            v_land = _grid_value(v_next, soc_min, delta_soc, soc_min + y * delta_soc, b_soc, b_value)
            if v_land == INF:
                continue
            total, te, ik, cost = _landing(t, c, m, at, y, v_land, s, axis, model, (i_hi, i_lo), drive, dt)
            if total < best:
                best = total
                b_col, b_mode, b_te, b_i, b_cost = c, m, te, ik, cost
    return best, b_col, b_mode, b_te, b_i, b_cost


@kernel
def _forward_scratch(n_cols, n_modes):
    """The scratch arrays of :func:`_forward_candidates` (per continuous window of a step)."""
    return (np.empty(n_cols * n_modes), np.empty(n_cols * n_modes, np.int64), np.empty(n_cols * n_modes, np.int64),
            np.empty(n_cols * n_modes, np.int64), np.empty((n_cols * n_modes, 4)))


@kernel(inline=True)
def _keep_choice(out, t, at, col, mode, te, ib, cost):
    """Write the decision of step t into ``out`` (Choice), its battery power from its current at ``at``."""
    out.column[t] = col
    out.mode[t] = mode
    out.motor_torque_nm[t] = te
    out.battery_current_a[t] = ib
    out.battery_power_w[t] = power_from_current_w(at, ib)
    out.cost_g[t] = cost


@kernel
def mixed_forward(soc_start, axis, values, drive, fixed, fixed_choice, model, dt, sublevels, boundary, out, offset):
    """Forward pass of the mixed method at the actual SoC, the pack as tabulated (``model``):
    in every step the best decision of :func:`_forward_candidates` against V_{t+1}. Writes
    ``out`` (Choice); returns the number of steps done (< n: no feasible decision). ``offset``
    (n+1,): the level of column 0 of each stored row of ``values`` (Band.offset)."""
    n, n_cols, n_modes = drive.win.allowed.shape
    scratch = _forward_scratch(n_cols, n_modes)
    no_slot = np.zeros((1, 1), np.int64)
    s = soc_start
    out.soc[0] = s
    for t in range(n):
        at = battery_at(model, s)
        best, b_col, b_mode, b_te, b_i, b_cost = _forward_candidates(
            t, s, at, -1, PlanValues(values[t + 1], SocAxis(axis.first + offset[t + 1] * axis.step, axis.step),
                                     boundary.soc_lo[t + 1], boundary.value_lo[t + 1]), drive, fixed,
            fixed_choice, no_slot, model, dt, sublevels, scratch)
        if b_col < 0:
            return t
        _keep_choice(out, t, at, b_col, b_mode, b_te, b_i, b_cost)
        s = soc_after(model, s, b_i, dt)
        out.soc[t + 1] = s
    return n


# =============================================================================================
# The mixed method with the previous slot as a state: starts and shifts priced (issue 26)
# =============================================================================================
class Slots(NamedTuple):
    """The mixed method's decisions by slot (2 column + engine running; S = 2 (G + 1)) and what a
    change of slot costs (workbench.models.transitions)."""

    pulse_j: np.ndarray          # (n, S, S) the battery's energy from slot p (step t-1) to s (step t), TR.4
    allowed: np.ndarray          # (n, S) bool: some decision of step t is in the slot
    fixed_slot: np.ndarray       # (n, F) int64: the slot of each fixed (and extreme) decision
    boundary_value: np.ndarray   # (n+1, S): V on the boundary line for each slot (NaN: no boundary point)
    initial: int                 # the slot before the first step


@kernel
def _slot_of_boundary(t, controls, drive, boundary, fixed_slot):
    """The slot of the boundary line's deciding decision of step t (-1: none)."""
    c_max = boundary.control[t]
    if c_max < 0:
        return -1
    if drive is not None:
        nc = controls.cost_g.shape[1]
        if c_max >= nc:  # a window clipped to the charge limit (_most_charge_of)
            n_modes = drive.win.allowed.shape[2]
            c, m = (c_max - nc) // n_modes, (c_max - nc) % n_modes
            return 2 * c + (1 if ENGINE_FUELLED[m] else 0)
    return fixed_slot[t, c_max]


@kernel
def _slot_boundary_values(t, controls, drive, model, dt, v_next, slots, boundary, axis):
    """The boundary point's value of step t for every slot: the deciding decision's cost and
    V_{t+1} of its slot where it lands, for the slots that move into it without a pulse (the
    others start lower than the boundary: no boundary point, NaN). Returns the deciding slot."""
    ns = slots.allowed.shape[1]
    for p in range(ns):
        slots.boundary_value[t, p] = np.nan
    sb = _slot_of_boundary(t, controls, drive, boundary, slots.fixed_slot)
    if sb < 0:
        return -1
    s_b = boundary.soc_lo[t]
    ib, cost = _boundary_decision(t, s_b, boundary.control[t], controls, drive, model, dt)
    s_land = soc_after(model, s_b, ib, dt)
    value = cost + _grid_value(v_next[sb], axis.first, axis.step, max(s_land, boundary.soc_lo[t + 1]),
                               boundary.soc_lo[t + 1], slots.boundary_value[t + 1, sb])
    for p in range(ns):
        if slots.pulse_j[t, p, sb] == 0.0:
            slots.boundary_value[t, p] = value
    return sb


@kernel
def _slot_values(t, i_first, i_end, steps, fixed, slots, v_next, q, axis, boundary, o_next):
    """Q_t(s, i): the least cost of step t from level i over the decisions in slot s, with V_{t+1}
    of slot s where each lands (the mixed recursion of :func:`_mixed_states`, one minimum per
    slot). ``steps.cost`` is (n, B, S, K) and ``steps.k_span`` (n, B, S, 2) here. q (S, X) is
    written for the levels i_first..i_end-1. Row j of the stored V_{t+1} is level o_next + j."""
    nf = fixed.count[t]
    ns, x = q.shape
    cost, k_span, block_of_level, k_lo, substeps = steps.cost, steps.k_span, steps.block_of_level, steps.k_lo, steps.substeps
    limits = steps.limits
    s0, ds = axis.first, axis.step
    s0_next = s0 + o_next * ds
    w_next = v_next.shape[1]
    b_soc = boundary.soc_lo[t + 1]
    evaluated = 0
    for i in range(i_first, i_end):
        for sp in range(ns):
            q[sp, i] = INF
        if s0 + i * ds < boundary.soc_lo[t] - 1e-12:  # below the boundary line: the end cannot be met
            continue
        b = block_of_level[i] - steps.block_first[t]  # the block's column in step t's stored tables
        base = i * substeps + k_lo
        for sp in range(ns):
            if not slots.allowed[t, sp]:
                continue
            kk_first = max(k_span[t, b, sp, 0], -base, limits.k_min[i] - k_lo)
            kk_end = min(k_span[t, b, sp, 1], (x - 1) * substeps - base + 1, limits.k_max[i] - k_lo + 1)
            best = INF
            v_row = v_next[sp]
            for kk in range(kk_first, kk_end):
                c = cost[t, b, sp, kk]
                if c == INF:
                    continue
                evaluated += 1
                y = base + kk
                if y % substeps == 0:
                    j = y // substeps - o_next
                    if j < 0 or j >= w_next:  # beyond the stored band: inf
                        continue
                    total = c + v_row[j]
                else:
                    total = c + _grid_value(v_row, s0_next, ds, s0 + y / substeps * ds, b_soc, slots.boundary_value[t + 1, sp])
                if total < best:
                    best = total
            q[sp, i] = best
        for f in range(nf):
            dx = fixed.level_step[t, b, f]
            if np.isnan(dx) or dx < limits.x_min[i] or dx > limits.x_max[i]:
                continue
            sp = slots.fixed_slot[t, f]
            evaluated += 1
            total = fixed.cost_g[t, f] + _grid_value(v_next[sp], s0_next, ds, s0 + (i + dx) * ds, b_soc,
                                                     slots.boundary_value[t + 1, sp])
            if total < q[sp, i]:
                q[sp, i] = total
    return evaluated


@kernel(inline=True)
def _shifted_min(q_row, dy, i_lo, i_hi, s0, ds, b_soc, b_value, best):
    """best[i] = min(best[i], Q at level i + dy) for i_lo <= i < i_hi: the row ``q_row``
    interpolated linearly at a constant offset dy (a pulse's SoC change in levels), the cell the
    boundary cuts through :func:`_grid_value`."""
    x = q_row.shape[0]
    k = int(np.floor(dy))
    a = dy - k
    if a > 1.0 - 1e-9:
        k += 1
        a = 0.0
    for i in range(i_lo, i_hi):
        j = i + k
        if j < 0 or j > x - 1:
            continue  # off the grid: inf
        lo = q_row[j]
        if a < 1e-9:
            v = lo
        elif j + 1 > x - 1:
            continue
        else:
            hi = q_row[j + 1]
            if lo < INF and hi < INF:
                v = lo + a * (hi - lo)
            else:
                v = _grid_value(q_row, s0, ds, s0 + (i + dy) * ds, b_soc, b_value)
        if v < best[i]:
            best[i] = v


@kernel
def mixed_backward_slots(steps, fixed, slots, values, extremes, drive, model, blocks, dt, axis, boundary, band, steps_range):
    """Backward recursion of the mixed method on (slot of the step before, SoC level):
    V_t(p, i) = min_s Q_t(s, SoC_i after the pulse of p -> s), Q_t(s, .) the least cost over the
    decisions of slot s (:func:`_slot_values`), the pulse (TR.5: the battery gives the start's or
    shift's energy at the start of the step, at the block's U_i) moving the SoC off the level, where
    Q is interpolated (with the boundary point where the deciding slot is reached without one).
    ``values`` (n+1, S, X) holds V_{t_end} on entry and V_t for t_start <= t < t_end on return;
    only the slots allowed at step t-1 are computed (the others are inf: no decision leads there).
    ``steps_range`` = (t_start, t_end): the steps t_end-1 down to t_start. Returns the
    transitions evaluated."""
    t_start, t_end = steps_range
    ns, w = values.shape[1], values.shape[2]
    x = steps.block_of_level.shape[0]  # the grid's levels (a stored row may hold only a band: Band.offset)
    n_blk = block_count(blocks)
    q = np.empty((ns, x))
    best = np.empty(x)
    now = np.empty(ns, np.int64)
    s0, ds = axis.first, axis.step
    # the levels of each voltage block: a run i_lo..i_hi-1 (block_of_level is non-decreasing)
    blk_lo, blk_hi = np.zeros(n_blk, np.int64), np.zeros(n_blk, np.int64)
    for i in range(x - 1, -1, -1):
        blk_lo[steps.block_of_level[i]] = i
    for i in range(x):
        blk_hi[steps.block_of_level[i]] = i + 1
    evaluated = 0
    for t in range(t_end - 1, t_start - 1, -1):
        i0, i1 = band.first[t], band.end[t]
        for sp in range(ns):
            for i in range(x):
                q[sp, i] = INF
        o_now, o_next = band.offset[t], band.offset[t + 1]
        sb = _slot_boundary_values(t, extremes, drive, model, dt, values[t + 1], slots, boundary,
                                   SocAxis(s0 + o_next * ds, ds))
        q_boundary = np.nan if sb < 0 else slots.boundary_value[t, sb]
        evaluated += _slot_values(t, i0, i1, steps, fixed, slots, values[t + 1], q, axis, boundary, o_next)
        n_now = 0
        for sp in range(ns):
            if slots.allowed[t, sp]:
                now[n_now] = sp
                n_now += 1
        for p in range(ns):
            for i in range(x):
                best[i] = INF
            if (t == 0 and p == slots.initial) or (t > 0 and slots.allowed[t - 1, p]):
                for r in range(n_now):
                    sp = now[r]
                    e = slots.pulse_j[t, p, sp]
                    for b in range(n_blk):
                        lo, hi = max(blk_lo[b], i0), min(blk_hi[b], i1)
                        if lo >= hi:
                            continue
                        if e == 0.0:
                            for i in range(lo, hi):
                                if q[sp, i] < best[i]:
                                    best[i] = q[sp, i]
                        else:  # TR.5 at the block's U_i: the same offset in levels for all its levels
                            dy = (soc_after_pulse(block_at(blocks, b), model, s0, e) - s0) / ds
                            _shifted_min(q[sp], dy, lo, hi, s0, ds, boundary.soc_lo[t],
                                         q_boundary if sp == sb else np.nan, best)
            for j in range(w):
                i = o_now + j
                values[t, p, j] = best[i] if i < x else INF
    return evaluated


@kernel
def mixed_forward_slots(soc_start, axis, values, drive, fixed, fixed_choice, slots, model, dt, sublevels, boundary, out,
                        offset):
    """Forward pass of the mixed method with the previous slot (:func:`mixed_backward_slots`): in
    every step, for every slot s the step allows, the pack first gives the pulse of the change
    from the slot before (TR.5, at the actual SoC), then the best decision of slot s
    (:func:`_forward_candidates`) against V_{t+1}(s, .). Writes ``out``; returns the steps done."""
    n, n_cols, n_modes = drive.win.allowed.shape
    ns = values.shape[1]
    scratch = _forward_scratch(n_cols, n_modes)
    s = soc_start
    p = slots.initial
    out.soc[0] = s
    for t in range(n):
        best = INF
        b_col, b_mode, b_te, b_i, b_cost, b_from = -1, -1, 0.0, 0.0, 0.0, s
        at_now = battery_at(model, s)
        for sp in range(ns):
            if not slots.allowed[t, sp]:
                continue
            s_e = soc_after_pulse(at_now, model, s, slots.pulse_j[t, p, sp])
            at = battery_at(model, s_e)
            total, col, mode, te, ib, cost = _forward_candidates(
                t, s_e, at, sp, PlanValues(values[t + 1, sp], SocAxis(axis.first + offset[t + 1] * axis.step, axis.step),
                                           boundary.soc_lo[t + 1], slots.boundary_value[t + 1, sp]),
                drive, fixed, fixed_choice, slots.fixed_slot, model, dt, sublevels, scratch)
            if col >= 0 and total < best:
                best = total
                b_col, b_mode, b_te, b_i, b_cost, b_from = col, mode, te, ib, cost, s_e
        if b_col < 0:
            return t
        _keep_choice(out, t, battery_at(model, b_from), b_col, b_mode, b_te, b_i, b_cost)
        s = soc_after(model, b_from, b_i, dt)
        p = 2 * b_col + (1 if ENGINE_FUELLED[b_mode] else 0)
        out.soc[t + 1] = s
    return n


@kernel
def replay_soc(soc_start, battery_power_w, pulse_j, model, dt, soc, current):
    """The SoC a sequence of battery terminal powers gives in the continuous model: at the start
    of each step the pack first gives the step's start or shift pulse ``pulse_j`` [J]
    (workbench.models.transitions, TR.5: :func:`soc_after_pulse`; zeros for free transitions),
    then eq. 2.10 from the pack at the SoC reached so far (``model``, as tabulated), eq. 2.8 with
    the coulombic efficiency on charge. Writes soc (n+1,) and current (n,); returns the first step
    that breaks a current limit or the pack's maximum power (n if none)."""
    n = battery_power_w.shape[0]
    s = soc_start
    soc[0] = s
    first_bad = n
    for t in range(n):
        s = soc_after_pulse(battery_at(model, s), model, s, pulse_j[t])
        at = battery_at(model, s)
        ib = current_from_power_a(at, battery_power_w[t])
        if not current_within(at, ib):
            if first_bad == n:
                first_bad = t
            if np.isnan(ib):
                ib = 0.0
        current[t] = ib
        s = soc_after(model, s, ib, dt)
        soc[t + 1] = s
    return first_bad


@kernel
def fixed_level_steps(count, battery_power_w, blocks, levels, out):
    """The real-valued level step of every fixed decision from every voltage block: eq. 2.10 from
    the pack in the block, eq. 4.1 inverted; NaN beyond the pack's limits. out (n, B, F)."""
    n, n_blk, nf = out.shape
    for t in range(n):
        for b in range(n_blk):
            at = block_at(blocks, b)
            for f in range(nf):
                if f >= count[t]:
                    out[t, b, f] = np.nan
                    continue
                ib = current_from_power_a(at, battery_power_w[t, f])
                out[t, b, f] = _level_of_current(ib, levels) if current_within(at, ib) else np.nan
