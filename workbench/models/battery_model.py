"""The battery's rules, written once and compiled (paper eqs. 2.7-2.10 and 4.1).

Every solver kernel, the Python :class:`~workbench.models.components.Battery` methods, the
simulator and the strategies take a battery current, a SoC step or a limit from the functions
here; nothing else computes one. A kernel never reads the internal voltage or resistance: it asks
the pack *at a SoC* (:func:`battery_at`, or :func:`block_at` for a voltage block of the level
methods) for a :class:`BatteryAt`, and hands that to the rules:

* :func:`current_from_power_a` - the current for a terminal power (eq. 2.10);
* :func:`power_from_current_w` - the terminal power of a current (eqs. 2.7, 2.9);
* :func:`most_discharge_current_a` - the current of the pack's maximum power (the root of eq. 2.10);
* :func:`current_within`, :func:`power_within`, :func:`within_limits` - the limits, each with its
  one tolerance (:data:`CURRENT_TOLERANCE_A`, :data:`POWER_TOLERANCE_W`);
* :func:`most_charge_current_a`, :func:`most_discharge_within_limits_a` - the largest charging and
  discharging current the limits allow (current, power, maximum power);
* :func:`level_step_bounds`, :func:`level_steps_within` - the current limits in level steps of
  eq. 4.1 (the same tolerance);
* :func:`soc_rate_per_s`, :func:`soc_after` - the SoC step with the coulombic efficiency (eq. 2.8),
  :func:`most_soc_rate_per_s` its fastest at the pack's current limits;
* :func:`current_for_soc_change_a` - eq. 2.8 solved for the current (eq. 4.1 for one level).

Two resistance models stand behind the same functions (:data:`RESISTANCE_MODELS`, the vehicle
file's ``[battery] model``): ``"rint"``, the paper's internal resistance R_i(SoC) (eq. 2.7, the
closed root of eq. 2.10), and ``"rint_current"``, a resistance that rises with the current,
R(SoC, I) = R_i(SoC) (1 + |I| / I_2) with I_2 the pack's current at which it doubles (eq. 2.10
then has no closed root: :func:`current_from_power_a` solves U_i I + R(SoC, I) I^2 = P by Newton's
method). No kernel knows which one it runs.

A third model, ``"rc"``, adds a state: a first-order RC branch (R_1, C_1 = tau / R_1) in series with
R_0 = R_i(SoC), whose polarisation voltage U_1 a causal drive carries from step to step (the
simulator, :meth:`Battery.over_step`); see "The first-order RC pack" below. The DP methods hold
one state (the SoC) and do not take it (:func:`workbench.solvers.optimize.optimize` refuses it);
without a state, an RC pack answers as its steady-state reduction, the Rint pack with
R_0 + R_1 (:meth:`Battery.steady_state`).

The pack reaches a kernel as one :class:`BatteryModel` (its table over SoC, capacity, efficiency
and limits), built by :meth:`Battery.model`; the voltage blocks of the level methods as one
:class:`BatteryBlocks`. The Python methods call the same compiled functions through the
vectorised wrappers at the end of this module.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .compiled import interp, kernel

#: a current within this of a limit is within it [A]
CURRENT_TOLERANCE_A = 1e-9
#: a terminal power within this of a limit is within it [W]
POWER_TOLERANCE_W = 1e-6
#: the models of ``[battery] model``: the paper's R_i(SoC); R_i(SoC) (1 + |I| / I_2); R_i(SoC) and an RC branch
RESISTANCE_MODELS = ("rint", "rint_current", "rc")
#: the models whose rules need a state besides the SoC (the polarisation voltage U_1)
MODELS_WITH_A_STATE = ("rc",)
#: Newton's method on eq. 2.10 with a current-dependent resistance stops at this relative change
NEWTON_TOLERANCE = 1e-13
NEWTON_ITERATIONS = 60


class BatteryModel(NamedTuple):
    """The pack as the compiled rules take it: the internal-resistance model of eq. 2.7 over its
    SoC table, eq. 2.8's capacity and coulombic efficiency, and its limits. Writable arrays
    (numba compiles read-only arrays as another type); build it with :meth:`Battery.model`."""

    soc: np.ndarray                      # (P,) the table's SoC points, increasing
    u_internal_v: np.ndarray             # (P,) U_i(SoC)
    r_charge_ohm: np.ndarray             # (P,) R_i(SoC) while charging
    r_discharge_ohm: np.ndarray          # (P,) R_i(SoC) while discharging
    capacity_as: float                   # 1 / C_bat of eq. 2.8
    coulombic_efficiency: float          # applies to charging current
    max_charge_current_a: float          # the constant limits (positive)
    max_discharge_current_a: float
    soc_dependent_limits: bool           # the table gives current limits over SoC as well
    max_charge_curve_a: np.ndarray       # (P,) the table's column (the constant where it has none); battery_at
    max_discharge_curve_a: np.ndarray    # (P,)  takes the smaller of the constant and the column interpolated
    max_charge_power_w: float            # terminal power limits (positive)
    max_discharge_power_w: float
    resistance_doubling_current_a: float  # I_2 of the "rint_current" model; inf: the paper's R_i(SoC)


class BatteryAt(NamedTuple):
    """The pack at one SoC (or one voltage block): what eq. 2.10 and the limits need. Built by
    :func:`battery_at` or :func:`block_at` only; a kernel passes it on and never reads it."""

    u_internal_v: float
    r_charge_ohm: float
    r_discharge_ohm: float
    max_charge_current_a: float
    max_discharge_current_a: float
    max_charge_power_w: float
    max_discharge_power_w: float
    resistance_doubling_current_a: float


class BatteryBlocks(NamedTuple):
    """The pack in each SoC block of the level methods (ch. 4: U_i and R_i at the block's centre,
    the current limits that hold at every level of the block, the least over them), each (B,)."""

    u_internal_v: np.ndarray
    r_charge_ohm: np.ndarray
    r_discharge_ohm: np.ndarray
    max_charge_current_a: np.ndarray
    max_discharge_current_a: np.ndarray
    max_charge_power_w: float
    max_discharge_power_w: float
    resistance_doubling_current_a: float


def voltage_blocks(battery, soc_grid, blocks: int):
    """The SoC levels ``soc_grid`` in ``blocks`` blocks of neighbouring levels, and the pack in each
    (BatteryBlocks): U_i and R_i at the block's centre, the current limits that hold at every level
    of the block (SoC-dependent limits: the least over them), the power limits and the resistance
    model. Returns (block of every level (X,) int64, BatteryBlocks)."""
    x = len(soc_grid)
    blocks = min(blocks, x)
    block_of_level = np.minimum((np.arange(x) * blocks) // x, blocks - 1).astype(np.int64)
    centres = np.array([soc_grid[block_of_level == b].mean() for b in range(blocks)])
    chg = np.array([battery.max_charge_current_at(soc_grid[block_of_level == b]).min() for b in range(blocks)])
    dis = np.array([battery.max_discharge_current_at(soc_grid[block_of_level == b]).min() for b in range(blocks)])
    return block_of_level, BatteryBlocks(battery.u_internal(centres), np.interp(centres, battery.soc, battery.r_charge_ohm),
                                         np.interp(centres, battery.soc, battery.r_discharge_ohm), chg, dis,
                                         float(battery.max_charge_power_w), float(battery.max_discharge_power_w),
                                         float(battery.resistance_doubling_current_a))


def blocks_between(blocks: BatteryBlocks, lo: int, hi: int) -> BatteryBlocks:
    """The BatteryBlocks of blocks lo..hi-1 only (the per-block arrays sliced, the pack's scalars
    kept): what a corridor's stage tables are computed for."""
    per_block = ("u_internal_v", "r_charge_ohm", "r_discharge_ohm", "max_charge_current_a", "max_discharge_current_a")
    return blocks._replace(**{f: getattr(blocks, f)[lo:hi] for f in per_block})


