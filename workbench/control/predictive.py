"""A causal controller with a preview of the road ahead: receding-horizon dynamic programming.

At each re-planning instant (every ``replan_every_s``; by default a fifth of the horizon, and
never more often than once a second) the controller solves the DP (the default mixed method) over the
``horizon_s`` ahead of it, on what it *predicts* of the road, with a terminal cost on the SoC at
the horizon's end: the charge left there is priced at ``price_g_per_soc`` grams of CO2 per unit
of SoC, V_H(SoC) = price (SoC_target - SoC). This gives the cost-to-go V_{t+1}(SoC) of every step
of the plan. In every step it then applies, on the *true* step it is driving (which its sensors
know), the decision with the least

    CO2_t(decision) dt + V_{t+1}(SoC after the decision),

among the decisions the power train allows there (the candidates ECMS uses, within the battery's
limits and the SoC window). So it is causal: only the preview is knowledge of the future.

* A horizon of 0 is ECMS with a constant price of charge (V is linear in SoC).
* A horizon that reaches the cycle's end uses the cycle's own end condition (charge-sustaining)
  instead of the price; with a perfect preview it is the global DP, applied step by step.
* The price: by default the marginal cost of charge of the global DP on the same cycle (the
  slope of the optimum over final SoC, the number the SoC correction of every comparison uses);
  a number, or another cycle's DP (``price_from="WLTC_3b"``) for a controller that does not know
  the cycle it drives. A plug-in's charge-depleting problem (the grid's electricity counted:
  ``grid_co2_g_per_kwh`` or the prices) defaults to the grid's price of putting a unit of SoC back,
  over the window below the initial SoC: the free end's co-state while the window's bottom does
  not bind (on a trip that outlasts the pack the charge is worth more: give the trip's price,
  ``benchmarks/bench_plugin_predictive.py``).

Previews (``preview=``): "perfect" (the cycle ahead as it will be driven: the upper bound of
what preview is worth), "smoothed" (route data only: the speeds ahead averaged over
``smoothing_s``, as a prediction from speed limits and traffic would be; the grade exact), and
"noisy" (the speeds ahead with a seeded error that wanders with the look-ahead time, a random
walk: ``noise_mps`` standard deviation at 10 s ahead, growing with the square root of the
look-ahead, none on the present; zero noise equals the perfect preview).

A predicted road the vehicle cannot drive (a noisy speed jump beyond what the power train can
accelerate) ends the plan before that step: the plan reaches the last step it can drive and
prices the charge there. Where no SoC the step can reach has a finite plan (the next predicted
step cannot be driven, or the window cannot be kept), the step is decided on the price alone and
the next step plans again; a plan to the cycle's end that cannot meet its end condition steers
closest to the target. ``plans`` counts the backward recursions, ``cut_plans`` the plans so
shortened, ``dead_plans`` the re-planning instants left without a finite plan.

An RC battery (``[battery] model = "rc"``) has a second state, its polarisation voltage U_1,
which the DP does not hold: the plans (and the default price) are solved on its steady-state
reduction, the Rint pack with R_0 + R_1 (:meth:`Vehicle.with_steady_state_battery`), while the
drive runs the RC pack: every step's candidates take the current, SoC and limits of the pack over
that step (:meth:`Battery.over_step`), and the plan's cost-to-go is read at the SoC they reach.

Engine starts and gear shifts (``Settings.transitions = "physics"``, the default;
:mod:`workbench.models.transitions`): the simulation pays each one's pulse from the battery at the
start of its step, and the controller prices it there: every candidate's SoC after the step (and
so V_{t+1} at it) is reached from the SoC after the pulse of the change from the previous step's
slot to the candidate's (TR.5). With a deterministic preview the plans hold the slot of the step
before as a state too (``plan_with_slots``, the default): the mixed method's recursion on (slot,
SoC level) over the horizon (``kernels.mixed_backward_slots`` on the stage tables by slot, computed
once; the whole cycle's by ``MixedSolver.backward_with_slots``), one cost-to-go per slot, and each
candidate is priced against its slot's from the SoC after its pulse: the whole cycle known is the
global DP with its starts and shifts, applied step by step. The stage tables by slot cost
2 (n_gears + 1) times the memory, a plan about 4 times the time. A noisy preview (a new road for
every plan), or ``plan_with_slots=False``, plans without the slot (``MixedSolver.backward``): those
plans ignore the pulses, their cost-to-go does not know that a start made now saves the next one
nor that the stop after a short run wastes it, and only the step being decided pays (NEDC, 20 s:
86.76 g/km and 161 starts against 81.42 and 33 with the slot; the SoC drifts to the window's floor
and chatters there). The default price of charge is the global DP's (with its transitions as the
settings say).

A horizon in metres is placed on the samples by the predicted speeds of a deterministic preview;
under the noisy preview by the route's speeds without the noise (the error is on the speeds the
plan optimises over, not on where it ends).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import time

import numpy as np

from ..errors import InputError
from ..models.cycle import DriveCycle
from ..solvers import solver
from ..solvers.base import end_window, grid_price_g_per_soc
from ..solvers.optimize import load_cycle, prepare
from ..solvers.values import EndWindow, PriceLine
from .simulator import Strategy
from ..models import battery_model as bm
from ..models.transitions import slot_of
from .strategies import candidates, command, feasible_candidates, pack_of, transition_pulses

#: the method whose backward pass over a window of steps, with a terminal value, plans ahead
PLANNING_METHOD = "mixed"

PREVIEWS = ("perfect", "smoothed", "noisy")
MIN_POINTS, MAX_POINTS = 2, 1000   # motor torques per window: both ends at least; 1000 is 0.1 % of a window
CANDIDATE_BYTES = 48               # peak memory of building the candidate table per window and point (NEDC: 32-56 B)
MAX_PRICE_G_PER_KWH = 10_000.0     # a price of charge beyond this per kWh of battery is a unit slip (mg, or per kWh)
#: the default re-planning interval as a share of the horizon: every decision is taken with at
#: least 80 % of the horizon ahead of it. Measured against re-planning every twentieth of the
#: horizon, once a second at most (NREL2VAIL, perfect preview, 1056 g per unit SoC, g/km): 20 s 117.910
#: -> 117.918, 60 s 117.682 -> 117.687, 120 s 117.440 -> 117.442, 300 s 117.078 -> 117.090; NEDC
#: 20 s 80.804 -> 80.824. That is at most a tenth of the gap between neighbouring horizons, and
#: the backward stages per decision fall from 20 (or H where that is every second) to 5
REPLAN_SHARE = 0.2


class Predictive(Strategy):
    """See the module's documentation. The horizon is ``horizon_s`` seconds (default 20 s) or
    ``horizon_m`` metres of road ahead (as a navigation system gives it: the plan then reaches
    the sample where the predicted speeds have covered that distance, so a plan made before a
    stop looks past it); not both.

    Parameters
    ----------
    horizon_s, horizon_m : float, optional
        The look-ahead [s] or [m], finite and >= 0 (0: no preview; beyond the cycle's end: the whole cycle).
    replan_every_s : float, optional
        Re-planning interval [s], > 0 (default: a fifth of the horizon, at least 1 s).
    preview : {'perfect', 'smoothed', 'noisy'}
    price_g_per_soc : float, optional
        The price of the charge left at the horizon [g CO2 per unit of SoC], finite and > 0, at most
        MAX_PRICE_G_PER_KWH per kWh of the battery (default: the DP's marginal cost on the cycle,
        or on ``price_from``; where the grid's electricity is counted, the grid's price of a unit
        of SoC over the window below the initial SoC).
    smoothing_s : float
        The smoothed preview's averaging window [s], 0 to the cycle's duration.
    noise_mps : float
        The noisy preview's error at 10 s ahead [m/s], >= 0.
    seed : int
        The noisy preview's random seed, a whole number >= 0.
    points : int
        Motor torques tried per torque window, MIN_POINTS-MAX_POINTS; its candidate table must fit
        the solvers' table memory limit (WORKBENCH_MEMORY_LIMIT_GIB).
    plan_with_slots : bool
        With physics transitions and a deterministic preview: plan with the slot of the step before
        as a state (default), or without it (the plans then ignore the pulses the drive pays).

    Raises
    ------
    InputError
        An argument out of its range (when built), or beyond what the cycle and the vehicle bound
        (when the drive starts, before any work).
    """

    sees_route_ahead = True  # its preview is its prediction of the route (sim.cycle); it decides on the present step

    @classmethod
    def examples(cls, vehicle, cycle, settings):
        """For the contract suite: a short horizon at a fixed price, the perfect and the smoothed preview."""
        return [cls(horizon_s=2.0, price_g_per_soc=1000.0, points=9),
                cls(horizon_s=2.0, price_g_per_soc=1000.0, points=9, preview="smoothed", smoothing_s=1.0)]

    def __init__(self, horizon_s: float | None = None, replan_every_s: float | None = None, preview: str = "perfect",
                 price_g_per_soc: float | None = None, price_from: str | DriveCycle | None = None,
                 smoothing_s: float = 20.0, noise_mps: float = 1.0, seed: int = 0, points: int = 41,
                 name: str | None = None, horizon_m: float | None = None, plan_with_slots: bool = True):
        if preview not in PREVIEWS:
            raise InputError("Predictive", "preview", f"{preview!r} is not one of {PREVIEWS}")
        if horizon_s is not None and horizon_m is not None:
            raise InputError("Predictive", "horizon_m", "give the horizon in seconds (horizon_s) or in metres (horizon_m), "
                             "not both")
        self.horizon_m = None if horizon_m is None else _non_negative("horizon_m", horizon_m)
        horizon_s = 20.0 if horizon_s is None and horizon_m is None else horizon_s
        self.horizon_s = None if horizon_s is None else _non_negative("horizon_s", horizon_s)
        self.replan_given = replan_every_s is not None
        if replan_every_s is None:  # a fifth of the horizon (REPLAN_SHARE), and not more often than every second
            replan_every_s = 1.0 if horizon_s is None else max(1.0, min(self.horizon_s, 1e6) * REPLAN_SHARE)
        for key, value in (("replan_every_s", replan_every_s), ("smoothing_s", smoothing_s), ("noise_mps", noise_mps)):
            _non_negative(key, value)
        if replan_every_s <= 0:
            raise InputError("Predictive", "replan_every_s", f"{replan_every_s!r} must be positive")
        if price_g_per_soc is not None:
            if isinstance(price_g_per_soc, bool) or not isinstance(price_g_per_soc, numbers.Real) \
                    or not (math.isfinite(price_g_per_soc) and price_g_per_soc > 0):
                raise InputError("Predictive", "price_g_per_soc", f"{price_g_per_soc!r} is not a finite number > 0 (g CO2 "
                                 "per unit of SoC; the DP's marginal cost of charge of the shipped hybrid is 300-3000); "
                                 "a price of 0 or less makes charge worthless and drains the battery")
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
            raise InputError("Predictive", "seed", f"{seed!r} is not a whole number >= 0 (the noisy preview's random seed)")
        if isinstance(points, bool) or not isinstance(points, numbers.Integral) or not MIN_POINTS <= points <= MAX_POINTS:
            raise InputError("Predictive", "points", f"{points!r} is not a whole number in {MIN_POINTS}-{MAX_POINTS} (motor "
                             "torques tried in each torque window; fewer than 2 leave only one end of every window)")
        self.plan_with_slots = bool(plan_with_slots)
        self.replan_every_s, self.preview = float(replan_every_s), preview
        self.price_given, self.price_from = (None if price_g_per_soc is None else float(price_g_per_soc)), price_from
        self.smoothing_s, self.noise_mps, self.seed, self.points = float(smoothing_s), float(noise_mps), int(seed), int(points)
        ahead = f"{horizon_s:g} s" if horizon_m is None else f"{horizon_m:g} m"
        self.name = name or f"predictive ({ahead}, {preview})"
        self.plans = 0
        self.planning_s = 0.0      # all planning, the shared stage tables included
        self.longest_plan_s = 0.0  # the longest single plan after the first: the latency at a re-planning instant
        self.cut_plans = self.dead_plans = 0

    # --------------------------------------------------------------------------------------
    def reset(self, sim):
        self.sim = sim
        req = sim.req
        self.dt, self.n = req.step_s, req.n_steps
        self.R = max(1, int(round(self.replan_every_s / self.dt)))
        # the cycle's end condition, as the solvers read it: sustain (the initial SoC, at least),
        # free, a target (at least) or a window (lo, hi)
        final = sim.settings.final_soc
        self.final_soc = sim.settings.initial_soc if final == "sustain" else final
        lo, self.end_hi = end_window(sim.settings)
        self.end_lo = -np.inf if lo is None else lo
        self.target = sim.settings.initial_soc if not np.isfinite(self.end_lo) else min(
            max(sim.settings.initial_soc, self.end_lo), self.end_hi)  # where the horizon's terminal cost points
        self._check_sizes(sim)
        self.price = self._price(sim)
        self.battery = sim.vehicle.battery.model
        # what the plans are solved on: the DP holds one state (the SoC), so an RC pack is planned as
        # its steady-state Rint reduction (R_0 + R_1, Vehicle.with_steady_state_battery); the drive
        # itself runs the RC pack (each step's candidates through the pack over that step)
        self.plan_vehicle = sim.vehicle.with_steady_state_battery()
        self.plan_battery = None if self.plan_vehicle is sim.vehicle else self.plan_vehicle.battery
        base = sim.cycle
        if not (base.is_regular and abs(base.step_s - self.dt) < 1e-12):
            base = base.resample(self.dt)
        self.samples = base  # sample k is the start of step k
        if self.preview == "smoothed":
            w = max(1, int(round(self.smoothing_s / self.dt)))
            kernel = np.ones(w) / w
            v = np.convolve(np.pad(base.speed_mps, (w // 2, w - 1 - w // 2), mode="edge"), kernel, mode="valid")
            self.predicted_speed = np.where(base.speed_mps > 0, np.maximum(v, 0.0), 0.0)  # stops stay stops
        else:
            self.predicted_speed = base.speed_mps
        if self.horizon_m is None:
            self.H = int(round(self.horizon_s / self.dt))
        else:  # the distance the predicted speeds cover by each sample (the steps' mean speeds, as the model drives them)
            v = self.predicted_speed
            self.predicted_m = np.concatenate([[0.0], np.cumsum(0.5 * (v[:-1] + v[1:]) * self.dt)])
            self.H = 0 if self.horizon_m == 0 else self.n
        self.plan, self.plan_t, self.plan_end = None, -1, -1
        self.plans, self.planning_s, self.longest_plan_s = 0, 0.0, 0.0
        self.reach_lead = 1 + self._pulse_steps(sim)
        self.cut_plans = self.dead_plans = 0
        # a deterministic preview (perfect, smoothed, or noisy without noise) predicts the same road
        # for every plan: its stage costs are computed once for the whole predicted cycle and every
        # plan slices them (the same numbers a plan's own problem would give), so a plan costs only
        # its backward recursion
        self.problem = self.tables = None
        self.slot_plans, self.slot_tables, self.slot_whole = None, None, False
        if self.H > 0 and (self.preview != "noisy" or self.noise_mps == 0):
            t0 = time.perf_counter()
            self.problem = prepare(self.plan_vehicle, self._predicted_part(0, self.n), self._plan_settings(), check=False)
            if self.problem.settings.transitions == "physics" and self._horizon_end(1) >= self.n:
                self._plan_whole_cycle_with_slots()  # one plan from the first step to the end, the slot a state
            elif self.problem.settings.transitions == "physics" and self.plan_with_slots:
                self.slot_tables = solver(PLANNING_METHOD)().tables(self.problem, slots=self.problem.transitions.n_slots)
                self.tables = self.slot_tables
                self.undriveable = self.slot_tables.undriveable_steps()
            else:
                self.tables = solver(PLANNING_METHOD)().tables(self.problem)
                self.undriveable = self.tables.undriveable_steps()
            self.planning_s += time.perf_counter() - t0

    def _plan_whole_cycle_with_slots(self):
        """A deterministic preview of the whole cycle with physics transitions: the mixed method's
        backward pass with the slot of the step before as a state (``MixedSolver.backward_with_slots``,
        the DP's own), once: V_{t+1}(s, SoC) for every slot s of step t, one cost-to-go per slot
        (``slot_plans[s]``). A candidate of slot s is then priced against ``slot_plans[s]`` from
        the SoC after its pulse: the DP's forward pass, step by step."""
        values, boundary, slots, tb, evaluated = solver(PLANNING_METHOD)().backward_with_slots(self.problem)
        self.slot_plans = solver(PLANNING_METHOD).plans_of_slots(values, boundary, slots.boundary_value, self.problem, tb,
                                                                  evaluated)
        self.slot_whole, self.plan_t, self.plan_end = True, -1, self.n  # row t + 1 of each is V_{t+1}
        self.plans += 1

    def _plan_with_slots(self, problem, tables, start: int, end: int, terminal, soc: float):
        """A windowed plan with the slot of the step before as a state (``MixedSolver.plan_with_slots``):
        one CostToGo per slot s of step start - 1, row j = V_{start+j}."""
        return solver(PLANNING_METHOD)().plan_with_slots(problem, tables, start, end, terminal, soc, self.reach_lead - 1)

    def _pulse_steps(self, sim) -> int:
        """How many steps of the pack's fastest SoC change (eq. 2.8) the largest start's or shift's
        pulse of the drive can move the SoC (TR.5: E / (U_i Q), at the least U_i; 0 for free
        transitions): a plan's band of levels (``reachable_from``) is widened by as many steps, so
        that every SoC a candidate reaches after its pulse has a cost-to-go. Only the changes between
        slots the windows allow in consecutive steps count."""
        from ..models.battery_model import most_soc_rate_per_s
        from ..models.powertrain import ENGINE_FUELLED

        if sim.settings.transitions == "free":
            return 0
        allowed = np.asarray(sim.windows.allowed)  # in reset: a preview reads the whole route
        battery_j = np.asarray(sim.transition_battery_j if hasattr(sim, "transition_battery_j")
                               else sim.transitions.battery_j)  # (n, S, S): the causal view's, or the simulator's own
        n, n_cols, n_modes = allowed.shape
        slot_allowed = np.zeros((n, 2 * n_cols), bool)
        for m in range(n_modes):
            slot_allowed[:, 2 * np.arange(n_cols) + int(ENGINE_FUELLED[m])] |= allowed[:, :, m]
        before = np.concatenate([np.zeros((1, 2 * n_cols), bool), slot_allowed[:-1]])
        before[0, 2 * (n_cols - 1)] = True  # the trip starts in neutral, the engine at rest
        pulse_j = np.abs(np.where(before[:, :, None] & slot_allowed[:, None, :], battery_j, 0.0)).max()
        from ..models.battery_model import battery_at, soc_after_pulse

        model = sim.vehicle.battery.model  # the largest SoC step of that pulse over the table (TR.5)
        pulse_soc = max(abs(float(soc_after_pulse(battery_at(model, float(s)), model, 0.0, float(pulse_j))))
                        for s in model.soc)
        bat = sim.vehicle.battery
        per_step = float(most_soc_rate_per_s(bat.model)) * self.dt
        return int(np.ceil(pulse_soc / per_step)) if per_step > 0 and np.isfinite(pulse_soc) else 0

    def _check_sizes(self, sim) -> None:
        """What only the cycle and the vehicle bound, refused before any work: the smoothing window
        within the cycle, the candidate table within the memory limit of the solvers' tables, a
        given price of charge of a plausible size for the battery."""
        from ..solvers.base import MEMORY_LIMIT_ENV, table_memory_limit_bytes

        duration_s = sim.cycle.duration_s
        if self.preview == "smoothed" and self.smoothing_s > duration_s:
            raise InputError("Predictive", "smoothing_s", f"{self.smoothing_s:g} s is longer than the cycle {sim.cycle.name} "
                             f"({duration_s:g} s): the speeds ahead are averaged over 0-{duration_s:g} s")
        rows = int(np.count_nonzero(sim.windows.allowed))  # (step, gear, mode) windows, each sampled at `points` torques
        nbytes = rows * self.points * CANDIDATE_BYTES
        if nbytes > table_memory_limit_bytes():
            raise InputError("Predictive", "points", f"{self.points}: the candidate table of {sim.cycle.name} would take "
                             f"{nbytes / 2**30:.3g} GiB ({rows:,} torque windows x {self.points} torques); use fewer points "
                             f"(the limit is {table_memory_limit_bytes() / 2**30:.3g} GiB; {MEMORY_LIMIT_ENV} lifts it)")
        energy_kwh = sim.vehicle.battery.energy_kwh
        if self.price_given is not None and self.price_given > MAX_PRICE_G_PER_KWH * energy_kwh:
            raise InputError("Predictive", "price_g_per_soc", f"{self.price_given:g} g per unit of SoC is "
                             f"{self.price_given / energy_kwh:,.0f} g CO2 per kWh of this {energy_kwh:.2f} kWh battery; at "
                             f"most {MAX_PRICE_G_PER_KWH:,.0f} g/kWh (charge made by the engine at 2-3 % efficiency), "
                             f"{MAX_PRICE_G_PER_KWH * energy_kwh:,.0f} g per unit of SoC here")

    def _plan_settings(self):
        return dataclasses.replace(self.sim.settings, soc_initial=None, final_soc=self.final_soc, method=PLANNING_METHOD,
                                   error_estimate=False)

    def _price(self, sim) -> float:
        if self.price_given is not None:
            return float(self.price_given)
        grid = grid_price_g_per_soc(sim.vehicle, sim.settings)
        if self.price_from is None and grid is not None:
            # a plug-in's charge-depleting trip: the charge is worth what the grid's electricity that
            # puts it back costs; the charge-sustaining DP's marginal cost would keep the pack full
            # (+16 % on WLTC 3b's first 1022 s, tests/test_plugin_predictive.py)
            return grid
        from .compare import soc_correction_factor

        cycle = sim.cycle if self.price_from is None else load_cycle(self.price_from)
        price = float(soc_correction_factor(sim.vehicle, cycle, sim.settings))  # an RC pack: on its reduction
        if not (math.isfinite(price) and price > 0):
            raise InputError("Predictive", "price", f"the DP's marginal cost of charge on {cycle.name} is {price:g} g per unit "
                             "of SoC, no price for the charge left at the horizon: give price_g_per_soc")
        return price

    def _predicted_part(self, start: int, end: int) -> DriveCycle:
        """What the controller believes of samples start..end (steps start..end-1)."""
        s = self.samples
        v = self.predicted_speed[start:end + 1].copy()
        if self.preview == "noisy" and self.noise_mps > 0:
            rng = np.random.default_rng((self.seed, start))
            # a random walk over the look-ahead: std noise_mps at 10 s, sqrt(look-ahead) growth, 0 now
            steps = self.noise_mps * np.sqrt(self.dt / 10.0) * rng.standard_normal(len(v) - 1)
            v = v + np.concatenate([[0.0], np.cumsum(steps)])
            v = np.where(s.speed_mps[start:end + 1] > 0, np.maximum(v, 0.0), 0.0)
        gear = None if s.gear is None else s.gear[start:end + 1]  # a prescribed schedule is known ahead too
        return DriveCycle(s.time_s[start:end + 1] - s.time_s[start], v, s.grade_m_per_m[start:end + 1],
                          name=f"{s.name} ahead of {s.time_s[start]:g} s", gear=gear)

    def _horizon_end(self, start: int) -> int:
        """The sample the plan from sample ``start`` reaches."""
        if self.horizon_m is None:
            return min(self.n, start + self.H)
        d = self.predicted_m
        return min(self.n, max(start + 1, int(np.searchsorted(d, d[start] + self.horizon_m - 1e-9))))

    def _due(self, t: int) -> bool:
        """Whether step t re-plans: every R steps (time), or once the predicted road has moved a
        fifth of the distance horizon on (and at least R steps on), or where the plan ends."""
        if self.plan_t < 0 or t + 1 > self.plan_end:
            return True
        if t - self.plan_t < self.R:
            return False
        if self.horizon_m is None or self.replan_given:
            return True
        return self.predicted_m[t] - self.predicted_m[self.plan_t] >= REPLAN_SHARE * self.horizon_m

    def _replan(self, t: int, soc: float):
        start = t + 1
        end = self._horizon_end(start)
        self.plan, self.plan_t, self.plan_end = None, t, end
        if end <= start:
            return
        t0 = time.perf_counter()
        to_end = end == self.n
        if self.tables is not None:
            problem, tables, offset = self.problem, self.tables, 0
            undriveable = self.undriveable
        else:
            settings = dataclasses.replace(self._plan_settings(), final_soc=self.final_soc if to_end else "free")
            problem, offset = prepare(self.plan_vehicle, self._predicted_part(start, end), settings, check=False), start
            tables = solver(PLANNING_METHOD)().tables(problem)
            undriveable = np.concatenate([np.zeros(start, bool), tables.undriveable_steps()])
        dead = np.flatnonzero(undriveable[start:end])
        if dead.size:  # the prediction cannot be driven from this step on: plan up to it, price the charge there
            self.cut_plans += 1
            end, to_end = start + int(dead[0]), False
            self.plan_end = end
            if end <= start:  # not even the next step: the price decides it
                self.dead_plans += 1
                self.planning_s += time.perf_counter() - t0
                return
        window = dict(tables=tables, start=start - offset, end=end - offset)
        terminal = None if to_end else self.price * (self.target - problem.soc_grid)
        # V_{t+1+j} is asked only at SoCs that j + 1 steps can reach from this one, and the largest
        # pulse of a start or a shift (reach_lead; the kernels are single-threaded: nothing to switch
        # off for a short horizon)
        if self.slot_tables is not None and problem is self.problem:  # the slot of the step before a state too
            self.slot_plans = self._plan_with_slots(problem, tables, start, end, terminal, soc)
            self.plan = self.slot_plans[0]  # where the plan ends and whether it lives; V by the candidate's slot
            finite = any(np.isfinite(p.values[0]).any() for p in self.slot_plans)
        else:
            self.slot_plans = None
            self.plan = solver(PLANNING_METHOD)().backward(problem, terminal_value_g=terminal,
                                                           reachable_from=(soc, self.reach_lead), **window)
            finite = np.isfinite(self.plan.values[0]).any()
        if not finite:  # no SoC of the plan's start can follow the prediction
            self.dead_plans += 1
            if not to_end:  # the price decides this step, and the next step plans again
                self.plan, self.plan_end, self.slot_plans = None, start, None
            # to the cycle's end: the inf plan stays, and the step goes closest to the target (_decide)
        took = time.perf_counter() - t0
        self.plans += 1
        self.planning_s += took
        if self.plans > 1:  # the first plan also loads the compiled kernels, which a controller does before it drives
            self.longest_plan_s = max(self.longest_plan_s, took)

    def _value(self, t: int, slot: int | None = None):
        """V_{t+1} (workbench.solvers.values: a plan's cost-to-go, the cycle's end window on the
        last step, else the price line) and its row for step t; with the whole cycle's plans per
        slot (:meth:`_plan_whole_cycle_with_slots`), that of a candidate of ``slot``."""
        if self.slot_plans is not None and slot is not None and t + 1 < self.n and t + 1 < self.plan_end + 1:
            return self.slot_plans[int(slot)], t - self.plan_t
        if self.plan is not None and t + 1 < self.plan_end + 1:
            return self.plan, t - self.plan_t
        if t + 1 >= self.n:  # the last step: the cycle's end condition
            return EndWindow(self.end_lo, self.end_hi), 0
        return PriceLine(self.price, self.target), 0

    def _value_next(self, t: int, soc_next: np.ndarray, slots=None) -> np.ndarray:
        """V_{t+1} at the SoC each candidate reaches (of each candidate's slot, ``slots``, where the
        plans are per slot)."""
        if self.slot_plans is None or slots is None:
            value, row = self._value(t)
            return value.at(row, soc_next)
        out = np.empty(len(soc_next))
        for slot in np.unique(slots):
            members = slots == slot
            value, row = self._value(t, slot)
            out[members] = value.at(row, soc_next[members])
        return out

    # --------------------------------------------------------------------------------------
    reference_decisions = False  # True: decide in Python (feasible_candidates), what the kernel is tested against

    def control(self, view, sim):
        t = view.step
        whole_known = (self.plan is not None and self.plan_end == self.n and self.preview != "noisy") or self.slot_whole
        if self.H > 0 and t + 1 < self.n and not whole_known and self._due(t):
            self._replan(t, view.soc)
        if not self.reference_decisions:
            cols, modes, te, co2, p_b = candidates(sim, t, self.points)
            k = self._best_candidate(t, co2, p_b, view, cols, modes)
            if k >= 0:
                return command(sim, cols[k], modes[k], te[k])
        return self._decide(view, sim)  # also where nothing reaches a finite cost-to-go

    def _best_candidate(self, t: int, co2, p_b, view, cols=None, modes=None) -> int:
        """The candidate of step t (CO2 rate [g/s], battery power [W]) with the least CO2 dt +
        V_{t+1}, compiled (the terminal value's best_decision); -1 if none is finite. With physics
        transitions the candidates of each slot (``cols``, ``modes``) start from the SoC after that
        slot's pulse (:func:`transition_pulses`): the best of each slot, compiled, from its SoC, then
        the least of those (CO2 dt + V_{t+1} as :meth:`_value_next` gives it; the lower index on a tie)."""
        value, row = self._value(t)
        battery = self.battery if self.plan_battery is None else pack_of(self.sim, view).model  # RC: the pack over this step
        window = (view.soc_min, view.soc_max)
        pulse = None if cols is None else transition_pulses(self.sim, view, cols, modes)[0]
        if pulse is None and self.slot_plans is None:
            return value.best_decision(row, co2, p_b, view.soc, self.dt, battery, window)
        slots = slot_of(cols, modes)
        best, k_best = np.inf, -1
        for slot in np.unique(slots):
            members = np.flatnonzero(slots == slot)
            e = 0.0 if pulse is None else float(pulse[members[0]])
            soc_start = self.sim.soc_after_transition(view.soc, e)  # TR.5
            value, row = self._value(t, slot)
            k = value.best_decision(row, co2[members], p_b[members], soc_start, self.dt, battery, window)
            if k < 0:
                continue
            k = int(members[k])
            at = bm.battery_at(battery, soc_start)
            soc_next = bm.soc_after(battery, soc_start, bm.current_from_power_a(at, float(p_b[k])), self.dt)
            total = float(co2[k] * self.dt + value.at(row, np.array([soc_next]))[0])
            if total < best or (total == best and k < k_best):
                best, k_best = total, k
        return k_best

    def _decide(self, view, sim):
        t = view.step
        cols, modes, te, co2, i_b, soc_next, ok = feasible_candidates(sim, view, self.points)
        j = np.full(len(co2), np.inf)
        if ok.any():
            j[ok] = co2[ok] * self.dt + self._value_next(t, soc_next[ok], slot_of(cols, modes)[ok])
        if not np.isfinite(j).any():  # nothing reaches a finite cost-to-go: the closest to the target that is allowed
            j = np.where(ok, np.abs(soc_next - self.target), np.inf)
            if not np.isfinite(j).any():
                j = np.where(np.isfinite(i_b), np.abs(soc_next - self.target), np.inf)
        k = int(np.argmin(j))
        return command(sim, cols[k], modes[k], te[k])


def _non_negative(key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
        raise InputError("Predictive", key, f"{value!r} is not a finite number >= 0")
    return float(value)
