"""A causal forward simulator: a strategy decides step by step, the power train's rules judge.

A strategy sees only the current step (:class:`StepView`) and returns a :class:`Command`: a gear
(0 = neutral at standstill), a motor torque and whether the engine runs. Without an explicit
``mode`` a motor torque of exactly 0 means the motor is not energised. :func:`simulate` runs the
commands through the same windows (:mod:`workbench.models.powertrain`) and the same result
builder as the DP; a command that breaks a rule is an error naming the step and the rule.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..errors import InfeasibleError
from ..models.cycle import DriveCycle
from ..models.powertrain import Mode, battery_step
from ..models.vehicle import Vehicle
from ..solvers.base import Trajectory
from ..solvers.optimize import load_cycle, load_vehicle, prepare
from ..solvers.result import OptimizationResult, build_result
from ..solvers.settings import Settings
from ..units import KMH_PER_MPS

TOL_NM = 1e-6
SOC_TOL = 1e-5  # the window's numerical tolerance: a tenth of a level at the paper's grid; the DP's
#                 voltage blocks move a replayed SoC by about 1e-6


@dataclass(frozen=True)
class StepView:
    """What a causal controller knows at step ``step``: shapes (n_gears,) for per-gear values."""

    step: int
    time_s: float
    step_s: float
    speed_mps: float
    acceleration_mps2: float
    grade_m_per_m: float
    standstill: bool
    required_torque_nm: np.ndarray
    speed_radps: np.ndarray
    driveable: np.ndarray
    soc: float
    previous_gear: int
    soc_min: float
    soc_max: float
    soc_target: float


@dataclass(frozen=True)
class Command:
    gear: int                  # 1..n_gears, or 0 (neutral)
    motor_torque_nm: float
    engine_on: bool
    mode: Mode | None = None   # optional: the mode; otherwise it follows from the three above


class Strategy:
    name = "strategy"

    def reset(self, sim: "Simulator"):
        """Called once before the first step."""

    def control(self, view: StepView, sim: "Simulator") -> Command:
        raise NotImplementedError


class Simulator:
    """Steps a strategy through the cycle with the models and limits the DP uses."""

    def __init__(self, vehicle: Vehicle, cycle: DriveCycle, settings: Settings | None = None):
        self.problem = prepare(vehicle, cycle, settings, check=False)
        self.vehicle, self.cycle, self.settings = self.problem.vehicle, self.problem.cycle, self.problem.settings
        self.req = self.problem.required
        self.windows = self.problem.windows
        self.driveable = self.windows.allowed[:, :-1].any(axis=2)  # (n, G): some mode can drive the step in this gear

    def where(self, t: int) -> str:
        return f"step {t} (t = {self.req.time_s[t]:g} s, {self.req.speed_mps[t] * KMH_PER_MPS:.1f} km/h)"

    def decode(self, t: int, cmd: Command) -> tuple[int, Mode]:
        """The column and mode of a command, or InfeasibleError."""
        G = self.req.n_gears
        te = float(cmd.motor_torque_nm)
        if self.req.standstill[t]:
            if cmd.gear != 0:
                raise InfeasibleError(f"{self.where(t)}: gear {cmd.gear} commanded at standstill (0 = neutral expected)", step=t)
            if cmd.mode is not None:
                return G, Mode(cmd.mode)
            if cmd.engine_on:
                return G, Mode.STANDSTILL_CHARGING
            if abs(te) > TOL_NM:
                raise InfeasibleError(f"{self.where(t)}: with the engine off at standstill the motor torque must be 0, "
                                      f"got {te:.1f} N m", step=t)
            return G, Mode.STANDSTILL_OFF
        if not 1 <= cmd.gear <= G:
            raise InfeasibleError(f"{self.where(t)}: gear {cmd.gear} does not exist (1..{G})", step=t)
        c = cmd.gear - 1
        if cmd.mode is not None:
            return c, Mode(cmd.mode)
        if cmd.engine_on:
            return c, (Mode.ENGINE_ALONE if te == 0.0 else Mode.HYBRID)
        if self.windows.required_torque_nm[t, c, Mode.ELECTRIC] > 0:
            return c, Mode.ELECTRIC
        return c, (Mode.FRICTION_BRAKING if te == 0.0 else Mode.RECUPERATION)

    def evaluate(self, t: int, cmd: Command, soc: float) -> dict:
        """Column, mode, battery current and power, CO2 and the next SoC of a command;
        InfeasibleError if it breaks a rule of the power train or a battery limit."""
        c, m = self.decode(t, cmd)
        te = float(cmd.motor_torque_nm)
        win = self.windows
        reason = win.explain(t, c, m, te, TOL_NM)
        if reason:
            raise InfeasibleError(f"{self.where(t)}: {reason}", step=t)
        known = win.tabulated(t, c, m, te)  # a candidate's numbers, computed once for the cycle
        p_b, co2_rate = known or (float(win.battery_power_w(t, c, m, te)), float(win.co2_rate_g_per_s(t, c, m, te)))
        i_b, soc_next, reason = battery_step(self.vehicle.battery, soc, p_b, self.req.step_s)
        if reason:
            raise InfeasibleError(f"{self.where(t)}: {reason}", step=t)
        return {"column": c, "mode": int(m), "motor_torque_nm": te, "battery_current_a": i_b, "battery_power_w": p_b,
                "co2_g": co2_rate * self.req.step_s, "soc_next": soc_next}

    def view(self, t: int, soc: float, previous_gear: int) -> StepView:
        req, s = self.req, self.settings
        return StepView(step=t, time_s=float(req.time_s[t]), step_s=req.step_s, speed_mps=float(req.speed_mps[t]),
                        acceleration_mps2=float(req.acceleration_mps2[t]), grade_m_per_m=float(req.grade_m_per_m[t]),
                        standstill=bool(req.standstill[t]), required_torque_nm=req.torque_nm[t], speed_radps=req.speed_radps[t],
                        driveable=self.driveable[t], soc=soc, previous_gear=previous_gear, soc_min=s.soc_min,
                        soc_max=s.soc_max, soc_target=s.initial_soc)

    def run(self, strategy: Strategy, with_reference: bool = True, enforce_window: bool = True) -> OptimizationResult:
        started = time.perf_counter()
        n = self.req.n_steps
        s = self.settings
        soc = np.empty(n + 1)
        soc[0] = s.initial_soc
        rows = []
        strategy.reset(self)
        prev = 0
        for t in range(n):
            cmd = strategy.control(self.view(t, soc[t], prev), self)
            e = self.evaluate(t, cmd, soc[t])
            soc[t + 1] = e["soc_next"]
            if enforce_window and not s.soc_min - SOC_TOL <= soc[t + 1] <= s.soc_max + SOC_TOL:
                raise InfeasibleError(f"{strategy.name}: step {t} (t = {self.req.time_s[t]:g} s): SoC {soc[t + 1]:.4f} leaves the "
                                      f"window [{s.soc_min}, {s.soc_max}]", step=t)
            rows.append(e)
            prev = cmd.gear
        col = lambda k, dtype=float: np.array([row[k] for row in rows], dtype=dtype)  # noqa: E731
        co2 = col("co2_g")
        tr = Trajectory(column=col("column", np.int64), mode=col("mode", np.int64), motor_torque_nm=col("motor_torque_nm"),
                        battery_current_a=col("battery_current_a"), battery_power_w=col("battery_power_w"), soc=soc,
                        co2_g=co2, objective_g=float(co2.sum()))
        res = build_result(self.problem, tr, strategy.name,
                           [f"causal strategy '{strategy.name}' simulated forward through the DP's models and limits"],
                           time.perf_counter() - started)
        if with_reference:
            from ..models.conventional import vehicle_reference

            res.reference = vehicle_reference(self.vehicle, self.cycle, s.step_s, s.kinematics)
        return res


def simulate(vehicle: Vehicle | str, cycle: DriveCycle | str, strategy: Strategy, settings: Settings | None = None,
             **kw) -> OptimizationResult:
    return Simulator(load_vehicle(vehicle), load_cycle(cycle), settings).run(strategy, **kw)