def widest_blocks(battery, soc_grid, block_of_level, blocks):
    """The voltage blocks ``blocks`` (BatteryBlocks of :func:`voltage_blocks`) with the *largest*
    current limits over each block's levels in place of the least: tables that hold every
    decision some level of the block allows (the mixed method keeps each level to its own limits
    with :func:`level_step_limits`)."""
    chg, dis = battery.max_charge_current_at(soc_grid), battery.max_discharge_current_at(soc_grid)
    n_blk = block_count(blocks)
    return blocks._replace(max_charge_current_a=np.array([chg[block_of_level == b].max() for b in range(n_blk)]),
                           max_discharge_current_a=np.array([dis[block_of_level == b].max() for b in range(n_blk)]))


@kernel
def block_count(blocks):
    """The number of voltage blocks of a BatteryBlocks."""
    return blocks.u_internal_v.shape[0]


# =============================================================================================
# The pack at a SoC
# =============================================================================================
@kernel
def battery_at(model, soc):
    """The pack at ``soc``: U_i(SoC), R_i(SoC) of eq. 2.7 as tabulated (linear between the table's
    points, its end values beyond) and the current limits there (the SoC-dependent ones where the
    table gives them: the smaller applies)."""
    chg = model.max_charge_current_a
    dis = model.max_discharge_current_a
    if model.soc_dependent_limits:
        chg = min(chg, interp(soc, model.soc, model.max_charge_curve_a))
        dis = min(dis, interp(soc, model.soc, model.max_discharge_curve_a))
    return BatteryAt(interp(soc, model.soc, model.u_internal_v), interp(soc, model.soc, model.r_charge_ohm),
                     interp(soc, model.soc, model.r_discharge_ohm), chg, dis, model.max_charge_power_w,
                     model.max_discharge_power_w, model.resistance_doubling_current_a)


