"""Drive cycles: time, speed, grade and (optionally) a prescribed gear.

A cycle file is a table CSV (see :mod:`workbench.tables`) with the columns ``time_s``,
``speed_mps`` and optionally ``grade_m_per_m`` (rise over run, tan of the slope angle),
``elevation_m`` and ``gear`` (prescribed gear, 0 = neutral). Metadata lines name the source.
Phases are given as ``# phase_<name>: <start_s>-<end_s>``.

The road's slope is given by ``grade_m_per_m`` or by ``elevation_m`` (see cycles/README.md):

* elevation alone: the grade follows from it (:func:`grade_from_elevation`). The distance the
  trace covers is measured along the road, so d(elevation)/d(distance) is the sine of the slope
  angle, and the grade (its tangent) is sin / sqrt(1 - sin^2); the slope force m g sin(alpha) of
  eq. 2.1 then does the work m g (h_end - h_start) over a climb (exactly on an even slope; on a
  varying one to the second-order error of the differences: 308.42 against 308.33 m on a wavy road).
* both: the grade column is used, and the elevation must agree with it: the grade integrated
  over the distance (sin(arctan(grade)) ds) must give the elevation within
  ELEVATION_TOLERANCE_M or ELEVATION_TOLERANCE_SHARE of its range, else the cycle is refused
  (a 500 m climb beside a grade column of 0 is a file that contradicts itself).
* neither: the road is flat.

The trace is read as piecewise linear between samples, so resampling onto a grid that contains
every original sample time keeps trace and distance exactly.

A trip is cycles one after the other on one time axis (:func:`trip`; by name
``DriveCycle.load("NEDC+WLTC_3b*2")``): a DriveCycle whose ``trip_parts`` say where each part lies,
so that messages name a step by its part (:meth:`DriveCycle.where`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import InputError
from ..shipped import CYCLES_DIR
from ..units import KMH_PER_MPS
from .components import frozen_array
from .tables import cached_load, read_table


def _available() -> dict[str, Path]:
    return {p.stem.lower(): p for p in sorted(CYCLES_DIR.glob("*.csv"))}


class TripPart(NamedTuple):
    """One cycle of a trip (:func:`trip`): its name and where it lies on the trip's time axis."""

    name: str
    start_s: float  # the trip's time at the part's first sample [s]
    end_s: float  # the trip's time at the part's last sample [s]
    own_start_s: float  # the part's own time at its first sample [s] (0 for the shipped cycles)


