"""Optimal operation of the parallel hybrid by dynamic programming (paper chs. 3-5).

Two methods share the models and the result type:

``exact`` (the paper's method, ch. 4)
    State: the SoC level. A decision is a gear and a level step k. The battery current of a step
    is exact, I = k dSoC / (C_bat dt) (eq. 4.1, with C_bat = 1/capacity, see Battery); its
    terminal power follows from eqs. 2.7 and 2.9, the motor's electrical power is what the
    battery gives minus the auxiliaries, the motor torque comes from the current map inverted
    at the step's speed (eq. 2.6), the engine gives the rest; its CO2 comes from the map.
    The recursion runs backward (cost-to-go), so the stored decision table gives the optimal
    continuation from every step and level.

``grid`` (what DPM and DynaProg users know)
    The motor torque on a control grid per gear, the next SoC off the grid, the cost-to-go
    interpolated linearly; the forward pass re-optimises at the actual SoC.

Modelling assumptions (also recorded in every result's ``assumptions``):

* Required torque includes the engine-side inertia always (the paper: the engine is assumed to
  revolve); standstill steps need no torque.
* Traction (required torque > 0): engine on with the motor between its generating limit and the
  smaller of its motoring limit and the required torque (eq. 4.2), engine torque between 0 and
  its full-load torque; or electric driving with clutch1 open, the engine off, the motor alone.
* Below idle speed a running engine turns at idle speed, clutch1 slipping.
* Braking (required torque <= 0): any gear whose speed the motor can turn; the motor takes at
  most ``recuperation_share`` of the decelerating torque and never more than its generating
  limit, the friction brakes the rest; the engine is off (no fuel).
* Standstill: everything off, or charging with the engine at the standstill charging speed,
  the motor generating at most the smaller of both machines' maximum torques (clutch2 open).
* The motor may also be left without current (its drag neglected): braking on the friction
  brakes alone, or the engine driving alone as in a conventional car.
* Level-rounding rule (exact method): the exact current of electric driving lies between two
  levels (its torque is fixed), so the next level on the discharge side is used and the friction
  brakes absorb the motor's excess torque. The motor torque recorded is the one the level's exact
  current gives, so the replay is exact; the result counts these steps and the energy the brakes
  take for it. With machines off and auxiliaries drawing current, the nearest level is used and
  the result counts it.
* Battery SoC-dependence: the internal voltage and resistance of a transition are taken at the
  centre of the source level's voltage block (``voltage_blocks`` blocks over the window; as many
  blocks as levels is exact per level).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from . import kernels
from .backward import RequiredTorques, check_driveable, required_torques
from .cycles import DriveCycle
from .errors import InfeasibleError, InputError
from .units import KM_PER_M, KMH_PER_MPS, RPM_PER_RAD_PER_S
from .vehicle import Vehicle

RESULT_MODES = ["standstill_off", "standstill_charging", "electric", "engine_only", "load_point_shift", "boost",
                "recuperation", "friction_braking"]


@dataclass(frozen=True)
class Settings:
    """Everything that defines an optimisation problem besides vehicle and cycle."""

    step_s: float = 0.5
    soc_min: float = 0.55
    soc_max: float = 0.65
    soc_levels: int = 1000          # intervals of the window; the grid has soc_levels + 1 points
    soc_initial: float | None = None  # None: the window's centre
    final_soc: str | float = "sustain"  # "sustain" | "free" | a target SoC
    method: str = "exact"           # "exact" | "grid"
    voltage_blocks: int = 10        # exact method: SoC blocks for U_i and R_i
    torque_points: int = 21         # grid method: motor-torque control points per gear
    recuperation_share: float | None = None  # None: the vehicle's
    shift_penalty_g: float = 0.0    # driveability (exact method): CO2-equivalent cost of a gear shift
    start_penalty_g: float = 0.0    # ... of an engine start
    no_shift_when_braking: bool = False
    min_shift_interval_s: float = 0.0  # at least this long between two gear shifts
    augmented: bool = False         # force the DP augmented by previous gear and engine state

    @property
    def is_augmented(self) -> bool:
        return (self.augmented or self.shift_penalty_g > 0 or self.start_penalty_g > 0 or self.no_shift_when_braking
                or self.min_shift_interval_s > 0)

    def validate(self):
        where = "settings"
        if self.step_s <= 0:
            raise InputError(where, "step_s", f"{self.step_s} must be positive")
        if not 0 <= self.soc_min < self.soc_max <= 1:
            raise InputError(where, "SoC window", f"[{self.soc_min}, {self.soc_max}] must satisfy 0 <= min < max <= 1")
        if self.soc_levels < 2:
            raise InputError(where, "soc_levels", f"{self.soc_levels} must be at least 2")
        if self.method not in ("exact", "grid"):
            raise InputError(where, "method", f"'{self.method}' is not 'exact' or 'grid'")
        s0 = self.initial_soc
        if not self.soc_min <= s0 <= self.soc_max:
            raise InputError(where, "soc_initial", f"{s0} lies outside the window [{self.soc_min}, {self.soc_max}]")
        if not (self.final_soc in ("sustain", "free") or isinstance(self.final_soc, (int, float))):
            raise InputError(where, "final_soc", f"{self.final_soc!r} is not 'sustain', 'free' or a number")
        if isinstance(self.final_soc, (int, float)) and not self.soc_min <= self.final_soc <= self.soc_max:
            raise InputError(where, "final_soc", f"target {self.final_soc} lies outside the window [{self.soc_min}, {self.soc_max}]")
        if self.voltage_blocks < 1 or self.torque_points < 2:
            raise InputError(where, "voltage_blocks/torque_points", "must be >= 1 and >= 2")
        if self.recuperation_share is not None and not 0 <= self.recuperation_share <= 1:
            raise InputError(where, "recuperation_share", f"{self.recuperation_share} is not in [0, 1]")
        if self.min_shift_interval_s < 0:
            raise InputError(where, "min_shift_interval_s", f"{self.min_shift_interval_s} must not be negative")
        if self.shift_penalty_g < 0 or self.start_penalty_g < 0:
            raise InputError(where, "shift_penalty_g/start_penalty_g", "penalties must not be negative")
        if self.is_augmented and self.method != "exact":
            raise InputError(where, "method", "driveability penalties and constraints need the exact method")

    @property
    def initial_soc(self) -> float:
        return 0.5 * (self.soc_min + self.soc_max) if self.soc_initial is None else float(self.soc_initial)

    @property
    def delta_soc(self) -> float:
        return (self.soc_max - self.soc_min) / self.soc_levels


# =============================================================================================
# Tables of a step that do not depend on the state
# =============================================================================================
@dataclass
class StepTables:
    """Per step and gear (column G: standstill charging) the quantities the kernels need."""

    t_req: np.ndarray
    speed_radps: np.ndarray      # gearbox-input speed (column G: the charging speed)
    motor_speed_radps: np.ndarray
    engine_speed_radps: np.ndarray
    motor_ok: np.ndarray
    engine_ok: np.ndarray
    tq_pts: np.ndarray
    cur_pts: np.ndarray
    n_pts: np.ndarray
    t_gen: np.ndarray
    t_mot: np.ndarray
    tce_max: np.ndarray
    co2_rows: np.ndarray
    eng_tq: np.ndarray


def step_tables(vehicle: Vehicle, req: RequiredTorques) -> StepTables:
    motor, engine = vehicle.motor, vehicle.engine
    n, G = req.torque_nm.shape
    w = np.concatenate([req.speed_radps, np.full((n, 1), vehicle.standstill_charging_speed_radps)], axis=1)
    t_req = np.concatenate([req.torque_nm, np.zeros((n, 1))], axis=1)
    w_m = w * vehicle.motor_ratio
    w_ce = np.maximum(w, engine.idle_speed_radps)
    engine_ok = w <= engine.max_speed_radps
    motor_ok = w_m <= motor.max_speed_radps
    w_m_c = np.minimum(w_m, motor.max_speed_radps)
    # the current map's row at each motor speed, restricted to the torque limits
    lo = motor.min_torque_nm(w_m_c)
    hi = motor.max_torque_nm(w_m_c)
    grid = motor.torque_nm
    P = len(grid) + 2
    tq = np.empty((n, G + 1, P))
    tq[..., 0] = lo
    tq[..., 1:-1] = np.clip(grid[None, None, :], lo[..., None], hi[..., None])
    tq[..., -1] = hi
    tq = np.sort(tq, axis=-1)
    rows = motor.current_row_a(w_m_c)  # (n, G+1, n_torque)
    cur = np.empty_like(tq)
    for idx in range(P):  # piecewise linear in torque along the row
        cur[..., idx] = _row_interp(grid, rows, tq[..., idx])
    tce_max = np.where(engine_ok, engine.max_torque_nm(w_ce), 0.0)
    co2_rows = _engine_rows(engine, np.minimum(w_ce, engine.max_speed_radps))
    return StepTables(t_req=t_req, speed_radps=w, motor_speed_radps=w_m, engine_speed_radps=w_ce, motor_ok=motor_ok,
                      engine_ok=engine_ok, tq_pts=tq, cur_pts=cur, n_pts=np.full((n, G + 1), P, np.int64),
                      t_gen=lo, t_mot=hi, tce_max=tce_max, co2_rows=co2_rows, eng_tq=engine.torque_nm.copy())


def _row_interp(grid, rows, tq):
    j = np.clip(np.searchsorted(grid, tq, side="right") - 1, 0, len(grid) - 2)
    a = (tq - grid[j]) / (grid[j + 1] - grid[j])
    r0 = np.take_along_axis(rows, j[..., None], axis=-1)[..., 0]
    r1 = np.take_along_axis(rows, (j + 1)[..., None], axis=-1)[..., 0]
    return r0 + a * (r1 - r0)


def _engine_rows(engine, w_ce):
    s = engine.speed_radps
    i = np.clip(np.searchsorted(s, w_ce, side="right") - 1, 0, len(s) - 2)
    a = ((w_ce - s[i]) / (s[i + 1] - s[i]))[..., None]
    return (1 - a) * engine.co2_g_per_s[i] + a * engine.co2_g_per_s[i + 1]


# =============================================================================================
# The result
# =============================================================================================
@dataclass
class OptimizationResult:
    """Optimal trajectories (per step, shape (n,) unless stated), summary and settings."""

    vehicle_name: str
    cycle_name: str
    settings: Settings
    time_s: np.ndarray
    speed_mps: np.ndarray
    gear: np.ndarray            # 0 at standstill
    mode: np.ndarray            # index into RESULT_MODES
    required_torque_nm: np.ndarray
    motor_torque_nm: np.ndarray
    engine_torque_nm: np.ndarray
    engine_speed_radps: np.ndarray
    engine_on: np.ndarray
    battery_current_a: np.ndarray
    battery_power_w: np.ndarray
    soc: np.ndarray             # (n+1,)
    co2_g_per_s: np.ndarray
    friction_brake_torque_nm: np.ndarray
    distance_m: float
    runtime_s: float
    counts: dict
    assumptions: list
    reference: dict = field(default_factory=dict)
    decision_tables: object = None  # DecisionTables (exact method) for continuations
    speed_radps_gearbox: np.ndarray = None  # gearbox-input speed of the chosen gear (0 in neutral)
    motor_speed_radps: np.ndarray = None
    motor_off: np.ndarray = None     # the motor without current (standstill off, friction braking, engine alone)

    @property
    def co2_g(self) -> float:
        return float(np.sum(self.co2_g_per_s) * self.settings.step_s)

    @property
    def co2_g_per_km(self) -> float:
        return self.co2_g / (self.distance_m * KM_PER_M)

    @property
    def cumulative_co2_g(self) -> np.ndarray:
        return np.cumsum(self.co2_g_per_s) * self.settings.step_s

    def mode_shares(self) -> dict:
        dt = self.settings.step_s
        energy = np.abs(self.required_torque_nm * np.where(self.gear > 0, self.speed_radps_gearbox, 0.0)) * dt
        total_e = energy.sum() or 1.0
        out = {}
        for m, name in enumerate(RESULT_MODES):
            sel = self.mode == m
            out[name] = {"time_share": float(np.mean(sel)), "energy_share": float(energy[sel].sum() / total_e)}
        return out

    @property
    def gear_shifts(self) -> int:
        """Changes between two real gears in consecutive steps (through neutral is no shift)."""
        g = self.gear
        return int(np.sum((g[1:] != g[:-1]) & (g[1:] > 0) & (g[:-1] > 0)))

    def summary(self) -> dict:
        s = self.settings
        minutes = len(self.time_s) * s.step_s / 60.0
        return {
            "vehicle": self.vehicle_name, "cycle": self.cycle_name, "method": s.method,
            "co2_g_per_km": self.co2_g_per_km, "co2_g": self.co2_g, "distance_km": self.distance_m * KM_PER_M,
            "soc_initial": float(self.soc[0]), "soc_final": float(self.soc[-1]), "soc_min_reached": float(self.soc.min()),
            "soc_max_reached": float(self.soc.max()), "runtime_s": self.runtime_s, "soc_levels": s.soc_levels,
            "step_s": s.step_s, "soc_window": [s.soc_min, s.soc_max], "final_soc_rule": s.final_soc,
            "gear_shifts": self.gear_shifts, "gear_shifts_per_min": self.gear_shifts / minutes,
            "engine_starts": int(np.sum(self.engine_on[1:] & ~self.engine_on[:-1])),
            "modes": self.mode_shares(), "counts": self.counts,
        }

    def to_dataframe(self):
        import pandas as pd

        return pd.DataFrame({
            "time_s": self.time_s, "speed_kmh": self.speed_mps * KMH_PER_MPS, "gear": self.gear,
            "mode": [RESULT_MODES[m] for m in self.mode], "required_torque_nm": self.required_torque_nm,
            "motor_torque_nm": self.motor_torque_nm, "engine_torque_nm": self.engine_torque_nm,
            "engine_speed_rpm": self.engine_speed_radps * RPM_PER_RAD_PER_S, "engine_on": self.engine_on,
            "motor_speed_rpm": self.motor_speed_radps * RPM_PER_RAD_PER_S, "motor_off": self.motor_off,
            "friction_brake_torque_nm": self.friction_brake_torque_nm,
            "battery_current_a": self.battery_current_a, "battery_power_w": self.battery_power_w,
            "soc_start": self.soc[:-1], "soc_end": self.soc[1:], "co2_g_per_s": self.co2_g_per_s,
            "cumulative_co2_g": self.cumulative_co2_g,
        })

    def to_json_dict(self) -> dict:
        settings = asdict(self.settings)
        return {"summary": self.summary(), "reference": self.reference, "settings": settings,
                "assumptions": self.assumptions, "time_series": self.to_dataframe().to_dict(orient="list")}

    def to_json(self, path=None, indent=1) -> str:
        text = json.dumps(self.to_json_dict(), indent=indent, default=_json_default, allow_nan=False)
        if path is not None:
            from pathlib import Path
            Path(path).write_text(text)
        return text


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.bool_,)):
        return bool(o)
    raise TypeError(type(o))


@dataclass
class DecisionTables:
    """Compact decision tables of the exact method: the optimal continuation from any state.

    ``policy[t, i]`` is the optimal level step from level i at step t (int16; -32768 where no
    feasible continuation exists); ``gear``, ``motor_torque_nm`` and ``mode`` per (step, voltage
    block, level step) give the rest of the decision.
    """

    policy: np.ndarray
    k_lo: int
    block_of_level: np.ndarray
    gear: np.ndarray
    motor_torque_nm: np.ndarray
    mode: np.ndarray
    cost_g: np.ndarray
    soc_grid: np.ndarray
    gear_count: int = 0

    def continuation(self, step: int, soc: float) -> dict:
        """Levels, gears, motor torques and CO2 of the optimal path from (step, nearest level)."""
        i = int(np.argmin(np.abs(self.soc_grid - soc)))
        levels, gears, torques, co2 = [i], [], [], []
        for t in range(step, self.policy.shape[0]):
            k = int(self.policy[t, i])
            if k == -32768:
                raise InfeasibleError(f"no feasible continuation from step {t}, SoC {self.soc_grid[i]:.5f}", step=t)
            b = self.block_of_level[i]
            kk = k - self.k_lo
            g = int(self.gear[t, b, kk])
            gears.append(g + 1 if 0 <= g < self.gear_count else 0)
            torques.append(float(self.motor_torque_nm[t, b, kk]))
            co2.append(float(self.cost_g[t, b, kk]))
            i += k
            levels.append(i)
        return {"level": np.array(levels), "soc": self.soc_grid[np.array(levels)], "gear": np.array(gears),
                "motor_torque_nm": np.array(torques), "co2_g": np.array(co2)}


# =============================================================================================
# Solving
# =============================================================================================
def optimize(vehicle: Vehicle | str = None, cycle: DriveCycle | str = "NEDC", settings: Settings | None = None,
             progress=None, with_reference: bool = True, **overrides) -> OptimizationResult:
    """Minimum-CO2 operation of a parallel hybrid over a cycle.

    ``overrides`` are Settings fields (``optimize(cycle="WLTC_3b", soc_levels=500)``).
    ``progress``: a callable taking a text line, for long runs.
    """
    from .vehicle import DEFAULT_VEHICLE

    vehicle = Vehicle.load(vehicle or DEFAULT_VEHICLE) if not isinstance(vehicle, Vehicle) else vehicle
    cycle = DriveCycle.load(cycle) if not isinstance(cycle, DriveCycle) else cycle
    settings = settings or Settings()
    if overrides:
        from dataclasses import replace
        settings = replace(settings, **overrides)
    settings.validate()
    if not vehicle.is_hybrid:
        raise InputError(vehicle.path or vehicle.name, "vehicle", "has no motor and battery: use conventional_co2()")
    if settings.recuperation_share is not None:
        from dataclasses import replace
        vehicle = replace(vehicle, recuperation_share=settings.recuperation_share)
    started = time.perf_counter()
    req = required_torques(vehicle, cycle, settings.step_s)
    check_driveable(vehicle, req, cycle.name)
    tables = step_tables(vehicle, req)
    say = progress or (lambda line: None)
    say(f"{cycle.name}: {req.n_steps} steps of {req.step_s:g} s, {settings.soc_levels + 1} SoC levels, method {settings.method}")
    if settings.method == "exact":
        out = _solve_exact(vehicle, req, tables, settings, cycle.name, say)
    else:
        out = _solve_grid(vehicle, req, tables, settings, cycle.name, say)
    runtime = time.perf_counter() - started
    result = _build_result(vehicle, cycle, req, tables, settings, out, runtime)
    if with_reference:
        result.reference = reference_co2(cycle, settings.step_s)
    return result


PROGRESS_STEPS = 4000  # routes longer than this report the backward recursion in chunks


def _chunks(n: int, size: int = 2000):
    """(start, end) step ranges from the end of the cycle backwards."""
    ends = list(range(n, 0, -size))
    return [(max(e - size, 0), e) for e in ends]


def _terminal_values(settings: Settings, soc_grid: np.ndarray, i0: int) -> tuple[np.ndarray, float | None]:
    v = np.full(len(soc_grid), np.inf)
    if settings.final_soc == "free":
        v[:] = 0.0
        return v, None
    target = soc_grid[i0] if settings.final_soc == "sustain" else float(settings.final_soc)
    if settings.method == "exact":
        v[int(np.argmin(np.abs(soc_grid - target)))] = 0.0
    else:
        v[soc_grid >= target - 1e-12] = 0.0  # one-sided: end at or above the target
    return v, target


def _battery_block_tables(battery, soc_grid, blocks):
    x = len(soc_grid)
    blocks = min(blocks, x)
    block_of_level = np.minimum((np.arange(x) * blocks) // x, blocks - 1).astype(np.int64)
    centres = np.array([soc_grid[block_of_level == b].mean() for b in range(blocks)])
    return (block_of_level, battery.u_internal(centres), np.interp(centres, battery.soc, battery.r_charge_ohm),
            np.interp(centres, battery.soc, battery.r_discharge_ohm))


def _level_step_range(vehicle, tables, settings, dt):
    bat, motor = vehicle.battery, vehicle.motor
    dq = settings.delta_soc * bat.capacity_as
    di_dis = dq / dt
    di_chg = dq / (dt * bat.coulombic_efficiency)
    # the largest battery currents the motor can ask for or give, bounded by the battery's limits
    u_min = bat.u_internal_v.min()
    i_motor_max = np.nanmax(tables.cur_pts) * motor.u_meas_v / u_min + vehicle.auxiliary_power_w / u_min
    i_motor_min = np.nanmin(tables.cur_pts) * motor.u_meas_v / u_min
    i_dis = min(bat.max_discharge_current_a, 2.0 * i_motor_max)
    i_chg = min(bat.max_charge_current_a, 2.0 * max(-i_motor_min, 1.0))
    k_lo = -int(math.floor(i_dis / di_dis + 1e-9))
    k_hi = int(math.floor(i_chg / di_chg + 1e-9))
    if k_hi - k_lo > 30000:
        raise InputError("settings", "soc_levels", f"{settings.soc_levels} levels give {k_hi - k_lo} level steps per time step; use fewer")
    return k_lo, k_hi, di_dis, di_chg


def _solve_exact(vehicle, req, tab, settings, cycle_name, say):
    bat = vehicle.battery
    dt = req.step_s
    soc_grid = settings.soc_min + settings.delta_soc * np.arange(settings.soc_levels + 1)
    i0 = int(round((settings.initial_soc - settings.soc_min) / settings.delta_soc))
    block_of_level, u_blk, rc_blk, rd_blk = _battery_block_tables(bat, soc_grid, settings.voltage_blocks)
    k_lo, k_hi, di_dis, di_chg = _level_step_range(vehicle, tab, settings, dt)
    n, B, K = req.n_steps, len(u_blk), k_hi - k_lo + 1
    S = 2 * (req.n_gears + 1) if settings.is_augmented else 1
    cost = np.full((n, B, K, S), np.inf)
    gear = np.full((n, B, K, S), -2, np.int8)
    tem = np.zeros((n, B, K, S))
    mode = np.zeros((n, B, K, S), np.int8)
    t0 = time.perf_counter()
    n_eval = kernels.exact_stage_costs(
        tab.t_req, tab.motor_ok, tab.engine_ok, tab.tq_pts, tab.cur_pts, tab.n_pts, tab.t_gen, tab.t_mot, tab.tce_max,
        tab.co2_rows, tab.eng_tq, req.standstill, u_blk, rc_blk, rd_blk, di_dis, di_chg, k_lo, k_hi,
        vehicle.motor.u_meas_v, vehicle.auxiliary_power_w, bat.max_charge_power_w, bat.max_discharge_power_w,
        vehicle.motor_ratio, vehicle.recuperation_share, dt, cost, gear, tem, mode)
    t1 = time.perf_counter()
    say(f"stage costs: {n_eval:,} gear x level-step evaluations in {t1 - t0:.2f} s")
    v_final, target = _terminal_values(settings, soc_grid, i0)
    # one backward recursion for both: the plain DP has one slot (S = 1) and no shift timer; the
    # augmented DP carries the previous gear and engine state (and the steps since a shift)
    S = cost.shape[3]
    min_gap = int(math.ceil(settings.min_shift_interval_s / req.step_s - 1e-9))
    T = min_gap + 1
    x = len(soc_grid)
    table_bytes = n * x * S * T * 3
    if table_bytes > 2 * 2**30:
        raise InputError("settings", "min_shift_interval_s / soc_levels",
                         f"the augmented decision tables would take {table_bytes / 2**30:.1f} GiB; use fewer levels or a shorter interval")
    best_slot = np.empty((n, x, S, T), np.int8)
    best_k = np.empty((n, x, S, T), np.int16)
    no_shift = (req.wheel_torque_nm < 0) if settings.no_shift_when_braking else np.zeros(n, bool)
    v0 = np.repeat(v_final[:, None, None], S, axis=1).repeat(T, axis=2)
    evaluated = 0
    for t_start, t_end in _chunks(n):
        evaluated += kernels.backward(cost, block_of_level, k_lo, v0, settings.shift_penalty_g, settings.start_penalty_g,
                                      no_shift, min_gap, best_slot, best_k, t_start, t_end)
        if n > PROGRESS_STEPS:
            say(f"  backward recursion {100 * (n - t_start) / n:5.1f} % (t = {req.time_s[t_start]:g} s)")
    extra = f" ({S} gear/engine slots x {T} shift timers)" if settings.is_augmented else ""
    say(f"backward recursion{extra}: {evaluated:,} transitions in {time.perf_counter() - t1:.2f} s")
    start_slot = S - 2 if S > 1 else 0  # no gear, engine off
    if not np.isfinite(v0[i0, start_slot, min_gap]):
        _diagnose_exact(cost.min(axis=3), block_of_level, k_lo, i0, soc_grid, req, settings, cycle_name, target, vehicle)
    levels = np.empty(n + 1, np.int64)
    slots = np.empty(n, np.int64)
    ks = np.empty(n, np.int64)
    levels[0] = i0
    prev, tau = start_slot, min_gap
    G = S // 2 - 1  # -1 for the plain DP: no shifts to track
    for t in range(n):
        s_ = int(best_slot[t, levels[t], prev, tau])
        shift = prev // 2 < G and s_ // 2 < G and s_ // 2 != prev // 2
        tau = 0 if shift else min(tau + 1, min_gap)
        slots[t] = s_
        ks[t] = best_k[t, levels[t], s_, tau]
        levels[t + 1] = levels[t] + ks[t]
        prev = s_
    blk = block_of_level[levels[:-1]]
    kk = ks - k_lo
    rows = np.arange(n)
    tables = None
    if S == 1:  # the continuation from any state needs no more than the level-step table
        tables = DecisionTables(best_k[:, :, 0, 0], k_lo, block_of_level, gear[..., 0], tem[..., 0], mode[..., 0],
                                cost[..., 0], soc_grid, req.n_gears)
    battery_current = np.where(ks > 0, ks * di_chg, ks * di_dis)
    counts = {"gear_level_evaluations": int(n_eval), "transitions_evaluated": int(evaluated),
              "level_steps_per_time_step": K, "voltage_blocks": B}
    if settings.is_augmented:
        counts.update({"state_slots": S, "shift_timer_states": T,
                       "objective_with_penalties_g": float(v0[i0, start_slot, min_gap])})
    return {"gear_index": gear[rows, blk, kk, slots].astype(np.int64), "motor_torque_nm": tem[rows, blk, kk, slots],
            "mode": mode[rows, blk, kk, slots].astype(np.int64), "co2_g": cost[rows, blk, kk, slots], "soc": soc_grid[levels],
            "battery_current_a": battery_current, "cost_g": float(v0[i0, start_slot, min_gap]), "counts": counts,
            "tables": tables, "u_blk": u_blk, "rc_blk": rc_blk, "rd_blk": rd_blk, "blk": blk}


def _boost_reason(vehicle, req, t, settings) -> str:
    """Why a traction step fails: the motor's share of the torque and the battery current it takes."""
    eng, mot, bat = vehicle.engine, vehicle.motor, vehicle.battery
    best = None
    for g in range(req.n_gears):
        w, treq = req.speed_radps[t, g], req.torque_nm[t, g]
        if treq <= 0 or w > mot.max_speed_radps:
            continue
        ce = eng.max_torque_nm(max(w, eng.idle_speed_radps)) if w <= eng.max_speed_radps else 0.0
        t_em = max(treq - ce, 0.0) / vehicle.motor_ratio
        if t_em > mot.max_torque_nm(w):
            continue
        i_m = float(mot.current_a_at(w, t_em))
        i_b = float(bat.current_from_power_a(settings.soc_max, -i_m * mot.u_meas_v - vehicle.auxiliary_power_w))
        if best is None or (np.isfinite(i_b) and -i_b < best[3]):
            best = (g, t_em, i_m, -i_b if np.isfinite(i_b) else np.inf)
    if best is None:
        return ""
    g, t_em, i_m, i_b = best
    limit = f"{bat.max_discharge_current_a:g} A" if np.isfinite(bat.max_discharge_current_a) else "no current limit"
    taken = f"{i_b:.1f} A" if np.isfinite(i_b) else "more than the pack's maximum power"
    return (f": at best gear {g + 1} needs {t_em:.1f} N m from the motor ({i_m:.1f} A at {mot.u_meas_v:g} V), which takes "
            f"{taken} from the battery even at SoC {settings.soc_max}; the battery allows {limit}")