@kernel
def pack_at_levels(model, soc_grid):
    """The pack at each SoC of ``soc_grid`` (:func:`battery_at`: the same numbers), as
    BatteryBlocks of one level each: a kernel that visits the same levels at every step asks
    :func:`block_at` for them instead of interpolating the pack's tables again (the grid method:
    its battery_at calls were half of its backward recursion's time)."""
    x = soc_grid.shape[0]
    u, r_chg, r_dis = np.empty(x), np.empty(x), np.empty(x)
    i_chg, i_dis = np.empty(x), np.empty(x)
    at = battery_at(model, soc_grid[0])
    for i in range(x):
        at = battery_at(model, soc_grid[i])
        u[i], r_chg[i], r_dis[i] = at.u_internal_v, at.r_charge_ohm, at.r_discharge_ohm
        i_chg[i], i_dis[i] = at.max_charge_current_a, at.max_discharge_current_a
    return BatteryBlocks(u, r_chg, r_dis, i_chg, i_dis, at.max_charge_power_w, at.max_discharge_power_w,
                         at.resistance_doubling_current_a)


@kernel
def block_at(blocks, b):
    """The pack in voltage block ``b`` of the level methods."""
    return BatteryAt(blocks.u_internal_v[b], blocks.r_charge_ohm[b], blocks.r_discharge_ohm[b],
                     blocks.max_charge_current_a[b], blocks.max_discharge_current_a[b], blocks.max_charge_power_w,
                     blocks.max_discharge_power_w, blocks.resistance_doubling_current_a)


# =============================================================================================
# Current and power (eqs. 2.7, 2.9, 2.10)
# =============================================================================================
@kernel
def _rising_discharge_root(u, r, i2):
    """"rint_current" on discharge, x = -I > 0: the discharge power U x - r (1 + x / I_2) x^2
    is greatest where its slope U - 2 r x - 3 (r / I_2) x^2 is 0."""
    a = 3.0 * r / i2
    return (-2.0 * r + np.sqrt(4.0 * r * r + 4.0 * a * u)) / (2.0 * a)