@dataclass(frozen=True, repr=False)
class DriveCycle:
    """A speed trace over time (frozen; its arrays are read-only), read as piecewise linear
    between the samples.

    Parameters
    ----------
    time_s : array_like
        The sample times [s], increasing, shape (n,), n >= 2.
    speed_mps : array_like
        The vehicle speed at each sample [m/s], not negative, shape (n,).
    grade_m_per_m : array_like, optional
        The road's grade at each sample [m/m] (rise over run, the tangent of the slope angle);
        None: from ``elevation_m``, else a flat road.
    name : str
        The cycle's name in results and messages.
    gear : array_like of int, optional
        The prescribed gear holding from each sample to the next (0 = neutral), 0..MAX_GEAR.
    elevation_m : array_like, optional
        The road's elevation at each sample [m]: gives the grade where none is given (see
        :func:`grade_from_elevation`), else must agree with it.
    phases : dict
        Named parts of the cycle: name -> (start [s], end [s]).
    source : str
        Where the trace comes from.
    trip_parts : tuple of TripPart
        For a trip (:func:`trip`): its cycles in order and their times, so that messages name a
        step by its part (:meth:`where`); empty for a plain cycle.

    Raises
    ------
    InputError
        An array that is not numbers, of another length than ``time_s``, with NaN or infinity;
        fewer than two samples; times that do not increase; a negative speed; a gear that is not
        a whole number in [0, MAX_GEAR]; an elevation that contradicts the grade.
    """

    time_s: np.ndarray
    speed_mps: np.ndarray
    grade_m_per_m: np.ndarray | None = None  # None: flat
    name: str = "cycle"
    gear: np.ndarray | None = None
    elevation_m: np.ndarray | None = None
    phases: dict = field(default_factory=dict)
    source: str = ""
    trip_parts: tuple = ()

    # fields added later: a plain cycle's fingerprint (the result store's key) stays what it was
    FINGERPRINT_UNLESS = {"trip_parts": ()}

    def __post_init__(self):
        name = self.name if isinstance(self.name, str) else repr(self.name)
        for label in ("time_s", "speed_mps", "grade_m_per_m", "elevation_m"):
            value = getattr(self, label)
            if value is None:
                continue
            try:
                if isinstance(value, (str, bytes)) or np.asarray(value).dtype.kind not in "biuf":
                    raise TypeError
                array = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                first = value if isinstance(value, (str, bytes)) else np.asarray(value, dtype=object).ravel()[:1].tolist()
                raise InputError(name, label, f"is not an array of numbers (it begins {str(first)[:40]})") from None
            object.__setattr__(self, label, array)
        if self.gear is not None:
            g = np.asarray(self.gear)
            if g.dtype.kind not in "iuf" or (g.size and not np.all(np.isfinite(g.astype(float)))) or np.any(g != np.round(g)) \
                    or np.any(g < 0) or np.any(g > MAX_GEAR):
                raise InputError(name, "gear", f"is not an array of whole gear numbers in [0, {MAX_GEAR}] (0 = neutral)")
            if g.ndim != 1 or len(g) != len(np.atleast_1d(self.time_s)):
                raise InputError(name, "gear", f"has shape {g.shape}: one prescribed gear per sample "
                                 f"({len(np.atleast_1d(self.time_s))}) is expected")
            object.__setattr__(self, "gear", g.astype(np.int64))
        given_grade = self.grade_m_per_m is not None
        if not given_grade:
            object.__setattr__(self, "grade_m_per_m", np.zeros(len(np.atleast_1d(self.time_s))))
        validate_trace(name, self.time_s, self.speed_mps, self.grade_m_per_m)
        if self.elevation_m is not None:
            e = self.elevation_m
            if e.ndim != 1 or len(e) != len(self.time_s) or not np.all(np.isfinite(e)):
                raise InputError(name, "elevation_m", "must be a 1-D array of finite numbers as long as time_s")
            if given_grade:
                check_grade_agrees_with_elevation(name, self.time_s, self.speed_mps, self.grade_m_per_m, e)
            else:
                object.__setattr__(self, "grade_m_per_m", grade_from_elevation(name, self.time_s, self.speed_mps, e))
        self._freeze()

    def _freeze(self) -> None:
        """Shared: never changed in place. Each array read-only and locked (a copy where the
        caller could still write it: the caller's own array stays writable and theirs)."""
        for label in ("time_s", "speed_mps", "grade_m_per_m", "elevation_m", "gear"):
            value = getattr(self, label)
            if value is not None:
                object.__setattr__(self, label, frozen_array(value, None))

    def __setstate__(self, state):  # unpickled (a Dask worker): read-only again
        self.__dict__.update(state)
        self._freeze()

    def __repr__(self) -> str:
        return (f"DriveCycle({self.name!r}, {self.duration_s:.0f} s, {self.distance_m / 1000:.3f} km, max "
                f"{self.max_speed_kmh:.1f} km/h, {len(self.time_s)} samples)")

    # ----- loading ---------------------------------------------------------------------------
    @classmethod
    def names(cls) -> list[str]:
        """The names of the shipped cycles (the files of ``cycles/``).

        Returns
        -------
        list of str
            Their file names without the suffix, sorted by file name.
        """
        return [p.stem for p in _available().values()]

    def check_moves(self) -> None:
        """A cycle for g CO2/km must cover a distance (a standstill-only trace is a valid cycle for
        the required torques, not for a figure per km).

        Raises
        ------
        InputError
            No sample has a positive speed.
        """
        if not np.any(self.speed_mps > 0):
            raise InputError(self.name, "speed_mps", "the vehicle never moves: no distance, so no g CO2/km")

    @classmethod
    def load(cls, name_or_path: str | Path) -> "DriveCycle":
        """Load a shipped cycle by name (case-insensitive, ``"NEDC"``), a cycle file by path, or
        a trip of them (``"WLTC_3b*4"``, ``"NEDC+NREL2VAIL"``, ``"NEDC+WLTC_3b*2"``).

        A file is read once per content (an edited file is read again); later loads share the
        frozen object.

        A text with ``+`` or ``*`` that is not an existing file is a trip (:func:`trip`): parts
        joined by ``+``, each a cycle name or file, optionally followed by ``*<count>`` (a
        positive whole number: that part so many times; ``*`` binds before ``+``). An existing
        file always wins: ``my+route.csv`` is read as that file where it exists (only the whole
        text is tried as a file: inside a trip a part is cut at ``+`` and ``*``). A
        :class:`pathlib.Path` is always a file.

        Parameters
        ----------
        name_or_path : str or pathlib.Path
            A shipped cycle's name (no suffix), the path of a cycle CSV (columns ``time_s``,
            ``speed_mps``, optionally ``grade_m_per_m``, ``elevation_m``, ``gear``; phases as
            ``# phase_<name>: <start_s>-<end_s>``), or a trip of them.

        Returns
        -------
        DriveCycle

        Raises
        ------
        InputError
            Neither a name nor a path, a folder, an unknown name (the message lists the shipped
            ones), or a file that breaks a rule of a cycle, naming the line and column; for a
            trip, an empty part (``"NEDC++UDDS"``), a count that is not a positive whole number
            (``"WLTC_3b*0"``, ``"WLTC_3b*1.5"``), an unknown part (named by its position), or a
            trip beyond MAX_TRIP_SAMPLES.
        """
        if not isinstance(name_or_path, (str, Path)) or not str(name_or_path).strip():
            raise InputError(repr(name_or_path), "cycle", "is neither a cycle name nor a cycle file")
        path = Path(name_or_path)
        if path.exists() and not path.is_file():
            raise InputError(path, "cycle", "is a folder or a device, not a cycle file")
        if isinstance(name_or_path, str) and not path.is_file() and ("+" in name_or_path or "*" in name_or_path):
            return _trip_from_text(name_or_path)
        if not path.suffix and not path.is_file():  # a name; a file without a suffix is still a file
            found = _available().get(str(name_or_path).lower())
            if found is None:
                raise InputError(name_or_path, "cycle name",
                                 f"no such cycle; shipped cycles are {cls.names()}")
            path = found
        return cached_load(cls._from_file, path)

    @classmethod
    def _from_file(cls, path: Path) -> "DriveCycle":
        f, cols = read_table(path, ["time_s", "speed_mps"], ["grade_m_per_m", "elevation_m", "gear"])
        phases = {}
        for key, value in f.metadata.items():
            if key.startswith("phase_"):
                try:
                    a, b = (float(x) for x in value.split("-"))
                except ValueError:
                    raise InputError(path, f"metadata '{key}'", f"'{value}' is not '<start_s>-<end_s>'") from None
                t0, t1 = float(cols["time_s"][0]), float(cols["time_s"][-1])
                if not (np.isfinite(a) and np.isfinite(b) and t0 - 1e-9 <= a < b <= t1 + 1e-9):
                    raise InputError(path, f"metadata '{key}'", f"'{value}' is not a part of the cycle's {t0:g}-{t1:g} s "
                                     "(start before end, both inside)")
                phases[key[len("phase_"):]] = (a, b)
        gear = cols.get("gear")
        if gear is not None:
            wrong = (gear != np.round(gear)) | (gear < 0) | (gear > MAX_GEAR)
            if np.any(wrong):
                bad = int(np.nonzero(wrong)[0][0])
                raise InputError(path, f"line {f.first_data_line + bad}, column 'gear'",
                                 f"gear {gear[bad]:g} is not a whole number in [0, {MAX_GEAR}]")
            gear = gear.astype(np.int64)
        try:
            return cls(cols["time_s"], cols["speed_mps"], cols.get("grade_m_per_m"),
                       name=f.metadata.get("cycle", path.stem), gear=gear,
                       elevation_m=cols.get("elevation_m"), phases=phases,
                       source=f.metadata.get("source", ""))
        except InputError as e:
            raise InputError(path, e.place, e.reason) from None

    # ----- derived values --------------------------------------------------------------------
    @property
    def duration_s(self) -> float:
        """The time from the first to the last sample [s]."""
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def distance_m(self) -> float:
        """Distance of the piecewise-linear trace [m] (trapezoidal integration is exact for it)."""
        return float(np.sum(np.diff(self.time_s) * 0.5 * (self.speed_mps[1:] + self.speed_mps[:-1])))

    @property
    def cumulative_distance_m(self) -> np.ndarray:
        """The distance driven up to each sample [m], shape (n,), starting at 0."""
        d = np.diff(self.time_s) * 0.5 * (self.speed_mps[1:] + self.speed_mps[:-1])
        return np.concatenate([[0.0], np.cumsum(d)])

    @property
    def height_m(self) -> np.ndarray:
        """The road's height above the start at each sample [m], shape (n,): the grade integrated
        along the road as the models read it (rise sin(arctan(grade)) per metre driven, the grade
        linear between samples); 0 throughout on a flat cycle."""
        g = self.grade_m_per_m
        return np.concatenate([[0.0], np.cumsum(np.sin(np.arctan(0.5 * (g[1:] + g[:-1]))) * np.diff(self.cumulative_distance_m))])

    @property
    def acceleration_mps2(self) -> np.ndarray:
        """Acceleration of each interval between samples [m/s^2], shape (n-1,)."""
        return np.diff(self.speed_mps) / np.diff(self.time_s)

    @property
    def max_speed_kmh(self) -> float:
        """The highest speed of the trace [km/h]."""
        return float(np.max(self.speed_mps) * KMH_PER_MPS)

    @property
    def is_regular(self) -> bool:
        """Whether the samples are evenly spaced (to 1e-9 s)."""
        dt = np.diff(self.time_s)
        return bool(np.allclose(dt, dt[0], rtol=0, atol=1e-9))

    @property
    def step_s(self) -> float:
        """The time between two samples of a regularly sampled cycle [s].

        Raises
        ------
        ValueError
            The cycle is not regularly sampled (:meth:`resample` it first).
        """
        if not self.is_regular:
            raise ValueError(f"cycle '{self.name}' is not regularly sampled; resample it first")
        return float(self.time_s[1] - self.time_s[0])

    def where(self, step: int, detail: str = "") -> str:
        """The words that name a step in messages: ``"step k (t = .. s<detail>)"``, and inside a
        trip also its part and the step within the part, on the part's own time axis:
        ``"step 11640 (t = 5820 s, 45.0 km/h), part 2 of 3 (NREL2VAIL), its step 9280 (t = 4640 s)"``
        (or ``"the join of part 1 of 2 (NEDC) and part 2 (UDDS)"`` for the step between two).

        Parameters
        ----------
        step : int
            The step (from sample ``step`` to the next) on this cycle's own samples: for a
            computation, the cycle resampled to its step (``RequiredTorques.cycle``).
        detail : str
            Words added inside the parentheses after the time (", 45.0 km/h").

        Returns
        -------
        str
        """
        t = float(self.time_s[step])
        text = f"step {step} (t = {self.time_s[step]:g} s{detail})"
        if not self.trip_parts:
            return text
        parts, n = self.trip_parts, len(self.trip_parts)
        i = max(0, int(np.searchsorted([p.start_s for p in parts], t + 1e-9, side="right")) - 1)
        part = parts[i]
        if t >= part.end_s - 1e-9 and i + 1 < n:
            return f"{text}, the join of part {i + 1} of {n} ({part.name}) and part {i + 2} ({parts[i + 1].name})"
        if self.is_regular:  # the step of the part computed alone at this step that holds this time
            within = int(np.floor((t - part.start_s) / self.step_s + 1e-9))
        else:
            within = step - int(np.searchsorted(self.time_s, part.start_s - 1e-9))
        return f"{text}, part {i + 1} of {n} ({part.name}), its step {within} (t = {t - part.start_s + part.own_start_s:g} s)"

    def phase_distance_m(self, phase: str) -> float:
        """The distance of a named phase (:meth:`slice` between its times).

        Parameters
        ----------
        phase : str
            A key of ``phases``.

        Returns
        -------
        float
            The phase's distance [m].

        Raises
        ------
        KeyError
            The cycle has no such phase.
        """
        a, b = self.phases[phase]
        part = self.slice(a, b)
        return part.distance_m

    # ----- transformations -------------------------------------------------------------------
    def resample(self, step_s: float) -> "DriveCycle":
        """The same trace on a regular grid of ``step_s`` from the first sample time.

        Speed, grade and elevation are interpolated linearly; the prescribed gear is held from
        the last sample at or before each new time. The end time is kept when it is a multiple of
        the step; otherwise the grid ends at the last multiple before it.

        Parameters
        ----------
        step_s : float
            The new time step [s].

        Returns
        -------
        DriveCycle
            The resampled cycle, with the same name, phases and source.

        Raises
        ------
        InputError
            A step that is not a positive finite number, or longer than the cycle.
        """
        step_s = check_step_s(self.name, step_s)
        t0, t1 = self.time_s[0], self.time_s[-1]
        if step_s > t1 - t0:
            raise InputError(self.name, f"step {step_s:g} s", f"is longer than the cycle ({t1 - t0:g} s)")
        n = int(np.floor((t1 - t0) / step_s + 1e-9)) + 1
        t = t0 + step_s * np.arange(n)
        gear = None
        if self.gear is not None:
            idx = np.searchsorted(self.time_s, t + 1e-9, side="right") - 1
            gear = self.gear[np.clip(idx, 0, len(self.gear) - 1)]
        out = DriveCycle(t, np.interp(t, self.time_s, self.speed_mps),
                         np.interp(t, self.time_s, self.grade_m_per_m), name=self.name, gear=gear,
                         phases=dict(self.phases), source=self.source, trip_parts=self.trip_parts)
        return out._with_elevation(None if self.elevation_m is None else np.interp(t, self.time_s, self.elevation_m))

    def part(self, start_s: float | None = None, end_s: float | None = None) -> "DriveCycle":
        """The cycle between two times, either of which may be None (the start, the end).

        Parameters
        ----------
        start_s : float, optional
            The first time kept [s]; None: the cycle's start.
        end_s : float, optional
            The last time kept [s]; None: the cycle's end.

        Returns
        -------
        DriveCycle
            This cycle itself where both are None, else :meth:`slice`.
        """
        if start_s is None and end_s is None:
            return self
        return self.slice(self.time_s[0] if start_s is None else start_s, self.time_s[-1] if end_s is None else end_s)

    def slice(self, start_s: float, end_s: float) -> "DriveCycle":
        """The part between two times (inclusive), time kept as in the full cycle.

        The samples within 1e-9 s of the range are kept (no sample is interpolated at its ends);
        the phases are not carried over, a trip's parts are (its steps keep their names).

        Parameters
        ----------
        start_s : float
            The first time kept [s].
        end_s : float
            The last time kept [s].

        Returns
        -------
        DriveCycle
            Named ``<name>[<start>-<end>]``.

        Raises
        ------
        InputError
            Fewer than two samples lie in the range.
        """
        m = (self.time_s >= start_s - 1e-9) & (self.time_s <= end_s + 1e-9)
        sel = lambda a: None if a is None else a[m]  # noqa: E731
        out = DriveCycle(self.time_s[m], self.speed_mps[m], self.grade_m_per_m[m],
                         name=f"{self.name}[{start_s:g}-{end_s:g}]", gear=sel(self.gear), source=self.source,
                         trip_parts=self.trip_parts)
        return out._with_elevation(sel(self.elevation_m))

    def _with_elevation(self, elevation_m) -> "DriveCycle":
        """This cycle (derived from one whose grade and elevation were checked or derived) with
        its elevation carried along, read-only. The grade stays the one the models use: it is not
        derived again, nor checked against an elevation that was interpolated in time (on a coarse
        step the distance of the resampled trace differs from the original, and the integrated
        grade drifts from the elevation: NREL2VAIL at 5 s by 16.8 m, refused as "two different
        roads" although it is the shipped file)."""
        if elevation_m is not None:
            object.__setattr__(self, "elevation_m", frozen_array(elevation_m))
        return self

    def to_dataframe(self):
        """The trace as a table, one row per sample.

        Returns
        -------
        pandas.DataFrame
            Columns ``time_s`` [s], ``speed_mps`` [m/s], ``grade_m_per_m`` [m/m], ``distance_m``
            (cumulative) [m], and ``gear`` and ``elevation_m`` [m] where the cycle has them.
        """
        import pandas as pd

        data = {"time_s": self.time_s, "speed_mps": self.speed_mps, "grade_m_per_m": self.grade_m_per_m,
                "distance_m": self.cumulative_distance_m}
        if self.gear is not None:
            data["gear"] = self.gear
        if self.elevation_m is not None:
            data["elevation_m"] = self.elevation_m
        return pd.DataFrame(data)


