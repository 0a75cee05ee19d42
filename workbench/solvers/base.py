"""What every solver takes and gives: the :class:`Problem` (vehicle, cycle, settings, the
required torques and the power-train windows, prepared once) and the :class:`Trajectory` of
decisions it found. The result builder (:mod:`workbench.solvers.result`) turns a trajectory into
an :class:`~workbench.solvers.result.OptimizationResult` for any solver."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import progress
from ..models.cycle import DriveCycle
from ..models.longitudinal import RequiredTorques
from ..models.powertrain import PowertrainWindows
from ..models.vehicle import Vehicle
from ..units import J_PER_KWH  # re-exported here: the grid's electricity in kWh
from .settings import Settings


@dataclass(frozen=True)
class Problem:
    """What every solver and the simulator work on, prepared once by
    :func:`workbench.solvers.optimize.prepare` (frozen; a coarser solve is
    ``dataclasses.replace(problem, settings=...)``).

    Parameters
    ----------
    vehicle : Vehicle
        The hybrid, checked by the rules of a vehicle file.
    cycle : DriveCycle
        The cycle or route.
    settings : Settings
        Validated, with the SoC resolution fixed (``soc_levels`` set) and the method chosen.
    required : RequiredTorques
        The required torques and speeds of every step in every gear (eqs. 2.1-2.5).
    windows : PowertrainWindows
        The power train's rules for every step, column and mode (ch. 4): torque windows,
        battery power and CO2 flow of a decision.
    shared : dict
        A place for tables that do not depend on the resolution (not compared, not shown; no
        built-in solver fills it at present).
    """

    vehicle: Vehicle
    cycle: DriveCycle
    settings: Settings
    required: RequiredTorques
    windows: PowertrainWindows
    shared: dict = field(default_factory=dict, compare=False, repr=False)  # tables that do not depend on the resolution

    @property
    def transitions(self):
        """What a start or a shift costs at every step (workbench.models.transitions.TransitionEnergies):
        zero with ``settings.transitions == "free"`` (the paper's assumption); :meth:`transitions_of`."""
        return self.transitions_of(self.settings.transitions or "physics")

    def transitions_of(self, kind: str):
        """The TransitionEnergies of ``kind``, computed once (kept in ``shared``, which a coarser
        solve's ``dataclasses.replace`` carries along).

        Parameters
        ----------
        kind : str
            "physics" (workbench.models.transitions, TR.1-TR.4) or "free" (zeros).

        Returns
        -------
        workbench.models.transitions.TransitionEnergies
            Shapes (n, S, S) [J].
        """
        from ..models.transitions import slot_energies

        key = ("transitions", kind)
        if key not in self.shared:
            self.shared[key] = slot_energies(self.windows, free=kind == "free")
        return self.shared[key]

    @property
    def soc_grid(self) -> np.ndarray:
        """The SoC levels soc_min + k delta_soc, k = 0..soc_levels, shape (soc_levels + 1,)."""
        s = self.settings
        return s.soc_min + s.delta_soc * np.arange(s.soc_levels + 1)

    @property
    def initial_level(self) -> int:
        """The level of the initial SoC (the exact method starts on it; it must be a level)."""
        s = self.settings
        return int(round((s.initial_soc - s.soc_min) / s.delta_soc))

    def check_initial_on_a_level(self):
        """InputError unless the initial SoC is a level (the exact method's transitions land on levels).

        Raises
        ------
        InputError
            The initial SoC lies more than 1e-9 from every level.
        """
        s = self.settings
        if abs(self.soc_grid[self.initial_level] - s.initial_soc) > 1e-9:
            from ..errors import InputError

            raise InputError("settings", "soc_initial", f"{s.initial_soc} lies between the levels of the exact method "
                             f"({s.soc_levels} levels over [{s.soc_min}, {s.soc_max}], one every {s.delta_soc:.6g}); choose "
                             "soc_levels so that it falls on one, or use method 'mixed' or 'grid'")


@dataclass
class Trajectory:
    """The decisions of every step (shape (n,), SoC (n+1,)) and what they cost: what
    :meth:`Solver.solve` returns; :func:`workbench.solvers.result.build_result` makes the result.

    Parameters
    ----------
    column : numpy.ndarray of int
        The gear index of each step (gear - 1), or the neutral column n_gears at standstill.
    mode : numpy.ndarray of int
        The :class:`~workbench.models.powertrain.Mode` of each step.
    motor_torque_nm : numpy.ndarray
        The motor's torque at its shaft [N m].
    battery_current_a : numpy.ndarray
        The battery current [A], positive charging (eq. 2.10).
    battery_power_w : numpy.ndarray
        The battery terminal power [W], positive charging.
    soc : numpy.ndarray
        The SoC at every sample, shape (n + 1,).
    co2_g : numpy.ndarray
        The CO2 of each step [g].
    objective_g : float
        What the solver minimised [g]: the CO2, plus the driveability penalties where there are any.
    counts : dict
        The solver's own figures (levels, transitions, ...), copied into the result's counts.
    rounded : numpy.ndarray of bool, optional
        The steps where the solver used its rounding rule (the exact method's fixed currents
        rounded to a level); None: none.
    decision_tables : object
        The exact method's DecisionTables for continuations (None otherwise).
    end_correction_g : float
        The CO2 equivalent of the charge the final SoC lacks against its target [g]: the mixed
        method's soft charge-sustaining end (:func:`soft_final_values`) prices it at the marginal
        price of charge; 0 where the end is met.
    """

    column: np.ndarray            # gear index, or the neutral column G at standstill
    mode: np.ndarray              # workbench.models.powertrain.Mode
    motor_torque_nm: np.ndarray
    battery_current_a: np.ndarray
    battery_power_w: np.ndarray
    soc: np.ndarray
    co2_g: np.ndarray             # per step
    objective_g: float            # what the solver minimised (CO2, plus penalties where there are any)
    counts: dict = field(default_factory=dict)
    rounded: np.ndarray | None = None   # the step used a solver's rounding rule
    decision_tables: object = None
    end_correction_g: float = 0.0  # the price of the charge the end lacks (the mixed method's soft end)

    @property
    def corrected_co2_g(self) -> float:
        """The CO2 of the decisions [g] with the end correction: what a result's headline shows."""
        return float(np.sum(self.co2_g)) + self.end_correction_g


class Solver:
    """A method of solving the problem. Subclasses set ``name``, their ``assumptions`` and
    implement :meth:`solve`; they may change the default resolution and what 'coarser' means.

    A new method is a subclass registered in :data:`workbench.solvers.registry.METHODS` (one line
    there, or an entry point of the group ``workbench.solvers``); it is built without arguments
    and must pass :func:`workbench.contracts.check_solver`.

    Class attributes
    ----------------
    name : str
        The method's name in results and messages.
    label : str
        A longer name for tables and figures.
    supports_driveability : bool
        Whether the method takes the driveability terms (shift and start penalties).
    assumptions : tuple of str
        What the method assumes, written into every result it gives.
    work_rate_per_s : float
        State transitions a second the time guard assumes [1/s] (low on purpose).
    final_soc_tolerance_levels : float
        How far below its target the final SoC may lie, in SoC levels.
    replay_hint : str
        What to tell the user when a result of the method does not replay.
    study_settings : tuple of str
        The settings besides the SoC levels that :meth:`coarser` coarsens too.
    """

    name = "solver"
    label = "solver"
    supports_driveability = False
    #: what its model can price of starts and shifts (workbench.models.transitions), the first its
    #: default: a method that does not hold the previous slot as a state takes them free (the paper's)
    transitions = ("free",)
    assumptions: tuple = ()
    #: state transitions a second the time guard (:func:`check_work`) assumes, low on purpose (a
    #: third to a tenth of what a 2-core machine does), so that its estimate is an upper figure;
    #: a method without its own figure gets the slowest built-in's
    work_rate_per_s: float = 6e6
    #: how far below its target the method's final SoC may lie, in SoC levels (the exact method
    #: rounds to levels: half a level); the replay check and the contract suite allow this much
    final_soc_tolerance_levels: float = 0.0
    #: what to tell the user when a result of the method does not replay (empty: nothing)
    replay_hint: str = ""
    #: the settings besides the SoC levels that the method coarsens in its resolution study
    #: (shown in every row of the study)
    study_settings: tuple = ()
    #: the names of the kernels (workbench.solvers.kernels) a solve compiles, for the "compiling"
    #: message (workbench.solvers.jit.announce_compilation); none: the message counts only the rules
    compiled_kernels: tuple = ()
    #: the method's colour in the figures (a CSS colour); None: one of workbench.viz.plots' palette
    colour: str | None = None
    #: the SoC level counts of the grid-convergence study (workbench.studies.analysis.grid_convergence);
    #: empty: a quarter, a half, once and twice the method's default levels on the study's vehicle
    convergence_levels: tuple = ()
    #: the design-study planner's (workbench.studies.design.solve_seconds) measured work over the
    #: counted transitions (:meth:`planned_transitions_per_state`), the reference cars, the stage
    #: costs and the replay included; a method without its own figure gets the largest built-in's
    study_work_factor: float = 2.0
    #: the rate [transitions/s] the planner assumes (None: :attr:`work_rate_per_s`, the time
    #: guard's) and the seconds it adds per time step (tables, forward pass)
    planning_rate_per_s: float | None = None
    planning_s_per_step: float = 0.0

    @classmethod
    def planned_transitions_per_state(cls, settings: Settings, vehicle) -> float:
        """The transitions the design-study planner counts per (time step, SoC level) at
        ``settings`` (SoC levels fixed): for a level method, the level steps the battery can make
        in a step, up to twice the motor's largest battery current each way (eq. 4.1).

        Parameters
        ----------
        settings : Settings
            The solver options, with the SoC levels fixed.
        vehicle : Vehicle
            The vehicle (its battery's peak currents and its motor's largest battery current).

        Returns
        -------
        float
            Transitions per time step and SoC level (a method with other decisions overrides it).
        """
        from . import resolution

        bat = vehicle.battery
        di = resolution.level_current_a(settings, bat)
        i_motor = resolution.motor_battery_current_a(vehicle)
        return (min(bat.peak_discharge_current_a, 2 * i_motor) + min(bat.peak_charge_current_a, 2 * i_motor)) / di + 1

    @classmethod
    def planned_seconds(cls, settings: Settings, vehicle, n_steps: float) -> float:
        """An upper figure of one solve's time [s] at ``settings`` (SoC levels fixed) over
        ``n_steps`` time steps, without the error estimate: the counted transitions times
        :attr:`study_work_factor` at the planner's rate, and :attr:`planning_s_per_step` a step.

        Parameters
        ----------
        settings : Settings
            The solver options, with the SoC levels fixed.
        vehicle : Vehicle
            The vehicle (see :meth:`planned_transitions_per_state`).
        n_steps : float
            Time steps of the cycle.

        Returns
        -------
        float
            The planned time of one solve [s].
        """
        rate = cls.planning_rate_per_s if cls.planning_rate_per_s is not None else cls.work_rate_per_s
        x = settings.soc_levels + 1
        return n_steps * x * cls.planned_transitions_per_state(settings, vehicle) * cls.study_work_factor / rate + (
            n_steps * cls.planning_s_per_step)

    @classmethod
    def default_levels(cls, settings: Settings, vehicle) -> int:
        """The SoC levels when the user fixes none: the default level current (see resolution).

        The default level current is 1/24 of the motor's largest battery current, at most a
        quarter of the pack's current limit
        (:func:`workbench.solvers.resolution.default_level_current_a`); the levels are the
        window's charge over the charge of that current in one step (eq. 4.1), rounded up, at least 2.

        Parameters
        ----------
        settings : Settings
            The settings (their SoC window and step).
        vehicle : Vehicle
            The vehicle (its motor's largest current and its battery's capacity).

        Returns
        -------
        int
            SoC intervals over the window (``soc_levels``; there are ``soc_levels + 1`` levels).
        """
        from .resolution import default_level_current_a, levels_for_current

        return levels_for_current(settings, vehicle.battery, default_level_current_a(vehicle))

    @classmethod
    def coarser(cls, settings: Settings) -> Settings:
        """The same problem at half the resolution (for the error estimate).

        Parameters
        ----------
        settings : Settings
            The settings of the result whose error is estimated.

        Returns
        -------
        Settings
            The same settings with half the SoC levels (at least 2); a subclass may coarsen more
            (the grid method halves its motor-torque points too).
        """
        from dataclasses import replace

        return replace(settings, soc_levels=max(settings.soc_levels // 2, 2))

    @classmethod
    def finer_controls(cls, settings: Settings) -> Settings | None:
        """The same problem with a finer control grid and the same SoC levels, for a method whose
        decisions lie on a grid of its own (the error estimate solves it too: a coarser study can
        agree with itself while the control grid's error is large); None for a method whose
        decisions are continuous.

        Parameters
        ----------
        settings : Settings
            The solver options of the solve to refine.

        Returns
        -------
        Settings or None
            The settings of the finer control grid, or None (the base class: no control grid).
        """
        return None

    def solve(self, problem: Problem, say) -> Trajectory:
        """The least-CO2 decisions of the problem: the method itself, implemented by each subclass.

        Parameters
        ----------
        problem : Problem
            The vehicle, cycle, settings (with the SoC resolution fixed), the required torques and
            the power train's windows (:func:`workbench.solvers.optimize.prepare`).
        say : callable
            Takes a line of text: progress of long runs.

        Returns
        -------
        Trajectory
            The decisions of every step, the SoC at every sample and the CO2 of every step [g]; the
            result builder and the replay check take it from there.

        Raises
        ------
        NotImplementedError
            Always, in the base class.
        """
        raise NotImplementedError


def end_window(settings) -> tuple[float | None, float]:
    """The end condition of the settings as (lowest, highest) final SoC, read once for every
    solver and controller: 'sustain' is (the initial SoC, soc_max), 'free' (None, soc_max), a
    target x (x, soc_max), a window (lo, hi) itself.

    Parameters
    ----------
    settings : Settings
        Its ``final_soc``, ``initial_soc`` and ``soc_max`` are read.

    Returns
    -------
    lowest : float or None
        The least final SoC (a fraction of the capacity); None for a free end.
    highest : float
        The largest final SoC.
    """
    f = settings.final_soc
    if isinstance(f, (tuple, list)):
        return float(f[0]), float(f[1])
    if f == "free":
        return None, float(settings.soc_max)
    return (float(settings.initial_soc) if f == "sustain" else float(f)), float(settings.soc_max)


def final_target(problem: Problem) -> float | None:
    """The SoC the end of the cycle must reach, at least (None: free end); see :func:`end_window`."""
    return end_window(problem.settings)[0]


def final_ceiling(problem: Problem) -> float:
    """The SoC the end of the cycle must not exceed: the window's upper end, else the SoC window's."""
    return end_window(problem.settings)[1]


def grid_electricity_j(battery, settings, soc_final):
    """The grid's electricity [J] that recharges the pack from ``soc_final`` to the initial SoC
    after the trip (a plug-in hybrid's charge-depleting problem): the energy the internal voltage
    stores between them over the coulombic and the charging efficiency (eqs. 2.7, 2.8:
    :meth:`~workbench.models.components.Battery.grid_energy_j`); negative (a credit) where the trip ends above
    its initial SoC. Vectorised over ``soc_final``.

    Parameters
    ----------
    battery : Battery
    settings : Settings
        Its initial SoC and ``charging_efficiency``.
    soc_final : array_like
        The SoC at the end of the trip [-].

    Returns
    -------
    numpy.ndarray or float
    """
    return battery.grid_energy_j(soc_final, settings.initial_soc, settings.charging_efficiency)


def grid_co2_g(battery, settings, soc_final):
    """The grid's CO2 [g] of :func:`grid_electricity_j` at ``settings.grid_co2_g_per_kwh`` (0
    where it is None: the electricity not counted). Vectorised over ``soc_final``. What the result
    reports; what the DP minimises is :func:`grid_term_g` (the same, unless the objective is money)."""
    if settings.grid_co2_g_per_kwh is None:
        return np.zeros_like(np.asarray(soc_final, float)) if np.ndim(soc_final) else 0.0
    return grid_electricity_j(battery, settings, soc_final) * (settings.grid_co2_g_per_kwh / J_PER_KWH)


def fuel_price_eur_per_g_co2(vehicle, settings) -> float | None:
    """The money objective's exchange rate: what one gram of the engine's CO2 costs in fuel
    [EUR/g] (``settings.fuel_price_eur_per_kg`` over 1000 g and the fuel's CO2 per gram burnt,
    :attr:`~workbench.models.components.Engine.co2_g_per_g_fuel`); None where the objective is CO2.

    Raises
    ------
    InputError
        The objective is money and the engine does not know its fuel's CO2 per gram.
    """
    if settings.objective != "money":
        return None
    per_g_fuel = vehicle.engine.co2_g_per_g_fuel
    if per_g_fuel is None or not per_g_fuel > 0:
        from ..errors import InputError

        raise InputError(f"the engine {vehicle.engine.name!r}", "co2_g_per_g_fuel", "the objective in money "
                         "(fuel_price_eur_per_kg) needs the fuel's CO2 per gram burnt, and this engine does not know it: "
                         "give its map the lines '# fuel_lhv_mj_per_kg' and '# co2_g_per_mj', or a fuel map with [engine] "
                         "co2_g_per_g_fuel")
    return settings.fuel_price_eur_per_kg / (1000.0 * per_g_fuel)


def electricity_weight_g_per_kwh(vehicle, settings) -> float | None:
    """What one kWh from the grid adds to the objective, in the objective's grams: the grid's CO2
    intensity ``grid_co2_g_per_kwh`` where the objective is CO2; where it is money, the grams of
    the engine's CO2 whose fuel costs what one kWh costs,

        w = electricity price / fuel price per g CO2 = 1000 c_fuel p_el / p_fuel  [g/kWh],

    so that minimising CO2_fuel + w E_grid minimises p_fuel m_fuel + p_el E_grid (the two differ by
    the positive factor :func:`fuel_price_eur_per_g_co2`). None: the grid's electricity is not
    counted (a charge-sustaining problem)."""
    if settings.objective == "money":
        return settings.electricity_price_eur_per_kwh / fuel_price_eur_per_g_co2(vehicle, settings)
    return settings.grid_co2_g_per_kwh


def grid_term_g(vehicle, settings, soc_final):
    """The objective's term for the grid's electricity that recharges the pack from ``soc_final``
    to the initial SoC after the trip [g, the objective's grams]: :func:`grid_electricity_j` times
    :func:`electricity_weight_g_per_kwh`; 0 where it is not counted. Vectorised over
    ``soc_final``; every solver's terminal value and every result's objective use it."""
    w = electricity_weight_g_per_kwh(vehicle, settings)
    if w is None:
        return np.zeros_like(np.asarray(soc_final, float)) if np.ndim(soc_final) else 0.0
    return grid_electricity_j(vehicle.battery, settings, soc_final) * (w / J_PER_KWH)


def grid_price_g_per_soc(vehicle, settings) -> float | None:
    """The grid's price of a unit of SoC [g per unit of SoC, the objective's grams]: the term
    (:func:`grid_term_g`) of recharging from the window's bottom to the initial SoC, over that
    SoC. A plug-in's charge is worth this while the bottom does not bind (the free end's
    co-state); the strategies take it as their price of charge. None where the grid's
    electricity is not counted or the initial SoC is the bottom."""
    if electricity_weight_g_per_kwh(vehicle, settings) is None or not settings.initial_soc > settings.soc_min:
        return None
    return float(grid_term_g(vehicle, settings, settings.soc_min)) / (settings.initial_soc - settings.soc_min)


def study_objective_g(problem: Problem, trajectory: "Trajectory") -> float:
    """What the DP minimised for ``trajectory``, the value every row of the resolution study
    compares [g]: the decisions' CO2 with the soft end's correction
    (:attr:`Trajectory.corrected_co2_g`) and the grid's electricity where it is counted
    (:func:`grid_term_g`: its CO2, or its cost in grams of fuel CO2 where the objective is money);
    :attr:`~workbench.solvers.result.OptimizationResult.objective_g_per_km` times the distance."""
    return trajectory.corrected_co2_g + float(grid_term_g(problem.vehicle, problem.settings, float(trajectory.soc[-1])))


def trajectory_co2_g(problem: Problem, trajectory: "Trajectory") -> float:
    """The CO2 a result of ``trajectory`` shows as its headline [g]: the decisions' CO2 with the
    soft end's correction and the grid's CO2 of recharging where a grid intensity is given
    (:func:`grid_co2_g`); equal to :func:`study_objective_g` unless the objective is money."""
    return trajectory.corrected_co2_g + float(grid_co2_g(problem.vehicle.battery, problem.settings, float(trajectory.soc[-1])))


def final_boundary_value(problem: Problem, end_soc: float, first_level: float) -> float:
    """The terminal value at the lowest end SoC ``end_soc`` where it lies above the grid's first
    level (the boundary line's last point): the grid's electricity of recharging from there in the
    objective's grams (:func:`grid_term_g`; 0 where it is not counted); NaN where the end is the grid's first level (a node of the grid)."""
    if not end_soc > first_level:
        return np.nan
    return float(grid_term_g(problem.vehicle, problem.settings, end_soc))


def final_values(problem: Problem, soc_grid) -> np.ndarray:
    """The terminal condition V_n on a SoC grid, written once for the level solvers: 0 where the
    end may lie (at or above the target, and at most the ceiling), infinity elsewhere; with a grid
    intensity or prices (a charge-depleting problem) the grid's electricity of recharging from each
    level to the initial SoC (:func:`grid_term_g`) where the end may lie.

    Both ends are taken with a margin of 1e-12 of SoC; a free end starts at the grid's first level.

    Parameters
    ----------
    problem : Problem
        Its settings give the end window (:func:`end_window`).
    soc_grid : numpy.ndarray
        The SoC levels, ascending, shape (levels,).

    Returns
    -------
    numpy.ndarray
        V_n [g CO2] at each level, shape (levels,): 0.0 (or the grid's term) or inf.

    Raises
    ------
    InputError
        No level of the grid lies in the end window (too few levels for a narrow final window).
    """
    target = final_target(problem)
    end = soc_grid[0] if target is None else max(target, soc_grid[0])
    ok = (soc_grid >= end - 1e-12) & (soc_grid <= final_ceiling(problem) + 1e-12)
    if not ok.any():
        from ..errors import InputError

        raise InputError("settings", "final_soc", f"no SoC level lies in the final window {list(problem.settings.final_soc)} "
                         f"(levels every {soc_grid[1] - soc_grid[0]:.2g}); use more levels or a wider window")
    return np.where(ok, grid_term_g(problem.vehicle, problem.settings, soc_grid), np.inf)


def soft_end_applies(settings) -> bool:
    """Whether the end condition of ``settings`` is the default charge-sustaining one, which the
    mixed method prices softly (:func:`soft_final_values`); a target, a window or a free end the
    user gives stays as given (hard).

    Parameters
    ----------
    settings : Settings
        Its ``final_soc`` is read.

    Returns
    -------
    bool
        True for ``final_soc == "sustain"``.
    """
    return isinstance(settings.final_soc, str) and settings.final_soc == "sustain"


def soft_final_values(problem: Problem, soc_grid, price_g_per_soc: float, band_levels: float) -> np.ndarray:
    """The soft charge-sustaining terminal value on a SoC grid: V_n = 0 at or above the target (as
    :func:`final_values`), price (target - SoC) over a band of ``band_levels`` SoC levels below it,
    infinity below the band.

    The hard end (0 or inf) makes V near the end a step function of the SoC, which the mixed
    method's interpolation between levels smooths; its forward pass then finds itself a fraction
    of a level short of the target and buys it with a burst of standstill charging (issue 26).
    Priced at the marginal price of charge, a fraction of a level left short costs what it is worth.

    Parameters
    ----------
    problem : Problem
        Its settings give the target (:func:`end_window`) and the level spacing.
    soc_grid : numpy.ndarray
        The SoC levels, ascending, shape (levels,).
    price_g_per_soc : float
        The price of charge [g CO2 per unit of SoC], positive.
    band_levels : float
        The width of the band below the target [SoC levels], positive.

    Returns
    -------
    numpy.ndarray
        V_n [g CO2] at each level, shape (levels,).
    """
    target = final_target(problem)
    v = final_values(problem, soc_grid)
    if target is None:
        return v
    inside = (soc_grid < target - 1e-12) & (soc_grid >= soft_end_lowest_soc(problem, band_levels) - 1e-12)
    return np.where(inside, price_g_per_soc * (target - soc_grid), v)


def soft_end_lowest_soc(problem: Problem, band_levels: float) -> float:
    """The lowest final SoC of the soft end (:func:`soft_final_values`): ``band_levels`` levels below
    the target, at least the grid's first level.

    Parameters
    ----------
    problem : Problem
        Its settings give the target and the level spacing (a charge-sustaining end).
    band_levels : float
        The band [SoC levels].

    Returns
    -------
    float
        The SoC (a fraction of the capacity).
    """
    s = problem.settings
    return max(float(final_target(problem)) - band_levels * float(s.delta_soc), float(s.soc_min))


def soc_corrected_co2_g(co2_g: float, price_g_per_soc: float, soc_final: float, soc_reference: float) -> float:
    """CO2 with the difference of the final SoC from a reference SoC charged (below it) or
    credited (above it) at a price of charge: co2 - price (SoC_final - SoC_reference) [g]. The one
    rule of every SoC correction (workbench.control.compare, the mixed method's soft end).

    Parameters
    ----------
    co2_g : float
        The CO2 of the operation [g].
    price_g_per_soc : float
        The price of charge [g CO2 per unit of SoC].
    soc_final, soc_reference : float
        The final SoC and the SoC it is compared with (fractions of the capacity).

    Returns
    -------
    float
        The corrected CO2 [g].
    """
    return co2_g - price_g_per_soc * (soc_final - soc_reference)


PROGRESS_STEPS = 4000  # routes longer than this report the backward recursion in chunks
CHUNK_STATE_STEPS = 2_000_000  # states x time steps of one backward range (about 0.1-0.5 s of work)


def chunks(n: int, size: int = 2000):
    """(start, end) step ranges from the end of the cycle backwards."""
    ends = list(range(n, 0, -size))
    return [(max(e - size, 0), e) for e in ends]


def backward_chunks(problem: "Problem", say, what: str = "backward recursion"):
    """The step ranges of a backward recursion, from the end of the cycle to its start, with a
    progress bar (workbench.progress: in a terminal, for work longer than half a second) or, on
    long routes without a bar, a progress line per range."""
    n, time_s = problem.required.n_steps, problem.required.time_s
    shown = progress.enabled()
    levels = problem.settings.soc_levels + 1
    desc = f"{problem.cycle.name}: {what}, {levels} levels"
    # Ctrl-C reaches Python between two ranges: keep each to a fraction of a second of work
    # (about CHUNK_STATE_STEPS states x steps), and to 500 steps where a bar shows the progress
    size = int(min(500 if shown else 2000, max(1, CHUNK_STATE_STEPS // levels)))
    said = 0  # tenths of the recursion reported so far (one line per tenth, however small the ranges)
    with progress.bar(n, desc, unit="step") as bar:
        for t_start, t_end in chunks(n, size):
            yield t_start, t_end
            bar.update(t_end - t_start)
            done = (n - t_start) / n
            if n > PROGRESS_STEPS and not shown and int(10 * done) > said:
                said = int(10 * done)
                say(f"  {what} {100 * done:5.1f} % (t = {time_s[t_start]:g} s)")


TABLE_MEMORY_LIMIT_BYTES = 2 * 2**30  # the largest stage and cost-to-go tables a solver allocates


MEMORY_LIMIT_ENV = "WORKBENCH_MEMORY_LIMIT_GIB"


def table_memory_limit_bytes() -> float:
    """TABLE_MEMORY_LIMIT_BYTES, or the environment's WORKBENCH_MEMORY_LIMIT_GIB (a machine with more memory)."""
    import os

    text = os.environ.get(MEMORY_LIMIT_ENV, "").strip()
    if not text:
        return TABLE_MEMORY_LIMIT_BYTES
    try:
        gib = float(text)
    except ValueError:
        gib = float("nan")
    if not gib > 0:  # inf: no limit (as WORKBENCH_TIME_LIMIT_MIN)
        from ..errors import InputError

        raise InputError(MEMORY_LIMIT_ENV, text, "is not a positive number of GiB")
    return gib * 2**30


TIME_LIMIT_ENV = "WORKBENCH_TIME_LIMIT_MIN"
TIME_LIMIT_MIN = 60.0  # the longest a solve may be estimated to take before it is refused
SAY_ESTIMATE_ABOVE_S = 30.0


def time_limit_min() -> float:
    """TIME_LIMIT_MIN, or the environment's WORKBENCH_TIME_LIMIT_MIN (inf: no limit) [min]: the
    longest a solve, or a design study, may be estimated to take before it is refused."""
    import os

    text = os.environ.get(TIME_LIMIT_ENV, "").strip()
    try:
        limit_min = float(text) if text else TIME_LIMIT_MIN
    except ValueError:
        limit_min = float("nan")
    if not limit_min > 0:
        from ..errors import InputError

        raise InputError(TIME_LIMIT_ENV, text, "is not a positive number of minutes")
    return limit_min


def check_work(problem: Problem, transitions: float, what: str, say=None, method: str = "mixed") -> float:
    """The time a solve of about ``transitions`` state transitions is estimated to take at most:
    refused with the estimate and the option that lifts it beyond WORKBENCH_TIME_LIMIT_MIN
    (default TIME_LIMIT_MIN, 60 min; inf: no limit), said beforehand when it is longer than
    SAY_ESTIMATE_ABOVE_S. Returns it [s]. The work rate is the method's
    (``Solver.work_rate_per_s`` of the registry's class)."""
    from .registry import solver

    limit_min = time_limit_min()
    estimate_s = float(transitions) / solver(method).work_rate_per_s
    s = problem.settings
    if estimate_s > 60 * limit_min:
        from ..errors import InputError

        raise InputError("settings", "resolution", f"{what}: about {transitions:.3g} state transitions ({problem.required.n_steps} "
                         f"steps x {s.soc_levels + 1} SoC levels), estimated at up to "
                         f"{f'{estimate_s:.1f} s' if estimate_s < 120 else f'{estimate_s / 60:.0f} min'}; use a larger "
                         f"level_current_a, a coarser step or a narrower window (the limit is {limit_min:g} min; "
                         f"{TIME_LIMIT_ENV} lifts it)")
    if estimate_s > SAY_ESTIMATE_ABOVE_S and say is not None:
        say(f"{what}: about {transitions:.3g} state transitions, estimated at up to {estimate_s:.0f} s")
    return estimate_s


def check_table_memory(problem: Problem, nbytes: float, what: str):
    """InputError before a solver allocates more than the table memory limit for its tables."""
    limit = table_memory_limit_bytes()
    if nbytes > limit:
        from ..errors import InputError

        s = problem.settings
        slots = ""
        if s.transitions == "physics":  # the slot of the step before as a state: S times the tables
            slots = (f" (with starts and shifts priced the tables hold the {problem.transitions.n_slots} slots of the step "
                     f"before: transitions='free' needs 1/{problem.transitions.n_slots} of it)")
        depleting = ""
        if s.method != "grid" and (s.grid_co2_g_per_kwh is not None or s.fuel_price_eur_per_kg is not None):
            depleting = ("; for a charge-depleting trip, method='grid' with soc_levels=100 and torque_points=21: its levels "
                         "span the window, not the charge, so its cost does not grow with the pack (the 10.5 kWh plug-in "
                         "over the Vail route: 8 s and 1.1 GB, benchmarks/bench_plugin.py)")
        raise InputError("settings", "resolution", f"{what} would take {nbytes / 2**30:.3g} GiB ({problem.required.n_steps} "
                         f"steps x {s.soc_levels + 1} SoC levels){slots}; use a larger level_current_a, a coarser step or a "
                         f"narrower window (the limit is {limit / 2**30:.3g} GiB; {MEMORY_LIMIT_ENV} lifts it){depleting}")
