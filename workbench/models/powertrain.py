"""The parallel hybrid's power train, written once (paper chs. 1, 2 and 4).

engine - clutch1 - motor - clutch2 - gearbox. For every step of a cycle, every *column* (the gears
1..G, and column G for neutral: clutch2 open at standstill) and every :class:`Mode`, this module
says whether the mode is allowed and the window of motor torque it allows. The exact and grid
solvers, the causal simulator, every strategy and the result builder take the windows from here;
none of them re-derives a rule. The numba kernels receive the same windows as arrays.

The rules (also in every result's ``assumptions``, :data:`ASSUMPTIONS`):
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property
from enum import IntEnum
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ..units import RPM_PER_RAD_PER_S
from .longitudinal import RequiredTorques
from .machine_model import EngineRows, MotorRows
from .vehicle import Vehicle

if TYPE_CHECKING:  # annotations only
    from .drive_model import Electrics


class Mode(IntEnum):
    """What the clutches and the machines do in a step. The order is the order in which solvers
    try the modes of a column (it decides ties)."""

    STANDSTILL_OFF = 0       # standstill, clutch2 open, both machines off
    STANDSTILL_CHARGING = 1  # standstill, clutch2 open, the engine at the charging speed drives the generating motor
    ELECTRIC = 2             # clutch1 open, engine off, the motor alone drives
    ENGINE_ALONE = 3         # the engine drives, the motor turns without current
    HYBRID = 4               # the engine drives, the motor energised: load-point shift or boost (eq. 4.2)
    FRICTION_BRAKING = 5     # braking on the friction brakes alone, the motor turns without current
    RECUPERATION = 6         # braking, engine off, the motor generates up to its share, the brakes the rest


N_MODES = len(Mode)
#: the engine burns fuel and its clutch1 is closed
ENGINE_FUELLED = np.array([False, True, False, True, True, False, False])
#: the motor draws or gives current (an unenergised motor draws nothing; its drag is neglected)
MOTOR_ENERGISED = np.array([False, True, True, False, True, False, True])
#: the mode belongs to standstill steps (column G, clutch2 open)
STANDSTILL_MODES = np.array([True, True, False, False, False, False, False])
#: the motor torque is a choice within the mode's window (the battery current continuous); the
#: other modes fix it: the motor without current, electric driving at the required torque
CONTINUOUS_MODES = MOTOR_ENERGISED & (np.arange(len(MOTOR_ENERGISED)) != Mode.ELECTRIC)


class Operation(IntEnum):
    """What a result shows per step: the mode, with the hybrid mode split by the battery current."""

    STANDSTILL_OFF = 0
    STANDSTILL_CHARGING = 1
    ELECTRIC = 2
    ENGINE_ONLY = 3
    LOAD_POINT_SHIFT = 4
    BOOST = 5
    RECUPERATION = 6
    FRICTION_BRAKING = 7

    @property
    def label(self) -> str:
        """The operation's name in lower case ("load_point_shift"), as tables and figures show it."""
        return self.name.lower()


OPERATION_NAMES = [op.label for op in Operation]
CURRENT_TOLERANCE_A = 1e-6  # below this battery current a hybrid step counts as 'engine only'

ASSUMPTIONS = (
    "Required torque: the engine's inertia counts only while clutch1 is closed (the engine runs: hybrid and "
    "engine-alone modes); with the engine decoupled (electric driving, braking) only the motor's and the clutches' "
    "inertia are accelerated (the paper adds the engine's always); a coupled engine never turns above its maximum "
    "speed; standstill steps need no torque.",
    "Traction (required torque > 0): engine on with the motor between its generating limit and the smaller of its "
    "motoring limit and the required torque (eq. 4.2), engine torque between 0 and its full-load torque; or electric "
    "driving with clutch1 open, the engine off, the motor alone, giving at least the required torque (any excess is "
    "taken by the friction brakes).",
    "Below idle speed a running engine turns at idle speed, clutch1 slipping.",
    "Braking (required torque <= 0): any gear whose speed the motor can turn; the motor takes at most "
    "recuperation_share of the decelerating torque and never more than its generating limit, the friction brakes the "
    "rest; the engine is off (no fuel).",
    "Standstill: everything off, or charging with the engine at the standstill charging speed, the motor generating at "
    "most the smaller of both machines' maximum torques (clutch2 open).",
    "The motor may also be left without current (its drag neglected): braking on the friction brakes alone, or the "
    "engine driving alone as in a conventional car.",
    "Battery: current (eq. 2.10) and power within the pack's limits; the auxiliary load is drawn from the battery "
    "in every step; a coulombic efficiency applies to charging current.",
)
if __doc__:  # None under python -OO
    __doc__ += "".join(f"\n* {a}" for a in ASSUMPTIONS) + "\n"


def topology_assumptions(vehicle) -> list[str]:
    """The lines a result of another arrangement than the paper's P2 adds to :data:`ASSUMPTIONS`
    (maps/README.md, "Where the motor sits")."""
    t = vehicle.topology
    if t in ("P3", "P4"):
        return [f"Topology {t}: the motor turns with the wheels whatever the gear; it drives and brakes alone with the "
                "gearbox in neutral (gear 0 while moving), the engine and the input shaft at rest."]
    if t in ("P0", "P1"):
        return [f"Topology {t}: the motor turns with the engine; electric driving and recuperation drag the unfuelled "
                "engine (its drag torque and inertia), clutch1 closed in every moving step."]
    if t == "series":
        return ["Topology series: the engine drives only its generator; the motor alone drives the wheels through its "
                "fixed ratio. Where the genset runs (gear k > 0: the k-th of genset_speeds_rpm, the engine at that "
                "speed), motor_torque_nm and motor_speed_radps are the generator's and the motor gives the wheel torque "
                "exactly, its current beside the generator's at the pack; in neutral (gear 0) they are the motor's "
                "(electric driving, braking) or, at standstill, the generator's (charging). The genset does not run "
                "while the car brakes."]
    return []


# =============================================================================================
# The windows of every step, column and mode
# =============================================================================================
class KernelWindows(NamedTuple):
    """The windows as the numba kernels take them (one group, so no two arrays can be swapped)."""

    allowed: np.ndarray              # (n, C, M) bool
    motor_lo_nm: np.ndarray          # (n, C, M) lower end of the motor-torque window
    motor_hi_nm: np.ndarray          # (n, C, M) upper end
    required_nm: np.ndarray          # (n, C, M) torque the machines deliver at the gearbox input
    engine_max_nm: np.ndarray        # (n, C) full-load torque of the coupled engine (0 where it cannot run)
    standstill: np.ndarray           # (n,) bool
    gain: np.ndarray                 # (n, C, 2) the coupling: required torque per motor torque, motoring and generating