@kernel
def most_discharge_current_a(at):
    """The current [A, negative] at the pack's maximum discharge power (U_i^2 / (4 R_i) for the
    paper's resistance), where the root of eq. 2.10 ends: a larger discharge current gives less
    power."""
    if np.isinf(at.resistance_doubling_current_a):
        return -at.u_internal_v / (2.0 * at.r_discharge_ohm)
    return -_rising_discharge_root(at.u_internal_v, at.r_discharge_ohm, at.resistance_doubling_current_a)


@kernel
def _rising_current_a(u, r, i2, power_w, disc):
    """Eq. 2.10 for R (1 + |I| / I_2) by Newton's method: P(I) = U_i I + R (1 + |I| / I_2) I^2 is
    convex and increasing from the maximum-power current on, so Newton's method from a current
    above the root converges monotonically: from the constant resistance's root on charge
    (``disc`` its discriminant U_i^2 + 4 P R; the rising resistance needs less current), from 0
    on discharge. NaN beyond the maximum discharge power."""
    if power_w >= 0.0:
        i = (-u + np.sqrt(disc)) / (2.0 * r)
    else:
        x_max = _rising_discharge_root(u, r, i2)
        if u * x_max - r * (1.0 + x_max / i2) * x_max * x_max < -power_w:
            return np.nan
        i = 0.0
    for _ in range(NEWTON_ITERATIONS):
        a = abs(i) / i2
        step = ((u + r * (1.0 + a) * i) * i - power_w) / (u + r * i * (2.0 + 3.0 * a))
        i -= step
        if abs(step) <= NEWTON_TOLERANCE * (1.0 + abs(i)):
            break
    return i


@kernel
def current_from_power_a(at, power_w):
    """Eq. 2.10: the battery current [A] for terminal power ``power_w`` (positive charges).

    From I = P / U_term (2.9) with U_term = U_i + I R (2.7): R I^2 + U_i I - P = 0. For the
    paper's R_i(SoC) its physical root is I = (-U_i + sqrt(U_i^2 + 4 P R_i)) / (2 R_i), R_i the
    charge or the discharge resistance by the sign of P. For R_i (1 + |I| / I_2) ("rint_current")
    the equation is cubic and increasing in I up to the maximum discharge power: Newton's method
    from the paper's root (charging: it lies above the root, the function is convex) or from 0
    (discharging: below it, concave), both converging monotonically. NaN where the discharge
    power exceeds the pack's maximum."""
    u = at.u_internal_v
    r = at.r_charge_ohm if power_w >= 0.0 else at.r_discharge_ohm
    disc = u * u + 4.0 * power_w * r
    i2 = at.resistance_doubling_current_a
    if np.isinf(i2):  # the paper's internal resistance: the closed root
        if disc < 0.0:
            return np.nan
        return (-u + np.sqrt(disc)) / (2.0 * r)
    return _rising_current_a(u, r, i2, power_w, disc)


@kernel
def resistance_ohm(at, current_a):
    """The internal resistance [Ohm] a current meets: R_i(SoC) of charge or discharge (eq. 2.7),
    times (1 + |I| / I_2) in the "rint_current" model."""
    r = at.r_charge_ohm if current_a >= 0 else at.r_discharge_ohm
    if np.isinf(at.resistance_doubling_current_a):
        return r
    return r * (1.0 + abs(current_a) / at.resistance_doubling_current_a)


@kernel
def power_from_current_w(at, current_a):
    """The terminal power [W] of a battery current: P = U_term I = (U_i + R I) I (eqs. 2.7, 2.9)."""
    return (at.u_internal_v + resistance_ohm(at, current_a) * current_a) * current_a


# =============================================================================================
# The limits: one rule each, one tolerance each
# =============================================================================================
@kernel
def current_within(at, current_a):
    """The current is a number and within the pack's charge and discharge limits at this SoC."""
    return (not np.isnan(current_a) and current_a <= at.max_charge_current_a + CURRENT_TOLERANCE_A
            and -current_a <= at.max_discharge_current_a + CURRENT_TOLERANCE_A)


