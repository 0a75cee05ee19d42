"""Shipped strategies: ECMS with a tuned factor, adaptive ECMS, a rule-based strategy, and
recorded trajectories. They decide from the power train's windows and are judged by the
simulator (:mod:`workbench.control.simulator`) like any other strategy."""

from __future__ import annotations

import numpy as np

from ..errors import InfeasibleError, InputError
from ..models.cycle import DriveCycle
from ..models.drive_model import engine_torque_from_split_nm
from ..models.powertrain import ENGINE_FUELLED, Mode, battery_within_limits
from ..models.transitions import slot_of
from ..models.vehicle import Vehicle
from ..solvers.base import grid_price_g_per_soc
from ..solvers.settings import Settings
from ..units import J_PER_MJ, KMH_PER_MPS, RPM_PER_RAD_PER_S
from .simulator import TOL_NM, Command, Simulator, Strategy


def candidates(sim: Simulator, t: int, points: int = 25):
    """Every decision the power train allows in step t, the motor torque sampled at ``points``
    points per window: arrays of column, mode, motor torque, CO2 rate [g/s] and battery terminal
    power [W]."""
    return sim.windows.candidate_table(points).at(t)


def pack_of(sim: Simulator, view):
    """The battery as the present step meets it: ``view.battery`` (for an RC pack the pack over
    this step from its polarisation voltage, :meth:`Battery.over_step`), the vehicle's otherwise."""
    return sim.vehicle.battery if getattr(view, "battery", None) is None else view.battery


def transition_pulses(sim: Simulator, view, cols, modes):
    """What a start or a shift costs each candidate of ``view.step`` (``Settings.transitions``,
    :mod:`workbench.models.transitions`): the battery's extra energy of the change from the
    previous step's slot to the candidate's (TR.1-TR.4, :attr:`StepView.transition_battery_j`) and
    the SoC after the pack gave it (TR.5, the simulator's rule): (pulse [J] (k,) or None, SoC the
    step's current flows from: an array (k,), or ``view.soc`` itself where no candidate pays one)."""
    row = getattr(view, "transition_battery_j", None)
    if row is None or not np.any(row):
        return None, view.soc
    pulse = np.asarray(row, float)[slot_of(cols, modes)]
    if not pulse.any():
        return None, view.soc
    return pulse, sim.soc_after_transition(view.soc, pulse)


def feasible_candidates(sim: Simulator, view, points: int = 25):
    """:func:`candidates` of ``view.step`` with, for each, the battery current at the present SoC
    (eq. 2.10; an RC pack's eq. RC.3 at its present polarisation voltage), the SoC it leads to
    (eq. 2.8) and whether it keeps the battery's limits and the SoC window: (cols, modes, te,
    co2 [g/s], battery current [A], soc_next, ok). A candidate that starts the engine or shifts
    (physics transitions) takes its current, limits and next SoC from the SoC after the pack gave
    that pulse (:func:`transition_pulses`), as the simulator does."""
    cols, modes, te, co2, p_b = candidates(sim, view.step, points)
    _, soc_start = transition_pulses(sim, view, cols, modes)
    bat = pack_of(sim, view)
    i_b = bat.current_from_power_a(soc_start, p_b)
    soc_next = bat.soc_after(soc_start, np.nan_to_num(i_b), view.step_s)
    ok = battery_within_limits(bat, i_b, p_b, soc_start) & (soc_next >= view.soc_min) & (soc_next <= view.soc_max)
    return cols, modes, te, co2, i_b, soc_next, ok


def command(sim: Simulator, column: int, mode: int, motor_torque_nm: float) -> Command:
    G = sim.req.n_gears
    return Command(int(column) + 1 if column < G else 0, float(motor_torque_nm), bool(ENGINE_FUELLED[int(mode)]),
                   Mode(int(mode)))


