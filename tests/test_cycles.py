"""Every shipped cycle against the reference totals of ../shared/data/README.md."""

import numpy as np
import pytest

from workbench import DriveCycle

# name: (duration s, distance m, relative tolerance on distance)
REFERENCE = {
    "NEDC": (1180, 11000, 0.003),
    "WLTC_3b": (1800, 23266, 0.0005),
    "UDDS": (1369, 11990, 0.0005),
    "HWFET": (765, 16507, 0.0005),
    "US06": (600, 12888, 0.0005),
    "Artemis_urban": (993, 4870, 0.0005),
    "Artemis_road": (1081, 17273, 0.0005),
    "Artemis_motorway_130": (1067, 28736, 0.0005),
    "NREL2VAIL": (5692, 139700, 0.002),
}


@pytest.mark.parametrize("name", sorted(REFERENCE))
def test_cycle_duration_and_distance_match_the_reference_totals(name):
    duration, distance, tol = REFERENCE[name]
    c = DriveCycle.load(name)
    assert c.duration_s == pytest.approx(duration, abs=1e-9)
    assert c.distance_m == pytest.approx(distance, rel=tol)


def test_nedc_top_speed_eudc_distance_and_prescribed_gears():
    c = DriveCycle.load("nedc")  # names are case-insensitive
    assert c.max_speed_kmh == pytest.approx(120.0)
    assert c.phase_distance_m("EUDC") == pytest.approx(6955, abs=1.0)
    assert c.gear is not None and set(np.unique(c.gear)) == {0, 1, 2, 3, 4, 5}
    assert np.all(c.gear[c.speed_mps == 0][:10] <= 1)


def test_wltc_3b_phases_and_the_sum_of_its_1hz_speeds():
    c = DriveCycle.load("WLTC_3b")
    assert np.sum(c.speed_mps * 3.6) == pytest.approx(83758.6, abs=0.05)
    assert c.max_speed_kmh == pytest.approx(131.3, abs=0.05)
    for phase, ref in {"low": 3094.5, "medium": 4755.9, "high": 7161.7, "extra_high": 8254.1}.items():
        assert c.phase_distance_m(phase) == pytest.approx(ref, abs=0.1)


def test_the_vail_route_has_grade_from_its_elevation_and_climbs_as_recorded():
    c = DriveCycle.load("NREL2VAIL")
    assert c.is_regular and c.step_s == 1.0
    # climbing integrated from grade over distance equals the elevation change (registered)
    dz = np.sum(0.5 * (c.grade_m_per_m[1:] + c.grade_m_per_m[:-1]) * np.diff(c.cumulative_distance_m))
    assert dz == pytest.approx(c.elevation_m[-1] - c.elevation_m[0], abs=25.0)
    assert c.elevation_m[0] == pytest.approx(5618.804 * 0.3048, abs=0.01)
    assert np.max(np.abs(c.grade_m_per_m)) < 0.15


@pytest.mark.parametrize("name", ["NEDC", "WLTC_3b", "UDDS", "NREL2VAIL"])
def test_resampling_to_half_a_second_keeps_the_trace_and_the_distance(name):
    c = DriveCycle.load(name)
    r = c.resample(0.5)
    assert r.distance_m == pytest.approx(c.distance_m, rel=1e-12)
    assert r.duration_s == c.duration_s
    np.testing.assert_allclose(r.speed_mps[::2], c.speed_mps, atol=1e-12)


def test_resampling_the_piecewise_linear_nedc_to_a_coarser_step_changes_distance_only_slightly():
    c = DriveCycle.load("NEDC")
    assert c.resample(2.0).distance_m == pytest.approx(c.distance_m, rel=2e-3)


def test_an_irregular_trace_is_brought_onto_a_regular_grid():
    c = DriveCycle(np.array([0.0, 0.7, 2.0, 3.1]), np.array([0.0, 1.4, 4.0, 4.0]), np.zeros(4))
    assert not c.is_regular
    r = c.resample(0.1)
    assert r.is_regular and r.time_s[-1] == pytest.approx(3.1)
    assert r.distance_m == pytest.approx(c.distance_m, rel=1e-9)