def _diagnose_exact(cost, block_of_level, k_lo, i0, soc_grid, req, settings, cycle_name, target, vehicle=None):
    n = cost.shape[0]
    dead = np.nonzero(~np.isfinite(cost).any(axis=(1, 2)))[0]
    if dead.size:
        t = int(dead[0])
        raise InfeasibleError(
            f"{cycle_name}: step {t} (t = {req.time_s[t]:g} s, {req.speed_mps[t] * KMH_PER_MPS:.1f} km/h, "
            f"{req.acceleration_mps2[t]:.2f} m/s^2, grade {100 * req.grade_m_per_m[t]:.1f} %): no gear and mode can take "
            f"this step at any SoC level ({dead.size} such steps in all){_boost_reason(vehicle, req, t, settings)}",
            step=t, time_s=float(req.time_s[t]))
    reach = np.zeros((n + 1, len(soc_grid)), np.bool_)
    kernels.reachable_levels(cost, block_of_level, k_lo, i0, reach)
    for t in range(n):
        if not reach[t + 1].any():
            raise InfeasibleError(
                f"{cycle_name}: step {t} (t = {req.time_s[t]:g} s, {req.speed_mps[t] * KMH_PER_MPS:.1f} km/h): no "
                f"transition keeps the SoC inside the window [{settings.soc_min}, {settings.soc_max}] from any SoC "
                f"reachable so far ({soc_grid[reach[t]].min():.4f}-{soc_grid[reach[t]].max():.4f})",
                step=t, time_s=float(req.time_s[t]))
    target_level = None if target is None else int(np.argmin(np.abs(soc_grid - target)))
    if settings.is_augmented and (target is None or reach[n, target_level]):
        raise InfeasibleError(f"{cycle_name}: the problem is feasible without the driveability constraints, but no path "
                              f"keeps them (no shift when braking: {settings.no_shift_when_braking}, minimum time "
                              f"between shifts {settings.min_shift_interval_s:g} s)")
    if target is not None:
        r = np.nonzero(reach[n])[0]
        raise InfeasibleError(
            f"{cycle_name}: the final SoC {target:.4f} cannot be reached: at the end of the cycle (step {n}) the "
            f"reachable SoC is {soc_grid[r[0]]:.4f}-{soc_grid[r[-1]]:.4f} inside the window "
            f"[{settings.soc_min}, {settings.soc_max}]", step=n, time_s=float(req.time_s[-1] + req.step_s))
    raise InfeasibleError(f"{cycle_name}: no feasible solution (final SoC rule {settings.final_soc})")