@dataclass(frozen=True)
class PowertrainWindows:
    """Speeds, limits and mode windows of every step t and column c (gears 0..G-1, neutral G).

    Shapes (n, C) or (n, C, M) with C = G + 1 and M = len(Mode). Column G is the standstill
    column: its speed is the standstill charging speed.
    """

    vehicle: Vehicle
    step_s: float
    n_gears: int
    standstill: np.ndarray             # (n,)
    gearbox_speed_radps: np.ndarray    # (n, C)
    motor_speed_radps: np.ndarray      # (n, C)
    engine_speed_radps: np.ndarray     # (n, C): at least idle speed (clutch1 slips below)
    motor_turns: np.ndarray            # (n, C): the motor may turn at this speed
    engine_turns: np.ndarray           # (n, C): the engine may run coupled at this speed
    engine_max_torque_nm: np.ndarray   # (n, C)
    motor_min_torque_nm: np.ndarray    # (n, C): generating limit (<= 0)
    motor_max_torque_nm: np.ndarray    # (n, C): motoring limit (>= 0)
    required_torque_nm: np.ndarray     # (n, C, M)
    allowed: np.ndarray                # (n, C, M)
    motor_lo_nm: np.ndarray            # (n, C, M)
    motor_hi_nm: np.ndarray            # (n, C, M)
    motor_rows: MotorRows
    engine_rows: EngineRows
    wheel_speed_radps: np.ndarray = None   # (n,)
    # (n, C, 2): what one N m of motor torque gives of the required torque at the column's coupling
    # point, motoring [..., 0] and generating [..., 1] (the coupling of the topology: coupling_gains)
    coupling_gain: np.ndarray = None

    @property
    def n_steps(self) -> int:
        return len(self.standstill)

    @property
    def neutral(self) -> int:
        """The column of clutch2 open (standstill)."""
        return self.n_gears

    @cached_property
    def extreme_decisions(self):
        """The decisions of every step whose battery power does not follow from a choice of
        current: the fixed-torque modes (electric driving at the required torque, the motor
        without current) and both ends of every continuous window (the most recuperation allowed,
        the engine at full load, ...). They include the most charging and the most discharging
        decision of every step. Per decision (n, F), the valid ones of a step first: valid,
        column, mode, motor torque, battery power [W], CO2 [g] (the battery's power limits
        applied)."""
        n, C = self.n_steps, self.n_gears + 1
        per_column = 7  # every mode of a gear: the fixed ones once, the continuous ones with both ends
        F = per_column * C
        valid = np.zeros((n, F), bool)
        column = np.zeros((n, F), np.int64)
        mode = np.zeros((n, F), np.int64)
        torque = np.zeros((n, F))
        for c in range(C):
            used = np.zeros(n, np.int64)
            for m in Mode:
                lo, hi = self.motor_lo_nm[:, c, m], self.motor_hi_nm[:, c, m]
                continuous = CONTINUOUS_MODES[m]
                ends = (lo, hi) if continuous else ((lo if m == Mode.ELECTRIC else np.zeros(n)),)
                for k, te in enumerate(ends):
                    rows = np.nonzero(self.allowed[:, c, m] & ((k == 0) | (hi > lo)))[0]
                    if rows.size == 0:
                        continue
                    assert np.all(used[rows] < per_column), "more decisions in one column than foreseen"
                    f = per_column * c + used[rows]
                    valid[rows, f] = True
                    column[rows, f] = c
                    mode[rows, f] = m
                    torque[rows, f] = te[rows]
                    used[rows] += 1
        steps = np.broadcast_to(np.arange(n)[:, None], (n, F))
        power = np.where(valid, self.battery_power_w(steps, column, mode, torque), 0.0)
        cost = np.where(valid, self.co2_rate_g_per_s(steps, column, mode, torque), 0.0) * self.step_s
        valid &= self.vehicle.battery.power_within(power)
        order = np.argsort(~valid, axis=1, kind="stable")  # the valid decisions of a step first
        width = max(int(valid.sum(axis=1).max()), 1)       # and no more columns than a step needs
        return tuple(np.take_along_axis(a, order, axis=1)[:, :width] for a in (valid, column, mode, torque, power, cost))

    def kernel_windows(self) -> KernelWindows:
        return KernelWindows(self.allowed, self.motor_lo_nm, self.motor_hi_nm, self.required_torque_nm,
                             self.engine_max_torque_nm, self.standstill, self.coupling_gain)

    # ---- the physics of a decision ----------------------------------------------------------
    def motor_current_a(self, step, column, mode, motor_torque_nm):
        """Motor current at U_meas (eq. 2.6); 0 where the mode leaves the motor without current."""
        step, column, mode, te = np.broadcast_arrays(*(np.asarray(a) for a in (step, column, mode, motor_torque_nm)))
        motor = self.vehicle.motor
        if self.vehicle.is_series:   # the generator's or the motor's, on the rows' one map, and the motor's beside the generator
            from .machine_model import machine_currents_a

            rows = self.motor_rows
            i_m = machine_currents_a(rows.map, rows.cell[step, column], rows.weight[step, column], te) + rows.offset_a[step, column]
            return np.where(MOTOR_ENERGISED[mode], i_m, 0.0)
        w = np.minimum(self.motor_speed_radps[step, column], motor.max_speed_radps)
        return np.where(MOTOR_ENERGISED[mode], motor.current_a_at(w, te), 0.0)

    def battery_power_w(self, step, column, mode, motor_torque_nm):
        """Battery terminal power [W], positive charging: the motor's electrical power and the
        auxiliaries (the compiled rule :func:`workbench.models.drive_model.battery_power_from_motor_w`)."""
        from .battery_model import elementwise
        from .drive_model import battery_powers_from_motor_w

        i_m = self.motor_current_a(step, column, mode, motor_torque_nm)
        return elementwise(battery_powers_from_motor_w, electrics_of(self.vehicle), i_m)

    def torque_for_battery_power_nm(self, step, column, power_w):
        """The motor torque [N m] (in a series hybrid's genset column the generator's) whose battery
        terminal power [W, positive charging] is ``power_w``: the motor current of that power
        (:func:`workbench.models.drive_model.motor_current_from_battery_a`) and eq. 2.6 inverted on
        the step's row (:func:`workbench.models.machine_model.motor_torque_from_current_nm`): the
        kernels' rule (``kernels._transition``). NaN beyond the machine's limits. Vectorised."""
        from .drive_model import motor_current_from_battery_a
        from .machine_model import motor_torque_from_current_nm

        step, column, p = np.broadcast_arrays(np.asarray(step, np.int64), np.asarray(column, np.int64),
                                              np.asarray(power_w, float))
        elec, rows = electrics_of(self.vehicle), self.motor_rows
        out = np.empty(step.shape)
        for idx in np.ndindex(step.shape):
            t, c = int(step[idx]), int(column[idx])
            out[idx] = motor_torque_from_current_nm(rows.torque_nm[t, c], rows.current_a[t, c], int(rows.count[t, c]),
                                                    float(motor_current_from_battery_a(elec, float(p[idx]))))
        return out

    def engine_torque_nm(self, step, column, mode, motor_torque_nm):
        """The fuelled engine's torque [N m]: what the machines must give minus the motor's share,
        within the engine's window (0 for a round-off below it, NaN beyond it: the compiled rules
        :func:`workbench.models.drive_model.engine_torque_from_split_nm` and
        :func:`~workbench.models.drive_model.engine_torque_within_nm`); 0 where the engine is off."""
        step, column, mode, te = np.broadcast_arrays(*(np.asarray(a) for a in (step, column, mode, motor_torque_nm)))
        fuelled = ENGINE_FUELLED[mode]
        t_req = np.where(fuelled, self.required_torque_nm[step, column, mode], 0.0)
        t_max = np.where(fuelled, self.engine_max_torque_nm[step, column], np.inf)
        gain = self.coupling_gain[step, column]
        tce = _engine_torques(gain[..., 0], gain[..., 1], t_req, np.where(fuelled, te, 0.0), t_max)
        return np.where(fuelled, tce, 0.0)

    def co2_rate_g_per_s(self, step, column, mode, motor_torque_nm):
        """CO2 flow of the engine from its map; 0 where it is off."""
        step, column, mode, te = np.broadcast_arrays(*(np.asarray(a) for a in (step, column, mode, motor_torque_nm)))
        eng = self.vehicle.engine
        tce = self.engine_torque_nm(step, column, mode, te)
        w = np.minimum(self.engine_speed_radps[step, column], eng.max_speed_radps)
        return np.where(ENGINE_FUELLED[mode], eng.co2_rate_g_per_s(w, tce), 0.0)

    def operating_points(self, step, column, mode, motor_torque_nm, battery_current_a) -> dict:
        """Everything a result shows of a sequence of decisions (arrays of one length)."""
        step, column, mode, te, i_b = (np.asarray(a) for a in (step, column, mode, motor_torque_nm, battery_current_a))
        fuelled = ENGINE_FUELLED[mode]
        energised = MOTOR_ENERGISED[mode]
        t_req = self.required_torque_nm[step, column, mode]
        at_standstill = STANDSTILL_MODES[mode]
        moving_unfuelled = ~fuelled & ~at_standstill
        te_on = np.where(energised, te, 0.0)
        gain = self.coupling_gain[step, column]
        # the motor's torque at the column's coupling point: engine_torque_from_split_nm with nothing
        # required, vectorised (its gain by the torque's sign)
        motor_share = np.where(te_on > 0, gain[..., 0], gain[..., 1]) * te_on
        brake = np.where(moving_unfuelled, np.maximum(motor_share - t_req, 0.0), 0.0)
        gearbox_speed = np.where(at_standstill, 0.0, self.gearbox_speed_radps[step, column])
        motor_speed = np.where(mode == Mode.STANDSTILL_OFF, 0.0, self.motor_speed_radps[step, column])
        # the speed the required torque acts at: the gearbox input in a gear, the wheels in the
        # neutral column of a P3 or P4 moving (coupling_gains)
        in_neutral = np.asarray(column) == self.n_gears
        coupling_speed = np.where(at_standstill, 0.0, np.where(in_neutral, self.wheel_speed_radps[step], gearbox_speed))
        if self.vehicle.is_series:   # the demand of every moving step is the wheels', whatever the genset does
            t_req = self.required_torque_nm[step, self.n_gears, Mode.ELECTRIC]
            coupling_speed = np.where(at_standstill, 0.0, self.wheel_speed_radps[step])
        return {
            "gear": np.where(column < self.n_gears, column + 1, 0),
            "operation": classify(mode, te, i_b),
            "required_torque_nm": np.where(at_standstill, 0.0, t_req),
            "engine_torque_nm": self.engine_torque_nm(step, column, mode, te),
            "engine_speed_radps": np.where(fuelled, self.engine_speed_radps[step, column], 0.0),
            "engine_on": fuelled,
            "motor_off": ~energised,
            "friction_brake_torque_nm": brake,
            "gearbox_speed_radps": gearbox_speed,
            "motor_speed_radps": motor_speed,
            "coupling_speed_radps": coupling_speed,
        }

    def explain(self, step: int, column: int, mode: Mode, motor_torque_nm: float, tolerance_nm: float = 1e-6) -> str | None:
        """Why a decision breaks a rule of the power train (None if it does not)."""
        t, c, m, te = int(step), int(column), Mode(mode), float(motor_torque_nm)
        gear = f"gear {c + 1}" if c < self.n_gears else "neutral"
        from .drive_model import engine_torque_from_split_nm

        # the motor's torque at the column's coupling point (the split rule with nothing required)
        motor_share = 0.0 - float(engine_torque_from_split_nm(*(float(x) for x in self.coupling_gain[t, c]), 0.0, te))  # 0.0 - : no '-0.0' in a message
        if bool(self.standstill[t]) != bool(STANDSTILL_MODES[m]):
            return (f"{m.name.lower()} is not possible {'at standstill' if self.standstill[t] else 'while moving'}"
                    f"{' (neutral, gear 0, expected)' if self.standstill[t] else ''}")
        if not self.motor_turns[t, c] and m != Mode.STANDSTILL_OFF:
            return (f"{gear} turns the motor at {self.motor_speed_radps[t, c] * RPM_PER_RAD_PER_S:.0f} rpm, above its "
                    f"{self.vehicle.motor.max_speed_radps * RPM_PER_RAD_PER_S:.0f} rpm")
        if ENGINE_FUELLED[m] and not self.engine_turns[t, c]:
            return (f"{gear} turns the engine at {self.gearbox_speed_radps[t, c] * RPM_PER_RAD_PER_S:.0f} rpm, above its "
                    f"{self.vehicle.engine.max_speed_radps * RPM_PER_RAD_PER_S:.0f} rpm")
        t_req = float(self.required_torque_nm[t, c, m])
        series = self.vehicle.is_series
        if series:
            # a series hybrid's engine drives its generator only: traction and braking are the wheels'
            # (the neutral column's required torque), the genset's window is the generator's
            gear = f"genset speed {c + 1}" if c < self.n_gears else "neutral"
            t_wheel = float(self.required_torque_nm[t, self.n_gears, Mode.ELECTRIC])
            if m == Mode.HYBRID and t_wheel <= 0:
                return f"the genset in series operation while braking ({t_wheel:.1f} N m at the wheels)"
            if m == Mode.HYBRID:
                t_req = t_wheel
        if MOTOR_ENERGISED[m]:
            lo_m, hi_m = float(self.motor_min_torque_nm[t, c]), float(self.motor_max_torque_nm[t, c])
            if not lo_m - tolerance_nm <= te <= hi_m + tolerance_nm:
                return (f"motor torque {te:.1f} N m outside its limits [{lo_m:.1f}, {hi_m:.1f}] N m at "
                        f"{self.motor_speed_radps[t, c] * RPM_PER_RAD_PER_S:.0f} rpm in {gear}")
        if m in (Mode.ELECTRIC, Mode.HYBRID, Mode.ENGINE_ALONE) and t_req <= 0:
            return f"{m.name.lower()} while braking ({t_req:.1f} N m required in {gear})"
        if m in (Mode.RECUPERATION, Mode.FRICTION_BRAKING) and t_req > 0:
            return f"{m.name.lower()} while {t_req:.1f} N m of traction are required in {gear}"
        if ENGINE_FUELLED[m]:
            tce = (0.0 if series else t_req) - (motor_share if MOTOR_ENERGISED[m] else 0.0)
            t_max = float(self.engine_max_torque_nm[t, c])
            if tce < -tolerance_nm or tce > t_max + tolerance_nm:
                return (f"engine torque {tce:.1f} N m outside [0, {t_max:.1f}] N m at "
                        f"{self.engine_speed_radps[t, c] * RPM_PER_RAD_PER_S:.0f} rpm in {gear}")
        if m == Mode.ELECTRIC and motor_share < t_req - tolerance_nm:
            return f"engine off but the motor gives {motor_share:.1f} of the {t_req:.1f} N m required in {gear}"
        if m == Mode.RECUPERATION and te < float(self.motor_lo_nm[t, c, m]) - tolerance_nm:
            return (f"recuperation {te:.1f} N m beyond the limit {float(self.motor_lo_nm[t, c, m]):.1f} N m "
                    f"({self.vehicle.recuperation_limit_share:.3g} of the braking torque or the generating limit)")
        if not self.allowed[t, c, m]:
            return f"{m.name.lower()} is not possible in {gear}"
        lo, hi = float(self.motor_lo_nm[t, c, m]), float(self.motor_hi_nm[t, c, m])
        if MOTOR_ENERGISED[m] and not lo - tolerance_nm <= te <= hi + tolerance_nm:
            return f"motor torque {te:.1f} N m outside the window [{lo:.1f}, {hi:.1f}] N m of {m.name.lower()} in {gear}"
        return None

    def within_rules(self, step, column, mode, motor_torque_nm, tolerance_nm: float = 1e-6) -> np.ndarray:
        """Vectorised: True where a decision is allowed and its motor torque lies in its mode's
        window (an unenergised motor gives none). The rules' reasons: :meth:`explain`."""
        step, column, mode, te = np.broadcast_arrays(*(np.asarray(a) for a in (step, column, mode, motor_torque_nm)))
        lo = self.motor_lo_nm[step, column, mode]
        hi = self.motor_hi_nm[step, column, mode]
        in_window = np.where(MOTOR_ENERGISED[mode], (te >= lo - tolerance_nm) & (te <= hi + tolerance_nm), te == 0.0)
        return self.allowed[step, column, mode] & in_window

    def candidates(self, step: int, points: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every allowed decision of a step with the motor torque sampled at ``points`` points per
        window (one point where the torque is fixed): arrays of column, mode and motor torque,
        ordered by column, then mode, then torque."""
        cols, modes, torques = [], [], []
        for c in range(self.n_gears + 1):
            for m in np.nonzero(self.allowed[step, c])[0]:
                x = self.sampled_torques(self.motor_lo_nm[step, c, m], self.motor_hi_nm[step, c, m], m, points)
                cols.extend([c] * x.shape[-1])
                modes.extend([m] * x.shape[-1])
                torques.extend(x)
        return np.array(cols, np.int64), np.array(modes, np.int64), np.array(torques, float)

    @staticmethod
    def sampled_torques(lo, hi, mode: int, points: int) -> np.ndarray:
        """The motor torques a candidate set tries in a window [lo, hi] (arrays of rows, or
        scalars): 0 without current, the lower end where the torque is fixed (electric driving, a
        window of one point), else ``points`` points from lo to hi. The one rule of a mode's
        torque where it is fixed: the candidates, the grid method's controls and the learning
        environment's actions take it from here."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        if not MOTOR_ENERGISED[mode]:
            return np.zeros(lo.shape + (1,))
        if mode == Mode.ELECTRIC or np.all(hi <= lo):
            return lo[..., None].copy()
        return np.linspace(lo, hi, points, axis=-1)

    def candidate_table(self, points: int) -> "CandidateTable":
        """:meth:`candidates` of every step at once, with their CO2 rate [g/s] and battery power
        [W] (the same decisions, in the same order, and the same numbers: the forward simulator
        and the strategies read a step's candidates from here instead of building them each step).
        Computed once per number of points."""
        cache = self.__dict__.setdefault("_candidate_tables", {})
        if points not in cache:
            cache[points] = self._build_candidate_table(points)
        return cache[points]

    def tabulated(self, step: int, column: int, mode: int, motor_torque_nm: float):
        """(battery power [W], CO2 rate [g/s]) of a decision that is one of the step's candidates
        in a table already built (the strategies' usual command), else None."""
        for table in self.__dict__.get("_candidate_tables", {}).values():
            cols, modes, torques, co2, p_b = table.at(step)
            k = np.flatnonzero((torques == motor_torque_nm) & (cols == column) & (modes == mode))
            if k.size:
                return float(p_b[k[0]]), float(co2[k[0]])
        return None

    def _build_candidate_table(self, points: int) -> "CandidateTable":
        n = self.n_steps
        parts = []  # (step, column, mode, torque) of each (column, mode), in the order candidates() takes them
        for c in range(self.n_gears + 1):
            for m in Mode:
                rows = np.nonzero(self.allowed[:, c, m])[0]
                if rows.size == 0:
                    continue
                lo, hi = self.motor_lo_nm[rows, c, m], self.motor_hi_nm[rows, c, m]
                one = not CONTINUOUS_MODES[m]
                wide = np.zeros(rows.size, bool) if one else hi > lo  # rows sampled at `points` torques
                for sel in (~wide, wide):
                    if sel.any():
                        x = self.sampled_torques(lo[sel], hi[sel], m, points if sel is wide else 1)
                        k = x.shape[1]
                        parts.append((np.repeat(rows[sel], k), c, int(m), x.ravel()))
        step = np.concatenate([p[0] for p in parts])
        order = np.argsort(step, kind="stable")  # by step; within a step the (column, mode) order above
        column = np.concatenate([np.full(p[0].size, p[1], np.int64) for p in parts])[order]
        mode = np.concatenate([np.full(p[0].size, p[2], np.int64) for p in parts])[order]
        torque = np.concatenate([p[3] for p in parts])[order]
        step = step[order]
        co2, power = np.empty(step.size), np.empty(step.size)
        for a in range(0, step.size, 1 << 18):  # in blocks, to bound the temporaries
            b = slice(a, a + (1 << 18))
            co2[b] = self.co2_rate_g_per_s(step[b], column[b], mode[b], torque[b])
            power[b] = self.battery_power_w(step[b], column[b], mode[b], torque[b])
        offsets = np.zeros(n + 1, np.int64)
        offsets[1:] = np.cumsum(np.bincount(step, minlength=n))
        return CandidateTable(offsets, column, mode, torque, co2, power)


class CandidateTable(NamedTuple):
    """:meth:`PowertrainWindows.candidates` of every step (rows ``offsets[t]:offsets[t + 1]`` are step t)."""

    offsets: np.ndarray              # (n + 1,)
    column: np.ndarray               # (K,)
    mode: np.ndarray                 # (K,)
    motor_torque_nm: np.ndarray      # (K,)
    co2_rate_g_per_s: np.ndarray     # (K,)
    battery_power_w: np.ndarray      # (K,)

    def at(self, step: int):
        """Column, mode, motor torque, CO2 rate [g/s] and battery power [W] of step ``step``'s candidates."""
        s = slice(self.offsets[step], self.offsets[step + 1])
        return self.column[s], self.mode[s], self.motor_torque_nm[s], self.co2_rate_g_per_s[s], self.battery_power_w[s]


def classify(mode, motor_torque_nm, battery_current_a):
    """The :class:`Operation` of each decision: the hybrid mode split by the battery current
    (charging: load-point shift, discharging: boost, none: engine only), braking by whether the
    motor generates."""
    mode = np.asarray(mode)
    te = np.asarray(motor_torque_nm, float)
    i_b = np.asarray(battery_current_a, float)
    out = np.select(
        [mode == Mode.STANDSTILL_OFF, mode == Mode.STANDSTILL_CHARGING, mode == Mode.ELECTRIC, mode == Mode.ENGINE_ALONE,
         (mode == Mode.HYBRID) & (i_b >= CURRENT_TOLERANCE_A), (mode == Mode.HYBRID) & (i_b <= -CURRENT_TOLERANCE_A),
         mode == Mode.HYBRID, (mode == Mode.RECUPERATION) & (te < 0)],
        [Operation.STANDSTILL_OFF, Operation.STANDSTILL_CHARGING, Operation.ELECTRIC, Operation.ENGINE_ONLY,
         Operation.LOAD_POINT_SHIFT, Operation.BOOST, Operation.ENGINE_ONLY, Operation.RECUPERATION],
        Operation.FRICTION_BRAKING)
    return out.astype(np.int64)


class MachineLimits(NamedTuple):
    """What the machines can do at a gearbox-input speed (the rule every solver, strategy,
    report and diagnosis reads: :func:`machine_limits`). Arrays of the speeds' shape."""

    gearbox_speed_radps: np.ndarray    # the gearbox input (eq. 2.5)
    motor_speed_radps: np.ndarray      # the motor on the gearbox input, through its ratio
    engine_speed_radps: np.ndarray     # at least idle speed (clutch1 slips below)
    motor_turns: np.ndarray            # the motor may turn at this speed (<= its maximum speed)
    engine_turns: np.ndarray           # the engine may run coupled (<= its maximum, >= a hard minimum speed)
    engine_max_torque_nm: np.ndarray   # full-load torque of the coupled engine (0 where it cannot run)
    motor_min_torque_nm: np.ndarray    # generating limit (<= 0), at the motor's speed capped at its maximum
    motor_max_torque_nm: np.ndarray    # motoring limit (>= 0), at the motor's speed capped at its maximum


def machine_limits(vehicle: Vehicle, gearbox_speed_radps, motor_speed_radps=None) -> MachineLimits:
    """The machines' speed windows and torque limits at a gearbox-input speed (eqs. 2.5, 4.2).

    The motor sits on the gearbox input (P2): it turns in every moving mode, the engine-alone and
    braking modes included, so a speed the motor cannot turn leaves no mode at all. Below idle
    speed a running engine turns at idle speed, clutch1 slipping (unless the file gives a hard
    minimum coupled speed, below which the engine cannot run coupled).

    Parameters
    ----------
    vehicle : Vehicle
        A hybrid (a motor and a battery).
    gearbox_speed_radps : array_like
        Gearbox-input speeds [rad/s], any shape.
    motor_speed_radps : array_like, optional
        The motor's speeds [rad/s] where they do not follow the gearbox input (a P3 or P4 motor
        turns with the wheels, a P0 or P1 with the engine: :func:`mode_rules`); None: the gearbox
        input's times the motor's ratio (P2).

    Returns
    -------
    MachineLimits
        Speeds [rad/s], whether each machine may turn, and the torque limits [N m] (the motor's on
        its own shaft; times ``vehicle.motor_ratio`` at the gearbox input).
    """
    motor, engine = vehicle.motor, vehicle.engine
    w = np.asarray(gearbox_speed_radps, float)
    w_m = w * vehicle.motor_ratio if motor_speed_radps is None else np.broadcast_to(np.asarray(motor_speed_radps, float), w.shape)
    w_ce = np.maximum(w, engine.idle_speed_radps)             # below idle, clutch1 slips
    engine_turns = w <= engine.max_speed_radps
    if vehicle.engine_min_speed_radps is not None:            # ... unless the file gives a hard minimum speed
        engine_turns &= w >= vehicle.engine_min_speed_radps
    motor_turns = w_m <= motor.max_speed_radps
    w_m_c = np.minimum(w_m, motor.max_speed_radps)
    return MachineLimits(w, w_m, w_ce, motor_turns, engine_turns, np.where(engine_turns, engine.max_torque_nm(w_ce), 0.0),
                         motor.min_torque_nm(w_m_c), motor.max_torque_nm(w_m_c))


def coupling_gains(vehicle: Vehicle, n_steps: int) -> np.ndarray:
    """The coupling of the topology: per step, column and direction, the torque one N m of motor
    torque gives at the column's coupling point (the gearbox input in a gear, the wheels in the
    neutral column of a P3 or P4 moving), ``[..., 0]`` when the motor drives and ``[..., 1]`` when
    it generates (the rule :func:`workbench.models.drive_model.engine_torque_from_split_nm`).

    * P2 (eq. 4.2): the motor on the gearbox input through its ratio, both ways; P1 the same on
      the crankshaft; P0 through its belt's ratio and efficiency (times it driving, over it
      generating).
    * P3, P4: the motor's torque reaches the wheels through its ratio R to the wheel and its
      drive's efficiency eta_m (times it when driving, over it when generating); in gear c the
      engine's share passes the gearbox forward, tau_in = tau_wh / (i_c eta_c) (eq. 2.3), so one N m
      of the motor is R eta_m / (i_c eta_c) (driving) or R / (eta_m i_c eta_c) (generating) of the
      gearbox-input torque. Exact for the constant efficiencies of eq. 2.3; the engine's share is
      taken as flowing forward through the gearbox (it drives in every mode it is fuelled in).

    Returns
    -------
    numpy.ndarray
        (n_steps, G + 1, 2).
    """
    G = vehicle.n_gears
    gain = np.full((n_steps, G + 1, 2), float(vehicle.motor_ratio))
    if vehicle.topology == "P0":  # the belt: its efficiency one way or the other
        gain[..., 0] *= vehicle.motor_drive_efficiency
        gain[..., 1] /= vehicle.motor_drive_efficiency
    if vehicle.motor_on_wheels:
        r, eta_m = vehicle.motor_wheel_ratio, vehicle.motor_drive_efficiency
        through = 1.0 / (np.asarray(vehicle.gear_ratios, float) * np.asarray(vehicle.driveline_efficiency, float))
        gain[:, :G, 0] = r * eta_m * through[None, :]
        gain[:, :G, 1] = r / eta_m * through[None, :]
        gain[:, G, 0] = r * eta_m
        gain[:, G, 1] = r / eta_m
    return gain


class ModeRules(NamedTuple):
    """The windows of every step, column and mode without the maps' rows (:func:`mode_rules`):
    the fields of :class:`PowertrainWindows` of the same names."""

    vehicle: Vehicle
    n_gears: int
    standstill: np.ndarray             # (n,)
    limits: MachineLimits              # (n, C) each
    required_torque_nm: np.ndarray     # (n, C, M)
    allowed: np.ndarray                # (n, C, M)
    motor_lo_nm: np.ndarray            # (n, C, M)
    motor_hi_nm: np.ndarray            # (n, C, M)
    coupling_gain: np.ndarray          # (n, C, 2): coupling_gains

    def driveable(self) -> np.ndarray:
        """(n, G): some mode of the power train can drive the step in this gear (every gear at
        standstill, where clutch2 is open; every gear where a P3 or P4 motor drives or brakes the
        step with the gearbox in neutral)."""
        return (self.allowed[:, :self.n_gears].any(axis=-1) | self.standstill[:, None]
                | self.allowed[:, self.n_gears].any(axis=-1)[:, None])


def charging_floor_nm(generating_limit_nm, engine_max_torque_nm, gain_generating):
    """The most a machine driven by the engine may generate [N m, <= 0]: its generating limit, and no
    more than the engine's full load gives through the coupling (-T_max / gain): standstill charging,
    and a series hybrid's genset. Vectorised."""
    return np.maximum(generating_limit_nm, -np.asarray(engine_max_torque_nm, float) / gain_generating)


def mode_rules(vehicle: Vehicle, req: RequiredTorques) -> ModeRules:
    """The rules of the power train on every step, column and mode (see the module docstring):
    which modes are allowed and their windows of motor torque, from :func:`machine_limits`.
    :func:`windows` adds the maps' rows; :func:`workbench.models.longitudinal.driveability` and
    :func:`gear_limit` read these same arrays.

    Parameters
    ----------
    vehicle : Vehicle
        A hybrid.
    req : RequiredTorques
        The cycle's required torques (:func:`workbench.models.longitudinal.required_torques`).

    Returns
    -------
    ModeRules
    """
    if vehicle.is_series:
        return _series_rules(vehicle, req)
    n, G = req.torque_nm.shape
    wheel = vehicle.motor_on_wheels   # P3, P4: the motor turns with the wheels whatever the gear
    on_engine = vehicle.motor_on_engine  # P0, P1: the motor turns with the engine
    st = req.standstill[:, None]
    gearbox_speed = np.concatenate([req.speed_radps, np.full((n, 1), vehicle.standstill_charging_speed_radps)], axis=1)
    motor_speed = None
    if wheel:
        gearbox_speed[:, G] = np.where(req.standstill, gearbox_speed[:, G], 0.0)   # moving in neutral: the input shaft at rest
        motor_speed = np.broadcast_to((req.wheel_speed_radps * vehicle.motor_wheel_ratio)[:, None], gearbox_speed.shape)
    zero_column = np.zeros((n, 1))
    t_coupled = np.concatenate([req.torque_nm, zero_column], axis=1)          # clutch1 closed (eq. 2.4)
    if on_engine:
        # with the engine, through its ratio (a belt's for a P0). Driving below idle the engine, and the
        # motor with it, turn at idle speed, clutch1 slipping (the faster side drives the slower);
        # braking, the wheels drive the dragged engine and the motor: they turn with the input shaft
        eng = vehicle.engine
        w_slow = np.minimum(gearbox_speed, eng.max_speed_radps)
        engine_braked = ~st & (t_coupled + eng.drag_nm(w_slow) <= 0)
        engine_shaft = np.where(engine_braked, gearbox_speed, np.maximum(gearbox_speed, eng.idle_speed_radps))
        motor_speed = engine_shaft * vehicle.motor_ratio
    lim = machine_limits(vehicle, gearbox_speed, motor_speed)
    gain = coupling_gains(vehicle, n)
    g_mot, g_gen = gain[..., 0], gain[..., 1]
    decoupled = req.decoupled_torque_nm if req.decoupled_torque_nm is not None else req.torque_nm
    t_decoupled = np.concatenate([decoupled, zero_column], axis=1)            # clutch1 open
    gears = np.zeros(G + 1, bool)
    gears[:G] = True
    moving = ~st & gears[None, :]
    drag = np.zeros_like(t_coupled)
    if wheel:
        # electric driving and braking with the gearbox in neutral (column G): the wheel torque
        # (eq. 2.2, the motor's inertia in it), without the engine's or the gearbox's
        t_decoupled[:, G] = np.where(req.standstill, 0.0, req.wheel_torque_nm)
        decoupled_columns = ~st & ~gears[None, :]
    elif on_engine:
        # a P0 or P1 motor reaches the wheels only through clutch1 closed: the unfuelled engine is
        # dragged, its inertia accelerated (eq. 2.4 with the engine) and its drag torque absorbed
        # (the full-load file's drag_torque_nm at its speed, 0 where the file gives none)
        drag = np.where(moving, eng.drag_nm(np.minimum(engine_shaft, eng.max_speed_radps)), 0.0)
        t_decoupled = np.where(moving, t_coupled + drag, 0.0)
        decoupled_columns = moving & lim.engine_turns
    else:
        decoupled_columns = moving
    engine_turns, motor_turns = lim.engine_turns, lim.motor_turns
    t_gen, t_mot, tce_max = lim.motor_min_torque_nm, lim.motor_max_torque_nm, lim.engine_max_torque_nm

    t_req = np.where(ENGINE_FUELLED[None, None, :], t_coupled[:, :, None], t_decoupled[:, :, None])
    allowed = np.zeros((n, G + 1, N_MODES), bool)
    lo = np.zeros((n, G + 1, N_MODES))
    hi = np.zeros((n, G + 1, N_MODES))
    traction = decoupled_columns & (t_decoupled > 0)   # the engine decoupled (or dragged): electric driving
    if on_engine and not vehicle.electric_driving:
        traction = np.zeros_like(traction)
    braking = decoupled_columns & (t_decoupled <= 0)
    engine_traction = moving & (t_coupled > 0)         # the engine coupled: it drives

    def rule(mode, ok, lower, upper):
        allowed[..., mode] = ok
        lo[..., mode] = np.where(ok, lower, 0.0)
        hi[..., mode] = np.where(ok, upper, 0.0)

    zero = np.zeros_like(t_coupled)
    neutral = st & ~gears[None, :]
    rule(Mode.STANDSTILL_OFF, neutral, zero, zero)
    # standstill charging: the motor generates at most the smaller of both machines' torques
    charge_lo = charging_floor_nm(t_gen, tce_max, g_gen)
    rule(Mode.STANDSTILL_CHARGING, neutral & motor_turns & engine_turns & bool(vehicle.standstill_charging), charge_lo, zero)
    # electric driving: at least the required torque from the motor alone (the brakes take any excess)
    need = t_decoupled / g_mot
    rule(Mode.ELECTRIC, traction & motor_turns & (need <= t_mot), need, t_mot)
    rule(Mode.ENGINE_ALONE, engine_traction & motor_turns & engine_turns & (t_coupled <= tce_max), zero, zero)
    # eq. 4.2: t_dr - t_max,ce <= t_em <= min(t_max,em, t_dr), and the generating limit (the
    # motor's share through the coupling: motoring where the engine alone falls short)
    short = t_coupled - tce_max
    hybrid_lo = np.maximum(t_gen, short / np.where(short > 0, g_mot, g_gen))
    hybrid_hi = np.minimum(t_mot, t_coupled / g_mot)
    rule(Mode.HYBRID, engine_traction & motor_turns & engine_turns & (hybrid_lo <= hybrid_hi), hybrid_lo, hybrid_hi)
    rule(Mode.FRICTION_BRAKING, braking & motor_turns, zero, zero)
    # the motor takes at most recuperation_share of the decelerating torque (ch. 4; a P4 no more
    # than its axle's share of the braking force)
    recup_lo = np.maximum(t_gen, vehicle.recuperation_limit_share * t_decoupled / g_gen)
    if on_engine:
        # the share of the decelerating torque, and no more than the dragged engine leaves
        recup_lo = np.maximum(t_gen, np.maximum(vehicle.recuperation_limit_share * t_coupled, t_decoupled) / g_gen)
    rule(Mode.RECUPERATION, braking & motor_turns & (recup_lo <= 0.0), recup_lo, zero)
    return ModeRules(vehicle, G, req.standstill, lim, t_req, allowed, lo, hi, gain)


def _series_rules(vehicle: Vehicle, req: RequiredTorques) -> ModeRules:
    """:func:`mode_rules` of a series hybrid (issue 22; maps/README.md): no mechanical path from
    the engine. Column k < K (K genset speeds, ``req.speed_radps``) is the engine-generator set
    running at the k-th speed w_k, the generator at r_g w_k; column K (neutral) has the genset off
    while moving, and at standstill is the genset at the standstill charging speed (as a P2's
    neutral column). The "motor" of a genset column is the generator (its torque T_g <= 0 the
    decision, the engine giving -r_g T_g, between 0 and its full load); the motor on the wheels
    gives the step's wheel torque exactly, and its current is added to the generator's at the pack
    (:func:`series_traction_current_a`, the rows' ``offset_a``). In the neutral column the motor
    drives alone (electric, at least the wheel torque: any excess goes to the friction brakes) or
    brakes (recuperation within the share, or friction), as a P4's in neutral.

    * traction: HYBRID in a genset column (series operation: the pack takes or gives the difference
      between the generator's and the motor's power), or ELECTRIC in neutral;
    * braking: RECUPERATION or FRICTION_BRAKING in neutral (the genset does not run while the car
      brakes);
    * standstill: STANDSTILL_OFF, or STANDSTILL_CHARGING with the genset at the standstill charging
      speed (``[hybrid] standstill_charging``, ``standstill_charging_speed_rpm``), in neutral.

    A step the motor cannot drive (its torque or speed) has no mode in any column; ENGINE_ALONE
    never applies (the engine cannot drive the wheels)."""
    n, K = req.speed_radps.shape
    C = K + 1
    mot, gen, eng = vehicle.motor, vehicle.generator, vehicle.engine
    st = req.standstill
    moving = ~st
    r_m, eta_m, r_g = vehicle.motor_wheel_ratio, vehicle.motor_drive_efficiency, vehicle.generator_ratio
    w_ch = vehicle.standstill_charging_speed_radps
    on_generator = series_on_generator(req.standstill, K)            # (n, C): the column's machine is the generator
    genset_speed = np.concatenate([req.speed_radps, np.where(st, w_ch, 0.0)[:, None]], axis=1)
    w_wheel_motor = req.wheel_speed_radps * r_m
    motor_speed = np.where(on_generator, genset_speed * r_g, w_wheel_motor[:, None])
    w_e = np.where(on_generator, genset_speed, eng.idle_speed_radps)
    engine_turns = on_generator & (w_e <= eng.max_speed_radps)
    top = np.where(on_generator, gen.max_speed_radps, mot.max_speed_radps)
    motor_turns = motor_speed <= top
    w_c = np.minimum(motor_speed, top)
    t_gen = np.where(on_generator, gen.min_torque_nm(w_c), mot.min_torque_nm(w_c))
    t_mot = np.where(on_generator, gen.max_torque_nm(w_c), mot.max_torque_nm(w_c))
    tce_max = np.where(engine_turns, eng.max_torque_nm(np.minimum(w_e, eng.max_speed_radps)), 0.0)
    lim = MachineLimits(np.where(on_generator, genset_speed, 0.0), motor_speed, w_e, motor_turns, engine_turns, tce_max,
                        t_gen, t_mot)
    gain = np.empty((n, C, 2))
    gain[:] = r_g                                          # the generator's torque at the engine's shaft
    gain[:, K, 0] = np.where(st, r_g, r_m * eta_m)         # the motor's at the wheels (as a P4's)
    gain[:, K, 1] = np.where(st, r_g, r_m / eta_m)
    t_wheel = np.where(moving, req.wheel_torque_nm, 0.0)
    t_decoupled = np.zeros((n, C))
    t_decoupled[:, K] = t_wheel
    t_coupled = np.zeros((n, C))                           # nothing is required of the engine but its generator
    t_req = np.where(ENGINE_FUELLED[None, None, :], t_coupled[:, :, None], t_decoupled[:, :, None])
    # the motor on the wheels in every moving column: it must give the wheel torque (or brake)
    need = t_wheel / (r_m * eta_m)
    wheel_motor_ok = moving & (w_wheel_motor <= mot.max_speed_radps)
    traction = wheel_motor_ok & (t_wheel > 0) & (need <= t_mot[:, K])
    braking = wheel_motor_ok & (t_wheel <= 0)
    allowed = np.zeros((n, C, N_MODES), bool)
    lo = np.zeros((n, C, N_MODES))
    hi = np.zeros((n, C, N_MODES))

    def rule(mode, ok, lower, upper):
        allowed[..., mode] = ok
        lo[..., mode] = np.where(ok, lower, 0.0)
        hi[..., mode] = np.where(ok, upper, 0.0)

    zero = np.zeros((n, C))
    neutral = np.zeros(C, bool)
    neutral[K] = True
    neutral = np.broadcast_to(neutral[None, :], (n, C))
    running = on_generator & motor_turns & engine_turns
    charge_lo = charging_floor_nm(t_gen, tce_max, gain[..., 1])     # the generator takes at most the engine's full load
    rule(Mode.STANDSTILL_OFF, neutral & st[:, None], zero, zero)
    rule(Mode.STANDSTILL_CHARGING, neutral & running & st[:, None] & bool(vehicle.standstill_charging), charge_lo, zero)
    rule(Mode.ELECTRIC, neutral & traction[:, None], need[:, None], t_mot)
    hybrid_lo, hybrid_hi = charge_lo, zero
    if vehicle.genset_operation == "best_line":   # each genset speed only where it is the best for the power
        line_lo, line_hi = genset_best_line(vehicle)
        hybrid_lo = np.maximum(charge_lo, np.r_[line_lo, 0.0][None, :])
        hybrid_hi = np.minimum(zero, np.r_[line_hi, 0.0][None, :])
    rule(Mode.HYBRID, ~neutral & running & traction[:, None] & (hybrid_lo <= hybrid_hi), hybrid_lo, hybrid_hi)
    rule(Mode.FRICTION_BRAKING, neutral & braking[:, None], zero, zero)
    recup_lo = np.maximum(t_gen, vehicle.recuperation_limit_share * t_decoupled / gain[..., 1])
    rule(Mode.RECUPERATION, neutral & braking[:, None] & (recup_lo <= 0.0), recup_lo, zero)
    return ModeRules(vehicle, K, req.standstill, lim, t_req, allowed, lo, hi, gain)


def genset_best_line(vehicle: Vehicle, points: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """A series hybrid's best operating line over its genset speeds (``[hybrid] genset_operation =
    "best_line"``): for each electrical power the generator gives (its current map at its U_meas),
    the genset speed of the least CO2 flow (the engine map at -r_g T_g); per speed, the generator's
    torques [N m] (lo, hi), each (K,), over which that speed is the best: the hull of its powers
    (lo > hi where it is never the best). Static: the genset's powers depend on its speed and torque
    only, not on the step."""
    gen, eng = vehicle.generator, vehicle.engine
    r_g = vehicle.generator_ratio
    w_e = np.asarray(vehicle.genset_speeds_radps, float)
    w_g = w_e * r_g
    t_lo = charging_floor_nm(gen.min_torque_nm(np.minimum(w_g, gen.max_speed_radps)), eng.max_torque_nm(w_e), r_g)   # (K,)
    share = np.linspace(0.0, 1.0, points)[None, :]
    torque = t_lo[:, None] * share                                                 # (K, P): 0 .. the most generation
    power = -gen.current_a_at(w_g[:, None], torque) * gen.u_meas_v                 # the generator's electrical power [W]
    co2 = eng.co2_rate_g_per_s(w_e[:, None], -r_g * torque)
    grid = np.linspace(0.0, float(power.max()), points)
    best = np.full((w_e.size, grid.size), np.inf)
    for k in range(w_e.size):   # the CO2 of each speed at each power it can give (its power rises with -T_g)
        order = np.argsort(power[k])
        p, c = power[k][order], co2[k][order]
        inside = (grid >= p[0]) & (grid <= p[-1])
        best[k, inside] = np.interp(grid[inside], p, c)
    winner = np.argmin(best, axis=0)
    lo, hi = np.full(w_e.size, 1.0), np.full(w_e.size, -1.0)   # empty unless it wins somewhere
    for k in range(w_e.size):
        won = (winner == k) & np.isfinite(best[k])
        if not won.any():
            continue
        order = np.argsort(power[k])
        t_of_p = np.interp(grid[won], power[k][order], torque[k][order])
        lo[k], hi[k] = float(t_of_p.min()), float(t_of_p.max())
    # each speed's band reaches to its neighbours' on the power grid: widen by a grid step each way
    step = float(grid[1] - grid[0]) if grid.size > 1 else 0.0
    for k in np.nonzero(lo <= hi)[0]:
        order = np.argsort(power[k])
        p, t = power[k][order], torque[k][order]
        p_lo, p_hi = np.interp(hi[k], t[::-1], p[::-1]), np.interp(lo[k], t[::-1], p[::-1])
        lo[k] = max(float(np.interp(p_hi + step, p, t)), t_lo[k])
        hi[k] = min(float(np.interp(max(p_lo - step, p[0]), p, t)), 0.0)
    return lo, hi


def series_on_generator(standstill, n_speeds: int) -> np.ndarray:
    """(n, K + 1): where a series hybrid's column is the genset's (its "motor" the generator): the
    genset columns, and the neutral column at standstill (charging); elsewhere the motor on the wheels."""
    st = np.asarray(standstill, bool)
    out = np.ones((st.size, n_speeds + 1), bool)
    out[:, n_speeds] = st
    return out


def series_traction_current_a(vehicle: Vehicle, req: RequiredTorques, rules: ModeRules) -> np.ndarray:
    """(n, C): the current [A at the motor's U_meas] the series hybrid's motor draws in every step
    and genset column while the genset runs in series operation (HYBRID): the wheel torque exactly,
    at the motor's speed (eq. 2.6); 0 in neutral (the motor's own decisions there) and where the
    genset does not run in series operation. Added to the generator's current at the pack."""
    n, C = rules.allowed.shape[:2]
    K = C - 1
    mot = vehicle.motor
    need = rules.required_torque_nm[:, K, Mode.ELECTRIC] / rules.coupling_gain[:, K, 0]
    w = np.minimum(rules.limits.motor_speed_radps[:, K], mot.max_speed_radps)
    i_trac = np.where(rules.allowed[:, :K, Mode.HYBRID].any(axis=1), mot.current_a_at(w, np.where(need > 0, need, 0.0)), 0.0)
    out = np.zeros((n, C))
    out[:, :K] = np.where(rules.allowed[:, :K, Mode.HYBRID], i_trac[:, None], 0.0)
    return out


def series_machine_map(vehicle: Vehicle):
    """One current map of a series hybrid's two machines, for the kernels' one map per problem
    (:class:`~.machine_model.MotorRows`): the motor's speeds, then the generator's shifted above
    them (a gap cell between, never read: every speed is clamped into its own machine's block,
    :func:`series_map_speed`), on the union of both torque axes (each machine's map is bilinear:
    evaluated on the finer grid it is the same function); the generator's currents at the motor's
    U_meas (I U_meas conserved). Returns (map, the generator's speed shift [rad/s])."""
    from .machine_model import machine_map, motor_currents_a, vectorised

    mot, gen = vehicle.motor.map_model, vehicle.generator.map_model
    torque = np.union1d(mot.torque_nm, gen.torque_nm)
    shift = float(mot.speed_radps[-1] - gen.speed_radps[0]) + 1.0
    speed = np.concatenate([mot.speed_radps, gen.speed_radps + shift])
    s1, t1 = np.meshgrid(mot.speed_radps, torque, indexing="ij")
    s2, t2 = np.meshgrid(gen.speed_radps, torque, indexing="ij")
    scale = float(vehicle.generator.u_meas_v) / float(vehicle.motor.u_meas_v)
    values = np.concatenate([vectorised(motor_currents_a, mot, s1, t1), scale * vectorised(motor_currents_a, gen, s2, t2)])
    return machine_map(speed, torque, values), shift


def series_map_speed(vehicle: Vehicle, motor_speed_radps, standstill, shift: float) -> np.ndarray:
    """(n, C): the speeds of :func:`series_machine_map` of every step and column, each machine's
    speed clamped into its own map's axis (the generator's shifted by ``shift``)."""
    mot, gen = vehicle.motor.map_model, vehicle.generator.map_model
    w = np.asarray(motor_speed_radps, float)
    K = w.shape[1] - 1
    on_generator = series_on_generator(standstill, K)
    w_gen = np.clip(np.minimum(w, vehicle.generator.max_speed_radps), gen.speed_radps[0], gen.speed_radps[-1]) + shift
    w_mot = np.clip(np.minimum(w, vehicle.motor.max_speed_radps), mot.speed_radps[0], mot.speed_radps[-1])
    return np.where(on_generator, w_gen, w_mot)


def windows(vehicle: Vehicle, req: RequiredTorques) -> PowertrainWindows:
    """The rules of the power train on every step, column and mode (see the module docstring):
    :func:`mode_rules` with the maps' rows of every step and column."""
    motor, engine = vehicle.motor, vehicle.engine
    at_rest = np.nonzero(~req.standstill & (req.speed_radps == 0).any(axis=1))[0]
    if at_rest.size and not np.any(motor.current_row_a(0.0)):
        from ..errors import InputError

        k = int(at_rest[0])
        raise InputError(motor.name, req.where(k), "the step starts from rest, so the motor turns at "
                         "0 rpm, where its map draws no current whatever the torque ([motor] no_load_losses = 'zero'): "
                         "torque cannot be found from current there. Use the mean-speed kinematics or no_load_losses = "
                         "'nearest'")
    r = mode_rules(vehicle, req)
    lim = r.limits
    w_m_c = np.minimum(lim.motor_speed_radps, motor.max_speed_radps)
    if vehicle.is_series:
        machines, shift = series_machine_map(vehicle)
        rows = _motor_rows(None, series_map_speed(vehicle, lim.motor_speed_radps, req.standstill, shift), lim.motor_min_torque_nm,
                           lim.motor_max_torque_nm, machines, series_traction_current_a(vehicle, req, r))
    else:
        rows = _motor_rows(motor, w_m_c, lim.motor_min_torque_nm, lim.motor_max_torque_nm)
    return PowertrainWindows(
        vehicle=vehicle, step_s=req.step_s, n_gears=r.n_gears, standstill=req.standstill,
        gearbox_speed_radps=lim.gearbox_speed_radps, motor_speed_radps=lim.motor_speed_radps,
        engine_speed_radps=lim.engine_speed_radps, motor_turns=lim.motor_turns, engine_turns=lim.engine_turns,
        engine_max_torque_nm=lim.engine_max_torque_nm, motor_min_torque_nm=lim.motor_min_torque_nm,
        motor_max_torque_nm=lim.motor_max_torque_nm, required_torque_nm=r.required_torque_nm,
        allowed=r.allowed, motor_lo_nm=r.motor_lo_nm, motor_hi_nm=r.motor_hi_nm, coupling_gain=r.coupling_gain, wheel_speed_radps=req.wheel_speed_radps,
        motor_rows=rows,
        engine_rows=_engine_rows(engine, np.minimum(lim.engine_speed_radps, engine.max_speed_radps)))


def prescribe_gears(win: PowertrainWindows, gear: np.ndarray, cycle_name: str, time_s, where=None) -> PowertrainWindows:
    """The windows with every moving step held in its prescribed gear (a cycle's ``gear``
    column, 1..G; 0 is neutral): the DP then chooses only the mode and the motor torque. A gear
    that does not exist, neutral while moving, or a prescribed gear that cannot drive its step is
    an error naming the step (``where``: step -> its words, RequiredTorques.where, which names a
    trip's part too)."""
    from ..errors import InfeasibleError, InputError

    if where is None:
        def where(k):
            return f"step {k} (t = {time_s[k]:g} s)"
    g = np.asarray(gear)
    n, G = len(win.standstill), win.n_gears
    if g.shape != (n,):
        raise InputError(cycle_name, "gear", f"{g.shape[0] if g.ndim else 0} prescribed gears for {n} steps")
    moving = ~win.standstill
    for bad, why in ((moving & (g > G), f"does not exist: the vehicle has {G} gears"),
                     (moving & (g < 1), "is neutral (0) while the vehicle moves")):
        if bad.any():
            k = int(np.nonzero(bad)[0][0])
            raise InputError(cycle_name, where(k), f"the prescribed gear {int(g[k])} {why}")
    keep = np.zeros(win.allowed.shape[:2], bool)
    keep[moving, np.clip(g[moving], 1, G) - 1] = True
    keep[~moving, G] = True
    allowed = win.allowed & keep[:, :, None]
    dead = np.nonzero(moving & ~allowed.any(axis=(1, 2)))[0]
    if dead.size:
        k = int(dead[0])
        raise InfeasibleError(f"{cycle_name}: {where(k)}: the prescribed gear {int(g[k])} cannot "
                              f"drive it: {_prescribed_gear_limit(win, k, int(g[k]) - 1)}; {dead.size} such steps in all",
                              step=k, time_s=float(time_s[k]))
    return replace(win, allowed=allowed, motor_lo_nm=np.where(allowed, win.motor_lo_nm, 0.0),
                   motor_hi_nm=np.where(allowed, win.motor_hi_nm, 0.0))


def _prescribed_gear_limit(win: PowertrainWindows, k: int, c: int) -> str:
    """The speed or torque limit that keeps column ``c`` from driving step ``k`` (:func:`gear_limit`)."""
    return gear_limit(win, k, c) or "no mode of the power train is allowed in this gear"


def gear_limit(win, k: int, c: int) -> str | None:
    """The speed or torque limit that keeps gear column ``c`` from driving step ``k``, read from
    the windows' own arrays (eq. 4.2), or None where a mode of the power train is allowed.

    Parameters
    ----------
    win : PowertrainWindows or ModeRules
        The windows (:func:`windows`) or the rules without the maps' rows (:func:`mode_rules`).
    k : int
        The step.
    c : int
        The column (a gear, 0..G-1).

    Returns
    -------
    str or None
        None exactly where ``win.allowed[k, c]`` allows a mode (or at standstill, where clutch2 is
        open); else the binding limit with its numbers: the motor's speed above its maximum (no
        mode of a P2 hybrid runs then: the motor turns with the gearbox input in every moving
        mode), the engine's speed outside its coupled window, the torque needed against what the
        motor alone or both machines give.
    """
    lim = win.limits if isinstance(win, ModeRules) else win
    if win.allowed[k, c].any() or win.standstill[k] or win.allowed[k, win.n_gears].any():
        return None   # (a P3 or P4 drives or brakes the step in neutral whatever the gear)
    vehicle = win.vehicle
    eng, rpm = vehicle.engine, RPM_PER_RAD_PER_S
    if vehicle.is_series:   # the motor alone drives the wheels, whatever the genset does
        K = win.n_gears
        w_m = float(lim.motor_speed_radps[k, K])
        if w_m > vehicle.motor.max_speed_radps:
            return (f"the motor would turn at {w_m * rpm:.0f} rpm, above its {vehicle.motor.max_speed_radps * rpm:.0f} rpm "
                    "(a series hybrid's motor alone drives the wheels)")
        t_wheel = float(win.required_torque_nm[k, K, Mode.ELECTRIC])
        gives = float(lim.motor_max_torque_nm[k, K]) * float(win.coupling_gain[k, K, 0])
        return (f"needs {t_wheel:.1f} N m at the wheels, where the motor gives {gives:.1f} N m at {w_m * rpm:.0f} rpm "
                "(a series hybrid's motor alone drives the wheels)")
    w = float(lim.gearbox_speed_radps[k, c])
    if not lim.motor_turns[k, c]:
        return (f"the motor would turn at {lim.motor_speed_radps[k, c] * rpm:.0f} rpm, above its "
                f"{vehicle.motor.max_speed_radps * rpm:.0f} rpm"
                + (f", and the engine above its {eng.max_speed_radps * rpm:.0f} rpm" if w > eng.max_speed_radps else ""))
    t_coupled = float(win.required_torque_nm[k, c, Mode.HYBRID])     # clutch1 closed
    t_alone = float(win.required_torque_nm[k, c, Mode.ELECTRIC])     # clutch1 open
    t_motor = float(win.coupling_gain[k, c, 0]) * float(lim.motor_max_torque_nm[k, c])
    if t_alone > 0 >= t_coupled:  # only the decoupled side needs traction: electric driving alone
        return f"needs {t_alone:.1f} N m from the motor alone at {w * rpm:.0f} rpm, where it gives {t_motor:.1f} N m"
    if t_coupled > 0 and not lim.engine_turns[k, c]:
        why = (f"above its {eng.max_speed_radps * rpm:.0f} rpm" if w > eng.max_speed_radps else
               f"below its minimum coupled speed {vehicle.engine_min_speed_radps * rpm:.0f} rpm")
        return f"the engine would turn at {w * rpm:.0f} rpm, {why}, and the motor alone gives {t_motor:.1f} of the {t_alone:.1f} N m needed"
    if t_coupled > 0:
        t_engine = float(lim.engine_max_torque_nm[k, c])
        return (f"needs {t_coupled:.1f} N m at {w * rpm:.0f} rpm, where the engine gives {t_engine:.1f} N m and the motor "
                f"{t_motor:.1f} N m, {t_engine + t_motor:.1f} N m together")
    return "no mode of the power train is allowed in this gear"


def _motor_rows(motor, w_m, t_gen, t_mot, machine_map=None, offset_a=None) -> MotorRows:
    """The current map with the speed cell of each motor speed, and its row there between the
    torque limits (the compiled rules of :mod:`.machine_model`); ``offset_a`` (n, C): a current
    added to the machine's (a series hybrid's motor beside its generator), 0 by default."""
    from .machine_model import cells_of, motor_row

    m = motor.map_model if machine_map is None else machine_map
    cell, weight = cells_of(m, w_m)
    tq, cu = motor_row(m, w_m, t_gen, t_mot)
    offset = np.zeros(np.shape(w_m)) if offset_a is None else np.ascontiguousarray(offset_a, float)
    return MotorRows(m, cell, weight, tq, cu + offset[..., None], np.full(w_m.shape, tq.shape[-1], np.int64), offset)


def _engine_rows(engine, w_ce) -> EngineRows:
    """The CO2 map with the speed cell of each engine speed (:func:`.machine_model.speed_cell`)."""
    from .machine_model import cells_of

    m = engine.map_model
    cell, weight = cells_of(m, w_ce)
    return EngineRows(m, cell, weight)


# =============================================================================================
# The battery side of a decision (eqs. 2.7-2.10, 2.8): one step forward
# =============================================================================================
def electrics_of(vehicle) -> "Electrics":
    """The vehicle's motor voltage, auxiliaries and coupling as the compiled rules take them
    (:class:`workbench.models.drive_model.Electrics`)."""
    from .drive_model import Electrics

    return Electrics(float(vehicle.motor.u_meas_v), float(vehicle.auxiliary_power_w), float(vehicle.motor_ratio))


def _engine_torques(gain_motoring, gain_generating, required_nm, motor_torque_nm, max_torque_nm) -> np.ndarray:
    """:func:`workbench.models.drive_model.engine_torques_nm` on arrays that broadcast together."""
    from .drive_model import engine_torques_nm

    arrays = np.broadcast_arrays(*(np.asarray(a, float) for a in (gain_motoring, gain_generating, required_nm,
                                                                   motor_torque_nm, max_torque_nm)))
    flat = [np.ascontiguousarray(a).reshape(-1) for a in arrays]
    out = np.empty(flat[0].shape[0])
    engine_torques_nm(*flat, out)
    return out.reshape(arrays[0].shape)


def battery_current_within(battery, current_a, soc):
    """The pack's current limits (vectorised): True where the current of a step from ``soc`` is
    finite and within them. SoC-dependent limits (the battery table's columns) apply at the SoC
    the step starts from, in every solver, strategy and diagnosis: the one compiled rule
    :func:`workbench.models.battery_model.current_within`."""
    return battery.current_within(soc, current_a)


def battery_within_limits(battery, current_a, power_w, soc):
    """The pack's current and power limits (vectorised): True where a step from ``soc`` respects
    them (:func:`workbench.models.battery_model.within_limits`)."""
    return battery.within_limits(soc, current_a, power_w)


def battery_step(battery, soc: float, power_w: float, step_s: float) -> tuple[float, float, str | None]:
    """Battery current for a terminal power at this SoC (eq. 2.10), the SoC after the step
    (eq. 2.8), and the reason if the pack cannot take it (beyond its maximum power, its current or
    power limits), else None. The compiled rules of :mod:`.battery_model`, one step.

    Parameters
    ----------
    battery : Battery
    soc : float
        The SoC the step starts from.
    power_w : float
        The battery's terminal power [W], positive charging.
    step_s : float
        The step [s].

    Returns
    -------
    (current [A], SoC after the step, reason or None)
    """
    from . import battery_model as bm

    model = battery.model
    at = bm.battery_at(model, float(soc))
    i_b = float(bm.current_from_power_a(at, float(power_w)))
    if not np.isfinite(i_b):
        return i_b, soc, f"the battery cannot deliver {-power_w / 1000:.1f} kW at SoC {soc:.4f}"
    soc_next = float(bm.soc_after(model, float(soc), i_b, float(step_s)))
    if bm.within_limits(at, i_b, float(power_w)):
        return i_b, soc_next, None
    chg, dis = at.max_charge_current_a, at.max_discharge_current_a
    if not bm.current_within(at, i_b):
        return i_b, soc_next, (f"battery current {i_b:.1f} A beyond the limits [-{dis:g}, {chg:g}] A"
                               f"{f' at SoC {soc:.4f}' if battery.soc_dependent_limits else ''}")
    return i_b, soc_next, f"battery power {power_w / 1000:.1f} kW beyond its limits"