class ECMS(Strategy):
    """Equivalent consumption minimisation: in every step the command with the least
    CO2 + s p(SoC) c_f E_batt, where E_batt = -U_i I dt is the chemical energy taken from the
    battery, c_f the engine fuel's CO2 per joule and s the equivalence factor. The usual penalty
    p(SoC) = 1 - ((SoC - SoC_target) / (window / 2))^3 makes charge dearer near the top of the
    window and cheaper near the bottom, so the SoC does not ride on its limits.

    With physics transitions (``Settings.transitions``) a candidate that starts the engine or
    shifts pays its pulse E_p (TR.1-TR.4, :func:`transition_pulses`): E_batt = E_p - U_i I dt, U_i
    and I at the SoC after the pulse (the pulse is drawn from U_i: its chemical energy is E_p).
    The price sees only this step: a start is paid when it happens, the stop that ends the run is
    free, and what the engine run saves later is not weighed against it.

    ``adaptive=True`` needs no cycle knowledge: a PI controller on the SoC error moves the
    factor, s = s0 + kp e + ki integral(e dt), e = SoC_target - SoC (A-ECMS)."""

    def __init__(self, s: float = 2.5, adaptive: bool = False, kp: float = 50.0, ki: float = 0.2, points: int = 25,
                 name: str | None = None, penalty_exponent: int = 3):
        self.s0, self.adaptive, self.kp, self.ki, self.points = s, adaptive, kp, ki, points
        self.exponent = penalty_exponent
        self.name = name or ("A-ECMS" if adaptive else f"ECMS (s = {s:.3f})")

    @classmethod
    def examples(cls, vehicle, cycle, settings):
        """For the contract suite: ECMS at a fixed factor, and adaptive ECMS."""
        return [cls(2.5, points=9), cls(adaptive=True, points=9)]

    def reset(self, sim):
        e = sim.vehicle.engine
        if e.co2_g_per_mj is None:
            raise InputError(e.name, "engine map header",
                             "ECMS needs the fuel's CO2 per energy: add '# co2_g_per_mj: <value>' to the CO2 map")
        self.c_f_g_per_j = e.co2_g_per_mj / J_PER_MJ
        self.integral = 0.0

    def control(self, view, sim):
        error = view.soc_target - view.soc
        s = self.s0
        if self.adaptive:
            self.integral += error * view.step_s
            s += self.kp * error + self.ki * self.integral
        return self.decide(view, sim, s, view.soc_target)

    def decide(self, view, sim, s: float, soc_target: float, soc_floor: float | None = None, keep=None,
               extra_cost_g=None) -> Command:
        """The command of least CO2 + s p(SoC) c_f E_batt, p(SoC) around ``soc_target``; with
        ``soc_floor`` only commands that keep the SoC above it where there are any (a reserve
        above the window's bottom, for the pulse of a shift or a start the next steps may need);
        with ``keep`` (a mask of the candidates' columns and modes, ``keep(cols, modes)``) only
        those where any of them is feasible (a learned policy's gear and engine flag); with
        ``extra_cost_g`` (``extra_cost_g(cols, modes)``, grams per candidate) that cost added (a
        learned policy's prior over the decisions)."""
        cols, modes, te, co2, p_b = candidates(sim, view.step, self.points)
        pulse, soc_start = transition_pulses(sim, view, cols, modes)
        pack = pack_of(sim, view)
        i_b = pack.current_from_power_a(soc_start, p_b)
        soc_next = pack.soc_after(soc_start, np.nan_to_num(i_b), view.step_s)
        ok = battery_within_limits(pack, i_b, p_b, soc_start) & (soc_next >= view.soc_min) & (soc_next <= view.soc_max)
        if soc_floor is not None and (ok & (soc_next >= soc_floor)).any():
            ok &= soc_next >= soc_floor
        if keep is not None:
            kept = ok & keep(cols, modes)
            self.kept = bool(kept.any())
            if self.kept:
                ok = kept
        bat = sim.vehicle.battery
        dt = view.step_s
        half = 0.5 * (view.soc_max - view.soc_min)
        if soc_target is not None:  # None: the price alone
            s *= 1.0 - ((view.soc - soc_target) / half) ** self.exponent
        e_batt = -bat.internal_power_w(soc_start, np.nan_to_num(i_b)) * dt
        if pulse is not None:  # a start's or a shift's pulse, drawn from U_i (TR.5)
            e_batt = e_batt + pulse
        j = co2 * dt + s * self.c_f_g_per_j * e_batt
        if extra_cost_g is not None:
            j = j + extra_cost_g(cols, modes)
        j = np.where(ok, j, np.inf)
        if not np.isfinite(j).any():
            aim = view.soc_target if soc_target is None else soc_target
            k = int(np.argmin(np.where(np.isfinite(i_b), np.abs(soc_next - aim), np.inf)))
        else:
            k = int(np.argmin(j))
        return command(sim, cols[k], modes[k], te[k])


