"""Training data from optima (issue 24, item 1): for every step of every optimum, the causal
features (:mod:`workbench.learn.features`) and the DP's decisions and price of charge.

:func:`dataset` solves each cycle's optimum on the sweep engine
(:func:`workbench.studies.execution.run_tasks`: Dask workers where there are several cycles,
resumable, each optimum stored under a content key, the vehicle's, the cycle's and the
settings' numbers and the code's fingerprint, as the design sweeps are), and turns each into
rows. What a row holds:

* ``features``: the road of the step and the state the DP was in (its SoC, the slot and the
  gear of its step before), as a controller in the loop would see them;
* ``slot_class``: the DP's gear and engine flag (2 column + engine on, column G neutral);
* ``split``: the DP's motor torque as a split of its mode's window
  (:func:`~workbench.learn.features.split_of_torque`), so that the DP's decisions are actions
  that replay (:func:`replay_actions`);
* ``costate_g_per_soc``: the DP's price of charge at the step, where its decision shows it: in a
  step where the DP chose a torque inside a continuous window (hybrid, charging, recuperation),
  the optimum's torque makes CO2_t + lambda (SoC_t - SoC_t+1) stationary (Pontryagin's principle
  on the Hamiltonian of the step), so lambda = dCO2_t / dSoC_t+1 along the torque, a central
  difference of +-1 N m of the DP's own models. NaN in the steps where the torque is fixed or on
  a window's edge. Its median on the NEDC is 1121 g per unit of SoC, against 1072 of the optimum's
  marginal cost of the final SoC (:func:`~workbench.control.compare.soc_correction_factor`).

The split is strict: :class:`Split` names the training cycles and the held-out ones by their
numbers (fingerprints), a held-out cycle that is also a training cycle is refused, and the
synthetic cycles are drawn from a Markov chain fitted to the training cycles alone
(:class:`~workbench.learn.synthetic.MarkovCycles`). The split is saved with the model.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..control.simulator import Command, Simulator
from ..errors import InfeasibleError, InputError
from ..models.cycle import DriveCycle
from ..models.design import fingerprint
from ..models.powertrain import CONTINUOUS_MODES, ENGINE_FUELLED, Mode
from ..solvers.optimize import load_cycle, load_vehicle, optimize
from ..solvers.settings import Settings
from .features import FEATURE_VERSION, feature_names, road_table, route_profile, slot_class, split_of_torque, state_row

DATASET_FORMAT = 2  # 2: the training cycles and each row's origin (the optimum's path or a DAgger round) kept
#: the stored optimum's record (``optimum_task``): its own format, so that a new dataset file
#: format does not solve the stored optima again
RECORD_FORMAT = 1
COSTATE_DELTA_NM = 1.0   # the torque step of the co-state's central difference
#: the shipped cycles held out of training by default: never seen by a model, its evaluation
HELD_OUT = ("WLTC_3b", "Artemis_urban", "HWFET", "NREL2VAIL")
#: the shipped cycles trained on by default (with synthetic cycles from them)
#: (US06 is not among them: the shipped wagon cannot drive it, its pack's 100 A are too few at 117
#: km/h; nor WLTC 3a: 90 % of its seconds are WLTC 3b's, a held-out cycle, and the overlap check refuses it)
TRAINING = ("NEDC", "UDDS", "Artemis_road", "Artemis_motorway_130")
SHARED_STRETCH_S = 60.0  # a held-out cycle may share no stretch this long, moving, with a training cycle
SHARED_MOVING_S = 20.0   # ... of which this long accelerating or braking (two cruises at one speed are no leak)
#: the synthetic cycles' hills: the shipped training cycles are flat, and a network that never saw a
#: grade drives the Vail route's climbs into the SoC window's floor (every learned strategy and
#: A-ECMS left the window there); trained on hills of 3 % it drives the route (+1.7 % against the DP)
GRADE_SIGMA = 0.03
SOC_OFFSETS = (0.0, -0.03, 0.03)  # the initial SoCs, around the one to sustain, each cycle is solved from
SYNTHETIC_TRIES = 3      # draws per synthetic cycle asked for, at most: a draw the vehicle cannot drive is replaced


@dataclass(frozen=True)
class Split:
    """The cycles a model is trained on and those held out for its evaluation, by name and by
    their numbers (a cycle renamed is the same cycle; one with other numbers is another)."""

    training: tuple = ()      # ((name, fingerprint), ...)
    held_out: tuple = ()
    held_out_sources: tuple = ()  # what each held-out cycle was given as (a shipped name, a file), to load it again

    @classmethod
    def of(cls, training, held_out, sources=None) -> "Split":
        tr = tuple((c.name, fingerprint(c, with_name=False)) for c in training)
        ho = tuple((c.name, fingerprint(c, with_name=False)) for c in held_out)
        given = tuple(str(x) if isinstance(x, (str, Path)) else c.name for x, c in zip(sources or held_out, held_out))
        split = cls(tr, ho, given)
        split.check()
        return split

    def check(self, source: str = "dataset split") -> None:
        """Refuse a split that leaks: a held-out cycle that is also trained on."""
        train = {f: n for n, f in self.training}
        leaks = [(n, train[f]) for n, f in self.held_out if f in train]
        if leaks:
            said = ", ".join(f"'{a}' (trained on as '{b}')" if a != b else f"'{a}'" for a, b in leaks)
            raise InputError(source, "held-out cycles", f"{said} would be both trained on and held out: the evaluation "
                             "cycles are never used in training")

    @staticmethod
    def check_overlap(training, held_out, source: str = "dataset split") -> None:
        """Refuse a held-out cycle that shares a stretch of SHARED_STRETCH_S seconds or more (moving,
        SHARED_MOVING_S of it accelerating or braking) with a training cycle: a cycle made of
        another's phases (WLTC 3a and 3b share 90 % of their seconds) is not held out."""
        for h in held_out:
            for c in training:
                shared = shared_stretch_s(c, h)
                if shared >= SHARED_STRETCH_S:
                    raise InputError(source, f"held-out cycle '{h.name}'", f"shares {shared:.0f} s of its speed trace with "
                                     f"the training cycle '{c.name}' (at most {SHARED_STRETCH_S:g} s): a held-out cycle must "
                                     "not be in training, not even in part")

    def is_trained_on(self, cycle: DriveCycle) -> str | None:
        """The training cycle's name if ``cycle`` (by its numbers) was trained on, else None."""
        f = fingerprint(cycle, with_name=False)
        return next((n for n, g in self.training if g == f), None)

    def record(self) -> dict:
        return {"training": [list(p) for p in self.training], "held_out": [list(p) for p in self.held_out],
                "held_out_sources": list(self.held_out_sources)}

    @classmethod
    def from_record(cls, rec: dict) -> "Split":
        return cls(tuple(tuple(p) for p in rec["training"]), tuple(tuple(p) for p in rec["held_out"]),
                   tuple(rec.get("held_out_sources", ())))


