"""The settings of an optimisation: the solver's options and the problem posed (the step, the SoC
window and its ends, the method and its resolution, driveability terms, the kinematics), besides
vehicle and cycle. The vehicle's physics (its recuperation share, standstill charging, limits) is
the vehicle's: a variant changes it (``workbench.models.design.variant``), never a setting."""

from __future__ import annotations

import difflib
import math
import numbers
from dataclasses import dataclass, fields, replace

from ..errors import InputError

MAX_GEARS = 1000  # the stage tables store columns as int16 and slots as 2 * column + 1

# the kind of every field: checked before any other rule, so that a string, a NaN or a boolean
# never reaches a comparison (or passes one silently: NaN > 0 is False, NaN < 0 too)
_REALS = {"step_s", "soc_min", "soc_max", "shift_penalty_g", "start_penalty_g", "min_shift_interval_s",
          "charging_efficiency"}
_OPTIONAL_REALS = {"level_current_a", "soc_initial", "grid_co2_g_per_kwh", "corridor_soc", "fuel_price_eur_per_kg",
                   "electricity_price_eur_per_kwh"}
_OPTIONAL_COUNTS = {"soc_levels", "voltage_blocks"}
_COUNTS = {"torque_points"}
_FLAGS = {"no_shift_when_braking", "augmented", "error_estimate", "prescribed_gears"}


def _real(name, value):
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputError("settings", name, f"{value!r} is not a number")
    if not math.isfinite(float(value)):
        raise InputError("settings", name, f"{value!r} is not a finite number")


def _count(name, value):
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(float(value)) \
            or float(value) != int(value):
        raise InputError("settings", name, f"{value!r} is not a whole number")