MAX_GEAR = 99  # a prescribed gear beyond this is a typo (an overflowing cast, before)

#: the samples of a trip at most (80 MB an array): 2800 h at 1 s, beyond what a problem may hold
#: (workbench.solvers.optimize.MAX_STEPS: 2 million steps); "NEDC*1000000" is refused before the
#: arrays are built instead of filling the memory
MAX_TRIP_SAMPLES = 10_000_000
#: a join step of a trip may change the speed at most so fast (g with a tyre-road friction of 1,
#: dry asphalt's upper end): a part that starts at 100 km/h after one that ended at rest is not a
#: trace (the DP would brake such a step away in the friction brakes without a word)
MAX_JOIN_ACCELERATION_MPS2 = 9.81


def trip(cycles, name: str | None = None) -> DriveCycle:
    """The cycles one after the other on one time axis: a trip (a plug-in hybrid's question is how
    to spend its battery over a whole one).

    The join: each cycle's first sample follows the previous one's last sample by one step of the
    cycle that follows (its first interval; 1 s for the shipped cycles). The two end samples are
    not merged into one: the parts keep every sample and every step as they are (speed, grade,
    acceleration, gear), so a solver sees each part exactly as alone, and one step more between
    two parts. (Merged, the one sample would have to carry one grade for two roads, NEDC's 0 and
    NREL2VAIL's 10.4 % at its start, and change a part's last step; the standstill step between
    them costs nothing but the auxiliaries' energy, the machines may stand off.) Where the parts
    meet at rest (every shipped cycle starts and ends so, but NREL2VAIL, which ends at 2.4 km/h)
    that step is a standstill: the trip's distance is exactly the sum of the parts' distances, and
    its duration the sum of their durations plus one join step for each pair (WLTC_3b*4:
    4 x 1800 s + 3 s). A part that ends or starts moving is joined
    by the same one step, the speed linear between (as the trace is read everywhere), and the
    trip's distance is longer by that step's distance (0.5 x step x the two speeds; 0.34 m after
    NREL2VAIL); a join that would change the speed faster than MAX_JOIN_ACCELERATION_MPS2 (a part
    cut out of a cycle at speed) is refused.

    The parts are not resampled: a computation resamples the trip to its step as any cycle (every
    part's samples stay on that grid where their durations and steps are whole multiples of it,
    as for the shipped cycles at 0.5 s and 1 s). The trip is evenly sampled when all parts share a
    step.

    The road: the grade is each part's own (a flat cycle's 0). Where any part has an elevation,
    the trip has one, continued: each part starts at the height where the previous one ended, a
    part with an elevation column rising as its column does, one without as its grade integrated
    along its distance (sin(arctan(grade)) ds, as :func:`check_grade_agrees_with_elevation`
    integrates it; a flat cycle stays level); the first part with an elevation column keeps its
    own heights (the NEDC before NREL2VAIL is driven at NREL2VAIL's 1712.6 m start).

    Parameters
    ----------
    cycles : sequence of DriveCycle or str or pathlib.Path
        The cycles in order, at least one: DriveCycle objects, or names or files
        (:meth:`DriveCycle.load`).
    name : str, optional
        The trip's name; None: the parts' names joined by ``+``, a run of one cycle as
        ``<name>*<count>`` (``"WLTC_3b*4"``, ``"NEDC+NREL2VAIL"``).

    Returns
    -------
    DriveCycle
        The trip, with ``trip_parts`` (the parts' names and times, for :meth:`DriveCycle.where`)
        and phases named by position: ``"1:NEDC"`` for the whole first part (the phase
        ``"2:NEDC"`` of ``NEDC*2`` is the second NEDC) and ``"1:NEDC:EUDC"`` for the first part's
        own phases, on the trip's time axis. A gear column only where every part has one (the
        last sample's gear holds over the join step).

    Raises
    ------
    InputError
        No cycle, a sequence that is not one of cycles (a text: use :meth:`DriveCycle.load` with
        ``"NEDC*2"``), an element that is neither a cycle nor a cycle name or file, a name that
        is not a non-empty text, more than MAX_TRIP_SAMPLES samples, or a join faster than
        MAX_JOIN_ACCELERATION_MPS2 (naming the two parts and their speeds).
    """
    if isinstance(cycles, (str, bytes, Path, DriveCycle)) or not hasattr(cycles, "__iter__"):
        raise InputError("trip", "cycles", f"{str(cycles)[:60]!r} is not a sequence of cycles; a trip by name is "
                         "DriveCycle.load('NEDC*2') or DriveCycle.load('NEDC+UDDS')")
    parts = []
    for i, c in enumerate(cycles):
        if isinstance(c, (str, Path)):
            c = DriveCycle.load(c)
        elif not isinstance(c, DriveCycle):
            raise InputError("trip", f"cycles[{i}]", f"{type(c).__name__} {str(c)[:40]!r} is neither a DriveCycle nor a "
                             "cycle name or file")
        parts.append(c)
    if not parts:
        raise InputError("trip", "cycles", "a trip of zero cycles: give at least one cycle")
    if name is not None and (not isinstance(name, str) or not name.strip()):
        raise InputError("trip", "name", f"{name!r} is not a non-empty text")
    return _join(parts, name)


