"""The kernels' compilation: what they compute does not depend on how they are compiled."""

import numpy as np
import pytest
from numba import njit

from workbench.solvers import kernels


@njit
def _numba_interp(x, xp, fp):
    return np.interp(x, xp, fp)


def test_the_kernels_interpolation_gives_np_interp_bit_for_bit():
    """kernels._interp replaces np.interp in the kernels (a tenth of its compile time): the same
    numbers to the last bit, at nodes, between them, outside, on repeated nodes, with infinite
    values and NaN, against numba's np.interp and numpy's."""
    rng = np.random.default_rng(7)
    cases = []
    for n in (1, 2, 3, 5, 12, 40):
        xp = np.sort(rng.uniform(0.0, 1.0, n))
        fp = rng.normal(0.0, 100.0, n)
        cases.append((xp, fp))
    xp = np.array([0.0, 0.1, 0.1, 0.2, 0.2, 0.2, 0.5, 0.9, 1.0])  # repeated nodes (a step in a table)
    cases.append((xp, np.arange(len(xp), dtype=float) ** 2))
    cases.append((np.linspace(0, 1, 6), np.array([1.0, np.inf, 3.0, -np.inf, 5.0, 5.0])))
    cases.append((np.linspace(0, 1, 6), np.array([np.inf, np.inf, 3.0, 3.0, np.nan, 1.0])))
    checked = 0
    for xp, fp in cases:
        queries = np.concatenate([xp, rng.uniform(-0.2, 1.2, 200), [np.nan, -np.inf, np.inf, xp[0] - 1e-17,
                                                                    xp[-1] + 1e-17, np.nextafter(xp[-1], -1)]])
        for x in queries:
            ours = kernels._interp(float(x), xp, fp)
            for reference in (_numba_interp(float(x), xp, fp), float(np.interp(x, xp, fp))):
                assert np.array_equal(ours, reference, equal_nan=True), (x, xp, fp, ours, reference)
            checked += 1
    assert checked > 1500
