"""The features a learned controller sees and the actions it gives (issue 24): written once, used
by the dataset from optima (:mod:`workbench.learn.dataset`), the learned policies
(:mod:`workbench.learn.policies`) and the environment (:class:`workbench.learn.env.HybridEnv`).

Every feature of step t is causal: it is made of step t and the steps before it, never a later
one (the test feeds a cycle's later steps garbage and finds the features unchanged).

* **The road** (:func:`road_table`, one row a step; :class:`RoadHistory` the same row a step at
  a time, for a controller in the loop): speed / 40 m/s, acceleration / 3 m/s^2, grade x 10,
  standstill, per gear the required torque at the gearbox input (eq. 2.4) over the engine's
  largest full-load torque, the gearbox input speed (eq. 2.5) over the engine's top speed and
  whether the gear can drive the step, and a short history: the speed 1 s, 3 s and 10 s before
  (0 before the cycle's start: it starts at rest), the mean speed of the last 30 s and of the
  last 120 s and the share of the last 120 s spent at rest (the kind of driving: town, road,
  motorway; the time before the start counts as neither at rest nor moving, so the share grows
  over the first 120 s).
* **The route ahead** (feature version 2): the mean grade of the next 1 km and of the next 5 km
  of the road (x 10), from the route's height over distance (:func:`route_profile`: what a
  navigation map knows) at the distance driven so far (the controller's own odometer). It is
  the one part of a row that is not made of the past: it reads the road's geometry ahead, never
  the speeds ahead (a test drives the same road at other speeds and finds it unchanged). Beyond
  the route's end the road is level. A strategy whose model reads it declares a preview of the
  route (``sees_route_ahead``).
* **The state** (:func:`state_row`): the SoC, the SoC minus the SoC to sustain (x 10), whether
  the engine ran in the step before and the gear of the step before over G.

The **action** (:func:`command_of_action`) is a gear (0 neutral), the engine on or off and a
split in [-1, 1] that places the motor torque in the window of the mode the gear and the engine
flag select: 0 the torque of the window nearest 0, -1 its lower end (the most charging), +1 its
upper (the most assisting), linear in between. Where the split puts the motor at exactly 0 N m
and the mode has a twin without current (hybrid: the engine alone; recuperation: friction
braking), the twin is taken: the motor idle draws nothing. :func:`split_of_torque` inverts it,
so that the DP's decisions become actions (its ``DpActions`` replay to its CO2, tested).
"""

from __future__ import annotations

import numpy as np

from ..control.simulator import SOC_TOL, Command
from ..errors import InfeasibleError
from ..models.powertrain import CONTINUOUS_MODES, ENGINE_FUELLED, Mode

#: bumped whenever a feature's definition changes: a model trained on another version is refused
#: (2: the last 120 s and the route's grade ahead added)
FEATURE_VERSION = 2
OBS_BOUND = 50.0           # every feature is clipped to +-OBS_BOUND (a launch's torque is a few full loads)
SPEED_SCALE_MPS = 40.0     # the speed features are v / 40 m/s
ACCELERATION_SCALE_MPS2 = 3.0
GRADE_SCALE = 10.0         # grade x 10: 0.1 for 1 %
SOC_ERROR_SCALE = 10.0     # (SoC - SoC to sustain) x 10: 0.1 for 0.01
LAGS_S = (1.0, 3.0, 10.0)  # the speed this long before
MEAN_WINDOW_S = 30.0       # the mean speed over this long before (the step included)
PATTERN_WINDOW_S = 120.0   # the mean speed and the share at rest over this long before (the step included)
PREVIEW_M = (1000.0, 5000.0)  # the mean grade of the road this far ahead
#: the features that read the route ahead (its grade by distance, never its speeds)
PREVIEW_FEATURES = tuple(f"mean grade of the next {d / 1000:g} km x 10 (the route ahead)" for d in PREVIEW_M)
N_STATE = 4
#: a continuous mode's twin without current, taken where its torque is exactly 0
MOTOR_OFF_TWIN = {Mode.HYBRID: Mode.ENGINE_ALONE, Mode.RECUPERATION: Mode.FRICTION_BRAKING}