def _trip_name(parts) -> str:
    """'NEDC+WLTC_3b*2': the parts' names, a run of one name as <name>*<count>."""
    runs = []
    for c in parts:
        if runs and runs[-1][0] == c.name:
            runs[-1][1] += 1
        else:
            runs.append([c.name, 1])
    return "+".join(n if k == 1 else f"{n}*{k}" for n, k in runs)


def _join(parts: list[DriveCycle], name: str | None) -> DriveCycle:
    name = _trip_name(parts) if name is None else name
    samples = sum(len(c.time_s) for c in parts)
    if samples > MAX_TRIP_SAMPLES:
        raise InputError(name, "trip", f"{len(parts)} cycles make {samples:,} samples; at most {MAX_TRIP_SAMPLES:,}")
    times, heights, trip_parts, phases = [], [], [], {}
    start_s, height_m = float(parts[0].time_s[0]), 0.0  # the trip's time starts where its first part's does
    for i, c in enumerate(parts):
        if i:
            prev, step_s = parts[i - 1], float(c.time_s[1] - c.time_s[0])
            start_s = float(times[-1][-1]) + step_s
            jump = abs(float(c.speed_mps[0] - prev.speed_mps[-1])) / step_s
            if jump > MAX_JOIN_ACCELERATION_MPS2:
                raise InputError(name, f"the join of part {i} of {len(parts)} ({prev.name}) and part {i + 1} ({c.name})",
                                 f"the one ends at {prev.speed_mps[-1] * KMH_PER_MPS:.1f} km/h, the other starts at "
                                 f"{c.speed_mps[0] * KMH_PER_MPS:.1f} km/h: the join step of {step_s:g} s would change the "
                                 f"speed at {jump:.1f} m/s^2, more than tyres can ({MAX_JOIN_ACCELERATION_MPS2:g} m/s^2); "
                                 "the parts of a trip meet at rest (as the shipped cycles start and end) or at one speed")
            # the join step: speed and grade linear between the two end samples (0 m where both stand)
            join_m = 0.5 * step_s * (prev.speed_mps[-1] + c.speed_mps[0])
            height_m += float(np.sin(np.arctan(0.5 * (prev.grade_m_per_m[-1] + c.grade_m_per_m[0]))) * join_m)
        t = start_s + (c.time_s - c.time_s[0])
        times.append(t)
        end_s = float(t[-1])
        if c.elevation_m is not None:
            up = c.elevation_m - c.elevation_m[0]
        else:  # the grade integrated along the road as the models read it (a flat cycle stays level)
            up = c.height_m
        heights.append(height_m + up)
        height_m += float(up[-1])
        label = f"{i + 1}:{c.name}"
        trip_parts.append(TripPart(c.name, start_s, end_s, float(c.time_s[0])))
        phases[label] = (start_s, end_s)
        for phase, (a, b) in c.phases.items():
            phases[f"{label}:{phase}"] = (float(a - c.time_s[0] + start_s), float(b - c.time_s[0] + start_s))
    elevation = None
    first = next((i for i, c in enumerate(parts) if c.elevation_m is not None), None)
    if first is not None:  # the first part with an elevation column keeps its own heights
        elevation = np.concatenate(heights)
        elevation += parts[first].elevation_m[0] - heights[first][0]
    gear = np.concatenate([c.gear for c in parts]) if all(c.gear is not None for c in parts) else None
    out = DriveCycle(np.concatenate(times), np.concatenate([c.speed_mps for c in parts]),
                     np.concatenate([c.grade_m_per_m for c in parts]), name=name, gear=gear, phases=phases,
                     source="a trip; " + "; ".join(f"{n}: {src}" for n, src in {c.name: c.source for c in parts}.items() if src),
                     trip_parts=tuple(trip_parts))
    # each part's grade and elevation were checked (or derived) when it was made: not again (the
    # integrated grade of a long trip drifts from the continued elevation by the parts' own gaps)
    return out._with_elevation(elevation)