def _grid_controls(vehicle, req, tab, settings):
    """Controls of every step for the grid method: (n, C) tables of cost, battery power, etc."""
    n, G1 = tab.t_req.shape
    G = G1 - 1
    nu = settings.torque_points
    dt = req.step_s
    r = vehicle.motor_ratio
    # per gear: nu torque points, electric driving, the engine alone; the last column: machines off
    C = G * (nu + 2) + 1
    te = np.zeros((n, C))
    gear = np.full((n, C), -1, np.int64)
    md = np.zeros((n, C), np.int64)
    valid = np.zeros((n, C), bool)
    frac = np.linspace(0.0, 1.0, nu)
    st = req.standstill
    for g in range(G):
        treq = tab.t_req[:, g]
        traction = treq > 0
        lo_eng = np.maximum(tab.t_gen[:, g], (treq - tab.tce_max[:, g]) / r)
        hi_eng = np.minimum(tab.t_mot[:, g], treq / r)
        lo_brk = np.maximum(tab.t_gen[:, g], vehicle.recuperation_share * treq / r)
        lo = np.where(traction, lo_eng, lo_brk)
        hi = np.where(traction, hi_eng, 0.0)
        ok = tab.motor_ok[:, g] & (lo <= hi) & ~st & np.where(traction, tab.engine_ok[:, g], True)
        cols = slice(g * (nu + 2), g * (nu + 2) + nu)
        te[:, cols] = lo[:, None] + frac[None, :] * (hi - lo)[:, None]
        gear[:, cols] = g
        md[:, cols] = np.where(traction, kernels.MODE_ENGINE, kernels.MODE_BRAKE)[:, None]
        valid[:, cols] = ok[:, None]
        e = g * (nu + 2) + nu  # electric driving
        te[:, e] = treq / r
        gear[:, e] = g
        md[:, e] = kernels.MODE_ELECTRIC
        valid[:, e] = traction & tab.motor_ok[:, g] & (treq / r <= tab.t_mot[:, g]) & ~st
        e += 1  # the engine alone, the motor without current
        te[:, e] = 0.0
        gear[:, e] = g
        md[:, e] = kernels.MODE_ENGINE_ALONE
        valid[:, e] = traction & tab.motor_ok[:, g] & tab.engine_ok[:, g] & (treq <= tab.tce_max[:, g]) & ~st
    # machines off: the last column; at standstill columns 0..nu-1 are the charging controls
    braking = ~st & (tab.t_req[:, :G] <= 0).any(axis=1)
    md[:, -1] = np.where(st, kernels.MODE_OFF, kernels.MODE_BRAKE_OFF)
    valid[:, -1] = st | braking
    gear[:, -1] = -1
    lo_c = np.maximum(tab.t_gen[:, G], -tab.tce_max[:, G] / r)
    s_idx = np.nonzero(st)[0]
    valid[s_idx, :-1] = False
    for c in range(nu):
        te[s_idx, c] = lo_c[s_idx] * c / max(nu - 1, 1)
        gear[s_idx, c] = G
        md[s_idx, c] = kernels.MODE_CHARGE
        valid[s_idx, c] = tab.motor_ok[s_idx, G] & tab.engine_ok[s_idx, G]
    gi = np.clip(gear, 0, G)
    rows = np.arange(n)[:, None]
    w_m = np.minimum(tab.motor_speed_radps[rows, gi], vehicle.motor.max_speed_radps)
    i_m = vehicle.motor.current_a_at(w_m, te)
    i_m = np.where((md == kernels.MODE_OFF) | (md == kernels.MODE_BRAKE_OFF) | (md == kernels.MODE_ENGINE_ALONE), 0.0, i_m)
    p_batt = -i_m * vehicle.motor.u_meas_v - vehicle.auxiliary_power_w
    fuelled = (md == kernels.MODE_ENGINE) | (md == kernels.MODE_CHARGE) | (md == kernels.MODE_ENGINE_ALONE)
    tce = np.where(fuelled, tab.t_req[rows, gi] - r * te, 0.0)
    tce = np.maximum(tce, 0.0)
    w_ce = tab.engine_speed_radps[rows, gi]
    co2 = np.where(fuelled,
                   vehicle.engine.co2_rate_g_per_s(np.minimum(w_ce, vehicle.engine.max_speed_radps), tce), 0.0) * dt
    bat = vehicle.battery
    valid &= (p_batt <= bat.max_charge_power_w) & (p_batt >= -bat.max_discharge_power_w)
    return co2, p_batt, valid, te, gear, md


