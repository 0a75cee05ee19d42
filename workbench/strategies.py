"""Real-time strategies against the optimum: a causal forward simulator, shipped strategies
(rule-based, ECMS with a tuned factor, adaptive ECMS), recorded trajectories, SoC correction.

A strategy sees only the current step (:class:`StepView`) and returns a :class:`Command`: a gear
(0 = neutral: standstill, or braking with the motor unenergised), a motor torque and whether the
engine runs. A commanded motor torque of exactly 0 means the motor is not energised (no current).
:func:`simulate` runs the command through the same models and limits as the DP and returns the
DP's result type; an infeasible command is an error naming the step and the limit.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from . import kernels
from .backward import required_torques
from .cycles import DriveCycle
from .dp import RESULT_MODES, OptimizationResult, Settings, optimize, reference_co2, step_tables
from .errors import InfeasibleError, InputError
from .units import KM_PER_M, KMH_PER_MPS, RPM_PER_RAD_PER_S
from .vehicle import Vehicle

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


class Strategy:
    name = "strategy"

    def reset(self, sim: "Simulator"):
        """Called once before the first step."""

    def control(self, view: StepView, sim: "Simulator") -> Command:
        raise NotImplementedError


# =============================================================================================
# The forward simulator
# =============================================================================================
class Simulator:
    """Steps a strategy through the cycle with the models and limits the DP uses."""

    def __init__(self, vehicle: Vehicle, cycle: DriveCycle, settings: Settings | None = None):
        self.vehicle = vehicle
        self.cycle = cycle
        self.settings = settings or Settings()
        self.req = required_torques(vehicle, cycle, self.settings.step_s)
        self.tab = step_tables(vehicle, self.req)
        from .backward import driveability
        self.drive = driveability(vehicle, self.req)

    # ---- the physics of one command ----------------------------------------------------------
    def evaluate(self, t: int, cmd: Command, soc: float) -> dict:
        """Engine torque, CO2, currents and SoC change of a command; InfeasibleError if it breaks a limit."""
        v, tab, req = self.vehicle, self.tab, self.req
        G = req.n_gears
        mot, eng, bat = v.motor, v.engine, v.battery
        r = v.motor_ratio
        dt = req.step_s
        where = f"step {t} (t = {req.time_s[t]:g} s, {req.speed_mps[t] * KMH_PER_MPS:.1f} km/h)"
        te = float(cmd.motor_torque_nm)
        if req.standstill[t]:
            if cmd.gear != 0:
                raise InfeasibleError(f"{where}: gear {cmd.gear} commanded at standstill (0 = neutral expected)", step=t)
            g = G  # the standstill charging column
            if cmd.engine_on:
                lo = max(tab.t_gen[t, g], -tab.tce_max[t, g] / r)
                if not lo - TOL_NM <= te <= TOL_NM:
                    raise InfeasibleError(f"{where}: standstill charging needs a motor torque in [{lo:.1f}, 0] N m, got {te:.1f}", step=t)
                t_req, w, w_ce, tce = 0.0, tab.speed_radps[t, g], tab.engine_speed_radps[t, g], -r * te
                mode = "standstill_charging"
            else:
                if abs(te) > TOL_NM:
                    raise InfeasibleError(f"{where}: with the engine off at standstill the motor torque must be 0, got {te:.1f} N m", step=t)
                t_req, w, w_ce, tce, mode = 0.0, 0.0, 0.0, 0.0, "standstill_off"
        else:
            if not 1 <= cmd.gear <= G:
                raise InfeasibleError(f"{where}: gear {cmd.gear} does not exist (1..{G})", step=t)
            g = cmd.gear - 1
            t_req, w = float(tab.t_req[t, g]), float(tab.speed_radps[t, g])
            if not tab.motor_ok[t, g]:
                raise InfeasibleError(f"{where}: gear {cmd.gear} turns the motor at {tab.motor_speed_radps[t, g] * RPM_PER_RAD_PER_S:.0f} rpm, "
                                      f"above its {mot.max_speed_radps * RPM_PER_RAD_PER_S:.0f} rpm", step=t)
            t_lo, t_hi = float(tab.t_gen[t, g]), float(tab.t_mot[t, g])
            if te != 0.0 and not t_lo - TOL_NM <= te <= t_hi + TOL_NM:
                raise InfeasibleError(f"{where}: motor torque {te:.1f} N m outside its limits [{t_lo:.1f}, {t_hi:.1f}] N m at "
                                      f"{tab.motor_speed_radps[t, g] * RPM_PER_RAD_PER_S:.0f} rpm in gear {cmd.gear}", step=t)
            if cmd.engine_on:
                if t_req < 0:
                    raise InfeasibleError(f"{where}: engine on while braking ({t_req:.1f} N m required in gear {cmd.gear})", step=t)
                if not tab.engine_ok[t, g]:
                    raise InfeasibleError(f"{where}: gear {cmd.gear} turns the engine at {w * RPM_PER_RAD_PER_S:.0f} rpm, above its maximum", step=t)
                tce = t_req - r * te
                w_ce = float(tab.engine_speed_radps[t, g])
                if tce < -TOL_NM or tce > tab.tce_max[t, g] + TOL_NM:
                    raise InfeasibleError(f"{where}: engine torque {tce:.1f} N m outside [0, {tab.tce_max[t, g]:.1f}] N m at "
                                          f"{w_ce * RPM_PER_RAD_PER_S:.0f} rpm in gear {cmd.gear}", step=t)
                tce = max(tce, 0.0)
                mode = "engine_only" if te == 0.0 else ("load_point_shift" if te < 0 else "boost")
            else:
                tce, w_ce = 0.0, 0.0
                if t_req > 0:
                    if r * te < t_req - TOL_NM:
                        raise InfeasibleError(f"{where}: engine off but the motor gives {r * te:.1f} of the {t_req:.1f} N m required in gear {cmd.gear}", step=t)
                    mode = "electric"
                else:
                    lim = max(t_lo, v.recuperation_share * t_req / r)
                    if te < lim - TOL_NM:
                        raise InfeasibleError(f"{where}: recuperation {te:.1f} N m beyond the limit {lim:.1f} N m "
                                              f"({v.recuperation_share:.3g} of the braking torque or the generating limit)", step=t)
                    mode = "recuperation" if te < 0 else "friction_braking"
        if te == 0.0:
            i_m = 0.0
        else:
            n = tab.n_pts[t, g]
            i_m = float(np.interp(te, tab.tq_pts[t, g, :n], tab.cur_pts[t, g, :n]))
        p_b = -i_m * mot.u_meas_v - v.auxiliary_power_w
        i_b = float(bat.current_from_power_a(soc, p_b))
        if not np.isfinite(i_b):
            raise InfeasibleError(f"{where}: the battery cannot deliver {-p_b / 1000:.1f} kW at SoC {soc:.4f}", step=t)
        if i_b > bat.max_charge_current_a + 1e-9 or -i_b > bat.max_discharge_current_a + 1e-9:
            raise InfeasibleError(f"{where}: battery current {i_b:.1f} A beyond the limits "
                                  f"[-{bat.max_discharge_current_a:g}, {bat.max_charge_current_a:g}] A", step=t)
        if p_b > bat.max_charge_power_w + 1e-6 or -p_b > bat.max_discharge_power_w + 1e-6:
            raise InfeasibleError(f"{where}: battery power {p_b / 1000:.1f} kW beyond its limits", step=t)
        co2 = float(eng.co2_rate_g_per_s(min(w_ce, eng.max_speed_radps), tce)) if cmd.engine_on else 0.0
        brake = max(r * te - t_req, 0.0) if (not cmd.engine_on and not req.standstill[t]) else 0.0
        return {"gear": cmd.gear, "mode": RESULT_MODES.index(mode), "t_req": t_req, "te": te, "tce": tce, "w_ce": w_ce,
                "w_gb": w, "w_m": 0.0 if req.standstill[t] and not cmd.engine_on else float(tab.motor_speed_radps[t, g]),
                "i_b": i_b, "p_b": p_b, "co2": co2, "brake": brake, "engine_on": bool(cmd.engine_on),
                "dsoc": float(bat.soc_rate_per_s(i_b)) * dt, "motor_off": te == 0.0}

    def view(self, t: int, soc: float, previous_gear: int) -> StepView:
        req, s = self.req, self.settings
        return StepView(step=t, time_s=float(req.time_s[t]), step_s=req.step_s, speed_mps=float(req.speed_mps[t]),
                        acceleration_mps2=float(req.acceleration_mps2[t]), grade_m_per_m=float(req.grade_m_per_m[t]),
                        standstill=bool(req.standstill[t]), required_torque_nm=req.torque_nm[t], speed_radps=req.speed_radps[t],
                        driveable=self.drive.driveable[t], soc=soc, previous_gear=previous_gear, soc_min=s.soc_min,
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
            soc[t + 1] = soc[t] + e["dsoc"]
            if enforce_window and not s.soc_min - SOC_TOL <= soc[t + 1] <= s.soc_max + SOC_TOL:
                raise InfeasibleError(f"{strategy.name}: step {t} (t = {self.req.time_s[t]:g} s): SoC {soc[t + 1]:.4f} leaves the "
                                      f"window [{s.soc_min}, {s.soc_max}]", step=t)
            rows.append(e)
            prev = cmd.gear
        col = lambda k, dtype=float: np.array([row[k] for row in rows], dtype=dtype)  # noqa: E731
        res = OptimizationResult(
            vehicle_name=self.vehicle.name, cycle_name=self.cycle.name, settings=dataclasses.replace(s, method=strategy.name),
            time_s=self.req.time_s, speed_mps=self.req.speed_mps, gear=col("gear", np.int64), mode=col("mode", np.int64),
            required_torque_nm=col("t_req"), motor_torque_nm=col("te"), engine_torque_nm=col("tce"),
            engine_speed_radps=col("w_ce"), engine_on=col("engine_on", bool), battery_current_a=col("i_b"),
            battery_power_w=col("p_b"), soc=soc, co2_g_per_s=col("co2"), friction_brake_torque_nm=col("brake"),
            distance_m=self.req.distance_m, runtime_s=time.perf_counter() - started,
            counts={"steps": n, "friction_brake_energy_j": float(np.sum(col("brake") * col("w_gb")) * self.req.step_s)},
            assumptions=[f"causal strategy '{strategy.name}' simulated forward through the DP's models and limits"],
            speed_radps_gearbox=col("w_gb"), motor_speed_radps=col("w_m"), motor_off=col("motor_off", bool))
        if with_reference:
            res.reference = reference_co2(self.cycle, s.step_s)
        return res


def simulate(vehicle: Vehicle, cycle: DriveCycle, strategy: Strategy, settings: Settings | None = None, **kw) -> OptimizationResult:
    vehicle = Vehicle.load(vehicle) if not isinstance(vehicle, Vehicle) else vehicle
    cycle = DriveCycle.load(cycle) if not isinstance(cycle, DriveCycle) else cycle
    return Simulator(vehicle, cycle, settings).run(strategy, **kw)


# =============================================================================================
# Candidates of one step (for ECMS and the rule-based strategy's limits)
# =============================================================================================
def candidates(sim: Simulator, t: int, points: int = 25):
    """Every command the models allow in step t (gear, motor torque, engine on) with its CO2 rate
    [g/s] and battery terminal power [W], as arrays."""
    v, tab, req = sim.vehicle, sim.tab, sim.req
    G, r = req.n_gears, v.motor_ratio
    gears, tes, ons = [], [], []
    if req.standstill[t]:
        gears.append(np.array([0]))
        tes.append(np.array([0.0]))
        ons.append(np.array([False]))
        if tab.engine_ok[t, G] and tab.motor_ok[t, G]:
            lo = max(tab.t_gen[t, G], -tab.tce_max[t, G] / r)
            x = np.linspace(lo, 0.0, points)[:-1]
            gears.append(np.zeros(len(x), int)); tes.append(x); ons.append(np.ones(len(x), bool))
    else:
        for g in range(G):
            if not tab.motor_ok[t, g]:
                continue
            treq = tab.t_req[t, g]
            if treq > 0:
                if tab.engine_ok[t, g]:
                    lo = max(tab.t_gen[t, g], (treq - tab.tce_max[t, g]) / r)
                    hi = min(tab.t_mot[t, g], treq / r)
                    # the torque window of eq. 4.2, plus 0: the engine alone, the motor unenergised
                    x = np.append(np.linspace(lo, hi, points) if lo <= hi else [], 0.0)
                    x = x[(treq - r * x) <= tab.tce_max[t, g] + TOL_NM]
                    gears.append(np.full(len(x), g + 1)); tes.append(x); ons.append(np.ones(len(x), bool))
                if treq / r <= tab.t_mot[t, g]:
                    gears.append(np.array([g + 1])); tes.append(np.array([treq / r])); ons.append(np.array([False]))
            else:
                lo = max(tab.t_gen[t, g], v.recuperation_share * treq / r)
                x = np.linspace(lo, 0.0, points)
                gears.append(np.full(len(x), g + 1)); tes.append(x); ons.append(np.zeros(len(x), bool))
    gear = np.concatenate(gears)
    te = np.concatenate(tes)
    on = np.concatenate(ons)
    g0 = np.where(gear == 0, G, gear - 1)
    i_m = np.zeros(len(te))
    for g in np.unique(g0):
        sel = (g0 == g) & (te != 0.0)
        n = tab.n_pts[t, g]
        i_m[sel] = np.interp(te[sel], tab.tq_pts[t, g, :n], tab.cur_pts[t, g, :n])
    p_b = -i_m * v.motor.u_meas_v - v.auxiliary_power_w
    tce = np.where(on, np.maximum(tab.t_req[t, g0] - r * te, 0.0), 0.0)
    w_ce = np.minimum(tab.engine_speed_radps[t, g0], v.engine.max_speed_radps)
    co2 = np.where(on, v.engine.co2_rate_g_per_s(w_ce, tce), 0.0)
    return gear, te, on, co2, p_b


# =============================================================================================
# Shipped strategies
# =============================================================================================
class ECMS(Strategy):
    """Equivalent consumption minimisation: in every step the command with the least
    CO2 + s p(SoC) c_f E_batt, where E_batt = -U_i I dt is the chemical energy taken from the
    battery, c_f the engine fuel's CO2 per joule and s the equivalence factor. The usual penalty
    p(SoC) = 1 - ((SoC - SoC_target) / (window / 2))^3 makes charge dearer near the top of the
    window and cheaper near the bottom, so the SoC does not ride on its limits.

    ``adaptive=True`` needs no cycle knowledge: a PI controller on the SoC error moves the
    factor, s = s0 + kp e + ki integral(e dt), e = SoC_target - SoC (A-ECMS)."""

    def __init__(self, s: float = 2.5, adaptive: bool = False, kp: float = 50.0, ki: float = 0.2, points: int = 25,
                 name: str | None = None, penalty_exponent: int = 3):
        self.s0, self.adaptive, self.kp, self.ki, self.points = s, adaptive, kp, ki, points
        self.exponent = penalty_exponent
        self.name = name or ("A-ECMS" if adaptive else f"ECMS (s = {s:.3f})")

    def reset(self, sim):
        e = sim.vehicle.engine
        if e.co2_g_per_mj is None:
            raise InputError(e.name, "engine map header",
                             "ECMS needs the fuel's CO2 per energy: add '# co2_g_per_mj: <value>' to the CO2 map")
        self.c_f_g_per_j = e.co2_g_per_mj / 1e6
        self.integral = 0.0

    def control(self, view, sim):
        gear, te, on, co2, p_b = candidates(sim, view.step, self.points)
        bat = sim.vehicle.battery
        i_b = bat.current_from_power_a(view.soc, p_b)
        dt = view.step_s
        ok = np.isfinite(i_b) & (i_b <= bat.max_charge_current_a) & (-i_b <= bat.max_discharge_current_a)
        soc_next = view.soc + bat.soc_rate_per_s(np.nan_to_num(i_b)) * dt
        ok &= (soc_next >= view.soc_min) & (soc_next <= view.soc_max)
        error = view.soc_target - view.soc
        s = self.s0
        if self.adaptive:
            self.integral += error * dt
            s += self.kp * error + self.ki * self.integral
        half = 0.5 * (view.soc_max - view.soc_min)
        s *= 1.0 - ((view.soc - view.soc_target) / half) ** self.exponent
        e_batt = -bat.u_internal(view.soc) * np.nan_to_num(i_b) * dt
        j = co2 * dt + s * self.c_f_g_per_j * e_batt
        j = np.where(ok, j, np.inf)
        if not np.isfinite(j).any():
            k = int(np.argmin(np.where(np.isfinite(i_b), np.abs(soc_next - view.soc_target), np.inf)))
        else:
            k = int(np.argmin(j))
        return Command(int(gear[k]), float(te[k]), bool(on[k]))


def tune_ecms(vehicle: Vehicle, cycle: DriveCycle, settings: Settings | None = None, s_range=(1.0, 6.0),
              tolerance_soc: float = 5e-4, iterations: int = 24, points: int = 25):
    """The equivalence factor that makes ECMS charge-sustaining on this cycle (bisection on the
    final SoC; a larger s makes battery energy dearer, so the final SoC rises with s)."""
    sim = Simulator(vehicle, cycle, settings)
    target = sim.settings.initial_soc
    lo, hi = s_range
    best = None
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        r = sim.run(ECMS(mid, points=points), with_reference=False, enforce_window=False)
        err = r.soc[-1] - target
        if best is None or abs(err) < abs(best[1]):
            best = (mid, err, r)
        if abs(err) <= tolerance_soc:
            break
        if err < 0:
            lo = mid
        else:
            hi = mid
    return best[0], best[2]


class RuleBased(Strategy):
    """A production-style rule set. Gear: the highest driveable gear keeping the engine above
    ``upshift_rpm`` (a speed-based shift schedule). Standstill: everything off. Braking: the most
    recuperation allowed. Traction: electric below ``ev_speed_kmh`` and ``ev_power_w`` while SoC is
    above ``soc_low``; otherwise the engine, shifting its load up by ``charge_power_w`` when SoC is
    below the target and assisting above ``assist_power_w`` when SoC is above it."""

    name = "rule-based"

    def __init__(self, ev_speed_kmh=30.0, ev_power_w=8000.0, soc_low=0.565, upshift_rpm=1700.0,
                 charge_power_w=3000.0, assist_power_w=30000.0):
        self.ev_speed_kmh, self.ev_power_w, self.soc_low = ev_speed_kmh, ev_power_w, soc_low
        self.upshift_rpm, self.charge_power_w, self.assist_power_w = upshift_rpm, charge_power_w, assist_power_w

    def control(self, view, sim):
        if view.standstill:
            return Command(0, 0.0, False)
        tab, t, v = sim.tab, view.step, sim.vehicle
        G = len(view.required_torque_nm)
        ok = tab.motor_ok[t, :G] & view.driveable
        w = view.speed_radps
        cand = [g for g in range(G) if ok[g] and w[g] * RPM_PER_RAD_PER_S >= self.upshift_rpm]
        g = max(cand) if cand else int(np.nonzero(ok)[0][0])
        treq = view.required_torque_nm[g]
        r = v.motor_ratio
        if treq <= 0:
            return Command(g + 1, float(max(tab.t_gen[t, g], v.recuperation_share * treq / r)), False)
        p_req = treq * w[g]
        if (view.speed_mps * KMH_PER_MPS < self.ev_speed_kmh and p_req < self.ev_power_w and view.soc > self.soc_low
                and treq / r <= tab.t_mot[t, g]):
            return Command(g + 1, float(treq / r), False)
        # engine on: make sure the engine can carry its share in this gear, else shift down
        while g > 0 and (not tab.engine_ok[t, g] or treq - r * tab.t_mot[t, g] > tab.tce_max[t, g]):
            g -= 1
            treq = view.required_torque_nm[g]
        if not tab.engine_ok[t, g]:
            g = int(np.nonzero(tab.engine_ok[t, :G] & ok)[0][-1])
            treq = view.required_torque_nm[g]
        lo = max(tab.t_gen[t, g], (treq - tab.tce_max[t, g]) / r)
        hi = min(tab.t_mot[t, g], treq / r)
        wm = max(tab.motor_speed_radps[t, g], 1.0)
        te = 0.0
        if view.soc < view.soc_target:
            te = -self.charge_power_w / wm
        elif p_req > self.assist_power_w and view.soc > self.soc_low:
            te = (p_req - self.assist_power_w) / wm
        if treq - r * te > tab.tce_max[t, g]:
            te = (treq - tab.tce_max[t, g]) / r
        te = float(min(max(te, lo), hi))
        return Command(g + 1, te, True)


class Recorded(Strategy):
    """A recorded control trajectory: gear, motor torque and (optionally) engine on per step."""

    def __init__(self, gear, motor_torque_nm, engine_on=None, name="recorded"):
        self.gear = np.asarray(gear, int)
        self.te = np.asarray(motor_torque_nm, float)
        self.on = None if engine_on is None else np.asarray(engine_on, bool)
        self.name = name

    @classmethod
    def from_csv(cls, path) -> "Recorded":
        """Columns ``gear``, ``motor_torque_nm`` and optionally ``engine_on`` (0/1 or true/false),
        one row per step of the simulation's time grid (``time_s`` is checked if present)."""
        import pandas as pd

        df = pd.read_csv(path)
        for c in ("gear", "motor_torque_nm"):
            if c not in df.columns:
                raise InputError(path, "header", f"missing column '{c}'; found {list(df.columns)}")
        bad = df[["gear", "motor_torque_nm"]].isna().any(axis=1)
        if bad.any():
            raise InputError(path, f"line {int(np.nonzero(bad.to_numpy())[0][0]) + 2}", "empty or NaN value")
        on = None
        if "engine_on" in df.columns:
            on = df["engine_on"].map(lambda x: str(x).strip().lower() in ("1", "true", "yes")).to_numpy()
        r = cls(df["gear"].to_numpy(), df["motor_torque_nm"].to_numpy(), on, name=f"recorded ({path})")
        r.time_s = df["time_s"].to_numpy() if "time_s" in df.columns else None
        return r

    def reset(self, sim):
        n = sim.req.n_steps
        if len(self.gear) != n:
            raise InputError(self.name, "rows", f"{len(self.gear)} rows for {n} steps of {sim.req.step_s:g} s")
        ts = getattr(self, "time_s", None)
        if ts is not None and not np.allclose(ts, sim.req.time_s, atol=1e-6):
            k = int(np.argmax(~np.isclose(ts, sim.req.time_s, atol=1e-6)))
            raise InputError(self.name, f"row {k}", f"time {ts[k]:g} s, the simulation's step is at {sim.req.time_s[k]:g} s")

    def control(self, view, sim):
        t = view.step
        te = float(self.te[t])
        if self.on is not None:
            on = bool(self.on[t])
        else:
            g = self.gear[t]
            treq = 0.0 if g == 0 else view.required_torque_nm[g - 1]
            on = (treq - sim.vehicle.motor_ratio * te) > TOL_NM if not view.standstill else te < 0
        return Command(int(self.gear[t]), te, on)