def cycle_files(name_or_path) -> list[Path]:
    """The files a cycle argument reads (for the command line's guard that an output never
    replaces an input): the file itself where it is one, a trip's parts that are files, else none.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        What :meth:`DriveCycle.load` takes.

    Returns
    -------
    list of pathlib.Path
        The existing files, resolved, in the order of the parts (no name twice).
    """
    if not isinstance(name_or_path, (str, Path)):
        return []
    if Path(name_or_path).is_file():
        return [Path(name_or_path).resolve()]
    if not isinstance(name_or_path, str):
        return []
    found = []
    for piece in name_or_path.split("+"):
        path = Path(piece.partition("*")[0].strip())
        if str(path) and path.is_file() and path.resolve() not in found:
            found.append(path.resolve())
    return found


def _trip_from_text(text: str) -> DriveCycle:
    """DriveCycle.load's trip syntax: 'NEDC+WLTC_3b*2' (see there)."""
    pieces = text.split("+")
    parts = []
    for i, raw in enumerate(pieces):
        where = f"part {i + 1} of {len(pieces)}"
        piece = raw.strip()
        if not piece:
            raise InputError(text, where, "is empty (a '+' with no cycle on one side): a trip is cycles joined by '+', "
                             "as 'NEDC+UDDS'")
        cycle_name, star, count_text = piece.partition("*")
        cycle_name = cycle_name.strip()
        count = 1
        if star:
            count_text = count_text.strip()
            if not count_text.isdigit() or not count_text.isascii():
                raise InputError(text, f"{where} '{piece}'", f"the count '{count_text}' after '*' is not a positive whole "
                                 "number (as 'WLTC_3b*4')")
            count = int(count_text)
            if count == 0:
                raise InputError(text, f"{where} '{piece}'", "a trip of zero cycles: the count after '*' must be at least 1")
        if not cycle_name:
            raise InputError(text, f"{where} '{piece}'", "no cycle name before '*' (as 'WLTC_3b*4')")
        if not Path(cycle_name).suffix and not Path(cycle_name).is_file() and cycle_name.lower() not in _available():
            raise InputError(text, f"{where} '{cycle_name}'", f"no such cycle (nor a cycle file); shipped cycles are "
                             f"{DriveCycle.names()}")
        try:
            cycle = DriveCycle.load(cycle_name)
        except InputError as e:  # the file's own error, and which part of the trip it is
            raise InputError(e.source, e.place, f"{e.reason} (part {i + 1} of the trip '{text}')") from None
        if count * len(cycle.time_s) > MAX_TRIP_SAMPLES:
            raise InputError(text, f"{where} '{piece}'", f"{count:,} times {len(cycle.time_s):,} samples; a trip holds at "
                             f"most {MAX_TRIP_SAMPLES:,}")
        parts += [cycle] * count
    return _join(parts, None)