def _solve_grid(vehicle, req, tab, settings, cycle_name, say):
    bat = vehicle.battery
    dt = req.step_s
    soc_grid = settings.soc_min + settings.delta_soc * np.arange(settings.soc_levels + 1)
    i0 = int(round((settings.initial_soc - settings.soc_min) / settings.delta_soc))
    co2, p_batt, valid, te, gear, md = _grid_controls(vehicle, req, tab, settings)
    n, C = co2.shape
    values = np.empty((n + 1, len(soc_grid)))
    values[n], target = _terminal_values(settings, soc_grid, i0)
    t0 = time.perf_counter()
    evaluated = 0
    for t_start, t_end in _chunks(n):
        evaluated += kernels.grid_backward(co2, p_batt, valid, soc_grid, bat.u_internal(soc_grid),
                                           np.interp(soc_grid, bat.soc, bat.r_charge_ohm),
                                           np.interp(soc_grid, bat.soc, bat.r_discharge_ohm), bat.capacity_as,
                                           bat.coulombic_efficiency, dt, bat.max_charge_current_a,
                                           bat.max_discharge_current_a, values, t_start, t_end)
        if n > PROGRESS_STEPS:
            say(f"  backward recursion {100 * (n - t_start) / n:5.1f} % (t = {req.time_s[t_start]:g} s)")
    say(f"backward recursion: {evaluated:,} state x control evaluations in {time.perf_counter() - t0:.2f} s")
    if not np.isfinite(values[0, i0]):
        t_bad = int(np.argmax(~np.isfinite(values[:, i0])))
        raise InfeasibleError(f"{cycle_name}: no feasible solution on the grid from SoC {soc_grid[i0]:.4f} (final SoC rule "
                              f"{settings.final_soc}); the cost-to-go first becomes infinite at step {t_bad}", step=t_bad)
    choice = np.empty(n, np.int64)
    soc_path = np.empty(n + 1)
    done = kernels.grid_forward(soc_grid[i0], co2, p_batt, valid, soc_grid, bat.soc, bat.u_internal_v, bat.r_charge_ohm,
                                bat.r_discharge_ohm, bat.capacity_as, bat.coulombic_efficiency, dt,
                                bat.max_charge_current_a, bat.max_discharge_current_a, values, choice, soc_path)
    if done < n:
        raise InfeasibleError(f"{cycle_name}: the forward pass found no feasible control at step {done} "
                              f"(t = {req.time_s[done]:g} s, SoC {soc_path[done]:.5f}): refine the SoC grid", step=done)
    rows = np.arange(n)
    p = p_batt[rows, choice]
    i_b = bat.current_from_power_a(soc_path[:-1], p)
    return {"gear_index": gear[rows, choice], "motor_torque_nm": te[rows, choice], "mode": md[rows, choice],
            "co2_g": co2[rows, choice], "soc": soc_path, "battery_current_a": i_b, "cost_g": float(co2[rows, choice].sum()),
            "counts": {"state_control_evaluations": int(evaluated), "controls_per_step": C}, "tables": None}