def feature_names(n_gears: int) -> list[str]:
    """What each entry of a feature row is, road first, then the state (see the module's docstring)."""
    G = range(1, n_gears + 1)
    return (["speed / 40 m/s", "acceleration / 3 m/s^2", "grade x 10", "standstill"]
            + [f"required torque, gear {g} / engine's full load" for g in G]
            + [f"input speed, gear {g} / engine's top speed" for g in G]
            + [f"gear {g} can drive the step" for g in G]
            + [f"speed {lag:g} s before / 40 m/s" for lag in LAGS_S] + [f"mean speed of the last {MEAN_WINDOW_S:g} s / 40 m/s"]
            + [f"mean speed of the last {PATTERN_WINDOW_S:g} s / 40 m/s", f"share of the last {PATTERN_WINDOW_S:g} s at rest"]
            + list(PREVIEW_FEATURES)
            + ["soc", "(soc - soc to sustain) x 10", "engine ran the step before", "gear the step before / G"])


def feature_definition(vehicle, step_s: float) -> dict:
    """What a model file records of its features, to refuse a vehicle or features it was not trained on."""
    return {"version": FEATURE_VERSION, "names": feature_names(vehicle.n_gears), "step_s": float(step_s),
            "torque_scale_nm": float(np.max(vehicle.engine.full_load_torque_nm)),
            "speed_scale_radps": float(vehicle.engine.max_speed_radps)}


def _lag_steps(step_s: float) -> tuple[np.ndarray, int, int]:
    lags = np.maximum(1, np.rint(np.asarray(LAGS_S) / step_s).astype(np.int64))
    return lags, max(1, int(round(MEAN_WINDOW_S / step_s))), max(1, int(round(PATTERN_WINDOW_S / step_s)))


def route_profile(cycle) -> tuple[np.ndarray, np.ndarray]:
    """The route as a navigation map knows it: the distance along the road [m] and the road's
    height there [m] (:attr:`~workbench.models.cycle.DriveCycle.height_m`: the grade as the models
    read it, integrated), at the cycle's samples."""
    return np.asarray(cycle.cumulative_distance_m, float), np.asarray(cycle.height_m, float)


def _grade_ahead(route, position_m) -> np.ndarray:
    """The mean grade of the next ``PREVIEW_M`` metres from ``position_m`` (x GRADE_SCALE): the
    height gained over the distance; level beyond the route's end."""
    distance_m, height_m = route
    h = np.interp(np.add.outer(position_m, _AHEAD_M), distance_m, height_m)  # (..., 1 + len(PREVIEW_M))
    return (h[..., 1:] - h[..., :1]) / _AHEAD_M[1:] * GRADE_SCALE


_AHEAD_M = np.array((0.0,) + PREVIEW_M)
#: the route of a strategy whose model does not read the route ahead: level (the features unread)
LEVEL_ROUTE = (np.array([0.0, 1.0]), np.zeros(2))


def road_table(req, driveable, vehicle, route) -> np.ndarray:
    """The road features of every step of a cycle, shape (n, 4 + 3 G + 8): row t is made of steps
    0..t and of the route ahead (its grade by distance). ``req`` the cycle's required torques
    (``Simulator.req``), ``driveable`` (n, G), ``route`` the cycle's :func:`route_profile`."""
    n = req.n_steps
    v = np.asarray(req.speed_mps, float)
    lags, window, pattern = _lag_steps(req.step_s)
    idx = np.arange(n)
    lagged = [np.where(idx >= k, v[np.maximum(idx - k, 0)], 0.0) for k in lags]

    def trailing_mean(values, w):  # the mean of the last w steps, the step included (0 before the start)
        csum = np.concatenate([[0.0], np.cumsum(values)])
        return (csum[idx + 1] - csum[np.maximum(idx + 1 - w, 0)]) / w

    rest = np.asarray(req.standstill, float)
    position_m = np.concatenate([[0.0], np.cumsum(v * req.step_s)])[:n]  # the odometer at each step's start
    ahead = _grade_ahead(route, position_m)
    torque_scale = float(np.max(vehicle.engine.full_load_torque_nm))
    speed_scale = float(vehicle.engine.max_speed_radps)
    x = np.column_stack([v / SPEED_SCALE_MPS, req.acceleration_mps2 / ACCELERATION_SCALE_MPS2, req.grade_m_per_m * GRADE_SCALE,
                         rest, req.torque_nm / torque_scale, req.speed_radps / speed_scale, np.asarray(driveable, float)]
                        + [s / SPEED_SCALE_MPS for s in lagged]
                        + [trailing_mean(v, window) / SPEED_SCALE_MPS, trailing_mean(v, pattern) / SPEED_SCALE_MPS,
                           trailing_mean(rest, pattern)] + list(ahead.T))
    return _clean(x)


