"""Numba kernels of the dynamic programs. Plain arrays and scalars in, preallocated arrays out.

No validation happens here: :mod:`workbench.dp` prepares and checks every input.
Modes (int8) written into the decision tables:
1 standstill, machines off; 2 standstill charging; 3 electric (engine off); 4 engine on;
5 braking (engine off, recuperation and/or friction brakes); 6 braking on the friction brakes
alone, the motor without current; 7 engine alone, the motor not energised. +8 marks a transition that used the level-rounding rule
(see :mod:`workbench.dp`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

INF = np.inf
MODE_OFF, MODE_CHARGE, MODE_ELECTRIC, MODE_ENGINE, MODE_BRAKE, MODE_BRAKE_OFF, MODE_ENGINE_ALONE = 1, 2, 3, 4, 5, 6, 7
ROUNDED = 8


@njit(cache=True, inline="always")
def _interp_row(x, y, n, xq):
    """Linear interpolation on increasing x[0:n] (duplicates allowed); NaN outside."""
    if xq < x[0] or xq > x[n - 1]:
        return np.nan
    for j in range(n - 1):
        if xq <= x[j + 1] and x[j + 1] > x[j]:
            return y[j] + (xq - x[j]) * (y[j + 1] - y[j]) / (x[j + 1] - x[j])
    return y[n - 1]


@njit(cache=True, inline="always")
def _battery_current(u, r_chg, r_dis, p):
    """Eq. 2.10 for terminal power p (positive charges); NaN beyond the maximum discharge power."""
    r = r_chg if p >= 0.0 else r_dis
    disc = u * u + 4.0 * p * r
    if disc < 0.0:
        return np.nan
    return (-u + np.sqrt(disc)) / (2.0 * r)


@njit(cache=True, inline="always")
def _level_current(k, di_dis, di_chg):
    return k * di_chg if k > 0 else k * di_dis


@njit(cache=True, inline="always")
def _level_of_current(i, di_dis, di_chg):
    """Real-valued level step whose current is i (eq. 4.1 solved for the SoC change)."""
    return i / di_chg if i > 0 else i / di_dis


@njit(cache=True)
def _try(cost, gear, tem, mode, t, b, kk, c, g, te, m):
    """Keep the cheapest option per (step, block, level step) and slot. With one slot (the plain
    DP) that is the cheapest over gears and modes; with (G+1) x 2 slots (the DP augmented by the
    previous gear and engine state) the cheapest per gear (G: none) and engine on/off."""
    n_slots = cost.shape[3]
    slot = 0
    if n_slots > 1:
        n_gears = n_slots // 2 - 1
        gslot = g if 0 <= g < n_gears else n_gears
        base = m & 7
        on = 1 if (base == MODE_ENGINE or base == MODE_CHARGE or base == MODE_ENGINE_ALONE) else 0
        slot = 2 * gslot + on
    if c < cost[t, b, kk, slot]:
        cost[t, b, kk, slot] = c
        gear[t, b, kk, slot] = g
        tem[t, b, kk, slot] = te
        mode[t, b, kk, slot] = m


@njit(cache=True)
def exact_stage_costs(t_req, motor_ok, engine_ok, tq_pts, cur_pts, n_pts, t_gen, t_mot, tce_max,
                      co2_rows, eng_tq, standstill, u_blk, rchg_blk, rdis_blk, di_dis, di_chg, k_lo, k_hi,
                      u_meas, p_aux, p_chg_max, p_dis_max, motor_ratio, rec_share, dt,
                      cost, gear, tem, mode):
    """Stage cost of every (step, voltage block, level step) for the exact-level method (ch. 4).

    Arrays: t_req, motor_ok, engine_ok, t_gen, t_mot, tce_max (n, G+1); tq_pts, cur_pts (n, G+1, P)
    with n_pts (n, G+1) valid points; co2_rows (n, G+1, E) over eng_tq (E,); standstill (n,);
    u_blk, rchg_blk, rdis_blk (B,). Column G is the standstill charging pseudo-gear.
    Outputs cost, gear, tem, mode (n, B, K, S) with K = k_hi - k_lo + 1 and S slots (see _try),
    cost prefilled with inf.
    Returns the number of (gear, level step) evaluations.
    """
    n, g1 = t_req.shape
    n_gears = g1 - 1
    n_blk = u_blk.shape[0]
    n_eval = 0
    ne = eng_tq.shape[0]
    for t in range(n):
        for b in range(n_blk):
            u = u_blk[b]
            rc = rchg_blk[b]
            rd = rdis_blk[b]
            # machines off (clutch2 open, motor not energised): the battery only feeds the
            # auxiliaries; at standstill, and while braking on the friction brakes alone
            i_off = _battery_current(u, rc, rd, -p_aux)
            x_off = _level_of_current(i_off, di_dis, di_chg)
            k_off = int(np.round(x_off))
            off_rounded = abs(x_off - k_off) >= 1e-9
            if standstill[t]:
                if k_lo <= k_off <= k_hi:
                    _try(cost, gear, tem, mode, t, b, k_off - k_lo, 0.0, -1, 0.0,
                         MODE_OFF + ROUNDED if off_rounded else MODE_OFF)
                g_first, g_last = n_gears, n_gears + 1
            else:
                g_first, g_last = 0, n_gears
            for g in range(g_first, g_last):
                if not motor_ok[t, g]:
                    continue
                np_ = n_pts[t, g]
                tq = tq_pts[t, g]
                cu = cur_pts[t, g]
                treq = t_req[t, g]
                ratio = motor_ratio
                if g == n_gears:  # standstill charging at the charging speed, clutch2 open
                    lo = max(t_gen[t, g], -tce_max[t, g] / ratio)
                    hi = 0.0
                    engine_on = True
                    m_base = MODE_CHARGE
                elif treq > 0.0:
                    # electric driving: the motor alone, clutch1 open. The exact current of the
                    # required torque is rounded to the next level on the discharge side; the
                    # excess torque is taken by the friction brakes (rule 'rounded to level').
                    te_need = treq / ratio
                    if te_need <= t_mot[t, g]:
                        i_m = _interp_row(tq, cu, np_, te_need)
                        i_b = _battery_current(u, rc, rd, -i_m * u_meas - p_aux)
                        if not np.isnan(i_b):
                            x = _level_of_current(i_b, di_dis, di_chg)
                            k = int(np.floor(x + 1e-9))
                            if k_lo <= k <= k_hi:
                                ik = _level_current(k, di_dis, di_chg)
                                pb = (u + (rc if ik >= 0 else rd) * ik) * ik
                                if -p_dis_max <= pb <= p_chg_max:
                                    te = _interp_row(cu, tq, np_, (-pb - p_aux) / u_meas)
                                    if not np.isnan(te):
                                        n_eval += 1
                                        m = MODE_ELECTRIC if abs(x - k) < 1e-9 else MODE_ELECTRIC + ROUNDED
                                        _try(cost, gear, tem, mode, t, b, k - k_lo, 0.0, g, te, m)
                    if not engine_ok[t, g]:
                        continue
                    # the engine alone, the motor turning without current (as in a conventional car)
                    if treq <= tce_max[t, g] and k_lo <= k_off <= k_hi:
                        c = _interp_row(eng_tq, co2_rows[t, g], ne, treq) * dt
                        _try(cost, gear, tem, mode, t, b, k_off - k_lo, c, g, 0.0,
                             MODE_ENGINE_ALONE + ROUNDED if off_rounded else MODE_ENGINE_ALONE)
                    lo = max(t_gen[t, g], (treq - tce_max[t, g]) / ratio)
                    hi = min(t_mot[t, g], treq / ratio)
                    engine_on = True
                    m_base = MODE_ENGINE
                else:
                    # the friction brakes alone, the motor turning without current
                    if k_lo <= k_off <= k_hi:
                        _try(cost, gear, tem, mode, t, b, k_off - k_lo, 0.0, g, 0.0,
                             MODE_BRAKE_OFF + ROUNDED if off_rounded else MODE_BRAKE_OFF)
                    lo = max(t_gen[t, g], rec_share * treq / ratio)
                    hi = 0.0
                    engine_on = False
                    m_base = MODE_BRAKE
                if lo > hi:
                    continue
                # battery currents at the window's ends: the lower torque charges more
                i_hi = _battery_current(u, rc, rd, -_interp_row(tq, cu, np_, hi) * u_meas - p_aux)
                i_lo = _battery_current(u, rc, rd, -_interp_row(tq, cu, np_, lo) * u_meas - p_aux)
                if np.isnan(i_lo):
                    continue
                x_hi = _level_of_current(i_hi, di_dis, di_chg) if not np.isnan(i_hi) else k_lo - 1.0
                x_lo = _level_of_current(i_lo, di_dis, di_chg)
                ka = max(int(np.ceil(x_hi - 1e-9)), k_lo)
                kb = min(int(np.floor(x_lo + 1e-9)), k_hi)
                for k in range(ka, kb + 1):
                    ik = _level_current(k, di_dis, di_chg)
                    pb = (u + (rc if ik >= 0 else rd) * ik) * ik
                    if pb > p_chg_max or pb < -p_dis_max:
                        continue
                    te = _interp_row(cu, tq, np_, (-pb - p_aux) / u_meas)
                    if np.isnan(te):
                        continue
                    n_eval += 1
                    if engine_on:
                        tce = treq - ratio * te
                        if tce < -1e-9:
                            continue  # beyond the window: the engine would have to absorb torque
                        if tce < 0.0:
                            tce = 0.0  # round-off at the window's end
                        if tce > tce_max[t, g] + 1e-9:
                            continue
                        c = _interp_row(eng_tq, co2_rows[t, g], ne, min(tce, eng_tq[ne - 1])) * dt
                        _try(cost, gear, tem, mode, t, b, k - k_lo, c, g, te, m_base)
                    else:
                        _try(cost, gear, tem, mode, t, b, k - k_lo, 0.0, g, te, m_base)
    return n_eval


@njit(cache=True)
def reachable_levels(cost, block_of_level, k_lo, start, reach):
    """Forward reachability from level ``start``: reach (n+1, X) bool."""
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


@njit(cache=True)
def _grid_value(v_next, s0, ds, s_next):
    """Linear interpolation of V at s_next; inf outside the grid or in a cell with an inf node."""
    x = v_next.shape[0]
    f = (s_next - s0) / ds
    if f < -1e-9 or f > x - 1 + 1e-9:
        return INF
    j = int(np.floor(f))
    if j > x - 2:
        j = x - 2
    if j < 0:
        j = 0
    a = min(max(f - j, 0.0), 1.0)
    v0 = v_next[j]
    v1 = v_next[j + 1]
    if a < 1e-9:
        return v0
    if a > 1.0 - 1e-9:
        return v1
    if v0 == INF or v1 == INF:
        return INF
    return v0 + a * (v1 - v0)


@njit(cache=True)
def _grid_best(t, soc, ctrl_cost, ctrl_pbatt, ctrl_valid, u, rc, rd, capacity_as, coulombic, dt,
               i_chg_max, i_dis_max, v_next, s0, ds):
    nc = ctrl_cost.shape[1]
    best = INF
    best_c = -1
    n_eval = 0
    for c in range(nc):
        if not ctrl_valid[t, c]:
            continue
        ib = _battery_current(u, rc, rd, ctrl_pbatt[t, c])
        if np.isnan(ib) or ib > i_chg_max or ib < -i_dis_max:
            continue
        rate = ib * coulombic if ib > 0 else ib
        n_eval += 1
        vv = _grid_value(v_next, s0, ds, soc + rate * dt / capacity_as)
        if vv == INF:
            continue
        total = ctrl_cost[t, c] + vv
        if total < best:
            best = total
            best_c = c
    return best, best_c, n_eval


@njit(cache=True)
def grid_backward(ctrl_cost, ctrl_pbatt, ctrl_valid, soc_grid, u_soc, rchg_soc, rdis_soc, capacity_as,
                  coulombic, dt, i_chg_max, i_dis_max, values, t_start, t_end):
    """DPM-style backward recursion with the control on a grid and linear interpolation of V.

    ctrl_cost, ctrl_pbatt (n, C): CO2 [g] and battery terminal power [W] of every control of a
    step (state independent: the 'split model'); ctrl_valid (n, C). Per state the battery current
    follows eq. 2.10 with U_i(SoC), R_i(SoC), the next SoC eq. 2.8. ``values`` (n+1, X) holds
    V_{t_end} on entry and V_t for t_start <= t < t_end on return. Returns the evaluation count.
    """
    x = soc_grid.shape[0]
    s0 = soc_grid[0]
    ds = soc_grid[1] - soc_grid[0]
    evaluated = 0
    for t in range(t_end - 1, t_start - 1, -1):
        for i in range(x):
            best, best_c, ne = _grid_best(t, soc_grid[i], ctrl_cost, ctrl_pbatt, ctrl_valid, u_soc[i], rchg_soc[i],
                                          rdis_soc[i], capacity_as, coulombic, dt, i_chg_max, i_dis_max,
                                          values[t + 1], s0, ds)
            evaluated += ne
            values[t, i] = best
    return evaluated


@njit(cache=True)
def grid_forward(soc_start, ctrl_cost, ctrl_pbatt, ctrl_valid, soc_grid, curve_soc, curve_u, curve_rc, curve_rd,
                 capacity_as, coulombic, dt, i_chg_max, i_dis_max, values, choice, soc_path):
    """Forward pass at the actual (off-grid) SoC: the best control against the stored V_{t+1}."""
    n = ctrl_cost.shape[0]
    s0 = soc_grid[0]
    ds = soc_grid[1] - soc_grid[0]
    soc = soc_start
    soc_path[0] = soc
    for t in range(n):
        u = np.interp(soc, curve_soc, curve_u)
        rc = np.interp(soc, curve_soc, curve_rc)
        rd = np.interp(soc, curve_soc, curve_rd)
        best, best_c, ne = _grid_best(t, soc, ctrl_cost, ctrl_pbatt, ctrl_valid, u, rc, rd, capacity_as, coulombic,
                                      dt, i_chg_max, i_dis_max, values[t + 1], s0, ds)
        choice[t] = best_c
        if best_c < 0:
            return t
        ib = _battery_current(u, rc, rd, ctrl_pbatt[t, best_c])
        soc += (ib * coulombic if ib > 0 else ib) * dt / capacity_as
        soc_path[t + 1] = soc
    return n


@njit(cache=True)
def backward(cost, block_of_level, k_lo, v_next, shift_penalty, start_penalty, no_shift, min_gap,
             best_slot, best_k, t_start, t_end):
    """Backward recursion of the exact method on (SoC level, previous slot, steps since the last shift).

    With one slot (S = 1) and min_gap = 0 this is the plain DP of the paper,
    V_t(i) = min_k c_t(b(i), k) + V_{t+1}(i + k); the slots and the timer add driveability.

    slot = 2 * gear + engine_on (gear G: none). With tau the steps since the last shift (capped at
    min_gap): V_t(i, p, tau) = min_s [ P(p, s) + min_k ( c_t(b(i), k, s) + V_{t+1}(i + k, s, tau') ) ],
    where a shift (p and s real gears that differ) costs shift_penalty, is forbidden where no_shift[t]
    or while tau < min_gap, and sets tau' = 0; otherwise tau' = min(tau + 1, min_gap). An engine start
    (s runs the engine, p did not) costs start_penalty. The inner minimum does not depend on p, which
    keeps the work at K S T + S^2 T per state (T = min_gap + 1). Runs the steps t_end-1 down to
    t_start (long routes report progress in chunks). cost (n, B, K, S); v_next (X, S, T) holds
    V_{t_end} on entry and V_{t_start} on return; writes best_slot (n, X, S, T) int8 (for each p,
    tau; -1 where nothing is feasible) and best_k (n, X, S, T) int16 (for each s, tau'; -32768).
    Returns the number of transitions evaluated.
    """
    _, _, kn, ns = cost.shape
    x = v_next.shape[0]
    ng = ns // 2 - 1
    nt = min_gap + 1
    v = np.empty((x, ns, nt))
    inner = np.empty((ns, nt))
    evaluated = 0
    for t in range(t_end - 1, t_start - 1, -1):
        for i in range(x):
            b = block_of_level[i]
            for s in range(ns):
                for tau2 in range(nt):
                    best = INF
                    bk = -32768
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
                            if no_shift[t] or tau < min_gap:
                                continue
                            val = inner[s, 0] + shift_penalty
                        else:
                            val = inner[s, min(tau + 1, min_gap)]
                        if val == INF:
                            continue
                        if s % 2 == 1 and ep == 0:
                            val += start_penalty
                        if val < best:
                            best = val
                            bs = s
                    v[i, p, tau] = best
                    best_slot[t, i, p, tau] = bs
        v_next[:, :, :] = v
    return evaluated