# =============================================================================================
# From decisions to the result
# =============================================================================================
def _build_result(vehicle, cycle, req, tab, settings, out, runtime):
    n = req.n_steps
    G = req.n_gears
    dt = req.step_s
    rows = np.arange(n)
    gi = out["gear_index"]
    md = out["mode"] & 7
    rounded = (out["mode"] & kernels.ROUNDED) > 0
    # braking on the friction brakes alone has no gear in the grid method: shown in the top gear
    # (what the wheels see is the same)
    gi = np.where((md == kernels.MODE_BRAKE_OFF) & (gi < 0), G - 1, gi)
    gcol = np.where(gi < 0, G, gi)
    t_req = tab.t_req[rows, gcol]
    tem = out["motor_torque_nm"]
    r = vehicle.motor_ratio
    engine_on = (md == kernels.MODE_ENGINE) | (md == kernels.MODE_CHARGE) | (md == kernels.MODE_ENGINE_ALONE)
    motor_off = (md == kernels.MODE_OFF) | (md == kernels.MODE_BRAKE_OFF) | (md == kernels.MODE_ENGINE_ALONE)
    machines_off = md == kernels.MODE_OFF
    tce = np.where(engine_on, np.maximum(t_req - r * tem, 0.0), 0.0)
    w_ce = np.where(engine_on, tab.engine_speed_radps[rows, gcol], 0.0)
    w_gb = np.where(md == kernels.MODE_CHARGE, 0.0, tab.speed_radps[rows, gcol])
    w_gb = np.where(md == kernels.MODE_OFF, 0.0, w_gb)
    brake = np.where(md == kernels.MODE_CHARGE, 0.0, np.where(engine_on, 0.0, np.maximum(r * tem - t_req, 0.0)))
    brake = np.where(md == kernels.MODE_OFF, 0.0, brake)
    brake = np.where(md == kernels.MODE_BRAKE_OFF, np.maximum(-t_req, 0.0), brake)
    i_b = out["battery_current_a"]
    soc = out["soc"]
    if settings.method == "exact":  # the battery model inside the DP uses the block's U_i, R_i
        blk = out["blk"]
        r_b = np.where(i_b >= 0, out["rc_blk"][blk], out["rd_blk"][blk])
        p_b = (out["u_blk"][blk] + r_b * i_b) * i_b
    else:
        p_b = vehicle.battery.power_from_current_w(soc[:-1], i_b)
    # result modes
    mode = np.empty(n, np.int64)
    tol = 1e-6
    mode[md == kernels.MODE_OFF] = RESULT_MODES.index("standstill_off")
    mode[md == kernels.MODE_CHARGE] = RESULT_MODES.index("standstill_charging")
    mode[md == kernels.MODE_ELECTRIC] = RESULT_MODES.index("electric")
    eng = md == kernels.MODE_ENGINE
    mode[eng & (np.abs(i_b) < tol)] = RESULT_MODES.index("engine_only")
    mode[md == kernels.MODE_ENGINE_ALONE] = RESULT_MODES.index("engine_only")
    mode[eng & (i_b >= tol)] = RESULT_MODES.index("load_point_shift")
    mode[eng & (i_b <= -tol)] = RESULT_MODES.index("boost")
    brk = md == kernels.MODE_BRAKE
    mode[brk & (tem < 0)] = RESULT_MODES.index("recuperation")
    mode[brk & (tem >= 0)] = RESULT_MODES.index("friction_braking")
    mode[md == kernels.MODE_BRAKE_OFF] = RESULT_MODES.index("friction_braking")
    w_m = np.where(machines_off, 0.0, tab.motor_speed_radps[rows, gcol])
    w_ce = np.where(md == kernels.MODE_ENGINE_ALONE, tab.engine_speed_radps[rows, gcol], w_ce)
    rounding_brake_j = float(np.sum(np.where(rounded & ~machines_off,
                                             np.maximum(r * tem - np.maximum(t_req, 0.0), 0.0), 0.0) * w_gb) * dt)
    counts = dict(out["counts"])
    n_x = settings.soc_levels + 1
    counts.update({
        "steps": n, "states": n_x,
        "decisions_eq_3_1": int(n_x ** 2 * (n - 3) + 2 * n_x) if n > 3 else None,
        "log10_combinations_eq_3_2": float((n - 2) * math.log10(n_x)) if n > 2 else None,
        "rounded_to_level_steps": int(np.sum(rounded)),
        "rounded_to_level_friction_energy_j": rounding_brake_j,
        "friction_brake_energy_j": float(np.sum(brake * w_gb) * dt),
    })
    assumptions = [line.strip() for line in __doc__.split("Modelling assumptions")[1].split("\n* ")[1:]]
    assumptions = [" ".join(a.split()) for a in assumptions]
    res = OptimizationResult(
        vehicle_name=vehicle.name, cycle_name=cycle.name, settings=settings, time_s=req.time_s, speed_mps=req.speed_mps,
        gear=np.where(machines_off | (md == kernels.MODE_CHARGE), 0, gi + 1), mode=mode,
        required_torque_nm=np.where(md == kernels.MODE_CHARGE, 0.0, t_req), motor_torque_nm=tem, engine_torque_nm=tce,
        engine_speed_radps=w_ce, engine_on=engine_on, battery_current_a=i_b, battery_power_w=p_b, soc=soc,
        co2_g_per_s=out["co2_g"] / dt, friction_brake_torque_nm=brake, distance_m=req.distance_m, runtime_s=runtime,
        counts=counts, assumptions=assumptions, decision_tables=out["tables"], speed_radps_gearbox=w_gb,
        motor_speed_radps=w_m, motor_off=motor_off)
    return res