def shared_stretch_s(a: DriveCycle, b: DriveCycle) -> float:
    """The longest stretch [s] over which two cycles, resampled at 1 s, drive the same speeds
    second by second (at any offset in time), counting only stretches that move throughout and
    accelerate or brake for SHARED_MOVING_S of them; 0 where there is none."""
    def at_1s(c):
        t = np.arange(0.0, float(c.time_s[-1]) + 1e-9, 1.0)
        return np.round(np.interp(t, c.time_s, c.speed_mps), 3)

    va, vb = at_1s(a), at_1s(b)
    best = 0.0
    for d in range(-len(vb) + 1, len(va)):
        x = va[max(d, 0):max(d, 0) + len(vb) - max(-d, 0)]
        y = vb[max(-d, 0):max(-d, 0) + len(x)]
        same = (x == y) & (x > 0.1)
        if same.sum() < SHARED_STRETCH_S:
            continue
        edges = np.flatnonzero(np.diff(np.concatenate([[0], same.astype(np.int8), [0]])))
        for i, j in zip(edges[::2], edges[1::2]):
            if j - i > best and np.count_nonzero(np.abs(np.diff(x[i:j])) > 1e-3) >= SHARED_MOVING_S:
                best = float(j - i)
    return best


@dataclass
class Dataset:
    """Rows of (features, targets) from optima; ``cycle`` names each row's cycle."""

    features: np.ndarray           # (N, F)
    slot_class: np.ndarray         # (N,) int
    split: np.ndarray              # (N,) in [-1, 1]; NaN where the DP's torque is fixed by its mode
    costate_g_per_soc: np.ndarray  # (N,) NaN where the decision does not show it
    cycle: np.ndarray              # (N,) str
    n_gears: int
    feature_names: list
    cycles: Split
    optima: dict = field(default_factory=dict)   # cycle name -> {co2_g_per_km, soc_final, steps, from_store}
    step_s: float = 0.5
    vehicle: object = None                       # the vehicle the optima are of
    settings: object = None                      # the DP's settings
    synthetic_dropped: dict = field(default_factory=dict)  # synthetic draws the vehicle could not drive -> why
    stats: dict = field(default_factory=dict)    # the sweep engine's figures (stored, computed, wall time)
    validation: list = field(default_factory=list)  # [(DriveCycle, optimum record)]: synthetic, not trained on
    training_cycles: list = field(default_factory=list)  # [DriveCycle]: the cycles the rows are of (DAgger drives them again)
    origin: np.ndarray | None = None  # (N,) int: 0 a step of an optimum's own path, k a state of DAgger's round k

    def __post_init__(self):
        if self.origin is None:
            self.origin = np.zeros(len(self.slot_class), np.int64)

    def __len__(self):
        return len(self.slot_class)

    def extended(self, rows: dict, round_: int) -> "Dataset":
        """The dataset with ``rows`` (``features``, ``slot_class``, ``split``, ``cycle``; no price of
        charge) added as DAgger's round ``round_``, checked."""
        n = len(rows["slot_class"])
        ds = dataclasses.replace(
            self, features=np.concatenate([self.features, rows["features"]]),
            slot_class=np.concatenate([self.slot_class, rows["slot_class"]]).astype(np.int64),
            split=np.concatenate([self.split, rows["split"]]),
            costate_g_per_soc=np.concatenate([self.costate_g_per_soc, np.full(n, np.nan)]),
            cycle=np.concatenate([self.cycle, np.asarray(rows["cycle"], dtype=object)]),
            origin=np.concatenate([self.origin, np.full(n, int(round_), np.int64)]))
        ds.check()
        return ds

    def check(self, source: str = "dataset") -> None:
        """Refuse an empty dataset, NaN features and a leaking split."""
        if len(self) == 0:
            raise InputError(source, "rows", "the dataset is empty: no optimum gave a step to learn from")
        bad = ~np.isfinite(self.features)
        if bad.any():
            r, c = map(int, np.argwhere(bad)[0])
            raise InputError(source, f"row {r} (cycle '{self.cycle[r]}'), feature '{self.feature_names[c]}'",
                             f"{self.features[r, c]!r} is not a finite number")
        if self.features.shape[1] != len(self.feature_names):
            raise InputError(source, "features", f"{self.features.shape[1]} columns for {len(self.feature_names)} names")
        if len(self.origin) != len(self):
            raise InputError(source, "origin", f"{len(self.origin)} origins for {len(self)} rows")
        self.cycles.check(source)
        trained = {n for n, _ in self.cycles.training}
        stray = sorted(set(self.cycle) - trained)
        if stray:
            raise InputError(source, "rows", f"rows of {stray}, which the split does not list as training cycles")


    def save(self, path) -> Path:
        """Write the dataset to ``path`` (``.npz``: the rows, and a JSON header with the format, the
        feature names, the vehicle's fingerprint, the settings and the split), atomically; an
        existing file is refused."""
        from ..studies.design import settings_record
        from .npz import save_npz

        header = {"format": DATASET_FORMAT, "feature_version": FEATURE_VERSION, "feature_names": self.feature_names,
                  "n_gears": self.n_gears, "step_s": self.step_s, "split": self.cycles.record(), "optima": self.optima,
                  "vehicle": self.vehicle.name, "vehicle_fingerprint": fingerprint(self.vehicle, with_name=False),
                  "settings": settings_record(self.settings),
                  "validation": [{"name": c.name, "co2_g": r["co2_g"], "soc_final": r["soc_final"],
                                  "distance_m": r["distance_m"]} for c, r in self.validation],
                  "training_cycles": [c.name for c in self.training_cycles]}
        cycles = {f"validation_{k}": np.stack([c.time_s, c.speed_mps, c.grade_m_per_m]) for k, (c, _) in enumerate(self.validation)}
        cycles.update({f"training_{k}": np.stack([c.time_s, c.speed_mps, c.grade_m_per_m])
                       for k, c in enumerate(self.training_cycles)})
        save_npz(path, "dataset", header, dict(features=self.features, slot_class=self.slot_class, split=self.split,
                                               costate_g_per_soc=self.costate_g_per_soc, cycle=self.cycle.astype(str),
                                               origin=self.origin, **cycles),
                 compressed=True)
        return path


