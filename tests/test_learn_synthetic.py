"""Synthetic training cycles from a Markov chain fitted to real ones (issue 24, item 1)."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.errors import InputError
from workbench.learn.synthetic import ACCEL_BIN_MPS2, STOP_MPS, MarkovCycles
from workbench.models.cycle import DriveCycle
from workbench.solvers.optimize import optimize

SOURCES = ("NEDC", "UDDS", "WLTC_3b")


@pytest.fixture(scope="module")
def chain():
    return MarkovCycles(SOURCES)


def test_the_same_seed_gives_the_same_cycle_and_another_another(chain):
    a, b, c = chain.sample(900, seed=7), chain.sample(900, seed=7), chain.sample(900, seed=8)
    assert np.array_equal(a.speed_mps, b.speed_mps) and a.name == "synthetic[7]"
    assert not np.array_equal(a.speed_mps[:900], c.speed_mps[:900])


def test_a_sample_starts_and_ends_at_rest_within_the_sources_limits(chain):
    for seed in range(5):
        cyc = chain.sample(1200, seed=seed)
        v = cyc.speed_mps
        assert v[0] == 0.0 and v[-1] == 0.0 and np.all(v >= 0.0)
        assert v.max() <= chain.top_speed_mps + 1e-9
        a = np.diff(v)
        assert a.max() <= chain.max_accel_mps2 + ACCEL_BIN_MPS2 / 2 + 1e-9
        assert -a.min() <= max(chain.max_decel_mps2, chain.stop_decel_mps2) + ACCEL_BIN_MPS2 / 2 + 1e-9
        assert len(v) >= 1200 and "NEDC" in cyc.source


def test_the_chain_reproduces_its_sources_statistics(chain):
    """Over a long sample the mean speed, the share of standstill and the mean |acceleration| come
    within a third of the sources' (a chain of first order over 2 m/s x 0.25 m/s^2 bins)."""
    cyc = chain.sample(20000, seed=1)
    v = cyc.speed_mps
    stats = {"mean_speed_mps": v.mean(), "stop_share": np.mean(v <= STOP_MPS), "mean_abs_accel_mps2": np.mean(np.abs(np.diff(v)))}
    for key, value in stats.items():
        assert value == pytest.approx(chain.stats[key], rel=0.33), (key, value, chain.stats[key])


def test_the_default_hybrid_drives_a_sample_and_the_dp_solves_it(chain):
    r = optimize(None, chain.sample(400, seed=3), with_reference=False, error_estimate=False)
    assert 40 < r.co2_g_per_km < 300 and abs(r.soc[-1] - r.soc[0]) < 1e-3


def test_bad_input_is_refused(chain):
    with pytest.raises(InputError, match="sources"):
        MarkovCycles([])
    still = DriveCycle(time_s=np.arange(10.0), speed_mps=np.zeros(10), name="still")
    with pytest.raises(InputError, match="never move"):
        MarkovCycles([still])
    for bad in (0, -5, float("nan"), "600", True):
        with pytest.raises(InputError, match="duration_s"):
            chain.sample(bad, seed=1)
    with pytest.raises(InputError, match="seed"):
        chain.sample(600, seed=1.5)
    for bad in (0, -0.5, 2.0, float("nan")):
        with pytest.raises(InputError, match="step_s"):
            chain.sample(600, seed=1, step_s=bad)
    assert chain.sample(60, seed=1, step_s=0.5).time_s[1] == 0.5


def test_hills_are_seeded_bounded_and_leave_the_speeds_alone():
    from workbench.learn.synthetic import GRADE_LIMIT, MarkovCycles

    chain = MarkovCycles(["NEDC", "UDDS"])
    flat = chain.sample(1200, seed=4)
    hilly = chain.sample(1200, seed=4, grade_sigma=0.03)
    again = chain.sample(1200, seed=4, grade_sigma=0.03)
    np.testing.assert_array_equal(hilly.speed_mps, flat.speed_mps)        # the hills do not change the chain's speeds
    np.testing.assert_array_equal(hilly.grade_m_per_m, again.grade_m_per_m)
    assert not flat.grade_m_per_m.any()
    g = hilly.grade_m_per_m
    assert np.abs(g).max() <= GRADE_LIMIT and g.std() > 0.005 and g[0] == 0.0
    with pytest.raises(InputError, match="grade spread"):
        chain.sample(100, seed=1, grade_sigma=0.5)