@kernel
def power_within(at, power_w):
    """The terminal power is within the pack's charge and discharge power limits."""
    return power_w <= at.max_charge_power_w + POWER_TOLERANCE_W and -power_w <= at.max_discharge_power_w + POWER_TOLERANCE_W


@kernel
def within_limits(at, current_a, power_w):
    """Both: the current and the power of a step within the pack's limits at the SoC it starts from."""
    return current_within(at, current_a) and power_within(at, power_w)


@kernel
def current_margin_a(at, current_a):
    """How far a current [A] stays inside the pack's current limit at this SoC: the charge limit
    less a charging current, the discharge limit less a discharging current's magnitude; negative
    beyond the limit, by that much (the limit is kept to :data:`CURRENT_TOLERANCE_A`:
    :func:`current_within`). NaN for NaN."""
    if current_a >= 0.0:
        return at.max_charge_current_a - current_a
    return at.max_discharge_current_a + current_a


@kernel
def most_charge_current_a(at):
    """The largest charging current [A, positive] the pack's limits allow at this SoC: its current
    limit, or the current of its charge power limit (eq. 2.10) where that is less (inf: neither
    limits it). The counterpart of :func:`most_discharge_within_limits_a`."""
    i = at.max_charge_current_a
    if power_from_current_w(at, i) > at.max_charge_power_w:
        i = current_from_power_a(at, at.max_charge_power_w)
    return i


@kernel
def most_discharge_within_limits_a(at):
    """The largest discharging current [A, negative] the pack allows at this SoC: its current
    limit, or the current of its discharge power limit (eq. 2.10) where that is less, and never
    beyond the current of its maximum power (:func:`most_discharge_current_a`, where the root of
    eq. 2.10 ends; a power limit above the maximum power does not bind)."""
    i = current_from_power_a(at, -at.max_discharge_power_w)
    if np.isnan(i):
        i = most_discharge_current_a(at)
    return max(-at.max_discharge_current_a, i)


@kernel
def level_step_bounds(at, discharge_step_a, charge_step_a):
    """The real-valued level steps (x_min <= 0 <= x_max) whose current the pack's current limits
    allow at this SoC, ``discharge_step_a`` [A] the current of one level down and ``charge_step_a``
    of one level up (eq. 4.1): the limits in levels, with the current's one tolerance
    (:data:`CURRENT_TOLERANCE_A`, as :func:`current_within`); -inf, inf where no limit is set."""
    return (-(at.max_discharge_current_a + CURRENT_TOLERANCE_A) / discharge_step_a,
            (at.max_charge_current_a + CURRENT_TOLERANCE_A) / charge_step_a)


@kernel
def level_steps_within(at, discharge_step_a, charge_step_a, k_lo, k_hi):
    """The whole level steps k of k_lo..k_hi (k_lo <= 0 <= k_hi) whose current the pack's current
    limits allow at this SoC: (first, last), the steps between :func:`level_step_bounds`, so a
    level step and a real-valued one are judged by the same rule and tolerance."""
    x_min, x_max = level_step_bounds(at, discharge_step_a, charge_step_a)
    first = k_lo if x_min <= k_lo else int(np.ceil(x_min))
    last = k_hi if x_max >= k_hi else int(np.floor(x_max))
    return first, last


# =============================================================================================
# The SoC (eq. 2.8, 4.1)
# =============================================================================================
@kernel
def soc_rate_per_s(model, current_a):
    """dSoC/dt [1/s] = I / capacity (eq. 2.8), the charging current times the coulombic efficiency."""
    return (model.coulombic_efficiency * current_a if current_a > 0 else current_a) / model.capacity_as


@kernel
def soc_change(model, current_a, step_s):
    """The SoC change of a step of ``step_s`` [s] at a constant current [A] (eq. 2.8)."""
    return soc_rate_per_s(model, current_a) * step_s