def load_dataset(path, vehicle=None) -> Dataset:
    """A dataset from its file (:meth:`Dataset.save`), for ``vehicle`` (default the shipped
    wagon): refused where the file is not a dataset of this format and feature version, or was
    made for another vehicle."""
    from .npz import read_npz

    path = Path(path)

    def read(header, z):
        if header.get("format") != DATASET_FORMAT:
            return header, None, None, None
        arrays = {k: z[k] for k in ("features", "slot_class", "split", "costate_g_per_soc", "cycle", "origin")}
        checks = [(DriveCycle(*z[f"validation_{k}"], name=v["name"]), v) for k, v in enumerate(header.get("validation", []))]
        trained = [DriveCycle(*z[f"training_{k}"], name=name) for k, name in enumerate(header.get("training_cycles", []))]
        return header, arrays, checks, trained

    header, arrays, checks, trained = read_npz(path, "dataset", read)
    if header.get("format") != DATASET_FORMAT or header.get("feature_version") != FEATURE_VERSION:
        raise InputError(path, "header", f"dataset format {header.get('format')!r}, feature version "
                         f"{header.get('feature_version')!r}; this workbench makes format {DATASET_FORMAT}, features "
                         f"{FEATURE_VERSION}: make the dataset again")
    vehicle = load_vehicle(vehicle)
    if fingerprint(vehicle, with_name=False) != header["vehicle_fingerprint"]:
        raise InputError(path, "vehicle", f"the dataset was made for '{header['vehicle']}', not for '{vehicle.name}' "
                         "(their numbers differ): give the vehicle it was made for")
    fields = {f.name for f in dataclasses.fields(Settings)}
    settings = Settings(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in header["settings"].items() if k in fields})
    ds = Dataset(features=arrays["features"], slot_class=arrays["slot_class"], split=arrays["split"],
                 costate_g_per_soc=arrays["costate_g_per_soc"], cycle=arrays["cycle"].astype(object),
                 n_gears=int(header["n_gears"]), feature_names=header["feature_names"],
                 cycles=Split.from_record(header["split"]), optima=header["optima"], step_s=float(header["step_s"]),
                 vehicle=vehicle, settings=settings, validation=checks, training_cycles=trained,
                 origin=arrays["origin"].astype(np.int64))
    ds.check(str(path))
    return ds