def check_step_s(name: str, step_s) -> float:
    """A time step: a positive finite number of seconds (not a string, not a bool)."""
    import numbers

    if isinstance(step_s, bool) or not isinstance(step_s, numbers.Real) or not np.isfinite(float(step_s)):
        raise InputError(name, "step_s", f"{step_s!r} is not a finite number of seconds")
    if step_s <= 0:
        raise InputError(name, "step_s", f"step {step_s:g} s is not positive")
    return float(step_s)


def validate_trace(name: str, time_s, speed_mps, grade) -> None:
    for label, a in (("time_s", time_s), ("speed_mps", speed_mps), ("grade_m_per_m", grade)):
        a = np.asarray(a)
        if a.ndim != 1 or len(a) != len(time_s):
            raise InputError(name, label, "must be a 1-D array as long as time_s")
        bad = np.nonzero(~np.isfinite(a))[0]
        if bad.size:
            raise InputError(name, f"{label}[{bad[0]}]", "is NaN or infinite")
    if len(time_s) < 2:
        raise InputError(name, "time_s", "a cycle needs at least two samples")
    bad = np.nonzero(np.diff(time_s) <= 0)[0]
    if bad.size:
        i = bad[0]
        raise InputError(name, f"sample {i + 1} (t = {time_s[i + 1]:g} s)",
                         f"time does not increase (previous sample t = {time_s[i]:g} s)")
    bad = np.nonzero(np.asarray(speed_mps) < 0)[0]
    if bad.size:
        i = bad[0]
        raise InputError(name, f"sample {i} (t = {time_s[i]:g} s)", f"negative speed {speed_mps[i]:g} m/s")