# =============================================================================================
# Forward replay and the conventional reference
# =============================================================================================
def replay(vehicle: Vehicle, cycle: DriveCycle, result: OptimizationResult) -> dict:
    """Run the result's gears and motor torques forward through the models.

    The motor current comes from the current map (eq. 2.6), the battery current from eq. 2.10
    at the SoC reached so far (exact U_i(SoC), R_i(SoC)), SoC from eq. 2.8, CO2 from the engine map.
    Returns the SoC trajectory and the CO2; they match the DP's to the voltage-block resolution.
    """
    req = required_torques(vehicle, cycle, result.settings.step_s)
    bat, mot, eng = vehicle.battery, vehicle.motor, vehicle.engine
    n = req.n_steps
    dt = req.step_s
    soc = np.empty(n + 1)
    soc[0] = result.soc[0]
    co2 = np.empty(n)
    i_motor = np.where(result.motor_off, 0.0, mot.current_a_at(result.motor_speed_radps, result.motor_torque_nm))
    p_batt = -i_motor * mot.u_meas_v - vehicle.auxiliary_power_w
    for t in range(n):
        i_b = bat.current_from_power_a(soc[t], p_batt[t])
        soc[t + 1] = soc[t] + float(bat.soc_rate_per_s(i_b)) * dt
    co2 = np.where(result.engine_on, eng.co2_rate_g_per_s(np.minimum(result.engine_speed_radps, eng.max_speed_radps),
                                                          result.engine_torque_nm), 0.0)
    return {"soc": soc, "co2_g_per_s": co2, "co2_g": float(co2.sum() * dt), "distance_m": req.distance_m}