def decisions_of(result) -> list[Command]:
    """The DP's decisions as commands (gear, motor torque, engine flag and mode of every step)."""
    return [Command(int(g), float(te), bool(on), Mode(int(m)))
            for g, te, on, m in zip(result.gear, result.motor_torque_nm, result.engine_on, result.mode)]


def implied_costate(sim: Simulator, t: int, cmd: Command, soc: float, previous_slot: int) -> float:
    """The price of charge [g per unit of SoC] a decision in a continuous window shows (see the
    module's docstring); NaN where its torque is fixed or the +-1 N m step leaves the window."""
    if cmd.mode is None or not CONTINUOUS_MODES[int(cmd.mode)]:
        return float("nan")
    d = COSTATE_DELTA_NM
    try:
        up = sim.evaluate(t, dataclasses.replace(cmd, motor_torque_nm=cmd.motor_torque_nm + d), soc, previous_slot=previous_slot)
        down = sim.evaluate(t, dataclasses.replace(cmd, motor_torque_nm=cmd.motor_torque_nm - d), soc, previous_slot=previous_slot)
    except InfeasibleError:
        return float("nan")
    dsoc = up["soc_next"] - down["soc_next"]
    return float((up["co2_g"] - down["co2_g"]) / dsoc) if dsoc != 0 else float("nan")