class RoadHistory:
    """:func:`road_table` a step at a time, from what a causal controller is shown (its
    :class:`~workbench.control.simulator.StepView`): the same numbers, tested."""

    def __init__(self, vehicle, step_s: float, route, out: np.ndarray | None = None):
        self.lags, self.window, self.pattern = _lag_steps(step_s)
        self.step_s = float(step_s)
        self.route = route                 # :func:`route_profile` of the road driven
        self.torque_scale = float(np.max(vehicle.engine.full_load_torque_nm))
        self.speed_scale = float(vehicle.engine.max_speed_radps)
        self.G = vehicle.n_gears
        self.speeds: list[float] = []
        self.rests: list[float] = []
        self.total = 0.0                   # the speeds of the last ``window`` steps, summed as they come
        self.total_long = 0.0              # ... of the last ``pattern`` steps
        self.rest_long = 0.0               # the steps at rest of the last ``pattern`` steps
        self.position_m = 0.0              # the odometer at the step's start
        size = 4 + 3 * self.G + len(self.lags) + 3 + len(PREVIEW_M)
        self.x = np.empty(size) if out is None else out   # ``out``: a caller's buffer of this size, written in place
        if self.x.shape != (size,):
            raise ValueError(f"RoadHistory: out has shape {self.x.shape}, the road row has {size} features")

    def row(self, view, speed_mps: float | None = None) -> np.ndarray:
        """The road features of ``view``'s step (call once a step, in order); ``speed_mps`` the speed
        the controller believes (a noisy sensor), default the view's. The array is reused: copy it to keep it."""
        v = float(view.speed_mps if speed_mps is None else speed_mps)
        rest = float(view.standstill)
        speeds, rests = self.speeds, self.rests
        if speeds:
            self.position_m += speeds[-1] * self.step_s
        speeds.append(v)
        rests.append(rest)
        t = len(speeds) - 1
        self.total += v
        self.total_long += v
        self.rest_long += rest
        if t >= self.window:
            self.total -= speeds[t - self.window]
        if t >= self.pattern:
            self.total_long -= speeds[t - self.pattern]
            self.rest_long -= rests[t - self.pattern]
        x, G = self.x, self.G
        x[0] = v / SPEED_SCALE_MPS
        x[1] = view.acceleration_mps2 / ACCELERATION_SCALE_MPS2
        x[2] = view.grade_m_per_m * GRADE_SCALE
        x[3] = rest
        np.divide(view.required_torque_nm, self.torque_scale, out=x[4:4 + G])
        np.divide(view.speed_radps, self.speed_scale, out=x[4 + G:4 + 2 * G])
        x[4 + 2 * G:4 + 3 * G] = view.driveable
        k = 4 + 3 * G
        for j, lag in enumerate(self.lags):
            x[k + j] = speeds[t - lag] / SPEED_SCALE_MPS if t >= lag else 0.0
        k += len(self.lags)
        x[k] = self.total / self.window / SPEED_SCALE_MPS
        x[k + 1] = self.total_long / self.pattern / SPEED_SCALE_MPS
        x[k + 2] = self.rest_long / self.pattern
        x[k + 3:] = _grade_ahead(self.route, self.position_m)
        return _clean_in_place(x)


def _clean_in_place(x: np.ndarray) -> np.ndarray:
    np.clip(x, -OBS_BOUND, OBS_BOUND, out=x)   # +-inf to the bound
    if np.isnan(x.sum()):                      # one sum in the loop's usual case, the mask only where needed
        x[np.isnan(x)] = 0.0
    return x


def state_row(soc, soc_target: float, previous_slot, previous_gear, n_gears: int, out: np.ndarray | None = None) -> np.ndarray:
    """The state features: (..., 4) for scalars or arrays of the SoC, the slot and the gear of the
    step before; for scalars written into ``out`` (4,) where given (a controller's step)."""
    if np.ndim(soc) == 0 and np.ndim(previous_slot) == 0 and np.ndim(previous_gear) == 0:  # a controller's step: fast
        s = float(soc)
        x = np.empty(N_STATE) if out is None else out
        values = (s, (s - soc_target) * SOC_ERROR_SCALE, float(int(previous_slot) % 2), float(previous_gear) / n_gears)
        for k, value in enumerate(values):  # as _clean, on four numbers (a controller's step: no array calls)
            x[k] = 0.0 if value != value else min(max(value, -OBS_BOUND), OBS_BOUND)
        return x
    soc = np.asarray(soc, float)
    x = np.stack(np.broadcast_arrays(soc, (soc - soc_target) * SOC_ERROR_SCALE, np.asarray(previous_slot) % 2,
                                     np.asarray(previous_gear, float) / n_gears), axis=-1)
    return _clean(x)


