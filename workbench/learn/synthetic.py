"""Synthetic drive cycles for training (issue 24, item 1): a Markov chain over speed and
acceleration fitted to real cycles, sampled with a seed.

The sources are resampled at 1 s. A state is (speed bin, the acceleration bin of the second before); the
next second's acceleration is drawn from those the sources made from that state (the values
themselves: standing and cruising keep an acceleration of 0 exactly; drawn uniformly within bins
from 0 up, a sample stood still 0.7 % of the time against its sources' 18 %, and with bins'
centres it drove a third too fast). A sample starts at rest, draws each second's acceleration,
integrates the speed (never below 0, never above the sources' top speed), and after
``duration_s`` brakes to a stop at the sources' median deceleration. A state the sources never
visited takes the accelerations of the nearest visited speed bin with the same acceleration bin,
else of the nearest visited state. The road is flat.

The chain reproduces what it is fitted on statistically, not any one cycle: fitted to the NEDC,
the UDDS and WLTC 3b (mean speed 10.6 m/s, standing 18 % of the time, mean |acceleration| 0.34
m/s^2), samples of 20 000 s drive at 11.6-13.5 m/s, stand 15-16 % and accelerate 0.31-0.33 on
average (seeds 1-3; tests/test_learn_synthetic.py).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..models.cycle import DriveCycle

SPEED_BIN_MPS = 2.0     # the chain's speed bins (a stop is bin 0: below 0.1 m/s)
ACCEL_BIN_MPS2 = 0.25   # its acceleration bins
STOP_MPS = 0.1
GRADE_SEGMENT_M = (300.0, 3000.0)  # a synthetic road's grade changes linearly between points this far apart
GRADE_LIMIT = 0.08                 # ... and stays within +-8 %


def _at_one_second(cycle: DriveCycle) -> np.ndarray:
    t = np.arange(0.0, float(cycle.time_s[-1]) + 1e-9, 1.0)
    return np.interp(t, cycle.time_s, cycle.speed_mps)


class MarkovCycles:
    """A Markov chain over (speed, acceleration) fitted to ``sources`` (DriveCycles or names).

    Parameters
    ----------
    sources : sequence of DriveCycle or str
        The cycles the chain is fitted on (at least one that moves).

    Raises
    ------
    InputError
        No source, or sources that never move.
    """

    def __init__(self, sources):
        cycles = [s if isinstance(s, DriveCycle) else DriveCycle.load(s) for s in sources]
        if not cycles:
            raise InputError("MarkovCycles", "sources", "no cycle to fit the chain on")
        self.source_names = [c.name for c in cycles]
        speeds = [_at_one_second(c) for c in cycles]
        v = np.concatenate([s[:-1] for s in speeds])
        a = np.concatenate([np.diff(s) for s in speeds])
        if not np.any(v > STOP_MPS):
            raise InputError("MarkovCycles", "sources", f"{self.source_names} never move: nothing to fit")
        self.top_speed_mps = float(max(s.max() for s in speeds))
        self.max_accel_mps2, self.max_decel_mps2 = float(a.max()), float(-a.min())
        braking = -a[(a < -0.1) & (v > STOP_MPS)]
        self.stop_decel_mps2 = float(np.median(braking)) if braking.size else 1.0
        self.n_v = int(np.ceil(self.top_speed_mps / SPEED_BIN_MPS)) + 2
        self.a_lo = int(np.rint(a.min() / ACCEL_BIN_MPS2))
        self.n_a = int(np.rint(a.max() / ACCEL_BIN_MPS2)) - self.a_lo + 1
        observed = {}  # (speed bin, acceleration bin of the second before) -> the accelerations that followed
        for sp in speeds:
            acc = np.diff(sp)
            vb, ab = self._v_bin(sp[:-1]), self._a_bin(acc)
            for k in range(1, acc.size):
                observed.setdefault((int(vb[k]), int(ab[k - 1])), []).append(float(acc[k]))
        self.observed = {key: np.asarray(val) for key, val in observed.items()}
        self._states = np.array(sorted(self.observed), dtype=np.int64)
        self.stats = {"mean_speed_mps": float(np.mean(np.concatenate(speeds))),
                      "stop_share": float(np.mean(np.concatenate(speeds) <= STOP_MPS)),
                      "mean_abs_accel_mps2": float(np.mean(np.abs(a)))}

    def _v_bin(self, v):
        v = np.asarray(v, float)
        return np.where(v <= STOP_MPS, 0, np.minimum(1 + (v // SPEED_BIN_MPS).astype(np.int64), self.n_v - 1))

    def _a_bin(self, a):
        return np.clip(np.rint(np.asarray(a, float) / ACCEL_BIN_MPS2).astype(np.int64) - self.a_lo, 0, self.n_a - 1)

    def _following(self, vb: int, ab: int) -> np.ndarray:
        """The accelerations the sources followed state (vb, ab) with; for a state they never
        visited, those of the nearest visited speed bin with the same acceleration bin, else of the
        nearest visited state."""
        got = self.observed.get((vb, ab))
        if got is not None:
            return got
        same = self._states[self._states[:, 1] == ab]
        if same.size:
            near = same[np.argmin(np.abs(same[:, 0] - vb))]
        else:
            near = self._states[np.argmin(np.abs(self._states[:, 0] - vb) + np.abs(self._states[:, 1] - ab))]
        return self.observed[(int(near[0]), int(near[1]))]

    def sample(self, duration_s: float, seed: int, step_s: float = 1.0, grade_sigma: float = 0.0) -> DriveCycle:
        """A synthetic cycle of about ``duration_s`` (plus the stop at its end), drawn with ``seed``.

        Parameters
        ----------
        duration_s : float
            How long the chain drives before the final stop [s], > 0.
        seed : int
            The random generator's seed: the same seed, the same cycle.
        step_s : float
            The cycle's sample time [s] (the chain runs at 1 s; finer steps interpolate).
        grade_sigma : float
            0: a flat road. Else a road of hills: the grade [m/m] changes linearly with the
            distance between points GRADE_SEGMENT_M apart (uniform in that range), each drawn
            from a normal law of this spread, kept within +-GRADE_LIMIT (the speeds are the
            chain's: a hill does not slow it). Drawn from its own generator, seeded by ``seed``.

        Returns
        -------
        DriveCycle
            Named ``synthetic[seed]`` with the sources in its ``source``.
        """
        if isinstance(duration_s, bool) or not isinstance(duration_s, (int, float)) or not (0 < duration_s < 1e6):
            raise InputError("MarkovCycles", "duration_s", f"{duration_s!r} is not a duration in (0, 1e6) s")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise InputError("MarkovCycles", "seed", f"{seed!r} is not a whole number")
        if isinstance(step_s, bool) or not isinstance(step_s, (int, float)) or not (0 < step_s <= 1.0):
            raise InputError("MarkovCycles", "step_s", f"{step_s!r} is not a sample time in (0, 1] s (the chain runs at 1 s)")
        rng = np.random.default_rng(int(seed))
        v, ab = [0.0], int(self._a_bin(0.0))
        for _ in range(int(round(duration_s))):
            following = self._following(int(self._v_bin(v[-1])), ab)
            a = float(following[rng.integers(following.size)])  # one the sources made from this state
            ab = int(self._a_bin(a))
            v_next = min(max(v[-1] + a, 0.0), self.top_speed_mps)
            if v_next <= STOP_MPS:
                v_next = 0.0
            v.append(v_next)
        while v[-1] > 0.0:  # the final stop
            v.append(max(v[-1] - self.stop_decel_mps2, 0.0))
        v.append(0.0)
        speed = np.asarray(v)
        t = np.arange(speed.size, dtype=float)
        if step_s != 1.0:
            t_new = np.arange(0.0, t[-1] + 1e-9, float(step_s))
            speed, t = np.interp(t_new, t, speed), t_new
        grade = np.zeros_like(speed)
        if grade_sigma:
            if isinstance(grade_sigma, bool) or not isinstance(grade_sigma, (int, float)) or not 0 < grade_sigma <= 0.1:
                raise InputError("MarkovCycles", "grade_sigma", f"{grade_sigma!r} is not a grade spread in (0, 0.1]")
            hills = np.random.default_rng([int(seed), 1])
            distance = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))])
            points = [0.0]
            while points[-1] < distance[-1]:
                points.append(points[-1] + hills.uniform(*GRADE_SEGMENT_M))
            values = np.clip(hills.normal(0.0, grade_sigma, len(points)), -GRADE_LIMIT, GRADE_LIMIT)
            values[0] = 0.0
            grade = np.interp(distance, points, values)
        return DriveCycle(time_s=t, speed_mps=speed, grade_m_per_m=grade, name=f"synthetic[{int(seed)}]",
                          source=f"Markov chain over speed and acceleration fitted to {', '.join(self.source_names)} "
                                 f"(workbench.learn.synthetic), seed {int(seed)}"
                                 + (f", hills of grade spread {grade_sigma:g}" if grade_sigma else ""))