def optimum_task(payload) -> dict:
    """One cycle's optimum and what a dataset keeps of it, run on a worker: the DP's decisions,
    its SoC, the implied co-state of every step; a cycle the vehicle cannot drive says why."""
    vehicle, cycle, settings = payload
    try:
        r = optimize(vehicle, cycle, settings, with_reference=False)
    except InfeasibleError as e:
        return {"status": "infeasible", "reason": str(e)}
    sim = Simulator(vehicle, cycle, settings)
    cmds = decisions_of(r)
    slot = sim.transitions.initial_slot
    slots, costate = [], []
    for t, cmd in enumerate(cmds):
        costate.append(implied_costate(sim, t, cmd, float(r.soc[t]), slot))
        slot = sim.slot(t, cmd)
        slots.append(slot)
    return {"status": "ok", "reason": None, "gear": r.gear.tolist(), "mode": np.asarray(r.mode).tolist(),
            "motor_torque_nm": r.motor_torque_nm.tolist(), "engine_on": np.asarray(r.engine_on, int).tolist(),
            "soc": r.soc.tolist(), "slot": slots, "costate_g_per_soc": [None if not np.isfinite(x) else x for x in costate],
            "co2_g_per_km": float(r.co2_g_per_km), "co2_g": float(r.co2_g), "soc_final": float(r.soc[-1]),
            "distance_m": float(r.distance_m)}


def task_key(vehicle, cycle, settings) -> str:
    from ..studies.design import task_key as sweep_key

    return hashlib.sha256(f"learn-optimum-{RECORD_FORMAT}|{sweep_key(vehicle, cycle, settings)}".encode()).hexdigest()


def rows_of(vehicle, cycle: DriveCycle, settings: Settings, record: dict, soc_target: float | None = None) -> dict:
    """A cycle's rows from its stored optimum (the features are made again from the cycle: they
    are cheap); ``soc_target`` the SoC to sustain of the state features (default the initial SoC)."""
    sim = Simulator(vehicle, cycle, settings)
    G = vehicle.n_gears
    gear = np.asarray(record["gear"], int)
    mode = np.asarray(record["mode"], int)
    te = np.asarray(record["motor_torque_nm"], float)
    soc = np.asarray(record["soc"], float)
    slot = np.asarray(record["slot"], int)
    n = sim.req.n_steps
    prev_slot = np.concatenate([[sim.transitions.initial_slot], slot[:-1]])
    prev_gear = np.concatenate([[0], gear[:-1]])
    x = np.hstack([road_table(sim.req, sim.driveable, vehicle, route_profile(cycle)),
                   state_row(soc[:n], sim.settings.initial_soc if soc_target is None else soc_target, prev_slot,
                             prev_gear, G)])
    win = sim.windows
    col = np.where(gear == 0, win.neutral, gear - 1)
    split = np.array([split_of_torque(win, t, col[t], mode[t], te[t]) if CONTINUOUS_MODES[mode[t]] else np.nan
                      for t in range(n)])
    classes = np.array([slot_class(gear[t], ENGINE_FUELLED[mode[t]], G) for t in range(n)])
    costate = np.array([np.nan if v is None else v for v in record["costate_g_per_soc"]], float)
    return {"features": x, "slot_class": classes, "split": split, "costate": costate}