@kernel
def soc_after(model, soc, current_a, step_s):
    """The SoC after a step of ``step_s`` at a constant current (eq. 2.8)."""
    return soc + soc_rate_per_s(model, current_a) * step_s


@kernel
def soc_after_pulse(at, model, soc, energy_j):
    """The SoC after the pack gives ``energy_j`` [J] (negative: takes it) from its internal voltage
    U_i of ``at`` (BatteryAt): a start's or a shift's pulse (workbench.models.transitions, TR.5),
    the charge E / U_i through eq. 2.8 (the coulombic efficiency where it charges), the pulse's
    own R_i losses neglected."""
    if energy_j == 0.0:
        return soc
    return soc_after(model, soc, -energy_j / at.u_internal_v, 1.0)


@kernel
def most_soc_rate_per_s(model):
    """The fastest the SoC can change [1/s], up or down: the larger of :func:`soc_rate_per_s` at the
    pack's constant charge limit and (its magnitude) at its constant discharge limit (eq. 2.8)."""
    return max(soc_rate_per_s(model, model.max_charge_current_a), -soc_rate_per_s(model, -model.max_discharge_current_a))


@kernel
def current_for_soc_change_a(model, delta_soc, step_s):
    """Eq. 2.8 solved for the current that changes the SoC by ``delta_soc`` in ``step_s`` (eq. 4.1
    for one level): delta_soc Q / dt, divided by the coulombic efficiency on charge."""
    if delta_soc <= 0:
        return delta_soc * model.capacity_as / step_s
    return delta_soc * model.capacity_as / (step_s * model.coulombic_efficiency)


# =============================================================================================
# The first-order RC pack ("rc"): a second state, the polarisation voltage U_1
# =============================================================================================
# The pack (signs as everywhere here: a positive current charges): the internal voltage U_i(SoC),
# R_0 = R_i(SoC) of eq. 2.7 in series, and one RC branch (R_1, C_1, tau = R_1 C_1) whose voltage
# U_1 is positive while charging,
#
#     U_t = U_i(SoC) + R_0 I + U_1,      dU_1/dt = I / C_1 - U_1 / (R_1 C_1)             (RC.1)
#
# (with a discharge-positive current I_d = -I and U_1,d = -U_1 this is the usual
# U_t = U_i - R_0 I_d - U_1,d). At a constant current over a step of dt, exactly,
#
#     U_1(t0 + s) = U_1 e^{-s/tau} + R_1 I (1 - e^{-s/tau})                              (RC.2)
#
# and its mean over the step is phi U_1 + (1 - phi) R_1 I with phi = (tau/dt)(1 - e^{-dt/tau}).
# The terminal power P of a step is its mean power (the energy the power train exchanges with
# the pack, over dt), so eq. 2.9 averaged over the step gives, with U_i held at the SoC the step
# starts from as in the paper,
#
#     P = (U_i + phi U_1) I + (R_0 + (1 - phi) R_1) I^2                                   (RC.3)
#
# This is eq. 2.10 with U_i + phi U_1 in place of U_i and R_0 + (1 - phi) R_1 in place of R_i:
# the paper's quadratic and its root, extended by the branch's memory of the steps before
# (phi U_1) and the part of R_1 the step's own current charges up ((1 - phi) R_1). So the pack
# over one step is a Rint pack (:func:`rc_over_step`), and every rule above (the current of a
# power, the power of a current, the maximum power, the current and power limits) holds for it
# unchanged. Limits: tau -> 0 (phi -> 0) gives R_0 + R_1, the steady-state reduction; R_1 = 0
# gives R_0 with U_1 = 0 for ever, the Rint pack itself, to the last bit. Energy: over a step
# P dt = U_i I dt + R_0 I^2 dt + integral(U_1^2 / R_1) dt + (C_1 / 2)(U_1'^2 - U_1^2) exactly.
@kernel
def polarisation_share(tau_s, step_s):
    """phi = (tau/dt)(1 - e^{-dt/tau}) of eq. RC.3: the share of the branch's voltage at the
    step's start in its mean over a step of ``step_s`` [s] at a constant current (1 for tau >> dt,
    0 for tau = 0: the branch settles at once)."""
    if tau_s <= 0.0:
        return 0.0
    x = step_s / tau_s
    return -np.expm1(-x) / x


