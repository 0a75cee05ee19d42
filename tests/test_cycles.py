"""Every shipped cycle against the reference totals of ../shared/data/README.md."""

import re

import numpy as np
import pytest

from workbench import DriveCycle
from workbench.errors import InputError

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


# ------------------------------------------------------------------------------------------
# Elevation: turned into grade, or refused when a grade column contradicts it (issue 25)
# ------------------------------------------------------------------------------------------
def _climb(rise_m: float, speed_mps: float = 15.0, n: int = 400, with_grade=None):
    """A cycle at constant speed (after a launch) whose road rises ``rise_m`` evenly along it."""
    t = np.arange(n, dtype=float)
    v = np.minimum(t, speed_mps)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]))])
    h = 100.0 + rise_m * s / s[-1]
    return DriveCycle(t, v, with_grade, name="climb", elevation_m=h)


def test_an_elevation_column_gives_the_grade_whose_slope_force_does_the_work_of_the_climb(hybrid):
    from workbench import required_torques

    climb, flat = _climb(500.0), _climb(0.0)
    sin = 500.0 / climb.distance_m
    moving = climb.speed_mps > 0
    # the distance runs along the road: d(elevation)/d(distance) is the sine, the grade the tangent
    assert climb.grade_m_per_m[moving] == pytest.approx(sin / np.sqrt(1 - sin ** 2), rel=1e-9)
    a, b = required_torques(hybrid, climb, 1.0), required_torques(hybrid, flat, 1.0)
    work_j = np.sum((a.force_n - b.force_n) * a.speed_mps * a.step_s)
    m, g = hybrid.mass_kg, hybrid.gravity_mps2
    # the extra wheel work is m g h (less the rolling resistance's cos(alpha) share)
    assert work_j == pytest.approx(m * g * 500.0 - m * g * hybrid.rolling_resistance * (1 - np.sqrt(1 - sin ** 2)) * climb.distance_m,
                                   rel=1e-6)


def test_a_cycle_file_with_only_an_elevation_column_is_driven_uphill(tmp_path, hybrid):
    from workbench import required_torques

    c = _climb(500.0)
    path = tmp_path / "climb.csv"
    path.write_text("time_s,speed_mps,elevation_m\n" + "\n".join(f"{t:g},{v:g},{h:.9g}" for t, v, h in
                                                                 zip(c.time_s, c.speed_mps, c.elevation_m)) + "\n")
    loaded = DriveCycle.load(path)
    assert loaded.grade_m_per_m.max() == pytest.approx(c.grade_m_per_m.max(), rel=1e-5)  # the file's 9 digits
    flat = DriveCycle(c.time_s, c.speed_mps, name="flat")
    assert required_torques(hybrid, loaded, 1.0).torque_nm.sum() > required_torques(hybrid, flat, 1.0).torque_nm.sum() * 1.5


def test_an_elevation_beside_a_grade_column_that_contradicts_it_is_refused():
    zero = np.zeros(400)
    with pytest.raises(InputError, match=r"climb: elevation_m, sample \d+ .*the grade column gives an elevation of 100.0 m "
                                         r"there, the elevation column .* the two columns describe different roads"):
        _climb(500.0, with_grade=zero)
    agreeing = _climb(500.0)
    DriveCycle(agreeing.time_s, agreeing.speed_mps, agreeing.grade_m_per_m, name="both", elevation_m=agreeing.elevation_m)


def test_an_elevation_that_rises_while_the_vehicle_stands_or_steeper_than_a_road_is_refused():
    t = np.arange(10.0)
    v = np.array([0, 0, 0, 1, 2, 3, 3, 3, 3, 3.0])
    with pytest.raises(InputError, match=r"elevation_m, samples 0-2 \(t = 0-2 s\): the elevation changes by 5 m while the vehicle stands"):
        DriveCycle(t, v, name="stand", elevation_m=np.array([0, 5, 5, 5, 5, 5, 5, 5, 5, 5.0]))
    with pytest.raises(InputError, match=r"elevation_m, sample \d+ .*(grade of \d+ %|no slope at all: the elevation changes by "
                                         r"more than the distance).*no road is steeper"):
        DriveCycle(t, v, name="wall", elevation_m=np.concatenate([np.zeros(5), 10 * np.arange(5.0)]))