def dataset(vehicle=None, cycles=TRAINING, held_out=HELD_OUT, settings: Settings | None = None, synthetic: int = 8,
            synthetic_duration_s: float = 1800.0, seed: int = 0, soc_offsets=SOC_OFFSETS, validation: int = 2,
            grade_sigma: float = GRADE_SIGMA,
            store: str | Path | None = None, scheduler=None, workers: int | None = None, progress: bool = True) -> Dataset:
    """Rows from the optima of ``cycles`` and of ``synthetic`` cycles drawn from them.

    Parameters
    ----------
    vehicle : Vehicle or str, optional
        The hybrid (default: the shipped wagon).
    cycles : sequence of str or DriveCycle
        The training cycles (shipped names, files or DriveCycles).
    held_out : sequence of str or DriveCycle
        The evaluation cycles: refused if one of them is among ``cycles`` (by its numbers), and
        recorded in the split. They are never solved here.
    settings : Settings, optional
        The DP's settings (default: the workbench's; the error estimate is not needed for rows).
    synthetic : int
        How many synthetic cycles of ``synthetic_duration_s`` to draw (seeds ``seed``,
        ``seed + 1``, ...) from a Markov chain fitted to ``cycles``.
    grade_sigma : float
        The synthetic cycles' hills (:meth:`MarkovCycles.sample`): 0 flat roads, as the shipped
        training cycles; the default 0.03 a road whose grade varies by about 3 % (:data:`GRADE_SIGMA`).
    validation : int
        Synthetic cycles drawn after the training ones and solved, but not trained on: the
        training chooses its strategy's settings on them (:func:`workbench.learn.model.train`), so
        that the held-out cycles are only ever looked at by the evaluation.
    soc_offsets : sequence of float
        Each training cycle is also solved from the SoC to sustain plus each offset, back to it
        (``final_soc`` the SoC to sustain, at least): states off the nominal path and how the DP
        returns from them (0 alone: the nominal optima only).
    store : path, optional
        A folder to keep each optimum in (``<key>.json``): a second call, or one after an
        interruption, solves only what is missing.
    scheduler, workers
        As :func:`workbench.studies.execution.run_tasks` (Dask where there are several optima).

    Raises
    ------
    InputError
        A held-out cycle among the training ones, no training cycle, an empty dataset, NaN features.
    """
    from ..studies.execution import ResultStore, run_tasks
    from .synthetic import MarkovCycles

    vehicle = load_vehicle(vehicle)
    settings = dataclasses.replace(settings or Settings(), error_estimate=False)
    real = [load_cycle(c) for c in ([cycles] if isinstance(cycles, (str, DriveCycle)) else cycles)]
    held_given = [held_out] if isinstance(held_out, (str, DriveCycle)) else list(held_out)
    out = [load_cycle(c) for c in held_given]
    if not real:
        raise InputError("dataset", "cycles", "no training cycle")
    Split.of(real, out)  # refuse a leak before anything is solved: the same cycle, or a shared stretch
    Split.check_overlap(real, out)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError("dataset", "seed", f"{seed!r} is not a seed (a whole number >= 0)")
    for name, count in (("synthetic", synthetic), ("validation", validation)):
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            raise InputError("dataset", name, f"{count!r} is not a count of synthetic cycles (0 or more)")
    chain = MarkovCycles(real) if synthetic or validation else None
    store_ = ResultStore(store) if store is not None else None
    stats: dict = {}

    def solve(cycles_, settings_=settings):
        tasks = [(task_key(vehicle, c, settings_), (vehicle, c, settings_)) for c in cycles_]
        got = run_tasks(optimum_task, tasks, store=store_, scheduler=scheduler, workers=workers,
                        desc="optima for the dataset", keep=lambda r: r.get("status") in ("ok", "infeasible"),
                        progress=progress, stats=stats)
        return {c.name: got[key] for (key, _), c in zip(tasks, cycles_)}

    def draw(k):
        c = chain.sample(synthetic_duration_s, seed=seed + k, step_s=1.0, grade_sigma=grade_sigma)
        return dataclasses.replace(c, name=f"synthetic-{seed + k}")

    made = [draw(k) for k in range(synthetic)]
    records = solve(real + made)
    # a draw the vehicle cannot drive (a hard acceleration at speed beyond the pack's power) is
    # replaced by the next seed's, up to SYNTHETIC_TRIES draws per cycle asked for
    drawn = synthetic
    while synthetic and sum(records[c.name].get("status") == "ok" for c in made) < synthetic and drawn < SYNTHETIC_TRIES * synthetic:
        missing = synthetic - sum(records[c.name].get("status") == "ok" for c in made)
        more = [draw(k) for k in range(drawn, drawn + missing)]
        drawn += missing
        records.update(solve(more))
        made += more
    checks = []
    for k in range(drawn, drawn + SYNTHETIC_TRIES * validation):  # the validation cycles: the next seeds' draws
        if len(checks) == validation:
            break
        c = draw(k)
        rec = solve([c])[c.name]
        if rec.get("status") == "ok":
            checks.append((dataclasses.replace(c, name=f"validation-{seed + k}"), rec))
    dropped = {c.name: records[c.name]["reason"] for c in made if records[c.name].get("status") != "ok"}
    made = [c for c in made if records[c.name].get("status") == "ok"]
    training = real + made
    split = Split.of(training, out, held_given)
    # the optima from other initial SoCs back to the one to sustain: states off the nominal path,
    # where the DP shows how it returns (a policy's SoC drifts; without them the network never saw it)
    target = settings.initial_soc
    runs = [(0.0, settings, records)]
    for d in soc_offsets:
        if d == 0.0:
            continue
        start = target + d
        if not settings.soc_min < start < settings.soc_max:
            raise InputError("dataset", "soc_offsets", f"{d:+g} starts at SoC {start:g}, outside the window "
                             f"({settings.soc_min:g}, {settings.soc_max:g})")
        off = dataclasses.replace(settings, soc_initial=start, final_soc=target)
        runs.append((d, off, solve(training, off)))
    parts, optima = [], {}
    for d, settings_, recs in runs:
        for c in training:
            rec = recs[c.name]
            label = c.name if d == 0.0 else f"{c.name} from SoC {target + d:.3f}"
            if rec.get("status") != "ok":
                optima[label] = {"status": rec.get("status"), "reason": rec.get("reason")}
                continue
            rows = rows_of(vehicle, c, settings_, rec, soc_target=target)
            rows["cycle"] = np.full(len(rows["slot_class"]), c.name, dtype=object)
            parts.append(rows)
            optima[label] = {"status": "ok", "co2_g_per_km": rec["co2_g_per_km"], "soc_final": rec["soc_final"],
                             "steps": len(rows["slot_class"]), "from_store": bool(rec.get("from_store"))}
    cat = (lambda k: np.concatenate([p[k] for p in parts])) if parts else (lambda k: np.empty((0, len(feature_names(vehicle.n_gears))))
                                                                               if k == "features" else np.empty(0))
    ds = Dataset(features=cat("features"), slot_class=cat("slot_class").astype(np.int64), split=cat("split"),
                 costate_g_per_soc=cat("costate"), cycle=cat("cycle"), n_gears=vehicle.n_gears,
                 feature_names=feature_names(vehicle.n_gears), cycles=split, optima=optima, step_s=settings.step_s,
                 vehicle=vehicle, settings=settings, synthetic_dropped=dropped, stats=stats, validation=checks,
                 training_cycles=training)
    ds.check()
    return ds