# =============================================================================================
# Comparison with SoC correction
# =============================================================================================
def soc_correction_factor(vehicle, cycle, settings: Settings | None = None, delta: float = 0.005) -> float:
    """g CO2 per unit of SoC on this cycle: the DP optimum's marginal cost of the final SoC,
    (CO2(final = s0 - d) - CO2(final = s0 + d)) / (2 d)."""
    s = settings or Settings()
    s0 = s.initial_soc
    lo = optimize(vehicle, cycle, dataclasses.replace(s, final_soc=s0 - delta), with_reference=False).co2_g
    hi = optimize(vehicle, cycle, dataclasses.replace(s, final_soc=s0 + delta), with_reference=False).co2_g
    return (hi - lo) / (2 * delta)


def compare(vehicle, cycle, settings: Settings | None = None, strategies=None, progress=None, extra=()):
    """The DP and the strategies on one cycle: a DataFrame with SoC-corrected figures.

    ``strategies=None`` runs the shipped set (ECMS tuned on this cycle, the rule-based strategy,
    A-ECMS); ``extra`` strategies (a recorded trajectory, your own) are added to it."""
    import pandas as pd

    vehicle = Vehicle.load(vehicle) if not isinstance(vehicle, Vehicle) else vehicle
    cycle = DriveCycle.load(cycle) if not isinstance(cycle, DriveCycle) else cycle
    settings = settings or Settings()
    say = progress or (lambda line: None)
    dp = optimize(vehicle, cycle, settings)
    grid = optimize(vehicle, cycle, dataclasses.replace(settings, method="grid", soc_levels=200), with_reference=False)
    lam = soc_correction_factor(vehicle, cycle, settings)
    say(f"DP optimum {dp.co2_g_per_km:.2f} g/km (exact levels), {grid.co2_g_per_km:.2f} g/km (grid method); "
        f"SoC correction {lam:.1f} g per unit SoC")
    results = {f"DP, exact levels ({settings.soc_levels})": dp, "DP, grid method (200 levels, 21 torques)": grid}
    if strategies is None:
        s_star, ecms = tune_ecms(vehicle, cycle, settings)
        ecms.settings = dataclasses.replace(ecms.settings, method=f"ECMS (s = {s_star:.3f}, tuned)")
        results[f"ECMS (tuned s = {s_star:.3f})"] = ecms
        say(f"ECMS tuned: s = {s_star:.3f}")
        strategies = [RuleBased(), ECMS(adaptive=True)]
    for st in list(strategies) + list(extra):
        t0 = time.perf_counter()
        results[st.name] = simulate(vehicle, cycle, st, settings, with_reference=False)
        say(f"{st.name}: {results[st.name].co2_g_per_km:.2f} g/km in {time.perf_counter() - t0:.1f} s")
    rows = []
    km = dp.distance_m * KM_PER_M
    best = min(dp.co2_g_per_km, grid.co2_g_per_km + lam * (grid.soc[0] - grid.soc[-1]) / km)
    for name, r in results.items():
        d_soc = r.soc[-1] - r.soc[0]
        corrected = (r.co2_g - lam * d_soc) / km
        summary = r.summary()
        rows.append({"strategy": name, "co2_g_per_km": r.co2_g_per_km, "soc_final": float(r.soc[-1]),
                     "soc_corrected_co2_g_per_km": corrected, "gap_to_optimum_percent": 100 * (corrected / best - 1),
                     "gear_shifts_per_min": summary["gear_shifts_per_min"], "engine_starts": summary["engine_starts"],
                     "runtime_s": r.runtime_s})
    table = pd.DataFrame(rows)
    table.attrs["soc_correction_g_per_unit_soc"] = lam
    table.attrs["soc_correction_method"] = ("CO2 equivalent of the final SoC difference at the DP optimum's marginal cost of "
                                            "charge on this cycle: central difference of the optimum over final SoC +-0.005")
    return table, results