def test_the_shipped_cycles_with_an_elevation_have_a_grade_that_agrees_with_it():
    with_elevation = [n for n in DriveCycle.names() if DriveCycle.load(n).elevation_m is not None]
    assert with_elevation == ["NREL2VAIL"]  # and its grade column is used as it is: its optimum stays 116.93 g/km
    from workbench.models.cycle import _distance_m

    c = DriveCycle.load("NREL2VAIL")
    risen = c.elevation_m[0] + np.concatenate([[0.0], np.cumsum(np.sin(np.arctan(0.5 * (c.grade_m_per_m[1:] + c.grade_m_per_m[:-1])))
                                                                 * np.diff(_distance_m(c.time_s, c.speed_mps)))])
    assert np.max(np.abs(risen - c.elevation_m)) < 5.0


def test_cycle_arrays_are_read_only_and_a_loaded_cycle_cannot_be_changed_for_later_loads():
    c = DriveCycle.load("NEDC")
    with pytest.raises(ValueError, match="read-only"):
        c.speed_mps[:] *= 2
    assert DriveCycle.load("NEDC").max_speed_kmh == pytest.approx(120.0)
    mine = np.array([0.0, 1.0, 2.0])
    DriveCycle(np.arange(3.0), mine, name="mine")
    mine[0] = 0.5  # the caller's own array stays the caller's


def test_a_cycle_with_grade_and_elevation_resampled_to_a_coarse_step_is_not_refused_as_two_roads():
    # NREL2VAIL at 5 s: the coarse trace's distance differs from the file's, so its integrated
    # grade drifts 16.8 m from the interpolated elevation; that is the resampling, not the file
    c = DriveCycle.load("NREL2VAIL")
    elevation_only = DriveCycle(c.time_s, c.speed_mps, name="elevation only", elevation_m=c.elevation_m)
    for cycle in (c, elevation_only):
        for step_s in (5.0, 10.0):
            r = cycle.resample(step_s)
            assert r.elevation_m is not None and not r.elevation_m.flags.writeable
            assert np.array_equal(r.grade_m_per_m, np.interp(r.time_s, cycle.time_s, cycle.grade_m_per_m))
            assert np.array_equal(r.elevation_m, np.interp(r.time_s, cycle.time_s, cycle.elevation_m))
    part = c.slice(1000, 2000)
    assert np.array_equal(part.elevation_m, c.elevation_m[(c.time_s >= 1000) & (c.time_s <= 2000)])


def test_an_elevation_in_whole_metres_that_jumps_more_than_the_distance_is_named_without_an_absurd_grade():
    c = DriveCycle.load("NREL2VAIL")
    with pytest.raises(InputError) as e:
        DriveCycle(c.time_s, c.speed_mps, name="whole metres", elevation_m=np.round(c.elevation_m))
    message = str(e.value)
    assert re.search(r"whole metres: elevation_m, sample \d+ \(t = \d+ s, [\d.]+ m along the road\): the elevation gives (a "
                     r"grade of \d{2,3} %|no slope at all: the elevation changes by more than the distance along the road)",
                     message), message
    assert "e+" not in message and len(message) < 600 and "Smooth it over some tens of metres" in message
    t = np.arange(6.0)
    with pytest.raises(InputError, match=r"no slope at all: the elevation changes by more than the distance along the road "
                                         r"\(2 m up per m"):
        DriveCycle(t, np.ones(6), name="jump", elevation_m=2 * t)


def test_a_grade_and_elevation_beside_a_speed_trace_a_few_per_cent_off_the_roads_distance_are_accepted():
    # a speedometer that reads 3 % high: the integrated grade misses the elevation by about 3 % of
    # the climb (50 m at the Vail route's summit), which is no other road
    c = DriveCycle.load("NREL2VAIL")
    DriveCycle(c.time_s, c.speed_mps * 1.03, c.grade_m_per_m, name="speedometer", elevation_m=c.elevation_m)
    with pytest.raises(InputError, match=r"feet: elevation_m, sample \d+ .*the two columns describe different roads"):
        DriveCycle(c.time_s, c.speed_mps, c.grade_m_per_m, name="feet", elevation_m=c.elevation_m / 0.3048)