def _clean(x: np.ndarray) -> np.ndarray:
    return np.clip(np.nan_to_num(np.asarray(x, float), nan=0.0, posinf=OBS_BOUND, neginf=-OBS_BOUND), -OBS_BOUND, OBS_BOUND)


# ---------------------------------------------------------------------------------------- actions
def action_modes(standstill: bool, engine_on: bool) -> tuple:
    """The modes an engine flag selects, in the order they are tried."""
    if standstill:
        return (Mode.STANDSTILL_CHARGING,) if engine_on else (Mode.STANDSTILL_OFF,)
    if engine_on:
        return (Mode.HYBRID, Mode.ENGINE_ALONE)
    return (Mode.ELECTRIC, Mode.RECUPERATION, Mode.FRICTION_BRAKING)


def action_mode(windows, t: int, column: int, engine_on: bool) -> int | None:
    """The mode a gear's column and the engine flag select at step t; None where none is allowed."""
    allowed = windows.allowed[t, column]
    return next((int(m) for m in action_modes(bool(windows.standstill[t]), engine_on) if allowed[m]), None)


def command_of_action(windows, t: int, gear: int, engine_on: bool, split: float) -> Command | None:
    """The command an action asks for at step t (see the module's docstring); None where its gear
    or its engine flag selects no allowed mode."""
    G = windows.n_gears
    if not (0 <= gear <= G) or not np.isfinite(split):
        return None
    c = windows.neutral if gear == 0 else gear - 1
    m = action_mode(windows, t, c, engine_on)
    if m is None:
        return None
    u = min(max(float(split), -1.0), 1.0)
    lo, hi = float(windows.motor_lo_nm[t, c, m]), float(windows.motor_hi_nm[t, c, m])
    if CONTINUOUS_MODES[m]:
        z = min(max(0.0, lo), hi)
        te = z + u * (z - lo) if u < 0 else z + u * (hi - z)
        twin = MOTOR_OFF_TWIN.get(Mode(m))
        if te == 0.0 and twin is not None and windows.allowed[t, c, twin]:
            m = int(twin)
    else:  # the mode's one torque (electric driving: the required; the motor without current: 0)
        te = float(windows.sampled_torques(lo, hi, m, 1)[0])
    return Command(gear=gear, motor_torque_nm=te, engine_on=bool(ENGINE_FUELLED[m]), mode=Mode(m))


def judged(sim, t: int, cmd: Command, soc: float, polarisation_v: float | None = None,
           previous_slot: int | None = None) -> dict | None:
    """The simulator's judgement of a command at step t from ``soc`` (``Simulator.evaluate``'s
    numbers), None where it breaks a rule or a limit or leaves the SoC window (by more than
    SOC_TOL, the simulator's own tolerance): what a learned controller's request is checked by."""
    try:
        e = sim.evaluate(t, cmd, soc, polarisation_v, previous_slot)
    except InfeasibleError:
        return None
    s = sim.settings
    return e if s.soc_min - SOC_TOL <= e["soc_next"] <= s.soc_max + SOC_TOL else None


def split_of_torque(windows, t: int, column: int, mode: int, motor_torque_nm: float) -> float:
    """The split that asks for ``motor_torque_nm`` in the window of ``mode`` (0 for a mode whose torque is fixed)."""
    if not CONTINUOUS_MODES[mode]:
        return 0.0
    lo, hi = float(windows.motor_lo_nm[t, column, mode]), float(windows.motor_hi_nm[t, column, mode])
    z = min(max(0.0, lo), hi)
    te = float(motor_torque_nm)
    if te < z:
        return max(-1.0, (te - z) / (z - lo)) if z > lo else 0.0
    return min(1.0, (te - z) / (hi - z)) if hi > z else 0.0


def slot_class(gear: int, engine_on: bool, n_gears: int) -> int:
    """The class an imitation learns: 2 column + engine flag (column G neutral), as the slots of
    :mod:`workbench.models.transitions`."""
    c = n_gears if gear == 0 else gear - 1
    return 2 * c + int(bool(engine_on))