@kernel
def polarisation_after_v(u1_v, r1_ohm, tau_s, current_a, step_s):
    """Eq. RC.2: the polarisation voltage U_1 [V] after a step of ``step_s`` [s] at a constant
    current [A] (positive charging), integrated exactly from ``u1_v``; R_1 I at once for tau = 0."""
    if tau_s <= 0.0:
        return r1_ohm * current_a
    settled = -np.expm1(-step_s / tau_s)  # 1 - e^{-dt/tau}
    return u1_v * (1.0 - settled) + r1_ohm * current_a * settled


@kernel
def rc_over_step(at, u1_v, r1_ohm, tau_s, step_s):
    """The RC pack over one step from polarisation voltage ``u1_v`` [V]: the Rint pack of eq.
    RC.3 (U_i + phi U_1, R_0 + (1 - phi) R_1; the limits of ``at``), for the rules above."""
    phi = polarisation_share(tau_s, step_s)
    r_step = (1.0 - phi) * r1_ohm
    return BatteryAt(at.u_internal_v + phi * u1_v, at.r_charge_ohm + r_step, at.r_discharge_ohm + r_step,
                     at.max_charge_current_a, at.max_discharge_current_a, at.max_charge_power_w,
                     at.max_discharge_power_w, at.resistance_doubling_current_a)


@kernel
def rc_replay(model, r1_ohm, tau_s, soc_start, u1_start_v, battery_power_w, pulse_j, step_s, soc, u1_v, current):
    """A sequence of terminal powers [W] through the RC pack: at the start of each step the pack
    first gives the step's start or shift pulse ``pulse_j`` [J] from U_i (workbench.models.transitions,
    TR.5: :func:`soc_after_pulse`, as kernels.replay_soc; U_1 left as it is; zeros for free
    transitions), then the current of eq. RC.3 at the SoC and U_1 reached so far (``model`` holds
    R_0 = R_i(SoC), the table's), the SoC of eq. 2.8 and U_1 of eq. RC.2. Writes soc (n+1,), u1_v
    (n+1,), current (n,); returns the first step beyond the pack's maximum power or its current or
    power limits (n if none)."""
    n = battery_power_w.shape[0]
    s, u = soc_start, u1_start_v
    soc[0], u1_v[0] = s, u
    first_bad = n
    for t in range(n):
        s = soc_after_pulse(battery_at(model, s), model, s, pulse_j[t])
        at = rc_over_step(battery_at(model, s), u, r1_ohm, tau_s, step_s)
        ib = current_from_power_a(at, battery_power_w[t])
        if not within_limits(at, ib, battery_power_w[t]):
            if first_bad == n:
                first_bad = t
            if np.isnan(ib):
                ib = 0.0
        current[t] = ib
        s = soc_after(model, s, ib, step_s)
        u = polarisation_after_v(u, r1_ohm, tau_s, ib, step_s)
        soc[t + 1], u1_v[t + 1] = s, u
    return first_bad


# =============================================================================================
# Vectorised, for the Python side (the same compiled rules, element by element)
# =============================================================================================
@kernel
def currents_from_powers_a(model, soc, power_w, out):
    """:func:`current_from_power_a` at ``battery_at(model, soc[k])`` for every k (1-D arrays)."""
    for k in range(out.shape[0]):
        out[k] = current_from_power_a(battery_at(model, soc[k]), power_w[k])


@kernel
def socs_after_pulses(model, soc, energy_j, out):
    """:func:`soc_after_pulse` at ``battery_at(model, soc[k])`` for every k (TR.5): the SoC each
    step of a path with starts and shifts draws its current from (``soc`` may be one longer)."""
    for k in range(out.shape[0]):
        out[k] = soc_after_pulse(battery_at(model, soc[k]), model, soc[k], energy_j[k])


