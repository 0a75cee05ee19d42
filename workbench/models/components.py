"""Component models: combustion engine (CO2 map), electric motor (current map), battery.

Sign conventions, stated once for the whole package:

* torques and speeds are those of the machine's own shaft; positive torque drives the vehicle;
* motor current ``motor_current_a`` (eq. 2.6) is the DC current the motor/inverter *draws* at the
  measuring voltage ``u_meas_v``: positive when motoring, negative when generating;
* battery current ``battery_current_a`` follows the paper (eq. 2.7): positive *charges* the
  battery; the battery terminal power ``battery_power_w = U_term * I`` is therefore positive when
  charging (this is the ``P_em`` of eq. 2.10).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..units import AS_PER_AH, J_PER_MJ, RAD_PER_S_PER_RPM, S_PER_H, W_PER_KW
from .tables import read_grid, read_table

if TYPE_CHECKING:  # annotations only: the compiled rules are imported where they are used
    from .battery_model import BatteryModel

U_MEAS_RANGE_V = (6.0, 2000.0)  # a DC bus: from a 12 V starter to the largest traction inverters
#: an inverter's efficiency ([motor] inverter_efficiency, Motor.with_inverter): below this a share
#: was given as a fraction of a per cent, or the inverter is no traction inverter
INVERTER_EFFICIENCY_RANGE = (0.5, 1.0)
INVERTER_EFFICIENCY_WHY = "an inverter passes 0.9-0.99 of the power it converts (a share, not a percentage)"
MAX_CO2_G_PER_S = 1000.0  # a map cell beyond this is a unit error (a 400 kW truck engine emits about 70 g/s)
MAX_CO2_G_PER_MJ = 150.0  # CO2 per MJ of fuel energy: hydrogen 0, methane 55-56, gasoline 73, diesel 74, coal about 95
CO2_G_PER_MJ_EXAMPLES = "about 56 for natural gas, 73.4 for gasoline, 74 for diesel"
#: the largest brake efficiency a map point may imply (mechanical power over fuel power): the best
#: engines in production reach 0.40-0.45 at their best point, large marine diesels about 0.5
MAX_BRAKE_EFFICIENCY = 0.5
#: the least a map's best point may reach: car engines have 0.25-0.45 at their best point, small
#: utility engines about 0.2; a best point below this is a map whose CO2 flow is too large (g/h, mg/s)
MIN_PEAK_BRAKE_EFFICIENCY = 0.15
TYPICAL_PEAK_BRAKE_EFFICIENCY = 0.35  # for the factor the messages name


def _locked(a: np.ndarray) -> bool:
    """Whether nobody can write ``a``'s memory: it and every array it views are read-only, and
    the memory is its own or immutable bytes (a read-only view of a caller's writable array is
    not: the caller changes it through the array it holds)."""
    while isinstance(a, np.ndarray):
        if a.flags.writeable:
            return False
        a = a.base
    return a is None or isinstance(a, bytes)


def frozen_array(value, dtype=float) -> np.ndarray:
    """A read-only array of ``value``: the array itself if it is locked already, else a copy.

    Components and cycles are shared (loaded once per file content, see :func:`tables.cached_load`,
    and passed between solvers); an array a caller could change in place would change every later
    user's vehicle. Arrays the caller passes in are copied, never locked under their feet. The
    copy is handed out as a read-only view of a read-only array, so that its WRITEABLE flag
    cannot be set again (numpy lets the owner of the memory do that)."""
    if isinstance(value, np.ndarray) and (dtype is None or value.dtype == dtype) and _locked(value):
        return value
    a = np.array(value, dtype=dtype, copy=True)
    a.flags.writeable = False
    view = a.view()
    view.flags.writeable = False
    return view


def freeze_arrays(obj, names) -> None:
    """Replace the array fields ``names`` of a frozen dataclass by read-only arrays (None stays)."""
    for name in names:
        value = getattr(obj, name)
        if value is None:
            continue
        try:
            kind = np.asarray(value).dtype.kind
            array = frozen_array(value, None if kind in "iub" else float)
        except (TypeError, ValueError):  # not numbers: kept as given, for the checks to name (check_vehicle)
            array = np.array(value, dtype=object)
            array.flags.writeable = False
        object.__setattr__(obj, name, array)


def _check_increasing(path, name, x):
    if len(x) < 2:  # one row: a curve over speed (or SoC) needs two points
        raise InputError(path, f"column '{name}'", f"{len(x)} row: a curve needs at least two {name} points")
    bad = np.nonzero(np.diff(x) <= 0)[0]
    if bad.size:
        raise InputError(path, f"column '{name}'", f"not strictly increasing at {x[bad[0]]} -> {x[bad[0] + 1]}")


def _axis_problem(values, name: str) -> str | None:
    a = np.asarray(values)
    if a.ndim != 1 or a.size < 2 or a.dtype.kind not in "iuf":
        return f"{name} is not a 1-D array of at least two numbers"
    if not np.all(np.isfinite(a)):
        return f"{name} has NaN or infinite values"
    if np.any(np.diff(a) <= 0):
        k = int(np.nonzero(np.diff(a) <= 0)[0][0])
        return f"{name} is not strictly increasing at {a[k]:g} -> {a[k + 1]:g}"
    return None


#: a fall of the CO2 flow as the torque rises at a speed, tolerated up to this share of the row's
#: range (its largest minus its smallest flow on the operated points): the noise of a measured
#: map at low load. A map whose rows or torque axis are reversed falls by its whole range.
MAX_CO2_DIP_SHARE = 0.02


def operated_points(engine: "Engine") -> np.ndarray:
    """Which points of the CO2 map an operating point can interpolate from, (speeds, torques) bool.

    The engine runs at torques from 0 N m (below, the fuel is cut off: the map is read at 0) to its
    full-load torque, at speeds up to its maximum speed; bilinear interpolation at (w, T) reads
    the four points around it. So point (i, j) is used when some speed between its neighbouring
    speeds (rows i - 1 and i + 1) lies below the maximum speed, and some torque between its
    neighbouring torques lies in [0, the highest full-load torque over those speeds]."""
    rows = np.asarray(engine.speed_radps, float)
    cols = np.asarray(engine.torque_nm, float)
    fl_w = np.asarray(engine.full_load_speed_radps, float)
    fl_t = np.asarray(engine.full_load_torque_nm, float)
    top = float(engine.max_speed_radps)
    n = len(rows)
    lo = np.concatenate([[-np.inf], rows[:-1]])  # the neighbouring speeds of each row
    hi = np.concatenate([rows[1:], [np.inf]])
    speed_used = lo < top
    t_top = np.empty(n)
    for i in range(n):  # the highest full-load torque between the neighbouring speeds (the curve's own knots count)
        a, b = max(lo[i], rows[0], fl_w[0]), min(hi[i], top, max(rows[-1], fl_w[-1]))
        knots = fl_w[(fl_w > a) & (fl_w < b)]
        t_top[i] = float(np.max(np.interp(np.concatenate([[a, b], knots]), fl_w, fl_t)))
    below = np.concatenate([[-np.inf], cols[:-1]])  # the neighbouring torques of each column
    above = np.concatenate([cols[1:], [np.inf]])
    return speed_used[:, None] & (below[None, :] < t_top[:, None]) & (above[None, :] > 0)


def co2_dips(engine: "Engine", used: np.ndarray | None = None) -> dict:
    """Where the CO2 flow falls as the torque rises at a speed, on the operated points.

    At each speed the flow of every point is compared with the largest flow at a lower torque of
    that speed: a dip within MAX_CO2_DIP_SHARE of the row's range is tolerated (noise), a deeper
    one refused (:func:`check_engine`).

    Returns
    -------
    dict
        ``refused``: (row, column of the higher flow, column) of the first refused dip, or None;
        ``n_refused``; ``n_tolerated``, ``largest_g_per_s`` and ``largest_share`` (of its row's
        range) of the tolerated dips, and ``where`` (row, column) of the largest.
    """
    co2 = np.asarray(engine.co2_g_per_s, float)
    out = {"refused": None, "n_refused": 0, "n_tolerated": 0, "largest_g_per_s": 0.0, "largest_share": 0.0, "where": None}
    if used is None:
        if co2.shape != (np.size(engine.speed_radps), np.size(engine.torque_nm)) or not np.all(np.isfinite(co2)):
            return out  # not a map at all: check_engine names it (required_torques reads no CO2)
        used = operated_points(engine)
    masked = np.where(used, co2, -np.inf)
    running = np.maximum.accumulate(masked, axis=1)  # the largest flow at this or a lower torque
    before = np.concatenate([np.full((co2.shape[0], 1), -np.inf), running[:, :-1]], axis=1)
    drop = np.where(used & np.isfinite(before), before - co2, 0.0)
    span = np.max(masked, axis=1) - np.min(np.where(used, co2, np.inf), axis=1)  # the row's range on its operated points
    span = np.where(used.any(axis=1), span, 0.0)
    rounding = 1e-9 * max(1.0, float(np.max(np.abs(co2)))) if co2.size else 0.0
    refused = drop > MAX_CO2_DIP_SHARE * span[:, None] + rounding
    tolerated = (drop > rounding) & ~refused
    out.update(n_refused=int(refused.sum()), n_tolerated=int(tolerated.sum()))
    if refused.any():
        i, j = (int(k) for k in np.argwhere(refused)[0])
        j0 = int(np.nonzero(masked[i, :j] == before[i, j])[0][0])
        out["refused"] = (i, j0, j)
    if tolerated.any():
        share = np.where(tolerated, drop / np.where(span[:, None] > 0, span[:, None], 1.0), 0.0)
        i, j = np.unravel_index(int(np.argmax(share)), share.shape)
        out.update(largest_g_per_s=float(drop[i, j]), largest_share=float(share[i, j]), where=(int(i), int(j)))
    return out


def check_engine(engine: "Engine", map_source, full_load_source=None, own_grid=None, rule: str = "error") -> None:
    """The rules every engine obeys, loaded from files or built in Python.

    The arrays are finite and consistent (axes strictly increasing, the map of shape speeds x
    torques), the full-load and drag torques non-negative, the idle speed inside the speeds; the
    CO2 flow lies in [0, MAX_CO2_G_PER_S] and never falls as the torque rises at a speed (more work
    from less fuel); and the brake efficiency it implies with the fuel's ``co2_g_per_mj``,

        eta = P_mech / P_fuel = (omega T) / (co2_g_per_s / co2_g_per_mj * 1e6),

    is at most MAX_BRAKE_EFFICIENCY on every map point with positive power, and at least
    MIN_PEAK_BRAKE_EFFICIENCY at the map's best point. A map in kg/s, or divided by 10, implies an
    engine better than any built; one in g/h an engine far worse.

    Parameters
    ----------
    engine : Engine
    map_source, full_load_source : path or text
        Named in the messages (the map file and the full-load file, or the vehicle built in Python).
    own_grid : (speeds [rad/s], torques [N m]) or None
        The map file's own axes, for a message that tells a file's point from one that the
        extrapolation rule ``rule`` added.

    Raises
    ------
    InputError
        naming the source, the point (speed in rpm, torque in N m) and the reason.
    """
    fl_source = map_source if full_load_source is None else full_load_source
    for name, values in (("speed axis", engine.speed_radps), ("torque axis", engine.torque_nm)):
        problem = _axis_problem(values, name)
        if problem:
            raise InputError(map_source, name, problem)
    co2 = np.asarray(engine.co2_g_per_s, float)
    if co2.shape != (len(engine.speed_radps), len(engine.torque_nm)) or not np.all(np.isfinite(co2)):
        raise InputError(map_source, "co2_g_per_s", f"shape {co2.shape} or values: one finite CO2 flow per speed and "
                         f"torque ({len(engine.speed_radps)} x {len(engine.torque_nm)}) is needed")
    problem = _axis_problem(engine.full_load_speed_radps, "full-load speeds")
    if problem:
        raise InputError(fl_source, "speed_rpm", problem)
    n_fl = len(engine.full_load_speed_radps)
    for name in ("full_load_torque_nm", "drag_torque_nm"):
        v = np.asarray(getattr(engine, name), float)
        if v.shape != (n_fl,) or not np.all(np.isfinite(v)) or np.any(v < 0):
            raise InputError(fl_source, name, f"must be {n_fl} finite non-negative torques, one per full-load speed")
    for name, lo, hi in (("idle_speed_radps", 0.0, float(engine.full_load_speed_radps[-1])),
                         ("max_speed_radps", 0.0, float(engine.full_load_speed_radps[-1])), ("inertia_kg_m2", -1e-300, 1e3)):
        v = getattr(engine, name)
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not (lo < v <= hi + 1e-9 * abs(hi)):
            raise InputError(fl_source, name, f"{v!r} is not in ({lo:g}, {hi:g}]")
    if engine.fuel_cut_off not in FUEL_CUT_OFF_RULES:
        raise InputError(map_source, "[engine] fuel_cut_off", f"{engine.fuel_cut_off!r} is not one of {list(FUEL_CUT_OFF_RULES)}")
    rows, cols = np.asarray(engine.speed_radps, float), np.asarray(engine.torque_nm, float)

    def at(i, j):
        return f"speed {rows[i] / RAD_PER_S_PER_RPM:.6g} rpm, torque {cols[j]:.6g} N m"

    def how(i, j):
        if own_grid is None or (np.any(np.isclose(own_grid[0], rows[i])) and np.any(np.isclose(own_grid[1], cols[j]))):
            return ""
        return f" ({rule} extrapolation beyond the map)"

    if np.any(co2 > MAX_CO2_G_PER_S):
        i, j = np.argwhere(co2 > MAX_CO2_G_PER_S)[0]
        raise InputError(map_source, at(i, j), f"CO2 flow {co2[i, j]:.4g} g/s is beyond {MAX_CO2_G_PER_S:g} g/s (about 18 MW "
                         "of fuel power): grams per hour or milligrams per second?")
    if np.any(co2 < 0):
        i, j = np.argwhere(co2 < 0)[0]
        raise InputError(map_source, at(i, j), f"negative CO2 flow {co2[i, j]:g} g/s{how(i, j)}")
    used = operated_points(engine)
    # at every speed the fuel rises with the torque (a Willans line: friction plus work over
    # efficiency); a fall is more work from less fuel. Equal neighbours are kept (a clamped edge,
    # or the rounding of a table), and so is a dip of at most MAX_CO2_DIP_SHARE of the row's range
    # (measurement noise at low load; named in the result's assumptions, co2_dips). Only the
    # points an operating point interpolates from are checked: a rectangular map's cells above
    # the full-load curve are never used.
    dips = co2_dips(engine, used)
    if dips["refused"] is not None:
        i, j0, j = dips["refused"]
        raise InputError(map_source, f"speed {rows[i] / RAD_PER_S_PER_RPM:.6g} rpm, torque {cols[j0]:.6g} -> {cols[j]:.6g} N m",
                         f"the CO2 flow falls from {co2[i, j0]:.4g} to {co2[i, j]:.4g} g/s while the torque rises: more "
                         f"work from less fuel ({dips['n_refused']} such points, more than {100 * MAX_CO2_DIP_SHARE:g} % of "
                         f"the row's range, which measurement noise is not; is a row or the torque axis in the wrong "
                         f"order?){how(i, j)}")
    x = engine.co2_g_per_mj
    if isinstance(x, bool) or not isinstance(x, (int, float, np.floating)) or not (0 < x <= MAX_CO2_G_PER_MJ):
        raise InputError(map_source, "co2_g_per_mj", f"{x!r}: an engine needs its fuel's CO2 per MJ of fuel energy in "
                         f"(0, {MAX_CO2_G_PER_MJ:g}] ({CO2_G_PER_MJ_EXAMPLES}): the map's brake efficiency is checked "
                         "with it, and ECMS needs the fuel's CO2 per energy")
    W, T = np.meshgrid(rows, cols, indexing="ij")
    p_mech_w = W * T
    p_fuel_w = co2 / x * J_PER_MJ
    powered = (p_mech_w > 0) & used
    with np.errstate(divide="ignore", invalid="ignore"):
        eta = np.where(powered, p_mech_w / p_fuel_w, np.nan)
    if not powered.any():
        raise InputError(map_source, "torque axis", "no point of the map gives power (no positive torque at a positive speed "
                         "up to the full-load curve)")
    i, j = np.unravel_index(int(np.nanargmax(eta)), eta.shape)
    best = float(eta[i, j])
    if best > MAX_BRAKE_EFFICIENCY:
        factor = best / TYPICAL_PEAK_BRAKE_EFFICIENCY
        raise InputError(map_source, at(i, j), f"the CO2 flow {co2[i, j]:.4g} g/s and co2_g_per_mj {x:g} imply a brake "
                         f"efficiency of {best:.3g} ({p_mech_w[i, j] / W_PER_KW:.1f} kW of work from "
                         f"{p_fuel_w[i, j] / W_PER_KW:.1f} kW of fuel); no engine exceeds {MAX_BRAKE_EFFICIENCY:g}. The "
                         f"CO2 flow is about {factor:.3g} times too small for the power: a map in kg/s (1000 times), "
                         f"a wrong conversion (kg/h and g/s differ by 3.6) or a wrong co2_g_per_mj?{how(i, j)}")
    if best < MIN_PEAK_BRAKE_EFFICIENCY:
        factor = TYPICAL_PEAK_BRAKE_EFFICIENCY / best
        raise InputError(map_source, at(i, j), f"the map's best point has a brake efficiency of {best:.3g} (CO2 flow "
                         f"{co2[i, j]:.4g} g/s, co2_g_per_mj {x:g}); engines reach 0.2-0.45 at their best point. The CO2 "
                         f"flow is about {factor:.3g} times too large for the power: a map in g/h or mg/s, a wrong "
                         "conversion (kg/h and g/s differ by 3.6) or a wrong co2_g_per_mj?")


# =============================================================================================
# Combustion engine
# =============================================================================================
@dataclass(frozen=True)
class Engine:
    """CO2 mass flow over speed x torque, with full-load curve, idle speed and drag torque.

    ``co2_g_per_s[i, j]`` belongs to ``speed_radps[i]`` and ``torque_nm[j]``; bilinear in between.
    Negative engine torque (dragged engine) burns no fuel (fuel cut-off), or with
    ``fuel_cut_off = 'drag_torque'`` the fuel falls to 0 between 0 N m and minus the drag torque
    (:meth:`dragged_co2_g_per_s`). The paper's emissions map (chapter 2, "Combustion engine"); the
    engine's torque and speed come from the wheels by eqs. 2.3-2.5.

    Usually loaded from files (:meth:`from_files`), which checks it (:func:`check_engine`); frozen,
    its arrays read-only; variants with ``dataclasses.replace`` or :meth:`scaled`.

    Parameters
    ----------
    name : str
        The engine's name in results and figures (the map's ``# component`` line, or its file name).
    speed_radps : numpy.ndarray
        The map's speed axis [rad/s], strictly increasing, shape (S,).
    torque_nm : numpy.ndarray
        The map's torque axis [N m], strictly increasing, shape (T,).
    co2_g_per_s : numpy.ndarray
        The CO2 mass flow of the fuelled engine at each map point [g/s], shape (S, T).
    full_load_speed_radps : numpy.ndarray
        The speeds of the full-load curve [rad/s], strictly increasing, shape (F,).
    full_load_torque_nm : numpy.ndarray
        The full-load (largest) torque at those speeds [N m], >= 0, shape (F,).
    drag_torque_nm : numpy.ndarray
        The torque the unfuelled engine absorbs when dragged, at the full-load speeds [N m], given
        >= 0, shape (F,).
    idle_speed_radps : float
        The idle speed [rad/s].
    max_speed_radps : float
        The highest speed at which the engine turns [rad/s] (loaded: the lower of the full-load
        curve's and the map's last speed).
    inertia_kg_m2 : float
        The engine's inertia J_en of eq. 2.4 [kg m^2].
    source : str
        Where the map comes from (the map's ``# source`` line).
    co2_g_per_mj : float, optional
        The fuel's CO2 per MJ of its energy [g/MJ] (the map's ``# co2_g_per_mj`` line); the brake
        efficiency is checked with it and ECMS prices the fuel by it.
    co2_g_per_g_fuel : float, optional
        The fuel's CO2 per gram of fuel burnt [g/g]: a fuel map's ``[engine] co2_g_per_g_fuel``, or
        a CO2 map's ``# fuel_lhv_mj_per_kg`` times its ``# co2_g_per_mj``; a fuel price per kg
        (``Settings.fuel_price_eur_per_kg``) is converted by it. None: not known.
    extrapolated : tuple of str
        The grid lines ``[engine] map_extrapolation`` added to the map's own (:func:`cover_grid`).
    fuel_cut_off : str
        ``[engine] fuel_cut_off``: 'zero_torque' (no fuel below 0 N m) or 'drag_torque' (fuel cut
        off only at or below minus the drag torque).
    """

    name: str
    speed_radps: np.ndarray
    torque_nm: np.ndarray
    co2_g_per_s: np.ndarray
    full_load_speed_radps: np.ndarray
    full_load_torque_nm: np.ndarray
    drag_torque_nm: np.ndarray  # >= 0, torque absorbed when dragged unfuelled, on the full-load speeds
    idle_speed_radps: float
    max_speed_radps: float
    inertia_kg_m2: float
    source: str = ""
    co2_g_per_mj: float | None = None  # of the fuel, from the map's '# co2_g_per_mj' line (ECMS needs it)
    co2_g_per_g_fuel: float | None = None  # of the fuel burnt (a fuel price per kg is converted by it); None: not known
    extrapolated: tuple = ()  # the grid lines [engine] map_extrapolation added to the map's own
    # [engine] fuel_cut_off: 'zero_torque' (no fuel below 0 N m) or 'drag_torque' (fuel cut off only
    # at or below minus the drag torque, the fuel flow falling to 0 between 0 N m and there along
    # the map's own low-load line, see dragged_co2_g_per_s)
    fuel_cut_off: str = "zero_torque"

    ARRAYS = ("speed_radps", "torque_nm", "co2_g_per_s", "full_load_speed_radps", "full_load_torque_nm", "drag_torque_nm")

    def __post_init__(self):
        freeze_arrays(self, self.ARRAYS)

    def __setstate__(self, state):  # unpickled (a Dask worker): read-only again
        self.__dict__.update(state)
        freeze_arrays(self, self.ARRAYS)

    @classmethod
    def from_files(cls, map_path: Path, full_load_path: Path, co2_g_per_g_fuel: float | None = None,
                   extrapolation: str = "error") -> "Engine":
        """A CO2 map (``# values: co2_g_per_s``), or a fuel map (``# values: fuel_g_per_s``) with the
        fuel's CO2 per gram ``co2_g_per_g_fuel`` (the vehicle file's ``[engine] co2_g_per_g_fuel``).

        The map must cover what the engine is asked for: speeds from idle to the full-load curve's
        last speed, torques from 0 (the engine idling or running without load) to the full-load
        torque. ``extrapolation`` (``[engine] map_extrapolation``) says what happens where it
        does not: ``error`` (the default) refuses the map, ``clamp`` and ``linear`` extend it
        (:func:`cover_grid`), for example down to 0 N m from a map whose first column is 10 N m.

        Parameters
        ----------
        map_path : pathlib.Path
            The CO2 or fuel map (speed_rpm x torque_nm, with the metadata lines ``# values``,
            ``# co2_g_per_mj`` or, for a fuel map, ``# fuel_lhv_mj_per_kg``, and optionally
            ``# component`` and ``# source``).
        full_load_path : pathlib.Path
            The full-load curve (columns ``speed_rpm``, ``max_torque_nm`` and optionally
            ``drag_torque_nm``; metadata ``# idle_speed_rpm`` and ``# inertia_kg_m2``).
        co2_g_per_g_fuel : float, optional
            The fuel's CO2 per gram of fuel burnt [g/g], for a fuel map (``# values: fuel_g_per_s``)
            only; the map's fuel flow times this is the CO2 flow.
        extrapolation : str
            'error', 'clamp' or 'linear': the rule where the map does not cover what the engine is
            asked for.

        Returns
        -------
        Engine
            The engine, checked by :func:`check_engine`.

        Raises
        ------
        InputError
            Naming the file, the place and the reason: a file that cannot be read as a grid or a
            table (missing, not numbers, missing columns); a map that is neither a CO2 map nor a
            fuel map with its factor (or a factor given for a CO2 map), a factor that disagrees
            with the map's own heating value and CO2 per MJ, no ``# co2_g_per_mj`` (nor a heating
            value to derive it); a full-load speed column not strictly increasing, a negative
            full-load or drag torque, a drag torque above the largest full-load torque, an idle
            speed outside (0, the last full-load speed] or an inertia outside [0, 1000] kg m^2; a
            map short of the needed ranges with ``extrapolation = 'error'`` (or an unknown rule); or
            an engine that breaks a rule of :func:`check_engine`.
        """
        g = read_grid(map_path, "speed_rpm", "torque_nm")
        kind = g.metadata.get("values")
        if co2_g_per_g_fuel is not None and kind != "fuel_g_per_s":
            raise InputError(map_path, "metadata 'values'", f"{kind!r}: [engine] co2_g_per_g_fuel is given, but this is "
                             "not a fuel map ('# values: fuel_g_per_s'); remove the factor or give the fuel map")
        co2_per_mj = _optional_float(map_path, g.metadata, "co2_g_per_mj", lo=0.0, hi=MAX_CO2_G_PER_MJ)
        lhv = _optional_float(map_path, g.metadata, "fuel_lhv_mj_per_kg", lo=0.0, hi=200.0)
        per_g_fuel = lhv * co2_per_mj / 1000.0 if lhv is not None and co2_per_mj is not None else None  # MJ/kg x g/MJ
        if kind == "fuel_g_per_s" and co2_g_per_g_fuel is not None:
            if per_g_fuel is not None:  # ECMS prices fuel by the map's g/MJ
                own = per_g_fuel
                if abs(own / float(co2_g_per_g_fuel) - 1) > 0.01:
                    raise InputError(map_path, "metadata 'co2_g_per_mj'", f"{g.metadata['fuel_lhv_mj_per_kg']} MJ/kg x "
                                     f"{g.metadata['co2_g_per_mj']} g/MJ = {own:.4g} g CO2 per g fuel, but the vehicle file's "
                                     f"co2_g_per_g_fuel is {co2_g_per_g_fuel:g}: which fuel is it?")
            if co2_per_mj is None and lhv is not None:  # g CO2 per g fuel over MJ per kg fuel
                co2_per_mj = float(co2_g_per_g_fuel) * 1000.0 / lhv
            g = replace(g, values=g.values * float(co2_g_per_g_fuel))  # the CO2 of burning the fuel completely
            kind = "co2_g_per_s"
            per_g_fuel = float(co2_g_per_g_fuel)
        elif kind == "fuel_g_per_s":
            meta = g.metadata
            known = (f" (this map's own metadata give {meta['fuel_lhv_mj_per_kg']} MJ/kg x {meta['co2_g_per_mj']} g/MJ = "
                     f"{lhv * co2_per_mj / 1000:.4g})" if lhv is not None and co2_per_mj is not None else "")
            raise InputError(map_path, "metadata 'values'", f"'fuel_g_per_s': a fuel map needs the fuel's CO2 per gram: "
                             f"give [engine] co2_g_per_g_fuel in the vehicle file (about 3.17 for gasoline, 3.16 for "
                             f"diesel, 2.75 for methane){known}")
        if kind != "co2_g_per_s":
            hint = ("a fuel map: multiply the fuel flow by the fuel's CO2 per gram (about 3.17 for gasoline, 3.16 for "
                    "diesel, 2.75 for methane), add '# co2_g_per_mj: <value>' and write '# values: co2_g_per_s'"
                    if kind and "fuel" in kind else "the engine map gives the CO2 flow: '# values: co2_g_per_s'")
            raise InputError(map_path, "metadata 'values'", f"{kind!r}: {hint}" if kind else f"missing: {hint}")
        if co2_per_mj is None:  # the brake-efficiency check below and ECMS need it: refused here, not after a solve
            how = ("a fuel map: add '# fuel_lhv_mj_per_kg: <value>' (the fuel's lower heating value) or '# co2_g_per_mj'"
                   if g.metadata.get("values") == "fuel_g_per_s" else "add it")
            raise InputError(map_path, "header", "missing metadata line '# co2_g_per_mj: <value>': the fuel's CO2 per MJ of "
                             f"its energy ({CO2_G_PER_MJ_EXAMPLES}), with which the map's brake efficiency is checked and "
                             f"ECMS prices the fuel; {how}")
        f, c = read_table(full_load_path, ["speed_rpm", "max_torque_nm"], ["drag_torque_nm"])
        _check_increasing(full_load_path, "speed_rpm", c["speed_rpm"])
        spd = c["speed_rpm"] * RAD_PER_S_PER_RPM
        if np.any(c["max_torque_nm"] < 0):
            k = int(np.nonzero(c["max_torque_nm"] < 0)[0][0])
            raise InputError(full_load_path, f"speed {c['speed_rpm'][k]:g} rpm",
                             f"full-load torque {c['max_torque_nm'][k]:g} N m is negative (the drag torque has its own column)")
        drag = c.get("drag_torque_nm", np.zeros_like(spd))
        if np.any(drag < 0):
            raise InputError(full_load_path, "column 'drag_torque_nm'", "drag torque must be given as a positive number")
        if np.any(drag > c["max_torque_nm"].max()):
            k = int(np.argmax(drag > c["max_torque_nm"].max()))
            raise InputError(full_load_path, f"speed {c['speed_rpm'][k]:g} rpm", f"drag torque {drag[k]:g} N m is above the "
                             f"largest full-load torque {c['max_torque_nm'].max():g} N m (friction is a fraction of it)")
        idle = f.meta_float("idle_speed_rpm", lo=0.0, hi=float(c["speed_rpm"].max()), lo_open=True, unit="rpm") * RAD_PER_S_PER_RPM
        rows, cols, values, extended = cover_grid(
            map_path, g.row_values * RAD_PER_S_PER_RPM, g.column_values, g.values,
            (idle, float(spd.max()), f"from the idle speed to the last speed of {full_load_path.name}"),
            (0.0, float(c["max_torque_nm"].max()), f"from 0 N m to the full-load torque of {full_load_path.name}"),
            extrapolation, "[engine] map_extrapolation", ("speed", 1 / RAD_PER_S_PER_RPM, "rpm"), ("torque", 1.0, "N m"))
        engine = cls(name=g.metadata.get("component", map_path.stem), speed_radps=rows,
                     torque_nm=cols, co2_g_per_s=values, full_load_speed_radps=spd,
                     full_load_torque_nm=c["max_torque_nm"], drag_torque_nm=drag, idle_speed_radps=idle,
                     max_speed_radps=min(spd.max(), rows.max()), extrapolated=tuple(extended),
                     inertia_kg_m2=f.meta_float("inertia_kg_m2", lo=0.0, hi=1e3, unit="kg m^2"),
                     source=g.metadata.get("source", ""), co2_g_per_mj=co2_per_mj, co2_g_per_g_fuel=per_g_fuel)
        own = (g.row_values * RAD_PER_S_PER_RPM, g.column_values)
        check_engine(engine, map_path, full_load_path, own_grid=own, rule=extrapolation)
        return engine

    @property
    def max_power_w(self) -> float:
        """The full-load curve's highest power [W] (on its own points, where the maximum of a
        piecewise-linear torque times speed lies or is within a fraction of a per cent)."""
        return float(np.max(self.full_load_speed_radps * self.full_load_torque_nm))

    def scaled(self, displacement_scale: float) -> "Engine":
        """The same engine design at ``displacement_scale`` times the displacement: at constant
        mean effective pressure the torque scales with the displacement and, at constant
        efficiency, so does the fuel (CO2) flow at the scaled torque:
        ``co2'(w, k T) = k co2(w, T)``; full-load and drag torque and the inertia times k, speeds
        and the specific CO2 map [g/kWh] unchanged. The rule ADVISOR uses (fc_trq_scale) and the
        one that made the shipped 1.6 l maps from the 1.9 l engine (tools/convert_source_data.py).

        Parameters
        ----------
        displacement_scale : float
            The factor k on the displacement [-], positive and finite.

        Returns
        -------
        Engine
            The scaled engine (named with its factor); this engine itself for k = 1.

        Raises
        ------
        InputError
            A factor that is not a positive finite number.
        """
        k = float(displacement_scale)
        if not (np.isfinite(k) and k > 0):
            raise InputError(self.name, "displacement_scale", f"{displacement_scale!r} is not a positive finite number")
        if k == 1.0:
            return self
        return replace(self, name=f"{self.name} (displacement x{k:g})", torque_nm=self.torque_nm * k,
                       co2_g_per_s=self.co2_g_per_s * k, full_load_torque_nm=self.full_load_torque_nm * k,
                       drag_torque_nm=self.drag_torque_nm * k, inertia_kg_m2=self.inertia_kg_m2 * k)

    def max_torque_nm(self, speed_radps):
        """The full-load torque at a speed, linear between the full-load curve's points (its end
        values beyond them). Vectorised.

        Parameters
        ----------
        speed_radps : array_like
            Engine speed [rad/s].

        Returns
        -------
        max_torque_nm : float or numpy.ndarray
            The largest torque the engine gives there [N m].
        """
        return np.interp(speed_radps, self.full_load_speed_radps, self.full_load_torque_nm)

    def drag_nm(self, speed_radps):
        """The torque the unfuelled engine absorbs when dragged (>= 0), from the full-load file:
        linear between the full-load curve's speeds (its end values beyond them). Vectorised.

        Parameters
        ----------
        speed_radps : array_like
            Engine speed [rad/s].

        Returns
        -------
        drag_nm : float or numpy.ndarray
            The drag torque T_drag there, as a positive number [N m].
        """
        return np.interp(speed_radps, self.full_load_speed_radps, self.drag_torque_nm)

    def fuel_cut_below_nm(self, speed_radps):
        """The engine torque at or below which the fuel is cut off: 0, or minus the drag torque
        (``fuel_cut_off = 'drag_torque'``). Vectorised.

        Parameters
        ----------
        speed_radps : array_like
            Engine speed [rad/s].

        Returns
        -------
        fuel_cut_below_nm : float or numpy.ndarray
            The torque of the fuel cut-off [N m], of the speed's shape: 0, or -T_drag at that speed.
        """
        s = np.asarray(speed_radps, float)
        return -self.drag_nm(s) if self.fuel_cut_off == "drag_torque" else np.zeros_like(s)

    def co2_rate_g_per_s(self, speed_radps, torque_nm):
        """CO2 flow of the engine at its shaft torque. Vectorised. At negative torque: 0 (fuel
        cut-off), or with ``fuel_cut_off = 'drag_torque'`` the dragged engine's flow of
        :meth:`dragged_co2_g_per_s` (no map has points below 0 N m).

        The compiled rule :func:`workbench.models.machine_model.co2_rate_g_per_s` (the kernels'),
        point by point; the map is read with speed and torque clamped to its axes.

        Parameters
        ----------
        speed_radps : array_like
            Engine speed [rad/s].
        torque_nm : array_like
            Engine shaft torque [N m] (broadcast with the speed).

        Returns
        -------
        co2_rate_g_per_s : numpy.ndarray
            The CO2 mass flow [g/s], of the broadcast shape (0-d for scalars).
        """
        from .machine_model import co2_rates_g_per_s, vectorised

        s = np.asarray(speed_radps, float)
        drag_cut = self.fuel_cut_off == "drag_torque"
        drag = self.drag_nm(s) if drag_cut else np.zeros_like(s)
        return vectorised(co2_rates_g_per_s, self.map_model, s, torque_nm, drag, flag=drag_cut)

    def dragged_co2_g_per_s(self, speed_radps, torque_nm):
        """CO2 flow [g/s] of the fuelled engine between 0 N m and minus its drag torque
        (``fuel_cut_off = 'drag_torque'``), continuous in value and slope with the map at 0 N m and
        zero at -T_drag: the compiled rule :func:`workbench.models.machine_model.dragged_co2_g_per_s`
        (a Willans line with losses rising quadratically from the map's to the drag torque; its
        docstring derives it). Vectorised; whatever the engine's own ``fuel_cut_off``.

        Parameters
        ----------
        speed_radps : array_like
            Engine speed [rad/s].
        torque_nm : array_like
            Engine shaft torque [N m], at most 0 (a positive torque is taken as 0 N m).

        Returns
        -------
        numpy.ndarray
            CO2 flow [g/s]: 0 at and below -T_drag, and at every torque where the drag torque is 0.
        """
        from .machine_model import co2_rates_g_per_s, vectorised

        s = np.asarray(speed_radps, float)
        t = np.minimum(np.asarray(torque_nm, float), 0.0)
        return vectorised(co2_rates_g_per_s, self.map_model, s, t, self.drag_nm(s), flag=True)

    @property
    def map_model(self):
        """The CO2 map as the compiled rules take it (:class:`workbench.models.machine_model.MachineMap`),
        built once per engine."""
        cached = self.__dict__.get("_map_model")
        if cached is None:
            from .machine_model import machine_map

            cached = machine_map(self.speed_radps, self.torque_nm, self.co2_g_per_s)
            self.__dict__["_map_model"] = cached  # a frozen dataclass: set past __setattr__ (replace() drops it)
        return cached

    @property
    def idle_co2_g_per_s(self) -> float:
        """The CO2 flow of the engine idling: at its idle speed and 0 N m [g/s]."""
        return float(self.co2_rate_g_per_s(self.idle_speed_radps, 0.0))

    def specific_co2_g_per_kwh(self, speed_radps, torque_nm):
        """CO2 per unit of mechanical work [g/kWh]; NaN where the engine gives no power.

        Parameters
        ----------
        speed_radps : array_like
            Engine speed [rad/s].
        torque_nm : array_like
            Engine shaft torque [N m].

        Returns
        -------
        numpy.ndarray
            The CO2 flow over the mechanical power, :meth:`co2_rate_g_per_s` x 3600 / (omega T [kW])
            [g/kWh], of the broadcast shape; NaN where omega T <= 0.
        """
        w = np.asarray(speed_radps, float)
        t = np.asarray(torque_nm, float)
        power_kw = w * t / W_PER_KW
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(power_kw > 0, self.co2_rate_g_per_s(w, t) * S_PER_H / power_kw, np.nan)

    def specific_co2_map_g_per_kwh(self):
        """Specific CO2 on the map's own grid, shape (speeds, torques); NaN at zero torque.

        Returns
        -------
        numpy.ndarray
            :meth:`specific_co2_g_per_kwh` at every map point [g/kWh], shape (S, T); NaN where the
            point gives no power (zero or negative torque, zero speed).
        """
        w, t = np.meshgrid(self.speed_radps, self.torque_nm, indexing="ij")
        return self.specific_co2_g_per_kwh(w, t)


def _optional_float(path, metadata, key, lo=None, hi=None):
    if key in metadata:
        try:
            v = float(metadata[key])
        except ValueError:
            v = None
        if v is not None and (not np.isfinite(v) or (lo is not None and v <= lo) or (hi is not None and v > hi)):
            raise InputError(path, f"metadata '{key}'", f"{metadata[key]} is not in ({lo:g}, {hi:g}]")
    if key not in metadata:
        return None
    try:
        return float(metadata[key])
    except ValueError:
        raise InputError(path, f"metadata '{key}'", f"'{metadata[key]}' is not a number") from None


#: what a map gives beyond its edges (the ``map_extrapolation`` keys of a vehicle file): refuse a
#: map that does not cover what the power train needs, hold the edge value, or extend the edge
#: cells' bilinear surface (the last two points of each axis) linearly
EXTRAPOLATION_RULES = ("error", "clamp", "linear")
#: the rules for the losses an efficiency map cannot give (``[motor] no_load_losses``)
NO_LOAD_LOSS_RULES = ("nearest", "zero")
#: how an efficiency motor map is interpolated (``[motor] map_interpolation``): bilinearly in the
#: current derived from it on its own grid, or bilinearly in efficiency (as DPM and DynaProg read
#: it), the current then derived; the second is resampled on load (see efficiency_interpolated_map)
MOTOR_INTERPOLATION_RULES = ("current", "efficiency")
#: the resampling of map_interpolation = 'efficiency' (efficiency_interpolated_map) refines the grid,
#: by these (speed, torque) factors, until the electrical power of the bilinear current map differs
#: from that of the efficiency interpolation by at most this share of the mechanical power, inside
#: the torque limits (or to the last factors, with the error reached stated). The speed factor is
#: cheap (the power train reads one row per step), the torque factor lengthens every row.
EFFICIENCY_RESAMPLING_TOLERANCE = 0.01
EFFICIENCY_RESAMPLING_FACTORS = ((4, 2), (8, 4), (16, 8))
RESAMPLING_POINTS_TOWARD_ZERO = 6  # more grid lines halving toward 0 rpm and 0 N m in the cells next to them
EFFICIENCY_RESAMPLING_POWER_FLOOR = 0.01  # of the motor's peak power: the least power the error is relative to
#: where the dragged engine's fuel is cut off (``[engine] fuel_cut_off``)
FUEL_CUT_OFF_RULES = ("zero_torque", "drag_torque")


def bilinear(x, y, z, xq, yq, extrapolation: str = "clamp"):
    """Bilinear interpolation on a rectilinear grid. Beyond the edges: the edge value
    (``clamp``, callers check ranges) or the edge cell's surface continued (``linear``)."""
    xq = np.asarray(xq, float)
    yq = np.asarray(yq, float)
    if extrapolation != "linear":
        xq = np.clip(xq, x[0], x[-1])
        yq = np.clip(yq, y[0], y[-1])
    i = np.clip(np.searchsorted(x, xq, side="right") - 1, 0, len(x) - 2)
    j = np.clip(np.searchsorted(y, yq, side="right") - 1, 0, len(y) - 2)
    a = (xq - x[i]) / (x[i + 1] - x[i])
    b = (yq - y[j]) / (y[j + 1] - y[j])
    return ((1 - a) * (1 - b) * z[i, j] + a * (1 - b) * z[i + 1, j]
            + (1 - a) * b * z[i, j + 1] + a * b * z[i + 1, j + 1])


def _on_own_grid(grid, speed_radps: float, torque_nm: float) -> bool:
    """Whether a point of an extended map is one of the file's own points (not a line that
    cover_grid added), for a message that blames the data or the extrapolation."""
    return bool(np.any(np.isclose(grid.row_values * RAD_PER_S_PER_RPM, speed_radps))
                and np.any(np.isclose(grid.column_values, torque_nm)))


def cover_grid(path, rows, columns, values, need_rows, need_columns, rule: str, key: str,
               row_label: tuple[str, float, str], column_label: tuple[str, float, str]):
    """The map extended to cover the ranges the power train needs, by its extrapolation ``rule``.

    ``need_rows`` and ``need_columns`` are (low, high, why) of each axis; the labels are (name,
    factor from the internal unit to the file's, unit) for the messages. ``error``: a map short of
    a needed range is refused, naming the axis, both ranges and ``key``, the vehicle-file key that
    sets the rule. ``clamp`` or ``linear``: the missing ends become new grid lines whose values
    are the edge's (clamp) or the edge cells continued (linear, see :func:`bilinear`). Returns
    (rows, columns, values, extended: list of what was added, for the component's description).
    """
    if rule not in EXTRAPOLATION_RULES:
        raise InputError(path, key, f"{rule!r} is not one of {list(EXTRAPOLATION_RULES)}")
    added = []
    axes = [np.asarray(rows, float), np.asarray(columns, float)]
    for k, ((lo, hi, why), (name, factor, unit)) in enumerate(((need_rows, row_label), (need_columns, column_label))):
        axis = axes[k]
        ends = []
        for end, beyond in ((lo, lo < axis[0] - 1e-9 * max(1.0, abs(axis[0]))), (hi, hi > axis[-1] + 1e-9 * max(1.0, abs(axis[-1])))):
            if not beyond:
                continue
            have = f"{axis[0] * factor:g} to {axis[-1] * factor:g} {unit}"
            if rule == "error":
                raise InputError(path, f"{name} axis", f"covers {have}, but the power train needs {end * factor:g} {unit} "
                                 f"({why}): extend the map, or set {key} = 'clamp' or 'linear'")
            added.append(f"{name} {end * factor:g} {unit} ({rule})")
            ends.append(end)
        axes[k] = np.unique(np.concatenate([axis, ends]))
    if not added:
        return rows, columns, values, added
    R, C = np.meshgrid(axes[0], axes[1], indexing="ij")
    return axes[0], axes[1], bilinear(np.asarray(rows, float), np.asarray(columns, float), values, R, C, rule), added


# =============================================================================================
# Electric motor
# =============================================================================================
@dataclass(frozen=True)
class Motor:
    """Current map I(torque, speed) measured at constant voltage ``u_meas_v`` (paper eq. 2.6).

    ``current_a[i, j]`` belongs to ``speed_radps[i]`` and ``torque_nm[j]``; bilinear in between.
    At every speed the current rises strictly with torque, so torque from current at a given speed
    is exact and unique (:meth:`torque_from_current_nm`). The electrical power is
    P_em = I(tau, n) U_meas (eq. 2.6).

    Usually loaded from files (:meth:`from_files`), which checks it (:func:`check_motor`); frozen,
    its arrays read-only; variants with ``dataclasses.replace``, :meth:`scaled` or
    :meth:`with_inverter`.

    Parameters
    ----------
    name : str
        The motor's name in results and figures (the map's ``# component`` line, or its file name).
    speed_radps : numpy.ndarray
        The map's speed axis [rad/s], strictly increasing, shape (S,).
    torque_nm : numpy.ndarray
        The map's torque axis [N m], strictly increasing, shape (T,).
    current_a : numpy.ndarray
        The DC current the motor (with its inverter) draws at ``u_meas_v`` at each map point
        [A], shape (S, T): positive when motoring, negative when generating.
    u_meas_v : float
        The voltage the map was measured at, U_meas of eq. 2.6 [V].
    limit_speed_radps : numpy.ndarray
        The speeds of the torque-limit curves [rad/s], strictly increasing, shape (L,); the last
        is the motor's highest speed.
    max_torque_nm_curve : numpy.ndarray
        The motoring limit at those speeds [N m], >= 0, shape (L,).
    min_torque_nm_curve : numpy.ndarray
        The published generating limit at those speeds [N m], <= 0, shape (L,) (the models use
        :meth:`min_torque_nm`).
    inertia_kg_m2 : float
        The motor's inertia on its own shaft [kg m^2] (the vehicle counts it times motor_ratio^2
        on the gearbox-input shaft).
    source : str
        Where the map comes from (the map's ``# source`` line).
    extrapolated : tuple of str
        The grid lines ``[motor] map_extrapolation`` added to the map's own (:func:`cover_grid`).
    interpolation_note : str
        How ``[motor] map_interpolation = 'efficiency'`` resampled the map, and its error
        (:func:`efficiency_interpolated_map`); empty otherwise.
    """

    name: str
    speed_radps: np.ndarray
    torque_nm: np.ndarray
    current_a: np.ndarray
    u_meas_v: float
    limit_speed_radps: np.ndarray
    max_torque_nm_curve: np.ndarray  # motoring limit (>= 0)
    min_torque_nm_curve: np.ndarray  # generating limit (<= 0)
    inertia_kg_m2: float
    source: str = ""
    extrapolated: tuple = ()  # the grid lines [motor] map_extrapolation added to the map's own
    interpolation_note: str = ""  # how [motor] map_interpolation = 'efficiency' resampled the map, and its error

    ARRAYS = ("speed_radps", "torque_nm", "current_a", "limit_speed_radps", "max_torque_nm_curve", "min_torque_nm_curve")

    def __post_init__(self):
        freeze_arrays(self, self.ARRAYS)

    def __setstate__(self, state):  # unpickled (a Dask worker): read-only again
        self.__dict__.update(state)
        freeze_arrays(self, self.ARRAYS)

    @classmethod
    def from_files(cls, map_path: Path, limits_path: Path, extrapolation: str = "error",
                   no_load_losses: str = "nearest", interpolation: str = "current") -> "Motor":
        """Load a current map (``current_a``) or an efficiency map (``efficiency``), see maps/README.

        The map must cover the speeds from 0 to the limit curve's last speed and the torques
        between its generating and motoring limits; ``extrapolation`` (``[motor]
        map_extrapolation``: error, clamp or linear) says what happens where it does not.
        ``no_load_losses`` (``[motor] no_load_losses``) is the rule for the losses an efficiency
        map cannot give (see :func:`current_map_from_efficiency`). ``interpolation`` (``[motor]
        map_interpolation``) of an efficiency map: ``current`` (the current derived on the map's
        own grid, bilinear in current) or ``efficiency`` (bilinear in efficiency, as DPM and
        DynaProg read it: :func:`efficiency_interpolated_map`).

        Parameters
        ----------
        map_path : pathlib.Path
            The current or efficiency map (speed_rpm x torque_nm, with the metadata lines
            ``# values`` and ``# u_meas_v``, and optionally ``# component`` and ``# source``).
        limits_path : pathlib.Path
            The torque limits (columns ``speed_rpm``, ``max_torque_nm``, ``min_torque_nm``;
            metadata ``# inertia_kg_m2``).
        extrapolation : str
            'error', 'clamp' or 'linear': the rule where the map does not cover what the motor is
            asked for.
        no_load_losses : str
            'nearest' or 'zero', for an efficiency map (:func:`current_map_from_efficiency`); a
            current map takes the default.
        interpolation : str
            'current' or 'efficiency', for an efficiency map; a current map takes 'current'.

        Returns
        -------
        Motor
            The motor, checked by :func:`check_motor`.

        Raises
        ------
        InputError
            Naming the file, the place and the reason: a file that cannot be read as a grid or a
            table (missing, not numbers, missing columns); a limit speed column not strictly
            increasing; no ``# u_meas_v`` line, or one that is no number or no DC-bus voltage in
            U_MEAS_RANGE_V; an unknown ``interpolation`` or ``no_load_losses`` rule, or one given
            for a current map; a map whose ``# values`` is neither ``current_a`` nor
            ``efficiency``; an efficiency outside (0, 1], a map without a positive speed after 0
            for the standstill losses (``nearest``), ``interpolation = 'efficiency'`` without
            ``no_load_losses = 'zero'``; a motoring limit below 0 or a generating limit above 0;
            an inertia outside [0, 1000] kg m^2; a map short of the needed ranges with
            ``extrapolation = 'error'`` (or an unknown rule); or a motor that breaks a rule of
            :func:`check_motor`.
        """
        g = read_grid(map_path, "speed_rpm", "torque_nm")
        kind = g.metadata.get("values", "")
        f, c = read_table(limits_path, ["speed_rpm", "max_torque_nm", "min_torque_nm"])
        _check_increasing(limits_path, "speed_rpm", c["speed_rpm"])
        if "u_meas_v" not in g.metadata:
            raise InputError(map_path, "header", "needs a '# u_meas_v: <volts>' line: the voltage the map was measured at (eq. 2.6)")
        try:
            u_meas = float(g.metadata["u_meas_v"])
        except ValueError:
            raise InputError(map_path, "metadata 'u_meas_v'", f"{g.metadata['u_meas_v']!r} is not a number") from None
        if not (np.isfinite(u_meas) and U_MEAS_RANGE_V[0] <= u_meas <= U_MEAS_RANGE_V[1]):
            raise InputError(map_path, "metadata 'u_meas_v'", f"{u_meas:g} V is not a DC-bus voltage in "
                             f"[{U_MEAS_RANGE_V[0]:g}, {U_MEAS_RANGE_V[1]:g}] V (volts, not kilovolts)")
        speed = g.row_values * RAD_PER_S_PER_RPM
        torque_axis, note = g.column_values, ""
        if interpolation not in MOTOR_INTERPOLATION_RULES:
            raise InputError(map_path, "[motor] map_interpolation", f"{interpolation!r} is not one of {list(MOTOR_INTERPOLATION_RULES)}")
        if kind == "current_a":
            current = g.values
            if interpolation != "current":
                raise InputError(map_path, "metadata 'values'", f"'current_a': [motor] map_interpolation = {interpolation!r} "
                                 "applies to an efficiency map (a current map is interpolated in current); remove the key")
        elif kind == "efficiency" and interpolation == "efficiency":
            _check_increasing(limits_path, "speed_rpm", c["speed_rpm"])
            limits = (c["speed_rpm"] * RAD_PER_S_PER_RPM, c["min_torque_nm"], c["max_torque_nm"])
            speed, torque_axis, current, note = efficiency_interpolated_map(map_path, speed, g.column_values, g.values, u_meas,
                                                                            no_load_losses, limits)
        elif kind == "efficiency":
            current = current_map_from_efficiency(map_path, speed, g.column_values, g.values, u_meas, no_load_losses)
        else:
            raise InputError(map_path, "metadata 'values'", f"{kind!r}: a motor map gives '# values: current_a' (the DC "
                             "current at u_meas_v, A) or '# values: efficiency' (0-1)" if kind else
                             "missing: a motor map needs '# values: current_a' or '# values: efficiency'")
        if kind == "current_a" and no_load_losses != "nearest":
            raise InputError(map_path, "metadata 'values'", f"'current_a': [motor] no_load_losses = {no_load_losses!r} "
                             "applies to an efficiency map (a current map gives its losses everywhere); remove the key")
        if np.any(c["max_torque_nm"] < 0) or np.any(c["min_torque_nm"] > 0):
            raise InputError(limits_path, "torque limits", "max_torque_nm must be >= 0 and min_torque_nm <= 0")
        lim_spd = c["speed_rpm"] * RAD_PER_S_PER_RPM
        own_speeds = speed
        speed, torque, current, extended = cover_grid(
            map_path, speed, torque_axis, current,
            (0.0, float(lim_spd.max()), f"from standstill to the last speed of {limits_path.name}"),
            (float(c["min_torque_nm"].min()), float(c["max_torque_nm"].max()), f"the torque limits of {limits_path.name}"),
            extrapolation, "[motor] map_extrapolation", ("speed", 1 / RAD_PER_S_PER_RPM, "rpm"), ("torque", 1.0, "N m"))
        motor = cls(name=g.metadata.get("component", map_path.stem), speed_radps=speed, torque_nm=torque,
                   current_a=current, u_meas_v=u_meas, limit_speed_radps=lim_spd,
                   max_torque_nm_curve=c["max_torque_nm"], min_torque_nm_curve=c["min_torque_nm"],
                   inertia_kg_m2=f.meta_float("inertia_kg_m2", lo=0.0, hi=1e3, unit="kg m^2"), source=g.metadata.get("source", ""),
                   extrapolated=tuple(extended), interpolation_note=note)
        check_motor(motor, map_path, limits_path, own_grid=(own_speeds, torque_axis), rule=extrapolation)
        return motor

    @property
    def max_power_w(self) -> float:
        """The motoring limit's highest mechanical power [W], on the limit curve's points."""
        return float(np.max(self.limit_speed_radps * self.max_torque_nm_curve))

    def scaled(self, power_scale: float) -> "Motor":
        """The same machine design at ``power_scale`` times the power, at the same speeds and DC
        voltage (ADVISOR's mc_trq_scale): torque axis and limits times k, the current at the
        scaled torque times k (``I'(w, k T) = k I(w, T)``, so the efficiency map over relative
        torque is unchanged), inertia times k.

        Parameters
        ----------
        power_scale : float
            The factor k on the power [-], positive and finite.

        Returns
        -------
        Motor
            The scaled motor (named with its factor); this motor itself for k = 1.

        Raises
        ------
        InputError
            A factor that is not a positive finite number.
        """
        k = float(power_scale)
        if not (np.isfinite(k) and k > 0):
            raise InputError(self.name, "power_scale", f"{power_scale!r} is not a positive finite number")
        if k == 1.0:
            return self
        return replace(self, name=f"{self.name} (power x{k:g})", torque_nm=self.torque_nm * k, current_a=self.current_a * k,
                       max_torque_nm_curve=self.max_torque_nm_curve * k, min_torque_nm_curve=self.min_torque_nm_curve * k,
                       inertia_kg_m2=self.inertia_kg_m2 * k)

    def with_inverter(self, efficiency: float) -> "Motor":
        """The machine behind an inverter of constant ``efficiency``, for a map measured on the
        machine's own (AC) side: the DC current is I / eta when motoring and I * eta when
        generating (eq. 2.6 at the same U_meas). The current still rises with torque, so torque
        from current stays exact. 1 (the default): the map is already the DC side's.

        Parameters
        ----------
        efficiency : float
            The inverter's efficiency eta [-], in INVERTER_EFFICIENCY_RANGE ([0.5, 1]).

        Returns
        -------
        Motor
            The motor with the DC current map (named with the efficiency); this motor itself for
            eta = 1.

        Raises
        ------
        InputError
            An efficiency that is no number or lies outside INVERTER_EFFICIENCY_RANGE (a
            percentage, say).
        """
        try:
            eta = float(efficiency)
        except (TypeError, ValueError):
            eta = float("nan")
        lo, hi = INVERTER_EFFICIENCY_RANGE
        if not (np.isfinite(eta) and lo <= eta <= hi):  # the rule of [motor] inverter_efficiency (models/schema.py)
            raise InputError(self.name, "inverter_efficiency", f"{efficiency!r} is not in [{lo:g}, {hi:g}]: {INVERTER_EFFICIENCY_WHY}")
        if eta == 1.0:
            return self
        return replace(self, name=f"{self.name} (inverter {eta:g})",
                       current_a=np.where(self.current_a > 0, self.current_a / eta, self.current_a * eta))

    @property
    def max_speed_radps(self) -> float:
        """The motor's highest speed, the limit curves' last speed [rad/s]."""
        return float(self.limit_speed_radps[-1])

    def max_torque_nm(self, speed_radps):
        """The motoring limit at a speed, linear between the limit curve's points (its end values
        beyond them). Vectorised.

        Parameters
        ----------
        speed_radps : array_like
            Motor speed [rad/s].

        Returns
        -------
        max_torque_nm : float or numpy.ndarray
            The largest motoring torque there [N m], >= 0.
        """
        return np.interp(speed_radps, self.limit_speed_radps, self.max_torque_nm_curve)

    def published_min_torque_nm(self, speed_radps):
        """The generating limit of the limits file at a speed, linear between its points (its end
        values beyond them); the models use :meth:`min_torque_nm`. Vectorised.

        Parameters
        ----------
        speed_radps : array_like
            Motor speed [rad/s].

        Returns
        -------
        published_min_torque_nm : float or numpy.ndarray
            The published generating limit there [N m], <= 0.
        """
        return np.interp(speed_radps, self.limit_speed_radps, self.min_torque_nm_curve)

    def min_torque_nm(self, speed_radps):
        """Generating limit used by the models: the published one or, at low speed, the torque of
        least current. Near standstill the losses exceed the mechanical power, so a stronger
        generating torque would draw *more* current; the friction brakes do that better, and the
        current map stays invertible (torque from current unique) down to this limit.

        Parameters
        ----------
        speed_radps : array_like
            Motor speed [rad/s].

        Returns
        -------
        min_torque_nm : numpy.ndarray
            The generating limit [N m], <= 0, of the speed's shape: the published limit, or the
            map torque between it and 0 N m of least current where that current is below the
            current at the published limit.
        """
        s = np.asarray(speed_radps, float)
        lo = self.published_min_torque_nm(s)
        rows = self.current_row_a(s)  # (..., n_torque)
        i_lo = self.current_a_at(s, lo)
        inside = (self.torque_nm > lo[..., None]) & (self.torque_nm <= 0.0)
        masked = np.where(inside, rows, np.inf)
        j = np.argmin(masked, axis=-1)
        i_min = np.take_along_axis(masked, j[..., None], axis=-1)[..., 0]
        return np.where(i_min < i_lo, self.torque_nm[j], lo)

    def current_row_a(self, speed_radps):
        """The current over the torque axis at the given speeds, linear between the map's speeds
        (the speed clamped to the map's axis).

        Parameters
        ----------
        speed_radps : array_like
            Motor speed [rad/s].

        Returns
        -------
        current_row_a : numpy.ndarray
            The DC current at U_meas at each of the map's torques [A], shape (..., n_torque)
            (the speed's shape, then the torque axis).
        """
        s = np.clip(np.asarray(speed_radps, float), self.speed_radps[0], self.speed_radps[-1])
        i = np.clip(np.searchsorted(self.speed_radps, s, side="right") - 1, 0, len(self.speed_radps) - 2)
        a = ((s - self.speed_radps[i]) / (self.speed_radps[i + 1] - self.speed_radps[i]))[..., None]
        return (1 - a) * self.current_a[i] + a * self.current_a[i + 1]

    def current_a_at(self, speed_radps, torque_nm):
        """Motor current I(tau, n), eq. 2.6 divided by U_meas. Vectorised: the compiled rule
        :func:`workbench.models.machine_model.motor_current_a` (the kernels') point by point; the
        map is read with speed and torque clamped to its axes.

        Parameters
        ----------
        speed_radps : array_like
            Motor speed [rad/s].
        torque_nm : array_like
            Motor shaft torque [N m] (broadcast with the speed).

        Returns
        -------
        current_a_at : numpy.ndarray
            The DC current drawn at U_meas [A], positive when motoring, of the broadcast shape
            (0-d for scalars).
        """
        from .machine_model import motor_currents_a, vectorised

        return vectorised(motor_currents_a, self.map_model, speed_radps, torque_nm)

    @property
    def map_model(self):
        """The current map as the compiled rules take it (:class:`workbench.models.machine_model.MachineMap`),
        built once per motor."""
        cached = self.__dict__.get("_map_model")
        if cached is None:
            from .machine_model import machine_map

            cached = machine_map(self.speed_radps, self.torque_nm, self.current_a)
            self.__dict__["_map_model"] = cached  # a frozen dataclass: set past __setattr__ (replace() drops it)
        return cached

    def efficiency(self, speed_radps, torque_nm):
        """Mechanical over electrical power when motoring (0 where no mechanical power is given).

        Parameters
        ----------
        speed_radps : array_like
            Motor speed [rad/s].
        torque_nm : array_like
            Motor shaft torque [N m].

        Returns
        -------
        numpy.ndarray
            max(omega T, 0) / P_em [-] where the motor draws electrical power (P_em > 0,
            :meth:`electric_power_w`), 0 where it draws none or gives power back; of the broadcast shape.
        """
        w = np.asarray(speed_radps, float)
        t = np.asarray(torque_nm, float)
        p_el = self.electric_power_w(w, t)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(p_el > 0, np.maximum(w * t, 0.0) / p_el, 0.0)

    def electric_power_w(self, speed_radps, torque_nm):
        """P_em = I(tau, n) * U_meas (eq. 2.6): electrical power drawn, positive when motoring.

        Parameters
        ----------
        speed_radps : array_like
            Motor speed [rad/s].
        torque_nm : array_like
            Motor shaft torque [N m].

        Returns
        -------
        electric_power_w : numpy.ndarray
            The electrical power P_em [W], of the broadcast shape (negative when generating).
        """
        return self.current_a_at(speed_radps, torque_nm) * self.u_meas_v

    def inversion_points(self, speed_radps):
        """Torque and current points of the piecewise-linear map row at one speed, restricted to
        the torque limits there; the current rises strictly along them (checked on load).

        Parameters
        ----------
        speed_radps : float
            Motor speed [rad/s] (one speed).

        Returns
        -------
        torque_nm : numpy.ndarray
            The generating limit (:meth:`min_torque_nm`), the map's torques strictly between the
            limits, and the motoring limit [N m], increasing.
        current_a : numpy.ndarray
            The DC current at U_meas at those torques [A] (:meth:`current_a_at`).
        """
        lo, hi = float(self.min_torque_nm(speed_radps)), float(self.max_torque_nm(speed_radps))
        tol = same_torque_tolerance_nm(self.torque_nm)  # a map point at a limit up to round-off is the limit
        inner = self.torque_nm[(self.torque_nm > lo + tol) & (self.torque_nm < hi - tol)]
        t = np.concatenate([[lo], inner, [hi]])
        return t, self.current_a_at(np.full_like(t, speed_radps), t)

    def torque_from_current_nm(self, speed_radps, current_a):
        """Inverse of the current map at a given speed, within the torque limits. Vectorised.

        Exact on the bilinear map: at a fixed speed the map is piecewise linear in torque and
        strictly rising, so the inverse is piecewise linear too. NaN where the current lies outside
        what the motor can draw or give back at that speed. The compiled rules of the kernels:
        the row of :func:`workbench.models.machine_model.motor_row` between the limits, inverted
        by :func:`~workbench.models.machine_model.motor_torque_from_current_nm`.

        Parameters
        ----------
        speed_radps : array_like
            Motor speed [rad/s].
        current_a : array_like
            The DC current drawn at U_meas [A] (broadcast with the speed).

        Returns
        -------
        torque_from_current_nm : numpy.ndarray
            The motor torque of that current [N m], of the broadcast shape (at least 1-D); NaN
            where the current lies outside the row between the torque limits.
        """
        from .machine_model import motor_row, motor_torque_from_current_nm

        s = np.atleast_1d(np.asarray(speed_radps, float))
        cur = np.atleast_1d(np.asarray(current_a, float))
        s, cur = np.broadcast_arrays(s, cur)
        tq, cu = motor_row(self.map_model, s, self.min_torque_nm(s), self.max_torque_nm(s))
        out = np.empty(s.shape)
        for idx in np.ndindex(s.shape):
            out[idx] = motor_torque_from_current_nm(tq[idx], cu[idx], tq.shape[-1], float(cur[idx]))
        return out


#: torque points closer than this share of the torque axis's least spacing are one point: a limit
#: interpolated from the limit curve and the map point it lies on differ by round-off (4e-15 N m on a
#: map resampled x16), which is no torque step
SAME_TORQUE_SHARE_OF_SPACING = 1e-9


def same_torque_tolerance_nm(torque_axis_nm) -> float:
    """The torque difference [N m] below which two torque points of a motor map are the same point:
    SAME_TORQUE_SHARE_OF_SPACING of the axis's least spacing."""
    return SAME_TORQUE_SHARE_OF_SPACING * float(np.min(np.diff(np.asarray(torque_axis_nm, float))))


def check_monotone_current(path, motor: "Motor"):
    """The current must rise strictly with torque between the torque limits at every speed.

    Checked on every map speed, half-way between and on a finer even grid, on the map's torque
    points inside the limits plus the limits themselves (the map is piecewise linear in torque at
    a fixed speed). Two torque points closer than :func:`same_torque_tolerance_nm` (a limit and
    the map point it lies on, up to round-off) are one point, not a torque step.
    """
    s = np.unique(np.concatenate([np.linspace(motor.speed_radps[0], motor.speed_radps[-1], 4 * len(motor.speed_radps) + 1),
                                  motor.speed_radps, 0.5 * (motor.speed_radps[1:] + motor.speed_radps[:-1])]))
    s = s[s <= motor.max_speed_radps]
    tol = same_torque_tolerance_nm(motor.torque_nm)
    # all speeds at once: the torque points [lo, the map's torques clipped to [lo, hi], hi] in order;
    # a clipped point repeats a limit (no torque step), so only steps of more than tol count
    lo, hi = np.asarray(motor.min_torque_nm(s), float), np.asarray(motor.max_torque_nm(s), float)
    grid = np.asarray(motor.torque_nm, float)
    t_all = np.concatenate([lo[:, None], np.clip(grid[None, :], lo[:, None], hi[:, None]), hi[:, None]], axis=1)
    cur_all = motor.current_a_at(np.broadcast_to(s[:, None], t_all.shape), t_all)
    skip = (s == 0.0) & (not np.any(motor.current_row_a(0.0)))
    if not np.any((np.diff(t_all, axis=1) > tol) & (np.diff(cur_all, axis=1) <= 0) & ~skip[:, None]):
        return
    for speed in s:  # the first speed that fails, for the message
        if speed == 0.0 and not np.any(motor.current_row_a(0.0)):
            continue  # no current at standstill whatever the torque: [motor] no_load_losses = 'zero' says so
        lo, hi = float(motor.min_torque_nm(speed)), float(motor.max_torque_nm(speed))
        t = np.concatenate([[lo], motor.torque_nm[(motor.torque_nm > lo + tol) & (motor.torque_nm < hi - tol)], [hi]])
        cur = motor.current_a_at(np.full_like(t, speed), t)
        bad = np.nonzero((np.diff(cur) <= 0) & (np.diff(t) > tol))[0]
        if bad.size:
            j = bad[0]
            raise InputError(path, f"speed {speed / RAD_PER_S_PER_RPM:g} rpm, torque {t[j]:g} -> {t[j + 1]:g} N m",
                             f"current {'falls' if cur[j + 1] < cur[j] else 'stays'} from {cur[j]:.4g} to {cur[j + 1]:.4g} A "
                             "while torque rises, so torque cannot be found from current (within the torque limits; checked "
                             "between the map's speeds too)")


def check_motor(motor: "Motor", map_source, limits_source=None, own_grid=None, rule: str = "error") -> None:
    """The rules every motor obeys, loaded from files or built in Python: finite arrays of
    consistent shapes, axes strictly increasing, the measuring voltage a DC-bus voltage, the
    motoring limit >= 0 >= the generating limit; the current rising strictly with torque between
    the limits at every speed (:func:`check_monotone_current`), and no free energy: the electrical
    power at U_meas is at least the mechanical power on every grid point (eq. 2.6; the losses
    I U - tau w are bilinear in a cell, so its corners decide).

    Raises
    ------
    InputError
        naming the source, the point and the reason.
    """
    lim_source = map_source if limits_source is None else limits_source
    for name, values in (("speed axis", motor.speed_radps), ("torque axis", motor.torque_nm)):
        problem = _axis_problem(values, name)
        if problem:
            raise InputError(map_source, name, problem)
    speed, torque, current = (np.asarray(motor.speed_radps, float), np.asarray(motor.torque_nm, float),
                              np.asarray(motor.current_a, float))
    if current.shape != (len(speed), len(torque)) or not np.all(np.isfinite(current)):
        raise InputError(map_source, "current_a", f"shape {current.shape} or values: one finite current per speed and "
                         f"torque ({len(speed)} x {len(torque)}) is needed")
    u = motor.u_meas_v
    if isinstance(u, bool) or not isinstance(u, (int, float, np.floating)) or not (U_MEAS_RANGE_V[0] <= u <= U_MEAS_RANGE_V[1]):
        raise InputError(map_source, "metadata 'u_meas_v'", f"{u!r} V is not a DC-bus voltage in "
                         f"[{U_MEAS_RANGE_V[0]:g}, {U_MEAS_RANGE_V[1]:g}] V (volts, not kilovolts)")
    problem = _axis_problem(motor.limit_speed_radps, "limit speeds")
    if problem:
        raise InputError(lim_source, "speed_rpm", problem)
    n = len(motor.limit_speed_radps)
    hi_curve, lo_curve = np.asarray(motor.max_torque_nm_curve, float), np.asarray(motor.min_torque_nm_curve, float)
    if hi_curve.shape != (n,) or lo_curve.shape != (n,) or not (np.all(np.isfinite(hi_curve)) and np.all(np.isfinite(lo_curve))):
        raise InputError(lim_source, "torque limits", f"must be {n} finite torques each, one per limit speed")
    if np.any(hi_curve < 0) or np.any(lo_curve > 0):
        raise InputError(lim_source, "torque limits", "max_torque_nm must be >= 0 and min_torque_nm <= 0")
    j = motor.inertia_kg_m2
    if isinstance(j, bool) or not isinstance(j, (int, float, np.floating)) or not (0 <= j <= 1e3):
        raise InputError(lim_source, "metadata 'inertia_kg_m2'", f"{j!r} is not in [0, 1000] [kg m^2]")
    check_monotone_current(map_source, motor)
    T, W = np.meshgrid(torque, speed)
    loss = current * u - T * W
    if np.any(loss < -1e-9 * max(1.0, float(np.max(np.abs(T * W))))):
        i, k = np.unravel_index(int(np.argmin(loss)), loss.shape)
        own = own_grid is None or (np.any(np.isclose(own_grid[0], speed[i])) and np.any(np.isclose(own_grid[1], torque[k])))
        how = "" if own else f" (the {rule} extrapolation beyond the map: use the other rule or extend the map)"
        raise InputError(map_source, f"speed {speed[i] / RAD_PER_S_PER_RPM:g} rpm, torque {torque[k]:g} N m",
                         f"the motor would give {-loss[i, k]:.4g} W more than it takes in (electrical "
                         f"{current[i, k] * u:.4g} W against mechanical {T[i, k] * W[i, k]:.4g} W){how}")


def current_map_from_efficiency(path, speed_radps, torque_nm, efficiency, u_meas_v, no_load_losses: str = "nearest"):
    """Current map from an efficiency map, at the measuring voltage (eq. 2.6).

    Mechanical power P = tau * omega. Motoring (P > 0): P_el = P / eta; generating: P_el = P * eta.
    The losses L = P_el - P are what an efficiency map cannot give at standstill (omega = 0: P = 0
    whatever eta, the paper's argument for current maps) and at zero torque. ``no_load_losses``
    is the rule there:

    * ``nearest`` (the default): the losses of the nearest measured column or row: at omega = 0
      the losses of the first positive speed at the same torque (copper losses, which dominate at
      standstill, depend on torque, not on speed), at tau = 0 the smaller of the losses of the two
      neighbouring torques (iron and friction losses remain), and none at tau = 0, omega = 0;
    * ``zero``: losses only where the data has them, P_el = P / eta or P * eta everywhere, so
      none at tau = 0 or omega = 0 (the convention of DPM's and DynaProg's motor models). The motor
      then draws no current at standstill whatever its torque: the mean-speed kinematics never
      ask for it while moving, the forward-difference ones do in a step that starts from rest.
    """
    if no_load_losses not in NO_LOAD_LOSS_RULES:
        raise InputError(path, "[motor] no_load_losses", f"{no_load_losses!r} is not one of {list(NO_LOAD_LOSS_RULES)}")
    eff = np.asarray(efficiency, float)
    if np.any(eff <= 0) or np.any(eff > 1):
        i, j = np.argwhere((eff <= 0) | (eff > 1))[0]
        raise InputError(path, f"speed {speed_radps[i] / RAD_PER_S_PER_RPM:g} rpm, torque {torque_nm[j]:g} N m",
                         f"efficiency {eff[i, j]:g} is not in (0, 1]")
    T, W = np.meshgrid(torque_nm, speed_radps)
    p_mech = T * W
    loss = np.where(p_mech > 0, p_mech * (1 / eff - 1), -p_mech * (1 - eff))
    if no_load_losses == "zero":
        return (p_mech + loss) / u_meas_v
    zero_s = np.nonzero(np.isclose(speed_radps, 0.0))[0]
    for i in zero_s:
        if i + 1 >= len(speed_radps):
            raise InputError(path, "speed axis", "needs a positive speed after 0 to set the standstill losses")
        loss[i, :] = loss[i + 1, :]
    zero_t = np.nonzero(np.isclose(torque_nm, 0.0))[0]
    for j in zero_t:
        neighbours = [k for k in (j - 1, j + 1) if 0 <= k < len(torque_nm)]
        loss[:, j] = np.min(loss[:, neighbours], axis=1)
        loss[zero_s, j] = 0.0  # no torque, no speed: the motor draws nothing
    return (p_mech + loss) / u_meas_v


def efficiency_interpolated_map(path, speed_radps, torque_nm, efficiency, u_meas_v, no_load_losses: str, limits):
    """A current map that reproduces an efficiency map interpolated bilinearly in efficiency.

    DPM and DynaProg read an efficiency map by bilinear interpolation of eta and compute
    P_el = P / eta motoring, P eta generating, so no current at 0 N m and at 0 rpm (the rule
    ``no_load_losses = 'zero'``, which this reading requires). The power train needs a current
    map that is piecewise linear in torque at every speed (torque from current exactly, eq. 2.6),
    so the map is resampled: on a finer grid the efficiency is the bilinear interpolation of the
    map's own and the current is derived there (:func:`current_map_from_efficiency`). The grid is
    k_s times finer in speed and k_t in torque (EFFICIENCY_RESAMPLING_FACTORS, the first pair
    that meets the tolerance), with RESAMPLING_POINTS_TOWARD_ZERO more points halving toward 0 rpm
    and 0 N m in the cells next to them (there P_el / P follows 1 / eta, which a line through 0
    cannot: the error is of first order in the spacing). The error stated is the largest
    difference of electrical power between the resampled current map and the efficiency
    interpolation, over max(|P|, EFFICIENCY_RESAMPLING_POWER_FLOOR x the peak power), on 9 points
    of every fine cell inside the torque limits.

    Parameters
    ----------
    path : path
        The map file, for the messages.
    speed_radps, torque_nm, efficiency : arrays
        The map's own axes [rad/s], [N m] and efficiency (speeds x torques).
    u_meas_v : float
        The measuring voltage [V].
    no_load_losses : str
        Must be ``zero`` (the reading DPM and DynaProg use).
    limits : (speeds [rad/s], generating limit [N m], motoring limit [N m])
        The torque limits, inside which the error is measured.

    Returns
    -------
    (speeds [rad/s], torques [N m], current [A], note)
        The resampled current map and a line for the result's assumptions (the factors and the
        error reached).

    Raises
    ------
    InputError
        with ``no_load_losses = 'nearest'``.
    """
    if no_load_losses != "zero":
        raise InputError(path, "[motor] map_interpolation", "'efficiency' reads the map as DPM and DynaProg do, with "
                         "P_el = P / eta, so without losses at 0 N m and 0 rpm: it needs [motor] no_load_losses = 'zero' "
                         "(or map_interpolation = 'current' for the 'nearest' losses)")
    speed, torque = np.asarray(speed_radps, float), np.asarray(torque_nm, float)
    eff = np.asarray(efficiency, float)
    current_map_from_efficiency(path, speed, torque, eff, u_meas_v, no_load_losses)  # the map's own checks first
    lim_w, lim_lo, lim_hi = (np.asarray(a, float) for a in limits)
    # the error is relative to the mechanical power, but not to less than a share of the peak
    # power: near standstill and 0 N m both vanish, and a relative error there is no error of a result
    floor_w = EFFICIENCY_RESAMPLING_POWER_FLOOR * float(np.max(lim_w * lim_hi))

    def finer(axis, k):
        out = np.unique(np.concatenate([np.linspace(a, b, k + 1) for a, b in zip(axis[:-1], axis[1:])]))
        extra = [out[j] * 0.5 ** np.arange(1, RESAMPLING_POINTS_TOWARD_ZERO + 1)
                 for z in np.nonzero(out == 0.0)[0] for j in (z - 1, z + 1) if 0 <= j < len(out)]
        return np.unique(np.concatenate([out, *extra]))

    f = np.array([0.25, 0.5, 0.75])
    for k_s, k_t in EFFICIENCY_RESAMPLING_FACTORS:
        s_f, t_f = finer(speed, k_s), finer(torque, k_t)
        current = current_map_from_efficiency(path, s_f, t_f, bilinear(speed, torque, eff, *np.meshgrid(s_f, t_f, indexing="ij")),
                                              u_meas_v, no_load_losses)
        ws = (s_f[:-1, None] + f[None, :] * np.diff(s_f)[:, None]).ravel()
        ts = (t_f[:-1, None] + f[None, :] * np.diff(t_f)[:, None]).ravel()
        w, t = (a.ravel() for a in np.meshgrid(ws, ts, indexing="ij"))
        inside = (t >= np.interp(w, lim_w, lim_lo)) & (t <= np.interp(w, lim_w, lim_hi)) & (w * np.abs(t) > 0)
        w, t = w[inside], t[inside]
        p = w * t
        eta = bilinear(speed, torque, eff, w, t)
        native_w = np.where(p > 0, p / eta, p * eta)
        error = np.abs(bilinear(s_f, t_f, current, w, t) * u_meas_v - native_w) / np.maximum(np.abs(p), floor_w)
        worst, mean = (float(np.max(error)), float(np.mean(error))) if error.size else (0.0, 0.0)
        if worst <= EFFICIENCY_RESAMPLING_TOLERANCE:
            break
    note = (f"[motor] map_interpolation = 'efficiency' (bilinear in efficiency, as DPM and DynaProg read the map): resampled "
            f"on load, {len(speed)} x {len(torque)} -> {len(s_f)} x {len(t_f)} points (speed x{k_s}, torque x{k_t}); inside "
            f"the torque limits its electrical power differs from the efficiency interpolation's by at most {worst:.2%} "
            f"(mean {mean:.3%}) of the mechanical power (of {EFFICIENCY_RESAMPLING_POWER_FLOOR:.0%} of the peak power where "
            "that is less)")
    return s_f, t_f, current, note


# =============================================================================================
# Battery
# =============================================================================================
def _limit_column(curve, constant, soc):
    """The current-limit column of the battery table as BatteryModel takes it: the column itself
    (battery_model.battery_at takes the smaller of the constant and the column interpolated, as
    Battery.max_*_current_at do), the constant where the table has none."""
    return np.full(len(soc), float(constant)) if curve is None else np.array(curve, float)


@dataclass(frozen=True)
class Battery:
    """Internal voltage U_i(SoC) and internal resistance R_i(SoC) of the pack (eq. 2.7).

    SoC integrates the current (eq. 2.8). The paper writes ``SoC = C_bat * integral(I dt) + SoC_0``
    and calls ``C_bat`` an equivalent capacity; dimensionally it is the inverse of the charge
    capacity, ``C_bat = 1 / capacity_as``. A coulombic efficiency applies to charging current.

    The resistance model (``resistance_model``, the vehicle file's ``[battery] model``,
    :data:`workbench.models.battery_model.RESISTANCE_MODELS`): ``"rint"`` the table's R_i(SoC)
    (eq. 2.7); ``"rint_current"`` R_i(SoC) (1 + |I| / I_2); ``"rc"`` the table's R_i(SoC) as R_0
    in series with one RC branch (eqs. RC.1-RC.3 of :mod:`workbench.models.battery_model`), whose
    polarisation voltage is a second state. The methods answer through the compiled rules of
    :mod:`workbench.models.battery_model` (:attr:`model`), the limits with their tolerances.

    Usually loaded from a module file (:meth:`from_file`), which checks it (:func:`check_battery`);
    frozen, its arrays read-only; variants with ``dataclasses.replace`` or :meth:`scaled`.

    Parameters
    ----------
    name : str
        The pack's name in results and figures (the module file's ``# component`` line, or its
        file name).
    soc : numpy.ndarray
        The table's SoC points [-], strictly increasing in [0, 1], shape (P,).
    u_internal_v : numpy.ndarray
        The pack's internal voltage U_i(SoC) of eq. 2.7 at those points [V], shape (P,).
    r_discharge_ohm : numpy.ndarray
        The pack's internal resistance R_i(SoC) while discharging [Ohm], shape (P,) (R_0 of an
        RC pack).
    r_charge_ohm : numpy.ndarray
        The pack's internal resistance R_i(SoC) while charging [Ohm], shape (P,).
    capacity_as : float
        The pack's charge capacity Q [A s], 1 / C_bat of eq. 2.8.
    coulombic_efficiency : float
        The share of a charging current that raises the SoC [-], in (0, 1].
    max_discharge_current_a : float
        The pack's constant discharge current limit, positive [A] (inf: none).
    max_charge_current_a : float
        The pack's constant charge current limit, positive [A] (inf: none).
    max_discharge_power_w : float
        The pack's discharge limit on the terminal power, positive [W] (inf: none).
    max_charge_power_w : float
        The pack's charge limit on the terminal power, positive [W] (inf: none).
    source : str
        Where the table comes from (the module file's ``# source`` line).
    discharge_current_curve_a : numpy.ndarray, optional
        The pack's SoC-dependent discharge current limit at the table's SoC points [A], positive,
        shape (P,); None: only the constant applies (the smaller of the two applies).
    charge_current_curve_a : numpy.ndarray, optional
        The same for the charge current [A].
    extrapolated : tuple of str
        The SoC points ``[battery] table_extrapolation`` added to the table's own.
    cells_in_series : int, optional
        The pack's cells in series (the module's times the modules in series), by which its
        voltage and resistance are checked per cell.
    cells_in_parallel : float, optional
        The pack's cells in parallel (the module's times the strings).
    resistance_model : str
        'rint', 'rint_current' or 'rc' (above).
    resistance_doubling_current_a : float
        I_2 of the 'rint_current' model, the pack's current at which its resistance doubles [A];
        inf with every other model.
    polarisation_resistance_ohm : float
        R_1 of the 'rc' model's RC branch, the pack's [Ohm]; 0 with every other model.
    polarisation_time_constant_s : float
        tau = R_1 C_1 of the 'rc' model's RC branch [s]; 0 with every other model.
    """

    name: str
    soc: np.ndarray
    u_internal_v: np.ndarray
    r_discharge_ohm: np.ndarray
    r_charge_ohm: np.ndarray
    capacity_as: float
    coulombic_efficiency: float = 1.0
    max_discharge_current_a: float = np.inf
    max_charge_current_a: float = np.inf
    max_discharge_power_w: float = np.inf
    max_charge_power_w: float = np.inf
    source: str = ""
    # SoC-dependent current limits of the pack on the table's ``soc`` (optional columns
    # max_discharge_current_a, max_charge_current_a of one string), None: only the constants apply
    discharge_current_curve_a: np.ndarray | None = None
    charge_current_curve_a: np.ndarray | None = None
    extrapolated: tuple = ()  # the SoC points [battery] table_extrapolation added to the table's own
    # the pack's cells: in series (the module's cells_in_series x the modules in series) and in
    # parallel (the module's cells_in_parallel x the strings); the plausibility of the voltage,
    # resistance and capacity is checked per cell (check_battery)
    cells_in_series: int | None = None
    cells_in_parallel: float | None = None
    # the resistance model ([battery] model, workbench.models.battery_model.RESISTANCE_MODELS):
    # "rint" the table's R_i(SoC) (eq. 2.7); "rint_current" R_i(SoC) (1 + |I| / I_2), I_2 the
    # pack's current at which the resistance doubles
    resistance_model: str = "rint"
    resistance_doubling_current_a: float = np.inf
    # "rc" (workbench.models.battery_model, eqs. RC.1-RC.3): the table's R_i(SoC) is R_0, in series
    # with one RC branch of the pack's resistance R_1 [Ohm] and time constant tau = R_1 C_1 [s]
    polarisation_resistance_ohm: float = 0.0
    polarisation_time_constant_s: float = 0.0

    ARRAYS = ("soc", "u_internal_v", "r_discharge_ohm", "r_charge_ohm", "discharge_current_curve_a", "charge_current_curve_a")
    # the paper's resistance model leaves a pack's fingerprint (models.design) what it was before the second model
    FINGERPRINT_UNLESS = {"resistance_model": "rint", "resistance_doubling_current_a": np.inf,
                          "polarisation_resistance_ohm": 0.0, "polarisation_time_constant_s": 0.0}

    def __post_init__(self):
        freeze_arrays(self, self.ARRAYS)

    def __setstate__(self, state):  # unpickled (a Dask worker): read-only again
        self.__dict__.update(state)
        freeze_arrays(self, self.ARRAYS)

    @classmethod
    def from_file(cls, path: Path, modules_in_series: int = 1, strings_in_parallel: int = 1, extrapolation: str = "error",
                  **limits) -> "Battery":
        """A module's table over SoC, times the modules in series and the strings in parallel.

        The module file declares its cells (``# cells_in_series``, ``# cells_in_parallel``, default
        1), so that its voltage, resistance and capacity are checked per cell (:func:`check_battery`).
        ``extrapolation`` (``[battery] table_extrapolation``): ``error`` (the default) keeps the
        table as it is, and a SoC window beyond it is refused when a problem is posed;
        ``clamp`` or ``linear`` extend the table to SoC 0 and 1 by its end values or its end
        segments continued.

        Parameters
        ----------
        path : pathlib.Path
            The module's table: columns ``soc``, ``u_internal_v``, ``r_discharge_ohm`` and
            optionally ``r_charge_ohm`` (default: the discharge resistance),
            ``max_discharge_current_a``, ``max_charge_current_a`` (of one string); metadata
            ``# capacity_ah``, ``# cells_in_series``, and optionally ``# cells_in_parallel``,
            ``# coulombic_efficiency``, ``# component`` and ``# source``.
        modules_in_series : int
            The modules in series in one string: the voltage and the resistance times this.
        strings_in_parallel : int
            The strings in parallel: the capacity and the current limits of the table times this,
            the resistance divided by it.
        extrapolation : str
            'error', 'clamp' or 'linear' (above).
        **limits : float
            Further fields of the pack, as given (not multiplied by the strings): the constant
            limits ``max_discharge_current_a``, ``max_charge_current_a`` [A] and
            ``max_discharge_power_w``, ``max_charge_power_w`` [W].

        Returns
        -------
        Battery
            The pack, model 'rint', checked by :func:`check_battery`.

        Raises
        ------
        InputError
            Naming the file, the place and the reason: a file that cannot be read as a table
            (missing, not numbers, missing columns); a SoC column with one row, not strictly
            increasing or outside [0, 1]; a voltage, resistance or current limit that is not
            positive (also after the extrapolation); an unknown ``extrapolation`` rule; no
            ``# cells_in_series`` line, or cells that are no whole number in [1, 10000]; a
            capacity outside (0, 100000] Ah or a coulombic efficiency outside (0, 1]; or a pack
            that breaks a rule of :func:`check_battery` (a cell's voltage, resistance or capacity
            out of its range, a limit that is not positive).
        """
        f, c = read_table(path, ["soc", "u_internal_v", "r_discharge_ohm"],
                          ["r_charge_ohm", "max_discharge_current_a", "max_charge_current_a"])
        _check_increasing(path, "soc", c["soc"])
        if c["soc"][0] < 0 or c["soc"][-1] > 1:
            raise InputError(path, "column 'soc'", "SoC must lie in [0, 1]")
        for col in ("u_internal_v", "r_discharge_ohm", "r_charge_ohm", "max_discharge_current_a", "max_charge_current_a"):
            if col in c and np.any(c[col] <= 0):
                k = int(np.argmax(c[col] <= 0))
                raise InputError(path, f"column '{col}', SoC {c['soc'][k]:g}", f"{c[col][k]:g} must be positive")
        limit_columns = [col for col in ("max_discharge_current_a", "max_charge_current_a") if col in c]
        if "r_charge_ohm" not in c:
            c["r_charge_ohm"] = c["r_discharge_ohm"]
        if extrapolation not in EXTRAPOLATION_RULES:
            raise InputError(path, "[battery] table_extrapolation", f"{extrapolation!r} is not one of {list(EXTRAPOLATION_RULES)}")
        extended = []
        if extrapolation != "error":  # the table over SoC 0-1: each column a grid with one (dummy) second axis
            x = c["soc"]
            for col in ["u_internal_v", "r_discharge_ohm", "r_charge_ohm"] + limit_columns:
                new, _, values, extended = cover_grid(path, x, np.array([0.0, 1.0]), np.stack([c[col], c[col]], axis=1),
                                                      (0.0, 1.0, "SoC 0 to 1"), (0.0, 1.0, ""), extrapolation,
                                                      "[battery] table_extrapolation", ("SoC", 1.0, ""), ("-", 1.0, ""))
                c[col] = values[:, 0]
                if np.any(c[col] <= 0):
                    k = int(np.argmax(c[col] <= 0))
                    raise InputError(path, f"column '{col}'", f"{extrapolation} extrapolation to SoC {new[k]:g} gives "
                                     f"{c[col][k]:.4g}, not positive: use 'clamp' or extend the table")
            c["soc"] = np.asarray(new, float)
        r_chg = c["r_charge_ohm"]
        ns, npar = modules_in_series, strings_in_parallel
        if "cells_in_series" not in f.metadata:
            raise InputError(path, "header", "missing metadata line '# cells_in_series: <n>': the cells in series in one "
                             "module (6 in a 7.2 V NiMH module, 12 in a 44 V lithium-ion one), by which its voltage, "
                             "resistance and capacity are checked per cell")
        cells_s = _whole_meta(f, "cells_in_series")
        cells_p = _whole_meta(f, "cells_in_parallel", 1)
        curves = {f"{col.split('_')[1]}_current_curve_a": c[col] * npar for col in limit_columns}  # of one string
        battery = cls(name=f.metadata.get("component", path.stem), soc=c["soc"], u_internal_v=c["u_internal_v"] * ns,
                      r_discharge_ohm=c["r_discharge_ohm"] * ns / npar, r_charge_ohm=r_chg * ns / npar,
                      capacity_as=f.meta_float("capacity_ah", lo=0.0, hi=1e5, lo_open=True, unit="Ah") * AS_PER_AH * npar,
                      coulombic_efficiency=f.meta_float("coulombic_efficiency", 1.0, lo=0.0, hi=1.0, lo_open=True),
                      source=f.metadata.get("source", ""), **curves, extrapolated=tuple(extended),
                      cells_in_series=cells_s * ns, cells_in_parallel=cells_p * npar, **limits)
        check_battery(battery, path, module=(cells_s, cells_p, ns, npar))
        return battery

    @property
    def energy_kwh(self) -> float:
        """Nominal energy: the capacity times the internal voltage averaged over the SoC table."""
        return float(self.capacity_as * np.mean(self.u_internal_v) / (S_PER_H * W_PER_KW))

    def stored_energy_j(self, soc_from, soc_to):
        """The energy [J] the pack's internal voltage stores between two SoC values: Q times the
        integral of U_i(SoC) from ``soc_from`` to ``soc_to`` (eqs. 2.7, 2.8: dE = U_i dQ, dQ = Q
        dSoC), exact for the table's linear U_i (trapezoids between its points, the end values
        beyond them, as :meth:`u_internal`); negative where ``soc_to < soc_from``. Vectorised over
        ``soc_from``. The charge a charger must give for it is this over the coulombic efficiency;
        the resistive losses of a slow charge belong to the charger's efficiency.

        Parameters
        ----------
        soc_from, soc_to : array_like
            State of charge [-].

        Returns
        -------
        numpy.ndarray or float
        """
        a = np.asarray(soc_from, float)
        b = np.broadcast_to(np.asarray(soc_to, float), a.shape)
        x = np.concatenate([[-1.0], self.soc, [2.0]])        # the end values held beyond the table
        u = np.concatenate([[self.u_internal_v[0]], self.u_internal_v, [self.u_internal_v[-1]]])
        cumulative = np.concatenate([[0.0], np.cumsum(0.5 * (u[1:] + u[:-1]) * np.diff(x))])

        def primitive(s):  # the integral of U_i from -1 to s [V]
            k = np.clip(np.searchsorted(x, s, side="right") - 1, 0, len(x) - 2)
            h = s - x[k]
            slope = (u[k + 1] - u[k]) / (x[k + 1] - x[k])
            return cumulative[k] + u[k] * h + 0.5 * slope * h * h

        out = self.capacity_as * (primitive(b) - primitive(a))
        return float(out) if out.ndim == 0 else out

    def grid_energy_j(self, soc_from, soc_to, charging_efficiency: float):
        """The electricity [J] a charger draws from the grid to bring the pack from ``soc_from``
        back to ``soc_to``: :meth:`stored_energy_j` over the coulombic efficiency (the charge the
        cells must be given for it, eq. 2.8) and over ``charging_efficiency`` (the charger's and the
        slow charge's resistive losses); negative (a credit) where ``soc_from > soc_to``. Vectorised
        over ``soc_from``.

        Parameters
        ----------
        soc_from, soc_to : array_like
            State of charge [-].
        charging_efficiency : float
            Of the charger, in (0, 1].

        Returns
        -------
        numpy.ndarray or float
        """
        return self.stored_energy_j(soc_from, soc_to) / (self.coulombic_efficiency * charging_efficiency)

    def u_internal(self, soc):
        """The internal voltage U_i(SoC) of eq. 2.7, linear between the table's points (its end
        values beyond them). Vectorised.

        Parameters
        ----------
        soc : array_like
            State of charge [-].

        Returns
        -------
        u_internal_v : float or numpy.ndarray
            U_i [V], of the SoC's shape.
        """
        return np.interp(soc, self.soc, self.u_internal_v)

    @property
    def lowest_internal_voltage_v(self) -> float:
        """The least U_i(SoC) of the table [V] (eq. 2.7): the voltage at which a power draws the most
        current, R_i left out."""
        return float(np.min(self.u_internal_v))

    def mean_internal_voltage_v(self, soc_lo: float, soc_hi: float, points: int = 11) -> float:
        """The mean U_i [V] (eq. 2.7) over ``points`` SoCs evenly spread over [soc_lo, soc_hi].

        Parameters
        ----------
        soc_lo, soc_hi : float
            The SoC window's ends [-].
        points : int
            How many SoCs, both ends included.

        Returns
        -------
        mean_internal_voltage_v : float
            The mean of :meth:`u_internal` there [V].
        """
        return float(np.mean(self.u_internal(np.linspace(soc_lo, soc_hi, points))))

    @property
    def capacity_ah(self) -> float:
        """The pack's capacity [Ah] (C_bat of eq. 2.8)."""
        return self.capacity_as / AS_PER_AH

    def levels_for_soc_window(self, soc_window: float, step_s: float, level_current_a: float) -> float:
        """How many SoC levels a window of ``soc_window`` holds when one level per step of ``step_s``
        is a discharge current of ``level_current_a`` [A] (eq. 4.1: dSoC = I dt / C_bat): a real
        number, the caller rounds.

        Parameters
        ----------
        soc_window : float
            The SoC window, its highest minus its lowest SoC [-].
        step_s : float
            The time step [s].
        level_current_a : float
            The current of one level per step [A], positive.

        Returns
        -------
        float
            soc_window Q / (step_s level_current_a) [-], not rounded.
        """
        return soc_window * self.capacity_as / (step_s * level_current_a)

    @property
    def soc_dependent_limits(self) -> bool:
        """Whether the table gives a current limit over SoC (``charge_current_curve_a`` or
        ``discharge_current_curve_a``), besides the constants."""
        return self.charge_current_curve_a is not None or self.discharge_current_curve_a is not None

    def max_charge_current_at(self, soc):
        """The charging current limit at a SoC: the constant, and the table's column if given
        (linear between its points, its end values beyond). Vectorised.

        Parameters
        ----------
        soc : array_like
            State of charge [-].

        Returns
        -------
        max_charge_current_at : numpy.ndarray
            The smaller of the two limits [A], positive (inf: no limit), of the SoC's shape.
        """
        s = np.asarray(soc, float)
        if self.charge_current_curve_a is None:
            return np.full(s.shape, self.max_charge_current_a)
        return np.minimum(self.max_charge_current_a, np.interp(s, self.soc, self.charge_current_curve_a))

    def max_discharge_current_at(self, soc):
        """The discharging current limit (positive) at a SoC, as :meth:`max_charge_current_at`.

        Parameters
        ----------
        soc : array_like
            State of charge [-].

        Returns
        -------
        max_discharge_current_at : numpy.ndarray
            The smaller of the constant and the table's limit [A], positive (inf: no limit), of
            the SoC's shape.
        """
        s = np.asarray(soc, float)
        if self.discharge_current_curve_a is None:
            return np.full(s.shape, self.max_discharge_current_a)
        return np.minimum(self.max_discharge_current_a, np.interp(s, self.soc, self.discharge_current_curve_a))

    @property
    def peak_charge_current_a(self) -> float:
        """The highest charging current the pack allows at any SoC [A] (inf: no limit)."""
        return float(np.max(self.max_charge_current_at(self.soc)))

    @property
    def peak_discharge_current_a(self) -> float:
        """The highest discharging current the pack allows at any SoC, positive [A] (inf: no limit)."""
        return float(np.max(self.max_discharge_current_at(self.soc)))

    def resistance(self, soc, charging):
        """The table's internal resistance R_i(SoC) of eq. 2.7 for charge or discharge, linear
        between the table's points (its end values beyond them): R_0 of an RC pack, without the
        current's factor of 'rint_current' (:func:`workbench.models.battery_model.resistance_ohm`
        has both). Vectorised.

        Parameters
        ----------
        soc : array_like
            State of charge [-].
        charging : array_like of bool
            True: the charge resistance; False: the discharge resistance (broadcast with the SoC).

        Returns
        -------
        numpy.ndarray
            R_i [Ohm], of the broadcast shape.
        """
        return np.where(charging, np.interp(soc, self.soc, self.r_charge_ohm), np.interp(soc, self.soc, self.r_discharge_ohm))

    @property
    def model(self) -> "BatteryModel":
        """The pack as the compiled rules take it (:class:`workbench.models.battery_model.BatteryModel`:
        writable copies of its table and its limits), built once per battery."""
        cached = self.__dict__.get("_model")
        if cached is None:
            from .battery_model import BatteryModel

            soc = np.array(self.soc, float)
            # an RC pack without its state answers as its steady-state reduction, R_0 + R_1 (steady_state)
            r1 = float(self.polarisation_resistance_ohm) if self.has_polarisation_state else 0.0
            cached = BatteryModel(soc, np.array(self.u_internal_v, float), np.array(self.r_charge_ohm, float) + r1,
                                  np.array(self.r_discharge_ohm, float) + r1, float(self.capacity_as),
                                  float(self.coulombic_efficiency), float(self.max_charge_current_a),
                                  float(self.max_discharge_current_a), bool(self.soc_dependent_limits),
                                  _limit_column(self.charge_current_curve_a, self.max_charge_current_a, soc),
                                  _limit_column(self.discharge_current_curve_a, self.max_discharge_current_a, soc),
                                  float(self.max_charge_power_w),
                                  float(self.max_discharge_power_w), float(self.resistance_doubling_current_a))
            self.__dict__["_model"] = cached  # a frozen dataclass: set past __setattr__ (not a field: replace() drops it)
        return cached

    @property
    def has_polarisation_state(self) -> bool:
        """The model carries a state besides the SoC (``"rc"``: the polarisation voltage U_1)."""
        from .battery_model import MODELS_WITH_A_STATE

        return self.resistance_model in MODELS_WITH_A_STATE

    def steady_state(self) -> "Battery":
        """The pack with one state: an RC pack's steady-state reduction, the Rint pack with
        R_i(SoC) = R_0(SoC) + R_1 (what eq. RC.1 gives at a constant current once U_1 has settled
        at R_1 I; what the DP can solve); any other pack itself.

        Returns
        -------
        Battery
            Model ``"rint"``, its charge and discharge resistances [Ohm] R_0(SoC) + R_1.
        """
        if not self.has_polarisation_state:
            return self
        r1 = float(self.polarisation_resistance_ohm)
        return replace(self, r_charge_ohm=np.asarray(self.r_charge_ohm, float) + r1,
                       r_discharge_ohm=np.asarray(self.r_discharge_ohm, float) + r1, resistance_model="rint",
                       polarisation_resistance_ohm=0.0, polarisation_time_constant_s=0.0)

    def over_step(self, polarisation_v: float, step_s: float) -> "Battery":
        """The pack as one step of a causal drive meets it: for an RC pack at polarisation voltage
        U_1 = ``polarisation_v`` [V] (positive after charging) and a step of ``step_s`` [s], the
        Rint pack of eq. RC.3 (U_i + phi U_1, R_0 + (1 - phi) R_1,
        :func:`workbench.models.battery_model.rc_over_step`), whose current for a power, SoC step
        and limits are the RC pack's over that step; any other pack itself. Its internal voltage
        includes phi U_1: price chemical energy (:meth:`internal_power_w`) on the vehicle's pack.

        Parameters
        ----------
        polarisation_v : float
            U_1 at the step's start [V].
        step_s : float
            The step [s].

        Returns
        -------
        Battery
        """
        if not self.has_polarisation_state:
            return self
        from .battery_model import polarisation_share

        phi = float(polarisation_share(float(self.polarisation_time_constant_s), float(step_s)))
        r_step = (1.0 - phi) * float(self.polarisation_resistance_ohm)
        return replace(self, u_internal_v=np.asarray(self.u_internal_v, float) + phi * float(polarisation_v),
                       r_charge_ohm=np.asarray(self.r_charge_ohm, float) + r_step,
                       r_discharge_ohm=np.asarray(self.r_discharge_ohm, float) + r_step, resistance_model="rint",
                       polarisation_resistance_ohm=0.0, polarisation_time_constant_s=0.0)

    def polarisation_after_v(self, polarisation_v: float, current_a: float, step_s: float) -> float:
        """Eq. RC.2: U_1 after a step at a constant current, integrated exactly
        (:func:`workbench.models.battery_model.polarisation_after_v`); 0 for a pack without the branch.

        Parameters
        ----------
        polarisation_v : float
            U_1 at the step's start [V].
        current_a : float
            The step's battery current [A], positive charging.
        step_s : float
            The step [s].

        Returns
        -------
        float
            U_1 at the step's end [V].
        """
        if not self.has_polarisation_state:
            return 0.0
        from .battery_model import polarisation_after_v

        return float(polarisation_after_v(float(polarisation_v), float(self.polarisation_resistance_ohm),
                                          float(self.polarisation_time_constant_s), float(current_a), float(step_s)))

    def current_from_power_a(self, soc, power_w):
        """Eq. 2.10: battery current [A] for terminal power ``power_w`` [W] (positive charges) at ``soc``.

        From I = P / U_term (2.9) with U_term = U_i + I R_i (2.7): R_i I^2 + U_i I - P = 0, whose
        physical root is I = (-U_i + sqrt(U_i^2 + 4 P R_i)) / (2 R_i). R_i is the charge or the
        discharge resistance according to the sign of P. NaN where the discharge power exceeds the
        maximum U_i^2 / (4 R_i) that the pack can deliver. Vectorised: the compiled rule
        (:func:`workbench.models.battery_model.current_from_power_a`) element by element, which
        solves the equation by Newton's method with the 'rint_current' model. An RC pack
        (``resistance_model = 'rc'``) answers as its steady-state reduction (R_0 + R_1,
        :meth:`steady_state`); over one step of a causal drive, ask :meth:`over_step`'s pack.

        Parameters
        ----------
        soc : array_like
            State of charge [-].
        power_w : array_like
            Terminal power P_em of eq. 2.10 [W], positive charging (broadcast with the SoC).

        Returns
        -------
        current_from_power_a : numpy.ndarray
            Battery current [A], positive charging, of the broadcast shape (0-d for scalars); NaN
            beyond the maximum discharge power.
        """
        from .battery_model import currents_from_powers_a, elementwise

        return elementwise(currents_from_powers_a, self.model, soc, power_w)

    def power_from_current_w(self, soc, current_a):
        """Terminal power [W] for a battery current [A]: P = U_term * I = (U_i + R_i I) I (eqs. 2.7,
        2.9), the compiled rule (:func:`workbench.models.battery_model.power_from_current_w`),
        with the battery's resistance model. Vectorised. An RC pack (``resistance_model = 'rc'``)
        answers as its steady-state reduction (R_0 + R_1, :meth:`steady_state`); over one step of a
        causal drive, ask :meth:`over_step`'s pack.

        Parameters
        ----------
        soc : array_like
            State of charge [-].
        current_a : array_like
            Battery current [A], positive charging (broadcast with the SoC).

        Returns
        -------
        power_from_current_w : numpy.ndarray
            Terminal power [W], positive charging, of the broadcast shape (0-d for scalars).
        """
        from .battery_model import elementwise, powers_from_currents_w

        return elementwise(powers_from_currents_w, self.model, soc, current_a)

    def deliverable_power_w(self, soc) -> float:
        """The largest discharge power [W] (negative) the pack delivers at ``soc``: the terminal
        power of the current where the root of eq. 2.10 ends
        (:func:`workbench.models.battery_model.most_discharge_current_a`; U_i^2 / (4 R_i) with the
        paper's resistance).

        Parameters
        ----------
        soc : float
            State of charge [-].

        Returns
        -------
        float
            Terminal power [W], negative (discharging).
        """
        from .battery_model import battery_at, most_discharge_current_a, power_from_current_w

        at = battery_at(self.model, float(soc))
        return float(power_from_current_w(at, most_discharge_current_a(at)))

    def current_within(self, soc, current_a):
        """True where a current [A] of a step from ``soc`` is a number within the pack's current
        limits there (:func:`workbench.models.battery_model.current_within`). Vectorised.

        Parameters
        ----------
        soc : array_like
            State of charge the step starts from [-].
        current_a : array_like
            Battery current [A], positive charging (broadcast with the SoC).

        Returns
        -------
        numpy.ndarray of bool
            Within :meth:`max_charge_current_at` and :meth:`max_discharge_current_at` up to
            CURRENT_TOLERANCE_A, and not NaN; of the broadcast shape.
        """
        from .battery_model import currents_within, elementwise

        return elementwise(currents_within, self.model, soc, current_a, dtype=bool)

    def current_margin_a(self, soc, current_a):
        """How far a current [A] of a step from ``soc`` stays inside the pack's current limit there
        (:func:`workbench.models.battery_model.current_margin_a`): the charge limit less a charging
        current, the discharge limit less a discharging current's magnitude. Vectorised.

        Parameters
        ----------
        soc : array_like
            State of charge the step starts from [-].
        current_a : array_like
            Battery current [A], positive charging (broadcast with the SoC).

        Returns
        -------
        numpy.ndarray
            The margin [A], negative beyond the limit (inf: no limit; NaN for a NaN current), of
            the broadcast shape.
        """
        from .battery_model import current_margins_a, elementwise

        return elementwise(current_margins_a, self.model, soc, current_a)

    def within_limits(self, soc, current_a, power_w):
        """True where a step from ``soc`` with this current [A] and terminal power [W] keeps the
        pack's current and power limits (:func:`workbench.models.battery_model.within_limits`).
        Vectorised.

        Parameters
        ----------
        soc : array_like
            State of charge the step starts from [-].
        current_a : array_like
            Battery current [A], positive charging.
        power_w : array_like
            Terminal power [W], positive charging.

        Returns
        -------
        numpy.ndarray of bool
            :meth:`current_within` and :meth:`power_within` both, of the broadcast shape.
        """
        from .battery_model import elementwise, steps_within_limits

        return elementwise(steps_within_limits, self.model, soc, current_a, power_w, dtype=bool)

    def power_within(self, power_w):
        """True where a terminal power [W] is within the pack's power limits
        (:func:`workbench.models.battery_model.power_within`; they do not depend on SoC).
        Vectorised.

        Parameters
        ----------
        power_w : array_like
            Terminal power [W], positive charging.

        Returns
        -------
        numpy.ndarray of bool
            Within ``max_charge_power_w`` and ``max_discharge_power_w`` up to POWER_TOLERANCE_W,
            of the power's shape.
        """
        from .battery_model import elementwise, powers_within

        return elementwise(powers_within, self.model, power_w, dtype=bool)

    def soc_rate_per_s(self, current_a):
        """dSoC/dt [1/s] = I / capacity (eq. 2.8), charging current times the coulombic efficiency
        (the compiled rule :func:`workbench.models.battery_model.soc_rate_per_s`). Vectorised.

        Parameters
        ----------
        current_a : array_like
            Battery current [A], positive charging.

        Returns
        -------
        soc_rate_per_s : numpy.ndarray
            The rate of change of the SoC [1/s], of the current's shape.
        """
        from .battery_model import elementwise, soc_rates_per_s

        return elementwise(soc_rates_per_s, self.model, current_a)

    def soc_after(self, soc, current_a, step_s):
        """The SoC after a step of ``step_s`` [s] at a constant current [A] (eq. 2.8), as the
        compiled rule :func:`workbench.models.battery_model.soc_after` gives it. Vectorised.

        Parameters
        ----------
        soc : array_like
            State of charge at the step's start [-].
        current_a : array_like
            Battery current [A], positive charging.
        step_s : float or array_like
            The step [s].

        Returns
        -------
        float or numpy.ndarray
            The SoC at the step's end [-], of the broadcast shape (not held within [0, 1]).
        """
        return soc + self.soc_rate_per_s(current_a) * step_s

    def internal_power_w(self, soc, current_a):
        """The chemical power U_i(SoC) I [W] behind a current (eq. 2.9 without the resistive loss;
        positive charging): what an equivalence factor prices (ECMS). Vectorised.

        Parameters
        ----------
        soc : array_like
            State of charge [-].
        current_a : array_like
            Battery current [A], positive charging.

        Returns
        -------
        internal_power_w : numpy.ndarray
            :meth:`u_internal` times the current [W], positive charging.
        """
        return self.u_internal(soc) * current_a

    def charge_per_soc_j(self, soc):
        """The internal energy of one unit of SoC at a SoC, Q U_i(SoC) [J] (a discharge; a charge
        adds the coulombic efficiency).

        Parameters
        ----------
        soc : array_like
            State of charge [-].

        Returns
        -------
        charge_per_soc_j : float or numpy.ndarray
            ``capacity_as`` times :meth:`u_internal` [J], of the SoC's shape.
        """
        return self.capacity_as * self.u_internal(soc)

    def terminal_voltage_v(self, soc, current_a):
        """The terminal voltage [V] at a current (eqs. 2.7, 2.9): the terminal power over the
        current, U_i at no current; with the battery's own resistance model. Vectorised.
        An RC pack (``resistance_model = 'rc'``) answers as its steady-state
        reduction (R_0 + R_1, :meth:`steady_state`); over one step of a causal drive, ask
        :meth:`over_step`'s pack.

        Parameters
        ----------
        soc : array_like
            State of charge [-].
        current_a : array_like
            Battery current [A], positive charging.

        Returns
        -------
        terminal_voltage_v : numpy.ndarray
            U_term [V], of the broadcast shape.
        """
        i = np.asarray(current_a, float)
        p = np.asarray(self.power_from_current_w(soc, i), float)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(i != 0.0, p / np.where(i != 0.0, i, 1.0), self.u_internal(soc))

    def current_for_soc_step_a(self, delta_soc, step_s):
        """Eq. 4.1 (eq. 2.8 solved for I): the current [A] that changes SoC by ``delta_soc`` in
        ``step_s`` [s] (:func:`workbench.models.battery_model.current_for_soc_change_a`):
        delta_soc Q / dt, divided by the coulombic efficiency on charge.

        Parameters
        ----------
        delta_soc : array_like
            The SoC change over the step [-], positive charging.
        step_s : float
            The step [s].

        Returns
        -------
        current_for_soc_step_a : numpy.ndarray
            Battery current [A], positive charging, of ``delta_soc``'s shape.
        """
        from .battery_model import current_for_soc_change_a

        d = np.asarray(delta_soc, float)
        out = np.array([current_for_soc_change_a(self.model, float(x), float(step_s)) for x in d.ravel()])
        return out.reshape(d.shape)

    def scaled(self, strings_factor: float) -> "Battery":
        """The same pack with ``strings_factor`` times the strings in parallel: capacity and current
        limits times the factor, resistance divided by it, power limits times it; so are the
        cells in parallel and I_2 of 'rint_current' (times it) and R_1 of 'rc' (divided by it),
        tau = R_1 C_1 unchanged; the voltage, the SoC table and the coulombic efficiency unchanged.

        Parameters
        ----------
        strings_factor : float
            The factor on the strings in parallel [-], positive.

        Returns
        -------
        Battery
            The scaled pack (its name unchanged).

        Raises
        ------
        InputError
            A factor that is not greater than 0 (NaN included).
        """
        f = float(strings_factor)
        if not f > 0:
            raise InputError(self.name, "strings factor", f"{strings_factor} must be positive")
        curves = {k: getattr(self, k) * f for k in ("charge_current_curve_a", "discharge_current_curve_a")
                  if getattr(self, k) is not None}
        cells = {} if self.cells_in_parallel is None else {"cells_in_parallel": self.cells_in_parallel * f}
        return replace(self, capacity_as=self.capacity_as * f, r_charge_ohm=self.r_charge_ohm / f, **curves, **cells,
                       r_discharge_ohm=self.r_discharge_ohm / f, max_charge_current_a=self.max_charge_current_a * f,
                       max_discharge_current_a=self.max_discharge_current_a * f,
                       max_charge_power_w=self.max_charge_power_w * f, max_discharge_power_w=self.max_discharge_power_w * f,
                       resistance_doubling_current_a=self.resistance_doubling_current_a * f,
                       polarisation_resistance_ohm=self.polarisation_resistance_ohm / f)  # tau = R_1 C_1 stays

    def integrate_soc(self, soc0, current_a, step_s):
        """SoC trajectory for a piecewise-constant current (eq. 2.8), shape (n+1,).

        Parameters
        ----------
        soc0 : float
            The SoC at the start [-].
        current_a : array_like
            The battery current of each step [A], positive charging, shape (n,).
        step_s : float or array_like
            The step(s) [s] (a scalar or shape (n,)).

        Returns
        -------
        numpy.ndarray
            The SoC at the start and after each step [-], shape (n+1,) (not held within [0, 1]).
        """
        return soc0 + np.concatenate([[0.0], np.cumsum(self.soc_rate_per_s(current_a) * step_s)])


#: a cell's open-circuit (internal) voltage: NiMH and NiCd 1.0-1.45 V, lead-acid 1.9-2.2 V,
#: lithium-ion 2.5-4.3 V (lithium titanate from 1.8 V)
CELL_VOLTAGE_RANGE_V = (1.0, 4.5)
#: a cell's internal resistance: about 0.1 mOhm for a 200 Ah lithium-ion cell, 2-5 mOhm for a 6 Ah
#: NiMH cell, 0.05-0.2 Ohm for a small 18650 cell worn out; outside is a unit error
CELL_RESISTANCE_RANGE_OHM = (1e-5, 1.0)
#: a cell's capacity: 0.01 Ah (a coin cell) to about 1000 Ah (the largest prismatic cells)
CELL_CAPACITY_RANGE_AH = (0.01, 1000.0)


def _whole_meta(f, key: str, default: int | None = None) -> int:
    v = f.meta_float(key, default, lo=1.0, hi=10_000.0)
    if v != int(v):
        raise InputError(f.path, f"metadata '{key}'", f"{f.metadata[key]} is not a whole number of cells")
    return int(v)


def check_battery(battery: Battery, source, module: tuple | None = None) -> None:
    """The rules every battery obeys, loaded from a file or built in Python.

    The table is finite (SoC strictly increasing in [0, 1], voltages and resistances positive,
    one per SoC point), the capacity, the coulombic efficiency and the limits positive; and per
    cell (the pack's voltage over its cells in series, its resistance times the cells in parallel
    over the cells in series, its capacity over the cells in parallel) the voltage lies in
    CELL_VOLTAGE_RANGE_V, the resistance in CELL_RESISTANCE_RANGE_OHM and the capacity in
    CELL_CAPACITY_RANGE_AH: a capacity in mAh, a resistance in mOhm or a voltage in kV is named
    for what it is, not found later as a resolution or a feasibility problem.

    Parameters
    ----------
    battery : Battery
    source : path or text
        Named in the messages: the module file, or the vehicle built in Python.
    module : (cells in series, cells in parallel, modules in series, strings in parallel) or None
        How the pack was built from a module file, for the messages.

    Raises
    ------
    InputError
    """
    b = battery
    problem = _axis_problem(b.soc, "column 'soc'")
    if problem:
        raise InputError(source, "column 'soc'", problem)
    if b.soc[0] < 0 or b.soc[-1] > 1:
        raise InputError(source, "column 'soc'", "SoC must lie in [0, 1]")
    n = len(b.soc)
    for col in ("u_internal_v", "r_discharge_ohm", "r_charge_ohm", "discharge_current_curve_a", "charge_current_curve_a"):
        v = getattr(b, col)
        if v is None and col.endswith("curve_a"):
            continue
        v = np.asarray(v, float)
        if v.shape != (n,) or not np.all(np.isfinite(v)):
            raise InputError(source, f"column '{col}'", f"must be {n} finite numbers, one per SoC point")
        if np.any(v <= 0):
            k = int(np.argmax(v <= 0))
            raise InputError(source, f"column '{col}', SoC {b.soc[k]:g}", f"{v[k]:g} must be positive")
    for name, lo_open, hi in (("capacity_as", True, None), ("coulombic_efficiency", True, 1.0),
                              ("max_discharge_current_a", True, np.inf), ("max_charge_current_a", True, np.inf),
                              ("max_discharge_power_w", True, np.inf), ("max_charge_power_w", True, np.inf)):
        v = getattr(b, name)
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or np.isnan(v) or v <= 0 \
                or (hi is not None and v > hi) or (hi is None and not np.isfinite(v)):
            raise InputError(source, name, f"{v!r} must be a positive number{'' if hi is None else f' at most {hi:g}'}")
    from .battery_model import RESISTANCE_MODELS

    if b.resistance_model not in RESISTANCE_MODELS:
        raise InputError(source, "[battery] model", f"{b.resistance_model!r} is not one of {list(RESISTANCE_MODELS)}")
    i2 = b.resistance_doubling_current_a
    if b.resistance_model != "rint_current" and not (isinstance(i2, (int, float, np.floating)) and np.isinf(i2) and i2 > 0):
        raise InputError(source, "[battery] resistance_doubling_current_a", f"{i2!r} is given, but the model is "
                         f"{b.resistance_model!r} (a resistance that does not depend on the current): set [battery] "
                         "model = 'rint_current' to use it")
    if b.resistance_model == "rint_current" and (isinstance(i2, bool) or not isinstance(i2, (int, float, np.floating))
                                                 or not np.isfinite(i2) or i2 <= 0):
        raise InputError(source, "[battery] resistance_doubling_current_a", f"{i2!r}: the model 'rint_current' needs the "
                         "current at which the resistance doubles, a positive number of A (of one string)")
    r1, tau = b.polarisation_resistance_ohm, b.polarisation_time_constant_s
    for key, v, unit in (("polarisation_resistance_ohm", r1, "Ohm"), ("polarisation_time_constant_s", tau, "s")):
        number = not isinstance(v, bool) and isinstance(v, (int, float, np.floating))
        if b.resistance_model == "rc" and not (number and np.isfinite(v) and v >= 0):
            raise InputError(source, f"[battery] {key}", f"{v!r}: the model 'rc' needs the RC branch's resistance "
                             "(Ohm, of one string) and time constant (s), each a finite number >= 0")
        if b.resistance_model != "rc" and not (number and v == 0):
            raise InputError(source, f"[battery] {key}", f"{v!r} is given, but the model is {b.resistance_model!r}: "
                             "set [battery] model = 'rc' to use the RC branch")
    s_cells, p_cells = b.cells_in_series, b.cells_in_parallel
    for name, v in (("cells_in_series", s_cells), ("cells_in_parallel", p_cells)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not (np.isfinite(v) and v > 0):
            raise InputError(source, name, f"{v!r}: the pack's cells in series and in parallel are needed (positive "
                             "numbers; a module file declares them with '# cells_in_series' and '# cells_in_parallel') to "
                             "check its voltage, resistance and capacity per cell")
    built = "" if module is None else (f" (a module of {module[0]} cell(s) in series{f' x {module[1]} in parallel' if module[1] != 1 else ''}, "
                                       f"{module[2]} module(s) in series, {module[3]} string(s))")
    u_cell = np.asarray(b.u_internal_v) / s_cells
    lo, hi = CELL_VOLTAGE_RANGE_V
    bad = np.nonzero((u_cell < lo) | (u_cell > hi))[0]
    if bad.size:
        k = int(bad[0])
        unit = "kilovolts or millivolts?" if u_cell[k] < lo / 100 or u_cell[k] > 100 * hi else "the wrong cells_in_series?"
        raise InputError(source, f"column 'u_internal_v', SoC {b.soc[k]:g}",
                         f"{u_cell[k] * (module[0] if module else s_cells):.4g} V for {module[0] if module else s_cells} cell(s) "
                         f"in series is {u_cell[k]:.3g} V a cell{built}; a cell has {lo:g}-{hi:g} V (NiMH 1.2, "
                         f"lithium-ion 3.2-4.2): {unit}")
    lo, hi = CELL_RESISTANCE_RANGE_OHM
    for col in ("r_discharge_ohm", "r_charge_ohm"):
        r_cell = np.asarray(getattr(b, col)) * p_cells / s_cells
        bad = np.nonzero((r_cell < lo) | (r_cell > hi))[0]
        if bad.size:
            k = int(bad[0])
            unit = "milliohms?" if r_cell[k] > hi else "a resistance in another unit?"
            raise InputError(source, f"column '{col}', SoC {b.soc[k]:g}",
                             f"{r_cell[k]:.3g} Ohm a cell{built}; a cell has {lo * 1e3:g} mOhm to {hi:g} Ohm (a 6 Ah NiMH "
                             f"cell about 3 mOhm, a 100 Ah lithium-ion cell about 0.3 mOhm): {unit}")
    q_cell = b.capacity_as / AS_PER_AH / p_cells
    lo, hi = CELL_CAPACITY_RANGE_AH
    if not lo <= q_cell <= hi:
        unit = (f"milliampere-hours? ({q_cell * (module[1] if module else p_cells):g} mAh is "
                f"{q_cell * (module[1] if module else p_cells) / 1000:g} Ah)" if q_cell > hi else "ampere-seconds or kAh?")
        raise InputError(source, "metadata 'capacity_ah'" if module else "capacity_as",
                         f"{q_cell:.4g} Ah a cell{built}; a cell holds {lo:g} to about {hi:g} Ah: {unit}")