def equivalence_factor_of_price(vehicle: Vehicle, price_g_per_soc: float, soc: float) -> float:
    """The ECMS factor whose price of battery energy equals a price of charge at a SoC: for a
    discharge, s c_f U_i dQ = price dSoC with dQ = Q dSoC, so s = price / (Q U_i(SoC) c_f) (a
    charge adds the coulombic efficiency; a starting guess needs no more). NaN without c_f."""
    bat, e = vehicle.battery, vehicle.engine
    if e.co2_g_per_mj is None:
        return float("nan")
    return float(price_g_per_soc / (float(bat.charge_per_soc_j(soc)) * e.co2_g_per_mj / J_PER_MJ))


def tune_ecms(vehicle: Vehicle, cycle: DriveCycle, settings: Settings | None = None, s_range=(1.0, 6.0),
              tolerance_soc: float = 5e-4, iterations: int = 24, points: int = 25, price_g_per_soc: float | None = None):
    """The equivalence factor that makes ECMS charge-sustaining on this cycle: a bracketed search
    on the final SoC, which rises with s (a larger s makes battery energy dearer). With a known
    price of charge (``price_g_per_soc``, the DP's marginal cost: its factor is usually within a
    few per cent) it starts there and steps out, 5 %, 10 %, 20 %, ..., until the final SoC changes
    sign; without one (or with one outside ``s_range``) it bisects ``s_range``. Once bracketed it
    takes regula-falsi steps (bisection where they would crawl along one end). It stops within
    ``tolerance_soc`` of the initial SoC, or where the bracket is narrower than 0.1 % of s (the
    final SoC jumps with s: a tolerance it steps over cannot be met). Returns (s, result) of the
    factor whose final SoC came closest."""
    sim = Simulator(vehicle, cycle, settings)
    target = sim.settings.initial_soc
    lo, hi = s_range
    f_lo = f_hi = None
    guess = None if price_g_per_soc is None else equivalence_factor_of_price(vehicle, price_g_per_soc, target)
    if guess is not None and not lo < guess < hi:  # NaN, or outside the range: bisect
        guess = None
    s = 0.5 * (lo + hi) if guess is None else guess
    step = 0.05
    best = None
    for _ in range(iterations):
        r = sim.run(ECMS(s, points=points), with_reference=False, enforce_window=False)
        err = r.soc[-1] - target
        if best is None or abs(err) < abs(best[1]):
            best = (s, err, r)
        if abs(err) <= tolerance_soc:
            break
        if err < 0:
            lo, f_lo = s, err
        else:
            hi, f_hi = s, err
        if hi - lo <= 1e-3 * hi:
            break
        if f_lo is not None and f_hi is not None:  # bracketed: regula falsi, kept off the ends
            s = lo - f_lo * (hi - lo) / (f_hi - f_lo)
            if not lo + 0.1 * (hi - lo) < s < hi - 0.1 * (hi - lo):
                s = 0.5 * (lo + hi)
        elif guess is not None:  # one side known: step out from the guess, twice as far each time
            s = min(max(s * (1 - step if err > 0 else 1 + step), lo + 1e-9), hi - 1e-9)
            step *= 2
        else:
            s = 0.5 * (lo + hi)
    return best[0], best[2]