#: when a cycle gives both grade and elevation, the grade integrated over the distance must meet
#: the elevation within the larger of these (the NREL2VAIL route: 4.0 m over a 1671 m range). The
#: share allows a trace whose distance is a few per cent off the road's (speedometers read 2-5 %
#: high, GPS and wheel distances differ by 1-3 %): the integrated grade then misses the elevation
#: by about that share of the climb (NREL2VAIL with its speed 2 % high: 30.6 m, 1.8 % of its range).
#: Columns of different roads miss by their whole range (a 500 m climb beside a grade of 0), a
#: grade in per cent by 100 times, an elevation in feet by 2.3 times the range.
ELEVATION_TOLERANCE_M = 5.0
ELEVATION_TOLERANCE_SHARE = 0.05
#: elevation may change this much while the vehicle stands (a barometric log's noise); more is refused
STANDSTILL_ELEVATION_TOLERANCE_M = 0.5
#: the steepest grade a road has (the steepest streets are about 0.35); a steeper derived grade is
#: an elevation in another unit or too noisy to differentiate
MAX_ROAD_GRADE = 0.45


def _distance_m(time_s, speed_mps) -> np.ndarray:
    t, v = np.asarray(time_s, float), np.asarray(speed_mps, float)
    return np.concatenate([[0.0], np.cumsum(np.diff(t) * 0.5 * (v[1:] + v[:-1]))])