@dataclass(frozen=True)
class Settings:
    """The solver's options and the problem posed, besides the vehicle and the cycle (frozen;
    :func:`dataclasses.replace` or ``optimize(..., field=value)`` changes a field).

    Parameters
    ----------
    step_s : float
        The time step of the DP [s]; the cycle is resampled to it.
    soc_min : float
        The lowest SoC allowed in every step (a fraction of the capacity, 0..1).
    soc_max : float
        The highest SoC allowed in every step.
    soc_levels : int, optional
        Intervals of the SoC window (``soc_levels + 1`` levels); None: from ``level_current_a``
        or the method's default (:meth:`~workbench.solvers.base.Solver.default_levels`).
    level_current_a : float, optional
        The discharge current of one SoC level per step (eq. 4.1) [A], instead of ``soc_levels``;
        None: the method's default.
    soc_initial : float, optional
        The SoC at the start; None: the window's centre.
    final_soc : str or float or tuple of float
        The end condition: "sustain" (at least the initial SoC), "free", a target SoC (at least
        it), or a window (lo, hi) the final SoC must lie in.
    method : str, optional
        A name in :data:`workbench.solvers.registry.METHODS`; None: 'mixed' ('exact' where the
        driveability terms need the augmented DP).
    voltage_blocks : int, optional
        The level methods' blocks of neighbouring SoC levels, in each of which the battery's U_i
        and R_i (eq. 2.10) are those at the block's centre; None: one per 0.01 of SoC.
    torque_points : int
        The grid method's motor-torque control points per gear.
    shift_penalty_g : float
        Driveability (exact method): the CO2-equivalent cost of a gear shift [g].
    start_penalty_g : float
        Driveability: the CO2-equivalent cost of an engine start [g].
    no_shift_when_braking : bool
        Driveability: no gear shift in a step whose wheel torque is negative.
    min_shift_interval_s : float
        Driveability: at least this long between two gear shifts [s].
    augmented : bool
        Force the DP augmented by the previous gear and engine state (also without penalties).
    error_estimate : bool
        Solve at half and a quarter of the resolution too: the discretisation error estimate.
    kinematics : str
        The stage kinematics of the required torques
        (:data:`workbench.models.longitudinal.KINEMATICS`): "mean" or "forward".
    prescribed_gears : bool
        Hold the cycle's gear column: the DP chooses only the mode and the motor torque.
    transitions : str, optional
        What engine starts and gear shifts cost (:mod:`workbench.models.transitions`): "physics"
        (the energy to spin the engine up and to bring the gearbox input to its new speed, given
        by the motor from the battery) or "free" (the paper's assumption); None: the method's
        default ("physics"; the exact method, the paper's, can only take "free").
    grid_co2_g_per_kwh : float, optional
        A plug-in hybrid's charge-depleting problem: the CO2 intensity of the grid's electricity
        [g/kWh]. The objective is then the engine's (tank-to-wheel) CO2 plus the grid's CO2 of the
        electricity that recharges the pack from its final SoC to its initial one after the trip
        (:func:`workbench.solvers.base.grid_electricity_j`; a credit where it ends higher). Needs
        an end that is not 'sustain' ('free', a target or a window). None: electricity not counted.
    charging_efficiency : float
        The share of the grid's electricity that reaches the pack's internal voltage when it is
        recharged (charger and the pack's resistance at a slow charge), in (0, 1]; read only with
        ``grid_co2_g_per_kwh`` or ``electricity_price_eur_per_kwh``. Default 0.9, a usual on-board
        AC charger.
    fuel_price_eur_per_kg : float, optional
        With ``electricity_price_eur_per_kwh``: the fuel's price [EUR/kg] (CNG is sold by the kg;
        gasoline at 1.80 EUR/l is 1.80 / 0.745 = 2.42 EUR/kg).
    electricity_price_eur_per_kwh : float, optional
        With ``fuel_price_eur_per_kg``: the grid's electricity price at the socket [EUR/kWh].
        Together they make a charge-depleting problem's objective money: the DP then minimises
        the fuel's cost plus the cost of the electricity that recharges the pack from its final
        SoC to its initial one (:func:`workbench.solvers.base.electricity_weight_g_per_kwh`); the
        engine must know its fuel's CO2 per gram (:attr:`Engine.co2_g_per_g_fuel`). With
        ``grid_co2_g_per_kwh`` too, the grid's CO2 is reported but not minimised. Needs an end
        that is not 'sustain'. None: the objective is CO2. A trip that ends above its initial SoC
        is credited the electricity it saves the next charge, at the same price (as the grid's
        CO2 is): where the engine's electricity is cheaper than the socket's, the optimum charges
        from the engine, and a trip that starts low can cost less than nothing. To forbid ending
        higher, give ``final_soc`` a window whose top is the initial SoC.
    corridor_soc : float, optional
        The mixed method coarse to fine: solve at a quarter of the levels, then at the levels
        only within this much SoC of the coarse optimum, widened where the fine optimum meets the
        corridor's edge (:meth:`workbench.solvers.mixed.MixedSolver.solve_in_corridor`): for a
        large pack (a plug-in's window) the work of the fine pass is the corridor's, not the
        window's. None: the whole window.

    Notes
    -----
    The fields are checked by :meth:`validate` (called by
    :func:`~workbench.solvers.optimize.prepare`), not when the object is made.
    """

    step_s: float = 0.5
    soc_min: float = 0.55
    soc_max: float = 0.65
    soc_levels: int | None = None   # intervals of the window (soc_levels + 1 points); None: from level_current_a
    level_current_a: float | None = None  # the battery current of one level per step (eq. 4.1); None: the method's default
    soc_initial: float | None = None  # None: the window's centre
    final_soc: str | float | tuple = "sustain"  # "sustain" | "free" | a target SoC (at least) | a window (lo, hi)
    method: str | None = None       # a name in workbench.solvers.registry.METHODS; None: 'mixed' ('exact' with driveability)
    voltage_blocks: int | None = None  # level methods: SoC blocks for U_i and R_i; None: one per 0.01 of SoC
    torque_points: int = 21         # grid method: motor-torque control points per gear
    shift_penalty_g: float = 0.0    # driveability (exact method): CO2-equivalent cost of a gear shift
    start_penalty_g: float = 0.0    # ... of an engine start
    no_shift_when_braking: bool = False
    min_shift_interval_s: float = 0.0  # at least this long between two gear shifts
    augmented: bool = False         # force the DP augmented by previous gear and engine state
    error_estimate: bool = True     # solve twice and four times coarser too: the discretisation error estimate
    kinematics: str = "mean"        # stage kinematics (models.longitudinal.KINEMATICS): "mean" or "forward"
    prescribed_gears: bool = False  # hold the cycle's gear column: the DP chooses only mode and motor torque
    transitions: str | None = None  # starts and shifts: "physics" (models.transitions), "free" (the paper); None: the method's
    grid_co2_g_per_kwh: float | None = None  # charge depletion: the grid's CO2 of the electricity that recharges the pack; None: not counted
    charging_efficiency: float = 0.9  # the grid's electricity reaching the pack's internal voltage (with grid_co2_g_per_kwh)
    corridor_soc: float | None = None  # mixed method, coarse to fine: the fine pass within this SoC of the coarse optimum
    fuel_price_eur_per_kg: float | None = None  # with electricity_price_eur_per_kwh: the objective is money
    electricity_price_eur_per_kwh: float | None = None  # at the socket, with the charging efficiency

    # fields added later, left out of the fingerprint at their old behaviour's value (a stored study stays valid)
    FINGERPRINT_UNLESS = {"fuel_price_eur_per_kg": None, "electricity_price_eur_per_kwh": None}

    @property
    def objective(self) -> str:
        """What the DP minimises: 'money' (the fuel's and the grid's electricity's cost, with
        ``fuel_price_eur_per_kg`` and ``electricity_price_eur_per_kwh``) or 'co2' (the engine's CO2,
        plus the grid's with ``grid_co2_g_per_kwh``)."""
        return "co2" if self.fuel_price_eur_per_kg is None else "money"

    @property
    def counts_grid(self) -> bool:
        """Whether the objective counts the grid's electricity that recharges the pack after the
        trip (a charge-depleting problem: a grid intensity or an electricity price given)."""
        return self.grid_co2_g_per_kwh is not None or self.electricity_price_eur_per_kwh is not None

    @property
    def is_augmented(self) -> bool:
        """Whether the DP must be augmented by the previous gear and engine state: ``augmented``,
        or any driveability penalty or constraint set."""
        return (self.augmented or self.shift_penalty_g > 0 or self.start_penalty_g > 0 or self.no_shift_when_braking
                or self.min_shift_interval_s > 0)

    def check_types(self):
        """Every field of the right kind and finite: the first check of :meth:`validate`.

        Raises
        ------
        InputError
            A number that is not one (a string, a boolean, NaN, inf), a count that is not whole,
            a flag that is not True or False, a method that is not a name, a final window that is
            not two numbers, or a kinematics that is not one of KINEMATICS; naming the field.
        """
        for name in _REALS:
            _real(name, getattr(self, name))
        for name in _OPTIONAL_REALS:
            if getattr(self, name) is not None:
                _real(name, getattr(self, name))
        for name in _COUNTS:
            _count(name, getattr(self, name))
        for name in _OPTIONAL_COUNTS:
            if getattr(self, name) is not None:
                _count(name, getattr(self, name))
        for name in _FLAGS:
            if not isinstance(getattr(self, name), bool):
                raise InputError("settings", name, f"{getattr(self, name)!r} is not True or False")
        if self.method is not None and not isinstance(self.method, str):
            raise InputError("settings", "method", f"{self.method!r} is not a method name")
        if isinstance(self.final_soc, (tuple, list)):
            if len(self.final_soc) != 2:
                raise InputError("settings", "final_soc", f"{self.final_soc!r}: a window is two SoC values (lo, hi)")
            for x in self.final_soc:
                _real("final_soc", x)
        elif not isinstance(self.final_soc, str):
            _real("final_soc", self.final_soc)
        from ..models.longitudinal import KINEMATICS

        if self.kinematics not in KINEMATICS:
            raise InputError("settings", "kinematics", f"{self.kinematics!r} is not one of {list(KINEMATICS)}")
        from ..models.transitions import TRANSITIONS

        if self.transitions is not None and (not isinstance(self.transitions, str) or self.transitions not in TRANSITIONS):
            raise InputError("settings", "transitions", f"{self.transitions!r} is not one of {list(TRANSITIONS)}")

    def validate(self):
        """Check the settings as a whole (after :meth:`check_types`): a positive step, a SoC window
        0 <= soc_min < soc_max <= 1 with the initial SoC and the end condition inside it, at least 2
        levels, a positive level current, a registered method, at least one voltage block and two
        torque points, no negative penalty or shift interval, a method that supports the
        driveability terms where they are set, a grid intensity that is not negative and only with
        an end that is not 'sustain', both prices or none (a positive fuel price, an electricity
        price that is not negative, an end that is not 'sustain'), and a charging efficiency in (0, 1].

        Raises
        ------
        InputError
            The first rule broken, naming the field and the reason.
        """
        from .registry import METHODS, solver

        self.check_types()
        where = "settings"
        if self.step_s <= 0:
            raise InputError(where, "step_s", f"{self.step_s} must be positive")
        if not 0 <= self.soc_min < self.soc_max <= 1:
            raise InputError(where, "SoC window", f"[{self.soc_min}, {self.soc_max}] must satisfy 0 <= min < max <= 1")
        if self.soc_levels is not None and self.soc_levels < 2:
            raise InputError(where, "soc_levels", f"{self.soc_levels} must be at least 2")
        if self.level_current_a is not None and not self.level_current_a > 0:
            raise InputError(where, "level_current_a", f"{self.level_current_a} must be positive")
        if self.method is not None and self.method not in METHODS:
            raise InputError(where, "method", f"'{self.method}' is not one of {sorted(METHODS)}")
        s0 = self.initial_soc
        if not self.soc_min <= s0 <= self.soc_max:
            raise InputError(where, "soc_initial", f"{s0} lies outside the window [{self.soc_min}, {self.soc_max}]")
        if isinstance(self.final_soc, (tuple, list)):
            lo, hi = (float(x) for x in self.final_soc)
            if not self.soc_min <= lo < hi <= self.soc_max:
                raise InputError(where, "final_soc", f"the window [{lo}, {hi}] must satisfy {self.soc_min} <= lo < hi <= "
                                 f"{self.soc_max} (the SoC window)")
        elif not (self.final_soc in ("sustain", "free") or isinstance(self.final_soc, (int, float))):
            raise InputError(where, "final_soc", f"{self.final_soc!r} is not 'sustain', 'free', a number or a window (lo, hi)")
        if isinstance(self.final_soc, (int, float)) and not self.soc_min <= self.final_soc <= self.soc_max:
            raise InputError(where, "final_soc", f"target {self.final_soc} lies outside the window [{self.soc_min}, {self.soc_max}]")
        if (self.voltage_blocks is not None and self.voltage_blocks < 1) or self.torque_points < 2:
            raise InputError(where, "voltage_blocks/torque_points", "must be >= 1 and >= 2")
        if self.min_shift_interval_s < 0:
            raise InputError(where, "min_shift_interval_s", f"{self.min_shift_interval_s} must not be negative")
        if self.shift_penalty_g < 0 or self.start_penalty_g < 0:
            raise InputError(where, "shift_penalty_g/start_penalty_g", "penalties must not be negative")
        if self.grid_co2_g_per_kwh is not None:
            if self.grid_co2_g_per_kwh < 0:
                raise InputError(where, "grid_co2_g_per_kwh", f"{self.grid_co2_g_per_kwh} must not be negative [g CO2/kWh]")
            if isinstance(self.final_soc, str) and self.final_soc == "sustain":
                raise InputError(where, "grid_co2_g_per_kwh", "a charge-sustaining end ('sustain') draws nothing from the "
                                 "grid: give final_soc 'free', a target or a window for a charge-depleting problem")
        prices = (self.fuel_price_eur_per_kg, self.electricity_price_eur_per_kwh)
        if (prices[0] is None) != (prices[1] is None):
            given, missing = (("fuel_price_eur_per_kg", "electricity_price_eur_per_kwh") if prices[1] is None
                              else ("electricity_price_eur_per_kwh", "fuel_price_eur_per_kg"))
            raise InputError(where, missing, f"the objective in money needs both prices: {given} is given, {missing} is not")
        if prices[0] is not None:
            if not self.fuel_price_eur_per_kg > 0:
                raise InputError(where, "fuel_price_eur_per_kg", f"{self.fuel_price_eur_per_kg} must be positive [EUR/kg] "
                                 "(free fuel leaves nothing to minimise but the electricity)")
            if self.electricity_price_eur_per_kwh < 0:
                raise InputError(where, "electricity_price_eur_per_kwh", f"{self.electricity_price_eur_per_kwh} must not "
                                 "be negative [EUR/kWh]")
            if isinstance(self.final_soc, str) and self.final_soc == "sustain":
                raise InputError(where, "electricity_price_eur_per_kwh", "a charge-sustaining end ('sustain') draws nothing "
                                 "from the grid: give final_soc 'free', a target or a window for a charge-depleting problem")
        if self.corridor_soc is not None:
            if not 0 < self.corridor_soc <= 1:
                raise InputError(where, "corridor_soc", f"{self.corridor_soc} must lie in (0, 1] (a half-width of SoC)")
            if self.chosen_method != "mixed":
                raise InputError(where, "corridor_soc", f"the corridor is the mixed method's; method {self.chosen_method!r} "
                                 "solves the whole window")
        if not 0 < self.charging_efficiency <= 1:
            raise InputError(where, "charging_efficiency", f"{self.charging_efficiency} must lie in (0, 1]")
        if self.is_augmented and not solver(self.chosen_method).supports_driveability:
            raise InputError(where, "method", f"driveability penalties and constraints need a method that supports them "
                                              f"({sorted(m for m in METHODS if solver(m).supports_driveability)})")

    @property
    def chosen_method(self) -> str:
        """The method: the one given, or the registry's default (workbench.solvers.registry.default_method:
        'mixed', or 'exact' where driveability penalties or constraints need the DP augmented by the
        previous gear and engine state)."""
        if self.method is not None:
            return self.method
        from .registry import default_method

        return default_method(self.is_augmented)

    @property
    def initial_soc(self) -> float:
        """The SoC at the start: ``soc_initial``, or the window's centre (rounded to 1e-12)."""
        return round(0.5 * (self.soc_min + self.soc_max), 12) if self.soc_initial is None else float(self.soc_initial)

    @property
    def blocks(self) -> int:
        """The voltage blocks of the level methods: as given, or one per 0.01 of the SoC window."""
        return self.voltage_blocks or max(1, int(round((self.soc_max - self.soc_min) / 0.01)))

    @property
    def delta_soc(self) -> float:
        """The SoC between two levels: (soc_max - soc_min) / soc_levels.

        Raises
        ------
        ValueError
            The levels are not fixed yet (``soc_levels`` None: :func:`~workbench.solvers.prepare` fixes them).
        """
        if self.soc_levels is None:
            raise ValueError("the settings' resolution is not resolved yet (workbench.solvers.prepare does that)")
        return (self.soc_max - self.soc_min) / self.soc_levels


#: keys that were settings once and are the vehicle's physics now, with where they are set
VEHICLE_KEYS = {"recuperation_share": "[hybrid] recuperation_share in its file, variant(vehicle, "
                                      "{'hybrid.recuperation_share': x}), --vary hybrid.recuperation_share=x, or "
                                      "dataclasses.replace(vehicle, recuperation_share=x) in Python"}


def with_overrides(settings: "Settings | None", overrides: dict) -> Settings:
    """``settings`` (or the defaults) with the keyword overrides of ``optimize(..., soc_levels=500)``;
    a key that is no setting is an error with the nearest name, never a TypeError or ignored."""
    names = [f.name for f in fields(Settings)]
    for key in overrides:
        if key in VEHICLE_KEYS:
            raise InputError("settings", key, f"is the vehicle's, not a solver option: change the vehicle ({VEHICLE_KEYS[key]})")
        if key not in names:
            close = difflib.get_close_matches(key, names, n=1, cutoff=0.6)
            hint = f"; did you mean '{close[0]}'?" if close else f"; the settings are {names}"
            raise InputError("settings", key, f"unknown setting{hint}")
    return replace(settings or Settings(), **overrides)