PLUG_IN_PLANS = ("blended", "cd-cs", "grid-price")


class PlugInECMS(ECMS):
    """ECMS for a plug-in hybrid on a trip it starts with a full battery: the battery's energy
    priced at what the grid charges for it, and a SoC reference that says how to spend it.

    The factor s0 is the grid's: a joule taken from the cells costs the grid's CO2 of the
    electricity that puts it back, ``grid_co2_g_per_kwh`` over the coulombic and the charging
    efficiency (Battery.grid_energy_j), so s0 c_f = that price and s0 = price / c_f (0 where the
    grid's CO2 is not counted: electricity free, the engine's CO2 alone). Where the objective is
    money, the price is the electricity's in grams of fuel CO2 of the same cost
    (:func:`workbench.solvers.base.grid_price_g_per_soc`). Around it a PI controller
    on the SoC error follows the reference (as A-ECMS), with the usual penalty around the reference.

    - ``plan="blended"``: the reference falls linearly with the distance driven, from the initial
      SoC to ``soc_end`` at the trip's end (the trip's length is known in advance, as from a
      navigation system: the strategy declares the route ahead, ``sees_route_ahead``, and reads
      only its length).
    - ``plan="cd-cs"``: charge depleting, then charge sustaining: the engine only where the motor
      cannot drive alone or where the battery's limits demand it (s = 0: battery energy free)
      until the SoC comes down to ``soc_end``, then A-ECMS around ``soc_end``. It needs no
      knowledge of the trip.

    - ``plan="grid-price"``: no reference: s = s0 all along, the price at which the end of the
      trip values charge (with a free end and the grid counted, the costate of the DP's terminal
      value: ECMS at this price is what Pontryagin's principle makes optimal while no SoC limit
      binds). It spends the battery only where that beats the grid, and charges it from the
      engine where the grid is the dearer (a coal-heavy grid). It needs no knowledge of the trip.

    ``soc_end``: the SoC the battery is spent down to; default 0.02 above the window's bottom
    (half way from it to the initial SoC where that is less).
    ``kp`` is 200, not A-ECMS's 50: the sustaining phase sits close to the window's bottom, and
    with 50 the SoC falls 0.02 below ``soc_end`` after the depleting phase of WLTC 3b x 4 (onto
    the window's edge), with 200 0.013 (measured on the 10.6 kWh pack; the test of the sustaining
    band, within 0.03 of ``soc_end``, is tests/test_plugin_strategies.py on WLTC 3b)."""

    def __init__(self, plan: str = "blended", soc_end: float | None = None, kp: float = 200.0, ki: float = 0.2,
                 points: int = 25, name: str | None = None):
        if plan not in PLUG_IN_PLANS:
            raise InputError("PlugInECMS", "plan", f"{plan!r} is not a plan; choose one of {', '.join(PLUG_IN_PLANS)}")
        super().__init__(0.0, adaptive=True, kp=kp, ki=ki, points=points, name=name or f"plug-in ECMS ({plan})")
        self.plan, self.soc_end = plan, soc_end

    sees_route_ahead = True  # the blended plan reads the trip's length (nothing else of the route)

    @classmethod
    def examples(cls, vehicle, cycle, settings):
        """For the contract suite: every plan."""
        return [cls(plan, points=9) for plan in PLUG_IN_PLANS]

    def reset(self, sim):
        super().reset(sim)
        s, bat = sim.settings, sim.vehicle.battery
        # default: 0.02 above the window's bottom (half way to the initial SoC in a narrower window)
        end = s.soc_min + min(0.02, 0.5 * (s.initial_soc - s.soc_min)) if self.soc_end is None else self.soc_end
        if isinstance(end, bool) or not isinstance(end, (int, float)):
            raise InputError("PlugInECMS", "soc_end", f"{end!r} is not a number")
        if not (s.soc_min <= end <= s.initial_soc):  # NaN too
            raise InputError("PlugInECMS", "soc_end", f"{end:g} must lie between the window's bottom {s.soc_min:g} and the "
                             f"initial SoC {s.initial_soc:g}: the plan spends the battery from one to the other")
        self.end_soc = end
        self.s_grid = 0.0
        price = grid_price_g_per_soc(sim.vehicle, s)  # g per unit of SoC: the grid's CO2, or its cost in grams of fuel CO2
        if price is not None:  # over the J that unit of SoC stores in the cells
            self.s_grid = price * (s.initial_soc - s.soc_min) / bat.stored_energy_j(s.soc_min, s.initial_soc) / self.c_f_g_per_j
        self.trip_m = float(sim.cycle.distance_m) if self.plan == "blended" else None
        self.driven_m = 0.0
        self.sustaining = False

    def reference(self, view) -> float:
        """The SoC the plan aims at now."""
        if self.plan == "blended":
            share = min(self.driven_m / self.trip_m, 1.0) if self.trip_m > 0 else 1.0
            return view.soc_target - (view.soc_target - self.end_soc) * share
        return self.end_soc

    def control(self, view, sim):
        ref = self.reference(view)
        self.driven_m += view.speed_mps * view.step_s
        floor = view.soc_min + self.RESERVE_SOC
        if self.plan == "grid-price":
            return self.decide(view, sim, self.s_grid, None, floor)
        if self.plan == "cd-cs" and not self.sustaining:
            if view.soc > self.end_soc:  # depleting: battery energy free, the least fuel now
                return self.decide(view, sim, 0.0, ref, floor)
            self.sustaining = True
        error = ref - view.soc
        self.integral += error * view.step_s
        s = max(self.s_grid + self.kp * error + self.ki * self.integral, 0.0)
        return self.decide(view, sim, s, ref, floor)

    #: the SoC kept above the window's bottom where a command allows it: a shift's or a start's
    #: pulse (TR.5) drawn at the bottom would leave the window (11 kJ of a 5 -> 3 downshift is
    #: 0.0009 of the 3.5 kWh pack) and the engine could not be given the gear the road needs
    RESERVE_SOC = 0.005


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
        return within_limits(sim, view, self.intended(view, sim))

    def intended(self, view, sim):
        """The rules' command, before the battery's limits are looked at."""
        if view.standstill:
            return Command(0, 0.0, False)
        win, t = sim.windows, view.step
        G = len(view.required_torque_nm)
        ok = win.motor_turns[t, :G] & view.driveable
        w = view.speed_radps
        cand = [g for g in range(G) if ok[g] and w[g] * RPM_PER_RAD_PER_S >= self.upshift_rpm]
        g = max(cand) if cand else (int(np.nonzero(ok)[0][0]) if ok.any() else 0)  # none: a P3 or P4 brakes in neutral
        # the column of electric driving and braking: the gear's, or neutral for a P3 or P4 motor
        ev = G if sim.vehicle.motor_on_wheels else g
        ev_gear = 0 if ev == G else g + 1
        if win.allowed[t, ev, Mode.RECUPERATION]:
            return Command(ev_gear, float(win.motor_lo_nm[t, ev, Mode.RECUPERATION]), False)  # the most recuperation allowed
        if win.allowed[t, ev, Mode.FRICTION_BRAKING]:
            return Command(ev_gear, 0.0, False)
        if sim.vehicle.is_series:
            return self._series(view, sim)
        treq = view.required_torque_nm[g]
        p_req = treq * w[g]
        if (view.speed_mps * KMH_PER_MPS < self.ev_speed_kmh and p_req < self.ev_power_w and view.soc > self.soc_low
                and win.allowed[t, ev, Mode.ELECTRIC]):
            return Command(ev_gear, float(win.motor_lo_nm[t, ev, Mode.ELECTRIC]), False)
        # engine on: shift down until the engine can carry its share (the hybrid window of eq. 4.2 exists)
        while g > 0 and not win.allowed[t, g, Mode.HYBRID]:
            g -= 1
        if not win.allowed[t, g, Mode.HYBRID]:
            hybrid_gears = np.nonzero(win.allowed[t, :G, Mode.HYBRID])[0]
            if hybrid_gears.size == 0:  # no gear lets the engine run (a hard minimum speed at a launch): electric
                if sim.vehicle.motor_on_wheels:
                    return Command(0, float(win.motor_lo_nm[t, G, Mode.ELECTRIC]), False)
                electric = np.nonzero(win.allowed[t, :G, Mode.ELECTRIC])[0]
                ge = int(electric[-1]) if electric.size else g
                return Command(ge + 1, float(win.motor_lo_nm[t, ge, Mode.ELECTRIC]), False)
            g = int(hybrid_gears[-1])
        lo, hi = win.motor_lo_nm[t, g, Mode.HYBRID], win.motor_hi_nm[t, g, Mode.HYBRID]
        wm = max(win.motor_speed_radps[t, g], 1.0)
        te = 0.0
        if view.soc < view.soc_target:
            te = -self.charge_power_w / wm
        elif p_req > self.assist_power_w and view.soc > self.soc_low:
            te = (p_req - self.assist_power_w) / wm
        te = float(min(max(te, lo), hi))  # the window also keeps the engine within its full load
        return Command(g + 1, te, True)

    def _series(self, view, sim):
        """A series hybrid's traction step, a power follower: electric as above; otherwise the genset
        gives the motor's electrical power (plus ``charge_power_w`` into the pack while SoC is below
        the target; the pack giving what the motor draws beyond ``assist_power_w`` while SoC is above
        it), at the genset speed of the least CO2 among those that can give it (the most it can give
        where none can). The generator's torque for a pack power is eq. 2.6 inverted on each genset
        column's row, which holds the motor's current beside the generator's."""
        win, t = sim.windows, view.step
        G = win.n_gears
        p_req = float(win.required_torque_nm[t, G, Mode.ELECTRIC]) * float(win.wheel_speed_radps[t])
        if (view.speed_mps * KMH_PER_MPS < self.ev_speed_kmh and p_req < self.ev_power_w and view.soc > self.soc_low
                and win.allowed[t, G, Mode.ELECTRIC]):
            return Command(0, float(win.motor_lo_nm[t, G, Mode.ELECTRIC]), False)
        speeds = np.nonzero(win.allowed[t, :G, Mode.HYBRID])[0]
        if speeds.size == 0:
            return Command(0, float(win.motor_lo_nm[t, G, Mode.ELECTRIC]), False)
        steps, hybrid = np.full(speeds.size, t), np.full(speeds.size, int(Mode.HYBRID))
        lo, hi = win.motor_lo_nm[t, speeds, Mode.HYBRID], win.motor_hi_nm[t, speeds, Mode.HYBRID]
        motor_w = float(win.motor_rows.offset_a[t, speeds[0]]) * float(sim.vehicle.motor.u_meas_v)   # the motor's draw
        pack_w = 0.0                                                   # terminal power, positive charging
        if view.soc < view.soc_target:
            pack_w = self.charge_power_w
        elif motor_w > self.assist_power_w and view.soc > self.soc_low:
            pack_w = -(motor_w - self.assist_power_w)
        te = win.torque_for_battery_power_nm(steps, speeds, pack_w)   # NaN beyond the generator's limits
        gives = win.battery_power_w(steps, speeds, hybrid, lo) >= pack_w - 1e-6   # within the engine's full load too
        te = np.where(gives, np.clip(np.where(np.isnan(te), hi, te), lo, hi), lo)
        co2 = win.co2_rate_g_per_s(steps, speeds, hybrid, te)
        k = int(np.argmin(np.where(gives, co2, np.inf))) if gives.any() else int(np.argmin(lo * win.motor_speed_radps[t, speeds]))
        return Command(int(speeds[k]) + 1, float(te[k]), True, Mode.HYBRID)