@kernel
def powers_from_currents_w(model, soc, current_a, out):
    """:func:`power_from_current_w` at ``battery_at(model, soc[k])`` for every k."""
    for k in range(out.shape[0]):
        out[k] = power_from_current_w(battery_at(model, soc[k]), current_a[k])


@kernel
def currents_within(model, soc, current_a, out):
    """:func:`current_within` at ``battery_at(model, soc[k])`` for every k."""
    for k in range(out.shape[0]):
        out[k] = current_within(battery_at(model, soc[k]), current_a[k])


@kernel
def current_margins_a(model, soc, current_a, out):
    """:func:`current_margin_a` at ``battery_at(model, soc[k])`` for every k."""
    for k in range(out.shape[0]):
        out[k] = current_margin_a(battery_at(model, soc[k]), current_a[k])


@kernel
def steps_within_limits(model, soc, current_a, power_w, out):
    """:func:`within_limits` at ``battery_at(model, soc[k])`` for every k."""
    for k in range(out.shape[0]):
        out[k] = within_limits(battery_at(model, soc[k]), current_a[k], power_w[k])


@kernel
def powers_within(model, power_w, out):
    """:func:`power_within` for every terminal power (the power limits do not depend on SoC)."""
    at = battery_at(model, model.soc[0])
    for k in range(out.shape[0]):
        out[k] = power_within(at, power_w[k])


@kernel
def level_step_limits(model, soc, discharge_step_a, charge_step_a, k_lo, k_hi, k_first, k_last, x_min, x_max):
    """:func:`level_steps_within` (into k_first, k_last) and :func:`level_step_bounds` (into x_min,
    x_max) at ``battery_at(model, soc[k])`` for every k."""
    for k in range(soc.shape[0]):
        at = battery_at(model, soc[k])
        k_first[k], k_last[k] = level_steps_within(at, discharge_step_a, charge_step_a, k_lo, k_hi)
        x_min[k], x_max[k] = level_step_bounds(at, discharge_step_a, charge_step_a)


@kernel
def soc_rates_per_s(model, current_a, out):
    """:func:`soc_rate_per_s` for every current."""
    for k in range(out.shape[0]):
        out[k] = soc_rate_per_s(model, current_a[k])


@kernel
def currents_for_soc_changes_a(model, delta_soc, step_s, out):
    """:func:`current_for_soc_change_a` for every SoC change."""
    for k in range(out.shape[0]):
        out[k] = current_for_soc_change_a(model, delta_soc[k], step_s)


@kernel
def block_currents_from_powers_a(blocks, block, power_w, out):
    """:func:`current_from_power_a` in voltage block ``block[k]`` for every k."""
    for k in range(out.shape[0]):
        out[k] = current_from_power_a(block_at(blocks, block[k]), power_w[k])


@kernel
def block_powers_from_currents_w(blocks, block, current_a, out):
    """:func:`power_from_current_w` in voltage block ``block[k]`` for every k."""
    for k in range(out.shape[0]):
        out[k] = power_from_current_w(block_at(blocks, block[k]), current_a[k])


def elementwise(rule, model, *arrays, dtype=float):
    """Call one of the vectorised rules above on arrays that broadcast together; the result has
    their shape (a 0-d array for scalars). Kept lean: a strategy calls it in every step."""
    given = [np.asarray(a) for a in arrays]
    shape = given[0].shape
    for a in given[1:]:
        if a.shape != shape:
            shape = np.broadcast_shapes(*(a.shape for a in given))
            break
    flat = []
    for a in given:
        kind = np.int64 if a.dtype.kind in "iu" else np.float64
        if a.shape != shape:
            a = np.full(shape, a, kind) if a.ndim == 0 else np.broadcast_to(a, shape)
        flat.append(np.ascontiguousarray(a, dtype=kind).reshape(-1))
    out = np.empty(flat[0].shape[0], dtype)
    rule(model, *flat, out)
    return out.reshape(shape)