def replay_actions(vehicle, cycle, settings: Settings | None = None):
    """The DP optimum's decisions as actions (gear, engine flag, split) replayed through
    :func:`~workbench.learn.features.command_of_action` and the simulator: (optimum, replayed
    result, requests the mapping could not make). The check that actions can say what the DP does."""
    from ..control.strategies import Recorded
    from .features import command_of_action

    vehicle, cycle = load_vehicle(vehicle), load_cycle(cycle)
    settings = settings or Settings()
    r = optimize(vehicle, cycle, dataclasses.replace(settings, error_estimate=False), with_reference=False)
    sim = Simulator(vehicle, cycle, settings)
    win = sim.windows
    gears, torques, ons, modes, missed = [], [], [], [], 0
    for t, cmd in enumerate(decisions_of(r)):
        c = win.neutral if cmd.gear == 0 else cmd.gear - 1
        u = split_of_torque(win, t, c, int(cmd.mode), cmd.motor_torque_nm)
        got = command_of_action(win, t, cmd.gear, bool(ENGINE_FUELLED[int(cmd.mode)]), u)
        if got is None:
            missed += 1
            got = cmd
        gears.append(got.gear), torques.append(got.motor_torque_nm), ons.append(got.engine_on), modes.append(int(got.mode))
    replayed = sim.run(Recorded(gears, torques, ons, name="the DP's actions", mode=modes), with_reference=False)
    return r, replayed, missed