def _elevation_over_distance(name, time_s, speed_mps, elevation_m):
    """The elevation as a function of the distance along the road: the distinct distances the
    trace reaches and the elevation there (the mean while the vehicle stands), and for every
    sample the index of its distance."""
    s = _distance_m(time_s, speed_mps)
    h = np.asarray(elevation_m, float)
    new_point = np.concatenate([[True], np.diff(s) > 0])
    index = np.cumsum(new_point) - 1
    n = int(index[-1]) + 1
    counts = np.bincount(index, minlength=n)
    h_mean = np.bincount(index, weights=h, minlength=n) / counts
    spread = np.zeros(n)
    np.maximum.at(spread, index, np.abs(h - h_mean[index]))
    bad = np.nonzero(spread > STANDSTILL_ELEVATION_TOLERANCE_M / 2)[0]
    if bad.size:
        k = np.nonzero(index == bad[0])[0]
        raise InputError(name, f"elevation_m, samples {k[0]}-{k[-1]} (t = {time_s[k[0]]:g}-{time_s[k[-1]]:g} s)",
                         f"the elevation changes by {np.ptp(h[k]):.3g} m while the vehicle stands: a road rises only as "
                         "the vehicle moves along it (smooth the elevation, or give grade_m_per_m)")
    return s[new_point], h_mean, index


def grade_from_elevation(name, time_s, speed_mps, elevation_m) -> np.ndarray:
    """The grade (rise over run, tan of the slope angle) at every sample from the elevation.

    The trace's distance s is measured along the road, so dh/ds = sin(alpha): at each distinct
    distance the derivative of the elevation over the distance (second-order differences on the
    uneven points, numpy.gradient), then grade = sin / sqrt(1 - sin^2). A sample where the vehicle
    stands takes the grade of the place it stands at.

    Raises
    ------
    InputError
        where the elevation rises while the vehicle stands, or gives a slope steeper than
        MAX_ROAD_GRADE (an elevation in feet over a distance in metres would not, but a noisy
        log differentiated over a few centimetres may).
    """
    s, h, index = _elevation_over_distance(name, time_s, speed_mps, elevation_m)
    if len(s) < 2:
        return np.zeros(len(time_s))  # never moves: the elevation is constant (checked above)
    sin = np.gradient(h, s, edge_order=1)
    grade = sin / np.sqrt(np.maximum(1.0 - sin * sin, 1e-300))
    steep = np.nonzero(~(np.abs(grade) <= MAX_ROAD_GRADE))[0]
    if steep.size:
        j = int(steep[0])
        k = int(np.nonzero(index == j)[0][0])
        # |sin| >= 1: the elevation changes by more than the road's length there (no grade at all)
        what = (f"a grade of {100 * grade[j]:.0f} %" if abs(sin[j]) < 1 else
                "no slope at all: the elevation changes by more than the distance along the road")
        raise InputError(name, f"elevation_m, sample {k} (t = {time_s[k]:g} s, {s[j]:.1f} m along the road)",
                         f"the elevation gives {what} ({sin[j]:.3g} m up per m along the road); no road is steeper than "
                         f"{100 * MAX_ROAD_GRADE:.0f} %: is the elevation in another unit, or too coarse or noisy to "
                         "differentiate (whole metres over the centimetres a launching vehicle covers)? Smooth it over "
                         "some tens of metres of road, or give grade_m_per_m")
    return grade[index]


def check_grade_agrees_with_elevation(name, time_s, speed_mps, grade, elevation_m) -> None:
    """Refuse a cycle whose grade column and elevation column contradict each other.

    The grade is integrated along the road as the models use it (the mean of the step's end
    grades, sin(arctan(grade)) times the distance of the step) and compared with the elevation
    from its first sample; the largest difference must be within ELEVATION_TOLERANCE_M or
    ELEVATION_TOLERANCE_SHARE of the elevation's range, whichever is larger."""
    s = _distance_m(time_s, speed_mps)
    h = np.asarray(elevation_m, float)
    g = np.asarray(grade, float)
    rise = np.sin(np.arctan(0.5 * (g[1:] + g[:-1]))) * np.diff(s)
    from_grade = h[0] + np.concatenate([[0.0], np.cumsum(rise)])
    gap = np.abs(from_grade - h)
    allowed = max(ELEVATION_TOLERANCE_M, ELEVATION_TOLERANCE_SHARE * float(np.ptp(h)))
    if gap.max() > allowed:
        k = int(np.argmax(gap > allowed))
        raise InputError(name, f"elevation_m, sample {k} (t = {time_s[k]:g} s, {s[k] / 1000:.3f} km along the road)",
                         f"the grade column gives an elevation of {from_grade[k]:.1f} m there, the elevation column "
                         f"{h[k]:.1f} m ({gap[k]:.1f} m apart, more than the {allowed:.1f} m allowed): the two columns "
                         "describe different roads; give one of them (the grade follows from the elevation)")