def within_limits(sim: Simulator, view, cmd: Command, points: int = 25) -> Command:
    """The command if the power train and the battery can take it at this SoC; otherwise the
    decision of the step closest to it in battery power (then the least CO2) that they can take,
    so that a causal strategy stays inside the limits by construction. The window's SoC bounds
    count as limits too."""
    t = view.step
    bat = pack_of(sim, view)
    try:
        e = sim.evaluate(t, cmd, view.soc)
        if view.soc_min <= e["soc_next"] <= view.soc_max or not view.soc_min <= view.soc <= view.soc_max:
            return cmd
        wanted_power = e["battery_power_w"]
    except InfeasibleError:
        try:
            c, m = sim.decode(t, cmd)
            wanted_power = float(sim.windows.battery_power_w(t, c, m, cmd.motor_torque_nm))
        except InfeasibleError:
            wanted_power = 0.0
    cols, modes, te, co2, p_b = candidates(sim, t, points)
    _, soc_start = transition_pulses(sim, view, cols, modes)  # each from the SoC after its start's or shift's pulse
    i_b = bat.current_from_power_a(soc_start, p_b)
    soc_next = bat.soc_after(soc_start, np.nan_to_num(i_b), view.step_s)
    ok = battery_within_limits(bat, i_b, p_b, soc_start) & (soc_next >= view.soc_min) & (soc_next <= view.soc_max)
    if not ok.any():
        ok = battery_within_limits(bat, i_b, p_b, soc_start)  # the window cannot be kept: at least the pack's limits
    if not ok.any():
        return cmd  # nothing is possible: the simulator says why
    score = np.where(ok, np.abs(p_b - wanted_power), np.inf)
    best = np.flatnonzero(score <= score.min() + 1e-6)
    k = int(best[np.argmin(co2[best])])
    return command(sim, cols[k], modes[k], te[k])