LAUNCH_SLIP_SPEED_RPM = 1500.0


def conventional_co2(vehicle: Vehicle, cycle: DriveCycle, step_s: float, gears: str = "best") -> dict:
    """CO2 of a car without hybrid parts, gears prescribed by the cycle or best per step.

    The engine idles at standstill and below idle speed (clutch slipping when driving), cuts fuel
    when the required torque is not positive above idle speed. A launch that the engine cannot pull
    at idle speed slips the clutch at 1500 rpm instead. ``gears="prescribed"`` uses the
    cycle's gear column (0 = neutral: idling); a step the prescribed gear cannot drive is an error.
    """
    req = required_torques(vehicle, cycle, step_s)
    eng = vehicle.engine
    n, G = req.torque_nm.shape
    w = req.speed_radps
    w_ce = np.maximum(w, eng.idle_speed_radps)
    ok = w <= eng.max_speed_radps
    t_max = eng.max_torque_nm(w_ce)
    tq = req.torque_nm
    idle = eng.idle_co2_g_per_s
    fuel_cut = (tq <= 0) & (w >= eng.idle_speed_radps)
    # a launch the idling engine cannot pull (steep real routes): the clutch slips with the engine
    # at LAUNCH_SLIP_SPEED_RPM, where the full-load torque is higher
    w_launch = LAUNCH_SLIP_SPEED_RPM / RPM_PER_RAD_PER_S
    launch = (tq > t_max) & (w < w_launch) & (eng.max_torque_nm(w_launch) >= tq)
    w_ce = np.where(launch, w_launch, w_ce)
    t_max = np.where(launch, eng.max_torque_nm(w_launch), t_max)
    rate = np.where(fuel_cut, 0.0, eng.co2_rate_g_per_s(np.minimum(w_ce, eng.max_speed_radps), np.maximum(tq, 0.0)))
    feasible = ok & (tq <= t_max)
    rate = np.where(feasible, rate, np.inf)
    st = req.standstill
    if gears == "prescribed":
        if cycle.gear is None:
            return None
        c = cycle if cycle.is_regular and abs(cycle.step_s - step_s) < 1e-12 else cycle.resample(step_s)
        g = c.gear[:-1]
        chosen = np.where(g > 0, rate[np.arange(n), np.clip(g - 1, 0, G - 1)], idle)
        chosen = np.where(st, idle, chosen)
        bad = np.nonzero(~np.isfinite(chosen))[0]
        if bad.size:
            k = bad[0]
            raise InputError(cycle.name, f"step {k} (t = {req.time_s[k]:g} s)",
                             f"the prescribed gear {g[k]} cannot drive {tq[k, g[k] - 1]:.1f} N m at "
                             f"{w[k, g[k] - 1] * RPM_PER_RAD_PER_S:.0f} rpm")
        gear = np.where(st, 0, g)
    else:
        best = np.argmin(rate, axis=1)
        chosen = np.where(st, idle, rate[np.arange(n), best])
        if not np.all(np.isfinite(chosen)):
            k = int(np.nonzero(~np.isfinite(chosen))[0][0])
            g = int(np.argmax(t_max[k] - tq[k]))
            raise InputError(cycle.name, f"step {k} (t = {req.time_s[k]:g} s, {req.speed_mps[k] * KMH_PER_MPS:.1f} km/h, "
                             f"{req.acceleration_mps2[k]:.2f} m/s^2, grade {100 * req.grade_m_per_m[k]:.1f} %)",
                             f"no gear of the conventional car can drive it: gear {g + 1} needs {tq[k, g]:.1f} N m, "
                             f"the engine gives {t_max[k, g]:.1f} N m at {w_ce[k, g] * RPM_PER_RAD_PER_S:.0f} rpm")
        gear = np.where(st, 0, best + 1)
    co2 = float(np.sum(chosen) * step_s)
    gi = np.clip(gear - 1, 0, G - 1)
    rows = np.arange(n)
    driving = gear > 0
    eng_speed = np.where(driving, w_ce[rows, gi], eng.idle_speed_radps)
    eng_torque = np.where(driving, np.maximum(tq[rows, gi], 0.0), 0.0)
    fuel_cut_chosen = driving & fuel_cut[rows, gi]
    return {"co2_g": co2, "co2_g_per_km": co2 / (req.distance_m * KM_PER_M), "gear": gear, "co2_g_per_s": chosen,
            "distance_m": req.distance_m, "time_s": req.time_s, "engine_speed_radps": eng_speed,
            "engine_torque_nm": eng_torque, "fuel_cut": fuel_cut_chosen}


def reference_co2(cycle: DriveCycle, step_s: float, vehicle: Vehicle | str | None = None) -> dict:
    from .vehicle import CONVENTIONAL_VEHICLE

    conv = vehicle if isinstance(vehicle, Vehicle) else Vehicle.load(vehicle or CONVENTIONAL_VEHICLE)
    out = {"vehicle": conv.name, "conventional_prescribed_gears_co2_g_per_km": None,
           "conventional_best_gear_co2_g_per_km": None, "notes": []}
    for key, gears in (("conventional_best_gear_co2_g_per_km", "best"), ("conventional_prescribed_gears_co2_g_per_km", "prescribed")):
        try:
            r = conventional_co2(conv, cycle, step_s, gears)
        except InputError as e:  # the hybrid's result stands; the reference says why it is missing
            out["notes"].append(f"{gears} gears: {e}")
            continue
        if r is None:
            out["notes"].append(f"{gears} gears: the cycle prescribes no gears")
        else:
            out[key] = r["co2_g_per_km"]
    return out
