"""A causal forward simulator: a strategy decides step by step, the power train's rules judge.

A strategy sees only the current step (:class:`StepView`) and returns a :class:`Command`: a gear
(0 = neutral at standstill), a motor torque and whether the engine runs. Without an explicit
``mode`` a motor torque of exactly 0 means the motor is not energised. :func:`simulate` runs the
commands through the same windows (:mod:`workbench.models.powertrain`) and the same result
builder as the DP; a command that breaks a rule is an error naming the step and the rule.

Causality is enforced, not a convention: the second argument of ``Strategy.reset`` and
``Strategy.control`` is a :class:`CausalSimulator`, a view of the simulator through which the
power train's windows and the required torques of the present step and the past can be read, and
nothing later (a read of a later step raises :class:`CausalityError`). A strategy with a declared
preview of the road (``sees_route_ahead = True``, the predictive controller) is also given the
route (``sim.cycle``) and, in ``reset`` only, the whole simulator's tables (to size its plans);
what it decides in ``control`` it decides from the present step and its own prediction.

Engine starts and gear shifts (``Settings.transitions``, :mod:`workbench.models.transitions`):
with "physics" (the default) every step first pays the pulse of the change from the previous
step's slot (2 column + engine running) to its command's, the battery's extra energy E_b for the
motor to start the engine or to bring the gearbox input to its new speed (TR.1-TR.4), taken from
the pack's internal voltage at the SoC the step starts from (TR.5,
:func:`workbench.models.battery_model.soc_after_pulse`); the command's battery current then flows
from the SoC after the pulse. That is the rule of the DP's forward pass and of its replay
(``kernels.replay_soc``), so a simulated result replays (``check_replay``). The pulse leaves an RC
pack's polarisation voltage as it is (its charge into C_1 is neglected as its R_i losses are).
With "free" (the paper's assumption) every change costs nothing and nothing of this applies.
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass
from enum import Enum

import numpy as np

from ..errors import InfeasibleError, WorkbenchError
from ..models import battery_model as bm
from ..models.cycle import DriveCycle
from ..models.powertrain import ENGINE_FUELLED, Mode, battery_step
from ..models.transitions import count_transitions, slot_energies, slot_of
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
    """What a causal controller knows at step ``step``: shapes (n_gears,) for per-gear values.

    Parameters
    ----------
    step : int
        The index of the step being decided.
    time_s : float
        The time at the step's start [s].
    step_s : float
        The step's duration [s].
    speed_mps : float
        The vehicle speed of the step [m/s] (by ``Settings.kinematics``: the mean of its ends,
        or the start's).
    acceleration_mps2 : float
        The step's acceleration [m/s^2].
    grade_m_per_m : float
        The road's grade [m/m] (rise over run).
    standstill : bool
        The vehicle stands still the whole step (gear 0, neutral, expected).
    required_torque_nm : numpy.ndarray
        The torque required at the gearbox input in each gear with the engine coupled
        (eq. 2.4) [N m], shape (n_gears,); a series hybrid's engine drives no wheel: zeros in its
        genset columns (its demand is ``wheel_torque_nm``).
    speed_radps : numpy.ndarray
        The gearbox input speed in each gear (eq. 2.5) [rad/s], shape (n_gears,).
    driveable : numpy.ndarray of bool
        Whether some mode of the power train can drive the step in each gear, shape (n_gears,).
    soc : float
        The battery's SoC at the step's start (a fraction of the capacity).
    previous_gear : int
        The gear of the previous step's command (0: neutral, or before the first step).
    soc_min : float
        The lowest SoC allowed (the settings' window).
    soc_max : float
        The highest SoC allowed.
    soc_target : float
        The SoC to sustain: the settings' initial SoC.
    polarisation_v : float
        The battery's state besides the SoC: an RC pack's polarisation voltage U_1 at the step's
        start [V] (eq. RC.2; 0 for a pack without one).
    battery : Battery
        The pack as this step meets it (:meth:`Battery.over_step`: its current for a power, SoC
        step and limits are those of this step, eq. RC.3); the vehicle's own pack for a Rint pack.
        A strategy asks it for currents and limits (``strategies.pack_of``).
    previous_slot : int, optional
        The slot of the previous step's command, 2 column + e (e = 1 where the engine ran; the
        neutral column n_gears; before the first step 2 n_gears, neutral with the engine at rest;
        :mod:`workbench.models.transitions`).
    transition_battery_j : numpy.ndarray, optional
        The battery's extra energy [J] of the change from ``previous_slot`` to each slot of this
        step, shape (2 (n_gears + 1),) (TR.1-TR.4: an engine start, a shift; negative where the
        motor takes energy back); zeros with ``Settings.transitions == "free"``. A command whose
        slot is s first takes ``transition_battery_j[s]`` from the pack at ``soc`` (TR.5,
        :meth:`Simulator.soc_after_transition`), then its own current.
    wheel_torque_nm : float
        The torque the wheels need (eq. 2.2, with a motor's inertia that turns with them) [N m].
    """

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
    # the battery's state besides the SoC: an RC pack's polarisation voltage U_1 [V] at the step's
    # start (0 for a pack without one), and the pack as this step meets it (Battery.over_step: its
    # current for a power, SoC step and limits are those of this step; the vehicle's own pack for
    # a Rint pack). A strategy asks ``view.battery`` for currents and limits.
    polarisation_v: float = 0.0
    battery: object = None
    # the slot of the previous command and the pulse of a change from it to each slot of this step
    # (workbench.models.transitions, TR.1-TR.5): what a start or a shift costs the battery now
    previous_slot: int | None = None
    transition_battery_j: np.ndarray | None = None
    wheel_torque_nm: float = 0.0


@dataclass(frozen=True)
class Command:
    """A strategy's decision of one step.

    Parameters
    ----------
    gear : int
        1..n_gears, or 0 (neutral), which is expected at standstill.
    motor_torque_nm : float
        The motor's torque at its shaft [N m], positive driving; without ``mode``, exactly 0 means
        the motor is not energised.
    engine_on : bool
        Whether the engine runs (fuelled).
    mode : Mode, optional
        The power train's mode; None: it follows from the three above (:meth:`Simulator.decode`).
    """

    gear: int                  # 1..n_gears, or 0 (neutral)
    motor_torque_nm: float
    engine_on: bool
    mode: Mode | None = None   # optional: the mode; otherwise it follows from the three above


class Strategy:
    """A causal strategy: :meth:`control` gives the command of each step.

    Class attributes
    ----------------
    name : str
        What results and tables call it.
    sees_route_ahead : bool
        The strategy declares a preview of the road: it is given ``sim.cycle`` (the route) and, in
        :meth:`reset`, the whole cycle's tables; without it, a read of a later step raises.
    """

    name = "strategy"
    sees_route_ahead = False

    def reset(self, sim: "CausalSimulator"):
        """Called once before the first step: prepare the run (the base class does nothing).

        Parameters
        ----------
        sim : CausalSimulator
            The vehicle, the settings and the causal view of the cycle's tables (nothing of a
            step is readable yet, unless the strategy declares ``sees_route_ahead``).
        """

    def control(self, view: StepView, sim: "CausalSimulator") -> Command:
        """The command of the present step: implemented by each strategy.

        Parameters
        ----------
        view : StepView
            What is known of the present step (its speed, torques, the SoC now).
        sim : CausalSimulator
            The power train's windows and the required torques of the present step and the past.

        Returns
        -------
        Command
            The decision; the simulator judges it by the power train's rules and the battery's limits.

        Raises
        ------
        NotImplementedError
            Always, in the base class.
        """
        raise NotImplementedError

    @classmethod
    def examples(cls, vehicle: Vehicle, cycle: DriveCycle, settings: Settings) -> list:
        """Instances the contract suite (:func:`workbench.contracts.check_strategy`) checks on
        ``vehicle`` and ``cycle``: by default the strategy built without arguments.

        Parameters
        ----------
        vehicle : Vehicle
            The vehicle of the contract's road.
        cycle : DriveCycle
            The contract's road.
        settings : Settings
            The contract's settings.

        Returns
        -------
        list of Strategy
        """
        return [cls()]


class CausalityError(WorkbenchError):
    """A strategy read a step after the present one (or the route without declaring a preview)."""


class _Clock:
    """The present step of a simulation, as the causal views check it."""

    def __init__(self, strategy_name: str, n_steps: int):
        self.name, self.n = strategy_name, n_steps
        self.present = -1      # before the first step: nothing of the cycle is known yet
        self.whole = False     # a strategy with a preview, in its reset: the whole cycle

    def check(self, step: int, what: str):
        if not self.whole and step > self.present:
            now = "before the first step" if self.present < 0 else f"at step {self.present}"
            raise CausalityError(f"strategy '{self.name}' read {what} of step {step} {now}: a causal strategy sees the "
                                 "present step and the past only (a strategy with a preview declares sees_route_ahead "
                                 "= True and reads the route from sim.cycle)")


def _last_step(key, n: int) -> int:
    """The latest step an index into the first axis of an (n, ...) array reads (-1: none)."""
    if key is Ellipsis or key is None:
        return n - 1
    if isinstance(key, (bool, np.bool_)):
        return n - 1
    if isinstance(key, (int, np.integer)):
        k = int(key)
        return k + n if k < 0 else k
    if isinstance(key, slice):
        steps = range(*key.indices(n))
        return max(steps) if len(steps) else -1
    a = np.asarray(key)
    if a.dtype == bool:
        hits = np.flatnonzero(a)
        return int(hits.max()) if hits.size else -1
    if a.size == 0:
        return -1
    a = a.astype(np.int64)
    return int(np.max(np.where(a < 0, a + n, a)))


class _PastRows:
    """An array over the cycle's steps (first axis) of which the present and past rows may be read."""

    __slots__ = ("_array", "_clock", "_what")

    def __init__(self, array: np.ndarray, clock: _Clock, what: str):
        self._array, self._clock, self._what = array, clock, what

    shape = property(lambda self: self._array.shape)
    ndim = property(lambda self: self._array.ndim)
    dtype = property(lambda self: self._array.dtype)

    def __len__(self):
        return len(self._array)

    def __getitem__(self, key):
        first = key[0] if isinstance(key, tuple) and key else key
        self._clock.check(_last_step(first, len(self._array)), self._what)
        return self._array[key]

    def __iter__(self):
        self._clock.check(len(self._array) - 1, f"{self._what} (all of it)")
        return iter(self._array)

    def __array__(self, dtype=None, copy=None):
        self._clock.check(len(self._array) - 1, f"{self._what} (all of it)")
        return np.asarray(self._array, dtype=dtype)

    def __repr__(self):
        return f"<{self._what}: the rows up to the present step of an array of shape {self._array.shape}>"


# the attributes that say nothing of the road ahead: the clock's schedule, the vehicle, the sizes
_TIMELESS = frozenset({"time_s", "step_s", "n_steps", "n_gears", "neutral", "vehicle", "notes"})
# the parameter names by which a model method takes the step(s) it is asked about
_STEP_PARAMETERS = ("step", "steps", "rows", "t")
# the classes whose arrays run over the cycle's steps (a result of theirs is wrapped as well)
_STEP_TABLE_MODULES = ("workbench.models.powertrain", "workbench.models.longitudinal")


def _causal(value, clock: _Clock, n: int, what: str):
    """``value`` as a strategy may see it: per-step arrays as :class:`_PastRows`, the step tables
    of the models as :class:`_CausalTable`, their methods checking the step they are asked about."""
    if isinstance(value, np.ndarray):
        return _PastRows(value, clock, what) if value.ndim >= 1 and value.shape[0] in (n, n + 1) else value
    if isinstance(value, Enum) or isinstance(value, type):
        return value
    if type(value).__module__ in _STEP_TABLE_MODULES:  # its own methods read its arrays whole
        return _CausalTable(value, clock, n, what)
    if isinstance(value, tuple):   # a named tuple keeps its fields (MotorRows.offset_a)
        items = [_causal(x, clock, n, f"{what}.{f}" if hasattr(value, "_fields") else f"{what}[{k}]")
                 for k, (f, x) in enumerate(zip(getattr(value, "_fields", range(len(value))), value))]
        return type(value)(*items) if hasattr(value, "_fields") else tuple(items)
    if inspect.ismethod(value):
        return _causal_method(value, clock, n, what)
    return value


def _causal_method(method, clock: _Clock, n: int, what: str):
    try:
        signature = inspect.signature(method)
    except (TypeError, ValueError):
        signature = None
    asks = [p for p in _STEP_PARAMETERS if signature is not None and p in signature.parameters]

    def call(*args, **kwargs):
        if asks:
            bound = signature.bind(*args, **kwargs)
            for p in asks:
                if p in bound.arguments:
                    clock.check(_last_step(bound.arguments[p], n), f"{what}()")
            return method(*args, **kwargs)  # about the steps it was asked: the present or the past
        return _causal(method(*args, **kwargs), clock, n, f"{what}()")

    call.__doc__ = method.__doc__
    return call


class _CausalTable:
    """A step table of the models (the windows, the required torques, a candidate table) with the
    rows of the present step and the past readable, and nothing later."""

    def __init__(self, table, clock: _Clock, n: int, what: str):
        self._table, self._clock, self._n, self._what = table, clock, n, what
        self._views = {}  # the view of each attribute, made once (they check the clock when read)

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        if name == "distance_m":  # the whole cycle's length: a statement about its end
            self._clock.check(self._n - 1, f"{self._what}.distance_m")
        if name not in self._views:
            value = getattr(self._table, name)
            self._views[name] = value if name in _TIMELESS else _causal(value, self._clock, self._n, f"{self._what}.{name}")
        return self._views[name]

    def __repr__(self):
        return f"<{self._what}, causal view at step {self._clock.present}>"


class CausalSimulator:
    """What a strategy is given of the :class:`Simulator`: the vehicle, the settings, and the
    power train's windows (``windows``), the required torques (``req``) and the driveable gears
    (``driveable``) and the battery energies of starts and shifts (``transition_battery_j``, (n, S, S):
    [t, slot before, slot now], TR.1-TR.4) of the present step and the past; :meth:`decode` and
    :meth:`evaluate` of the present step. A read of a later step raises :class:`CausalityError`.

    Parameters
    ----------
    sim : Simulator
        The simulator it gives a view of.
    strategy : Strategy
        The strategy it is built for (its name in messages; its ``sees_route_ahead``).
    """

    def __init__(self, sim: "Simulator", strategy: Strategy):
        n = sim.req.n_steps
        self._sim = sim
        self._clock = _Clock(getattr(strategy, "name", type(strategy).__name__), n)
        self._preview = bool(getattr(strategy, "sees_route_ahead", False))
        self.vehicle, self.settings = sim.vehicle, sim.settings
        self.req = _CausalTable(sim.req, self._clock, n, "the required torques")
        self.windows = _CausalTable(sim.windows, self._clock, n, "the power train's windows")
        self.driveable = _PastRows(sim.driveable, self._clock, "the driveable gears")
        # (n, S, S): the battery's extra energy of a change of slot [t, before, now] (TR.1-TR.4)
        self.transition_battery_j = _PastRows(sim.transitions.battery_j, self._clock,
                                              "the battery energies of starts and shifts")

    @property
    def present_step(self) -> int:
        """The step being decided (-1 before the first)."""
        return self._clock.present

    @property
    def cycle(self) -> DriveCycle:
        """The route, for a strategy that declares a preview of it (``sees_route_ahead``).

        Raises
        ------
        CausalityError
            The strategy declares no preview.
        """
        if not self._preview:
            raise CausalityError(f"strategy '{self._clock.name}' read the route (sim.cycle) without declaring a preview "
                                 "of it (sees_route_ahead = True): a causal strategy sees the present step and the past only")
        return self._sim.cycle

    @property
    def problem(self):
        """Never given: the whole problem holds every step of the cycle.

        Raises
        ------
        CausalityError
            Always; a strategy reads ``sim.windows`` and ``sim.req`` of the present step.
        """
        raise CausalityError(f"strategy '{self._clock.name}' asked for the whole problem (sim.problem), which holds every "
                             "step of the cycle: a causal strategy reads sim.windows and sim.req of the present step")

    def where(self, t: int) -> str:
        """A step's place in words, for messages: its index, time and speed.

        Parameters
        ----------
        t : int
            The step.

        Returns
        -------
        str
            "step <t> (t = <time> s, <speed> km/h)".
        """
        return self._sim.where(t)

    def decode(self, t: int, cmd: Command) -> tuple[int, Mode]:
        """:meth:`Simulator.decode` of the present step (or a past one).

        Parameters
        ----------
        t : int
            The step.
        cmd : Command
            The command.

        Returns
        -------
        column : int
            The gear index (gear - 1), or the neutral column n_gears at standstill.
        mode : Mode
            The command's mode, or the one its gear, torque and engine state give.

        Raises
        ------
        CausalityError
            ``t`` is a later step.
        InfeasibleError
            As :meth:`Simulator.decode`.
        """
        self._clock.check(int(t), "a command's decoding")
        return self._sim.decode(t, cmd)

    def evaluate(self, t: int, cmd: Command, soc: float, polarisation_v: float | None = None,
                 previous_slot: int | None = None) -> dict:
        """:meth:`Simulator.evaluate` of the present step (or a past one).

        Parameters
        ----------
        t : int
            The step.
        cmd : Command
            The command.
        soc : float
            The SoC at the step's start (before the pulse of a start or a shift).
        polarisation_v : float, optional
            An RC pack's polarisation voltage U_1 at the step's start [V]; default the one the
            drive reached there.
        previous_slot : int, optional
            The slot of the step before (:attr:`StepView.previous_slot`); default the one the
            drive came from.

        Returns
        -------
        dict
            As :meth:`Simulator.evaluate`.

        Raises
        ------
        CausalityError
            ``t`` is a later step.
        InfeasibleError
            As :meth:`Simulator.evaluate`.
        """
        self._clock.check(int(t), "a command's evaluation")
        return self._sim.evaluate(t, cmd, soc, polarisation_v, previous_slot)

    def soc_after_transition(self, soc, pulse_j):
        """:meth:`Simulator.soc_after_transition` (no step's data: the pack's own rule).

        Parameters
        ----------
        soc : float
            The SoC at the step's start.
        pulse_j : float or array_like
            The battery's extra energy of a start or a shift [J] (:attr:`StepView.transition_battery_j`).

        Returns
        -------
        float or numpy.ndarray
            The SoC after the pulse, the shape of ``pulse_j``.
        """
        return self._sim.soc_after_transition(soc, pulse_j)


class Simulator:
    """Steps a strategy through the cycle with the models and limits the DP uses.

    The problem is prepared as the DP's (:func:`~workbench.solvers.optimize.prepare`, without the
    check that every step is driveable: a strategy meets an undriveable step as an error there).

    Parameters
    ----------
    vehicle : Vehicle
        The hybrid.
    cycle : DriveCycle
        The cycle or route.
    settings : Settings, optional
        The step, the SoC window and the initial SoC (default: ``Settings()``).

    Raises
    ------
    InputError
        Settings or a vehicle the DP would refuse too (:func:`~workbench.solvers.optimize.prepare`).
    """

    def __init__(self, vehicle: Vehicle, cycle: DriveCycle, settings: Settings | None = None):
        self.problem = prepare(vehicle, cycle, settings, check=False)
        self.vehicle, self.cycle, self.settings = self.problem.vehicle, self.problem.cycle, self.problem.settings
        self.req = self.problem.required
        self.windows = self.problem.windows
        self.driveable = self.windows.allowed[:, :-1].any(axis=2)  # (n, G): some mode can drive the step in this gear
        # the battery's second state (an RC pack's U_1, eq. RC.2) of every step's start, as far as
        # the drive has come; 0 (a rested pack) at the start
        self.polarisation_v = np.zeros(self.req.n_steps + 1)
        self._pack = (-1, None)  # the pack over the present step (Battery.over_step), made once a step
        # what a start or a shift costs (TR.1-TR.4; zeros for free transitions), and the slot of the
        # step before each step as far as the drive has come (neutral, the engine at rest, before it)
        self.transitions = self.problem.transitions
        self.slot_before = np.full(self.req.n_steps, self.transitions.initial_slot, np.int64)

    def soc_after_transition(self, soc, pulse_j):
        """TR.5: the SoC after the pack gives a start's or a shift's pulse ``pulse_j`` [J]
        (negative: takes it) from its internal voltage at ``soc``, the compiled rule
        :func:`workbench.models.battery_model.soc_after_pulse` of the DP's forward pass and replay;
        ``soc`` itself for a pulse of 0. The chemical U_i(SoC) for an RC pack too (the pulse's charge
        into its RC branch neglected, as its R_i losses).

        Parameters
        ----------
        soc : float
            The SoC at the step's start.
        pulse_j : float or array_like
            The battery's extra terminal energy [J], positive discharging.

        Returns
        -------
        float or numpy.ndarray
            The SoC after the pulse (a float for a float ``pulse_j``, else an array of its shape).
        """
        model = self.vehicle.battery.model
        soc = float(soc)
        if np.ndim(pulse_j) == 0:
            e = float(pulse_j)
            return soc if e == 0.0 else float(bm.soc_after_pulse(bm.battery_at(model, soc), model, soc, e))
        e = np.asarray(pulse_j, float)
        out = np.full(e.shape, soc)
        at = bm.battery_at(model, soc)
        for value in np.unique(e[e != 0.0]):  # one SoC per distinct pulse (one per slot of the step)
            out[e == value] = bm.soc_after_pulse(at, model, soc, float(value))
        return out

    def soc_after_transitions(self, result) -> np.ndarray:
        """The SoC each step of a drive's result starts its current from: its SoC at the step's
        start after the pulse of its start or shift (TR.1-TR.5; the SoC itself with free
        transitions).

        Parameters
        ----------
        result : OptimizationResult
            A result on this simulator's cycle and settings (its gear and mode of every step).

        Returns
        -------
        numpy.ndarray
            (n,) the SoC after each step's pulse.
        """
        column = np.where(result.gear > 0, result.gear - 1, self.req.n_gears)
        pulse_j = count_transitions(self.transitions, column, np.asarray(result.mode, np.int64)).battery_j
        soc = np.ascontiguousarray(result.soc[:-1], dtype=float)
        out = np.empty(soc.shape[0])
        bm.socs_after_pulses(self.vehicle.battery.model, soc, np.ascontiguousarray(pulse_j, dtype=float), out)
        return out

    def slot(self, t: int, cmd: Command) -> int:
        """The slot of a command (2 column + 1 where the engine runs; :mod:`workbench.models.transitions`).

        Parameters
        ----------
        t : int
            The step.
        cmd : Command
            The command.

        Returns
        -------
        int

        Raises
        ------
        InfeasibleError
            As :meth:`decode`.
        """
        c, m = self.decode(t, cmd)
        return int(slot_of(c, int(m)))

    def pack_over_step(self, t: int, polarisation_v: float | None = None):
        """The battery as step ``t`` meets it (:meth:`Battery.over_step`); the vehicle's pack for
        a pack without a second state.

        Parameters
        ----------
        t : int
            The step.
        polarisation_v : float, optional
            An RC pack's U_1 at the step's start [V]; default the one the drive reached there.

        Returns
        -------
        Battery
            Its current for a power, SoC step and limits are the pack's over this step (eq. RC.3).
        """
        battery = self.vehicle.battery
        if not battery.has_polarisation_state:
            return battery
        if polarisation_v is None:
            if self._pack[0] == t:
                return self._pack[1]
            pack = battery.over_step(float(self.polarisation_v[t]), self.req.step_s)
            self._pack = (t, pack)
            return pack
        return battery.over_step(float(polarisation_v), self.req.step_s)

    def where(self, t: int) -> str:
        """A step's place in words, for messages: its index, time and speed.

        Parameters
        ----------
        t : int
            The step.

        Returns
        -------
        str
            "step <t> (t = <time> s, <speed> km/h)", inside a trip with its part and the step in it
            (:meth:`workbench.models.cycle.DriveCycle.where`).
        """
        return self.req.where(t, f", {self.req.speed_mps[t] * KMH_PER_MPS:.1f} km/h")

    def decode(self, t: int, cmd: Command) -> tuple[int, Mode]:
        """The column and mode of a command, or InfeasibleError.

        Without ``cmd.mode``: at standstill the engine on is standstill charging and off the machines
        off; while moving the engine on is the engine alone (motor torque exactly 0) or hybrid, the
        engine off electric driving where the step needs traction, else friction braking (motor
        torque exactly 0) or recuperation.

        Parameters
        ----------
        t : int
            The step.
        cmd : Command
            The command.

        Returns
        -------
        column : int
            The gear index (gear - 1), or the neutral column n_gears at standstill.
        mode : Mode
            The command's mode, or the one its gear, torque and engine state give.

        Raises
        ------
        InfeasibleError
            A gear other than 0 at standstill, a motor torque with the engine off at standstill,
            or a gear that does not exist.
        """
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
        in_neutral = cmd.gear == 0 and self.vehicle.motor_on_wheels   # a P3, P4 or series motor drives or brakes in neutral
        if not (1 <= cmd.gear <= G or in_neutral):
            raise InfeasibleError(f"{self.where(t)}: gear {cmd.gear} does not exist (1..{G}"
                                  f"{'; 0, neutral, for a P3 or P4 motor alone' if self.vehicle.motor_on_wheels else ''})", step=t)
        c = G if in_neutral else cmd.gear - 1
        if cmd.mode is not None:
            return c, Mode(cmd.mode)
        if cmd.engine_on:   # a series hybrid's genset never runs alone: 0 N m is its window's end
            return c, (Mode.ENGINE_ALONE if te == 0.0 and not self.vehicle.is_series else Mode.HYBRID)
        if self.windows.required_torque_nm[t, c, Mode.ELECTRIC] > 0:
            return c, Mode.ELECTRIC
        return c, (Mode.FRICTION_BRAKING if te == 0.0 else Mode.RECUPERATION)

    def evaluate(self, t: int, cmd: Command, soc: float, polarisation_v: float | None = None,
                 previous_slot: int | None = None) -> dict:
        """Column, mode, battery current and power, CO2 and the next SoC of a command;
        InfeasibleError if it breaks a rule of the power train or a battery limit.

        With ``Settings.transitions == "physics"`` the pack first gives the pulse of the change
        from ``previous_slot`` to the command's slot (TR.1-TR.4) at ``soc`` (TR.5,
        :meth:`soc_after_transition`), and the command's current flows from the SoC after it.

        Parameters
        ----------
        t : int
            The step.
        cmd : Command
            The command.
        soc : float
            The SoC at the step's start (before the pulse).
        polarisation_v : float, optional
            An RC pack's polarisation voltage U_1 at the step's start [V]; default the one the
            drive reached there (:attr:`polarisation_v`).
        previous_slot : int, optional
            The slot of the step before; default the one the drive came from (:attr:`slot_before`).

        Returns
        -------
        dict
            ``column``, ``mode`` (int), ``motor_torque_nm`` [N m], ``battery_current_a`` [A] and
            ``battery_power_w`` [W] (positive charging; eqs. 2.6, 2.10 at the SoC after the pulse;
            an RC pack's eq. RC.3 at its U_1), ``co2_g`` of the step [g], ``soc_next`` (eq. 2.8) and
            ``polarisation_next_v`` [V] (eq. RC.2; 0 for a pack without the branch); ``slot``,
            ``transition_battery_j`` [J] (the pulse, 0 for none) and ``soc_after_transition``.

        Raises
        ------
        InfeasibleError
            The command cannot be decoded, breaks a rule of the power train's windows (by more
            than TOL_NM), or the pack cannot take its battery power at this SoC (beyond its maximum
            power, its current or power limits; an RC pack's with its current over this step).
        """
        c, m = self.decode(t, cmd)
        te = float(cmd.motor_torque_nm)
        win = self.windows
        reason = win.explain(t, c, m, te, TOL_NM)
        if reason:
            raise InfeasibleError(f"{self.where(t)}: {reason}", step=t)
        known = win.tabulated(t, c, m, te)  # a candidate's numbers, computed once for the cycle
        p_b, co2_rate = known or (float(win.battery_power_w(t, c, m, te)), float(win.co2_rate_g_per_s(t, c, m, te)))
        slot = 2 * c + int(ENGINE_FUELLED[int(m)])
        before = int(self.slot_before[t] if previous_slot is None else previous_slot)
        pulse_j = float(self.transitions.battery_j[t, before, slot])  # TR.1-TR.4
        soc_start = self.soc_after_transition(soc, pulse_j)            # TR.5
        pack = self.pack_over_step(t, polarisation_v)
        i_b, soc_next, reason = battery_step(pack, soc_start, p_b, self.req.step_s)
        if reason:
            after = f" (after the {pulse_j / 1000:.2f} kJ of a {self._change(before, slot)})" if pulse_j else ""
            raise InfeasibleError(f"{self.where(t)}: {reason}{after}", step=t)
        u1 = self.polarisation_v[t] if polarisation_v is None else polarisation_v
        return {"column": c, "mode": int(m), "motor_torque_nm": te, "battery_current_a": i_b, "battery_power_w": p_b,
                "co2_g": co2_rate * self.req.step_s, "soc_next": soc_next,
                "polarisation_next_v": self.vehicle.battery.polarisation_after_v(u1, i_b, self.req.step_s),
                "slot": slot, "transition_battery_j": pulse_j, "soc_after_transition": soc_start}

    def _change(self, before: int, slot: int) -> str:
        """A change of slot in words, for messages: an engine start and/or a shift."""
        G = self.req.n_gears
        what = []
        if before % 2 == 0 and slot % 2 == 1:
            what.append("engine start")
        if before // 2 < G and slot // 2 < G and before // 2 != slot // 2:
            what.append(f"shift {before // 2 + 1} -> {slot // 2 + 1}")
        return " and ".join(what) or "change of slot"

    def view(self, t: int, soc: float, previous_gear: int, previous_slot: int | None = None) -> StepView:
        """What a causal strategy is shown of step ``t``.

        Parameters
        ----------
        t : int
            The step.
        soc : float
            The SoC at its start.
        previous_gear : int
            The gear of the previous command (0: neutral, or before the first step).
        previous_slot : int, optional
            The slot of the previous command; default the one the drive came from (:attr:`slot_before`).

        Returns
        -------
        StepView
        """
        req, s = self.req, self.settings
        before = int(self.slot_before[t] if previous_slot is None else previous_slot)
        pulses = self.transitions.battery_j[t, before].copy()  # (S,): this step's row only
        return StepView(step=t, time_s=float(req.time_s[t]), step_s=req.step_s, speed_mps=float(req.speed_mps[t]),
                        acceleration_mps2=float(req.acceleration_mps2[t]), grade_m_per_m=float(req.grade_m_per_m[t]),
                        standstill=bool(req.standstill[t]), required_torque_nm=req.torque_nm[t], speed_radps=req.speed_radps[t],
                        driveable=self.driveable[t], soc=soc, previous_gear=previous_gear, soc_min=s.soc_min,
                        soc_max=s.soc_max, soc_target=s.initial_soc, polarisation_v=float(self.polarisation_v[t]),
                        battery=self.pack_over_step(t), previous_slot=before, transition_battery_j=pulses,
                        wheel_torque_nm=float(req.wheel_torque_nm[t]))

    def run(self, strategy: Strategy, with_reference: bool = True, enforce_window: bool = True) -> OptimizationResult:
        """Run a strategy through the cycle: ``reset`` once, then ``control`` in every step through
        the causal view, each command judged by :meth:`evaluate` and the SoC carried forward
        (eqs. 2.10, 2.8); the decisions become a result as the DP's do.

        Parameters
        ----------
        strategy : Strategy
            The strategy instance (its ``name`` names the result's method).
        with_reference : bool
            Attach the conventional reference car's CO2 (``result.reference``).
        enforce_window : bool
            Refuse a step whose SoC leaves the settings' window (by more than SOC_TOL).

        Returns
        -------
        OptimizationResult
            The strategy's operation, its CO2 and SoC, as an optimisation's result.

        Raises
        ------
        InfeasibleError
            A command breaks a rule or a limit (:meth:`evaluate`), or the SoC leaves the window.
        CausalityError
            The strategy reads a later step, or the route without a declared preview.
        """
        started = time.perf_counter()
        n = self.req.n_steps
        s = self.settings
        soc = np.empty(n + 1)
        soc[0] = s.initial_soc
        self.polarisation_v = u1 = np.zeros(n + 1)  # an RC pack starts rested (U_1 = 0)
        self._pack = (-1, None)
        rows = []
        present = CausalSimulator(self, strategy)
        present._clock.whole = present._preview  # a declared preview sizes its plans on the whole route
        try:
            strategy.reset(present)
        finally:
            present._clock.whole = False
        prev = 0
        self.slot_before = np.full(n, self.transitions.initial_slot, np.int64)
        for t in range(n):
            present._clock.present = t
            if t > 0:
                self.slot_before[t] = rows[-1]["slot"]
            cmd = strategy.control(self.view(t, soc[t], prev), present)
            e = self.evaluate(t, cmd, soc[t])  # the pulse of a start or a shift first (TR.5), then the step
            soc[t + 1] = e["soc_next"]
            u1[t + 1] = e["polarisation_next_v"]
            if enforce_window and not s.soc_min - SOC_TOL <= soc[t + 1] <= s.soc_max + SOC_TOL:
                raise InfeasibleError(f"{strategy.name}: {self.req.where(t)}: SoC {soc[t + 1]:.4f} leaves the "
                                      f"window [{s.soc_min}, {s.soc_max}]", step=t)
            rows.append(e)
            prev = cmd.gear
        col = lambda k, dtype=float: np.array([row[k] for row in rows], dtype=dtype)  # noqa: E731
        co2 = col("co2_g")
        column, mode = col("column", np.int64), col("mode", np.int64)
        tr = Trajectory(column=column, mode=mode, motor_torque_nm=col("motor_torque_nm"),
                        battery_current_a=col("battery_current_a"), battery_power_w=col("battery_power_w"), soc=soc,
                        co2_g=co2, objective_g=float(co2.sum()), counts=transition_counts(self.problem, column, mode))
        notes = [f"causal strategy '{strategy.name}' simulated forward through the DP's models and limits"]
        if s.transitions == "physics":
            notes.append("engine starts and gear shifts paid by the battery at the start of their step (the motor spins "
                         "the engine up and brings the gearbox input to its new speed: workbench.models.transitions, "
                         "TR.1-TR.5)")
        bat = self.vehicle.battery
        if bat.has_polarisation_state:
            notes.append(f"first-order RC battery (R_1 = {bat.polarisation_resistance_ohm:.4g} Ohm, tau = "
                         f"{bat.polarisation_time_constant_s:g} s, eqs. RC.1-RC.3 of workbench.models.battery_model): its "
                         "polarisation voltage carried from step to step, from 0 (a rested pack)")
        res = build_result(self.problem, tr, strategy.name, notes, time.perf_counter() - started)
        if bat.has_polarisation_state:
            res.counts.update(polarisation_final_v=float(u1[-1]), polarisation_max_abs_v=float(np.max(np.abs(u1))))
        if with_reference:
            from ..models.conventional import vehicle_reference

            res.reference = vehicle_reference(self.vehicle, self.cycle, s.step_s, s.kinematics)
        return res


def transition_counts(problem, column, mode) -> dict:
    """The engine starts and gear shifts of a drive and what they cost by physics (TR.1-TR.4 of
    :mod:`workbench.models.transitions`), whether the run paid them or not: the counts a result
    shows beside its figures.

    Parameters
    ----------
    problem : workbench.solvers.base.Problem
        The prepared problem (its windows, settings and cached transition energies).
    column, mode : array_like
        (n,) the column and mode of every step.

    Returns
    -------
    dict
        ``transitions`` ("physics": paid; "free": the paper's assumption, not paid),
        ``transition_starts`` and ``transition_shifts`` (the trip starting in neutral with the
        engine at rest, so an engine running in the first step is a start), ``start_energy_j`` and
        ``shift_energy_j`` [J] (the mechanical energy: spinning the engine up with the clutch's slip;
        the change of the gearbox input's kinetic energy, upshifts negative), ``transition_battery_j``
        [J] (the battery's extra energy for them) and ``transition_battery_paid_j`` [J] (what the run
        took from the battery for them: 0 with free transitions).
    """
    paid = problem.settings.transitions == "physics"
    if paid:
        energies = problem.transitions
    else:  # what they would cost: the energies of "physics", kept with the problem's shared tables as Problem.transitions keeps them
        energies = problem.shared.get(("transitions", "physics"))
        if energies is None:
            energies = problem.shared[("transitions", "physics")] = slot_energies(problem.windows, free=False)
    count = count_transitions(energies, np.asarray(column, np.int64), np.asarray(mode, np.int64))
    battery_j = float(count.battery_j.sum())
    return {"transitions": problem.settings.transitions, "transition_starts": count.starts,
            "transition_shifts": count.shifts, "start_energy_j": count.start_energy_j,
            "shift_energy_j": count.shift_energy_j, "transition_battery_j": battery_j,
            "transition_battery_paid_j": battery_j if paid else 0.0}


def simulate(vehicle: Vehicle | str, cycle: DriveCycle | str, strategy: Strategy, settings: Settings | None = None,
             **kw) -> OptimizationResult:
    """Run a causal strategy forward through the vehicle on a cycle (:meth:`Simulator.run`).

    Parameters
    ----------
    vehicle : Vehicle or str
        The hybrid, or the name or path of its vehicle file.
    cycle : DriveCycle or str
        The cycle, or the name or path of a cycle file.
    strategy : Strategy
        The strategy instance.
    settings : Settings, optional
        The step, the SoC window and the initial SoC (default: ``Settings()``).
    **kw
        ``with_reference`` and ``enforce_window`` of :meth:`Simulator.run`.

    Returns
    -------
    OptimizationResult
        The strategy's operation.

    Raises
    ------
    InputError
        A vehicle or cycle that cannot be loaded, or bad settings.
    InfeasibleError
        A command breaks a rule or a limit, or the SoC leaves the window.
    CausalityError
        The strategy reads a later step.
    """
    return Simulator(load_vehicle(vehicle), load_cycle(cycle), settings).run(strategy, **kw)