class Recorded(Strategy):
    """A recorded control trajectory: gear, motor torque and (optionally) engine on per step."""

    def __init__(self, gear, motor_torque_nm, engine_on=None, name="recorded", mode=None):
        self.gear = np.asarray(gear, int)
        self.te = np.asarray(motor_torque_nm, float)
        self.on = None if engine_on is None else np.asarray(engine_on, bool)
        self.mode = None if mode is None else np.asarray(mode, int)
        self.name = name

    @classmethod
    def examples(cls, vehicle, cycle, settings):
        """For the contract suite: the rule-based strategy's drive of ``cycle``, recorded (gear,
        motor torque, engine on and mode of every step)."""
        from .simulator import simulate

        r = simulate(vehicle, cycle, RuleBased(), settings, with_reference=False)
        return [cls(r.gear, r.motor_torque_nm, r.engine_on, name="recorded (rule-based)", mode=r.mode)]

    @classmethod
    def from_csv(cls, path) -> "Recorded":
        """Columns ``gear``, ``motor_torque_nm`` and optionally ``engine_on`` (0/1 or true/false)
        and ``control_mode`` (a mode name as in a result's CSV: ``hybrid``, ``recuperation``, ...;
        without it a motor torque of 0 means the motor is not energised), one row per step of the
        simulation's time grid (``time_s`` is checked if present)."""
        import pandas as pd
        from pathlib import Path

        if not Path(path).is_file():
            raise InputError(path, "file", "does not exist")
        try:
            df = pd.read_csv(path)
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
            raise InputError(path, "CSV", str(e).splitlines()[0] if str(e) else "unreadable") from None
        for c in ("gear", "motor_torque_nm"):
            if c not in df.columns:
                raise InputError(path, "header", f"missing column '{c}'; found {list(df.columns)}")
        for c in ("gear", "motor_torque_nm"):
            numeric = pd.to_numeric(df[c], errors="coerce")
            bad = numeric.isna() | ~np.isfinite(numeric.fillna(0.0))
            if bad.any():
                k = int(np.nonzero(bad.to_numpy())[0][0])
                raise InputError(path, f"line {k + 2}, column '{c}'", f"{df[c].iloc[k]!r} is not a finite number")
            if c == "gear" and (numeric != numeric.round()).any():
                k = int(np.nonzero((numeric != numeric.round()).to_numpy())[0][0])
                raise InputError(path, f"line {k + 2}, column 'gear'", f"{df[c].iloc[k]} is not a whole gear")
            df[c] = numeric
        on = None
        if "engine_on" in df.columns:
            words = df["engine_on"].map(lambda x: str(x).strip().lower())
            odd = ~words.isin(["1", "0", "true", "false", "yes", "no", "1.0", "0.0"])
            if odd.any():
                k = int(np.nonzero(odd.to_numpy())[0][0])
                raise InputError(path, f"line {k + 2}, column 'engine_on'", f"{df['engine_on'].iloc[k]!r} is not 0/1 or true/false")
            on = words.isin(["1", "true", "yes", "1.0"]).to_numpy()
        mode = None
        if "control_mode" in df.columns:
            names = {m.name.lower(): int(m) for m in Mode}
            unknown = sorted(set(map(str, df["control_mode"])) - set(names))
            if unknown:
                raise InputError(path, "column 'control_mode'", f"unknown mode(s) {unknown}; the modes are {sorted(names)}")
            mode = df["control_mode"].map(lambda x: names[str(x)]).to_numpy()
        r = cls(df["gear"].to_numpy(), df["motor_torque_nm"].to_numpy(), on, name=f"recorded ({path})", mode=mode)
        r.time_s = df["time_s"].to_numpy() if "time_s" in df.columns else None
        return r

    def reset(self, sim):
        n = sim.req.n_steps
        if len(self.gear) != n:
            raise InputError(self.name, "rows", f"{len(self.gear)} rows for {n} steps of {sim.req.step_s:g} s")
        bad = np.nonzero((self.gear < 0) | (self.gear > sim.req.n_gears))[0]
        if bad.size:
            raise InputError(self.name, f"row {int(bad[0])}", f"gear {int(self.gear[bad[0]])} is not in 0..{sim.req.n_gears} "
                             f"(0: neutral at standstill)")
        if not np.all(np.isfinite(self.te)):
            raise InputError(self.name, f"row {int(np.nonzero(~np.isfinite(self.te))[0][0])}", "motor torque is not finite")
        ts = getattr(self, "time_s", None)
        if ts is not None and not np.allclose(ts, sim.req.time_s, atol=1e-6):
            k = int(np.argmax(~np.isclose(ts, sim.req.time_s, atol=1e-6)))
            raise InputError(self.name, f"row {k}", f"time {ts[k]:g} s, the simulation's step is at {sim.req.time_s[k]:g} s")

    def control(self, view, sim):
        t = view.step
        te = float(self.te[t])
        if self.on is not None:
            on = bool(self.on[t])
        elif view.standstill:  # charging at standstill needs the engine
            on = te < 0
        else:  # the engine runs where the motor alone (the engine decoupled) does not give the required torque
            g = int(self.gear[t])
            c = g - 1 if 1 <= g <= sim.req.n_gears else sim.req.n_gears   # gear 0 while moving: a P3 or P4 in neutral
            need = sim.windows.required_torque_nm[t, c, Mode.ELECTRIC]
            on = float(engine_torque_from_split_nm(*sim.windows.coupling_gain[t, c], float(need), te)) > TOL_NM  # eq. 4.2
        return Command(int(self.gear[t]), te, on, None if self.mode is None else Mode(int(self.mode[t])))


