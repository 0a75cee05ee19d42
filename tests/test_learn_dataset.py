"""Training data from optima (issue 24, item 1): causal features, written once for the dataset
and the controller in the loop; the DP's decisions as actions that replay to its CO2; its price
of charge; a split that never lets a held-out cycle into training; bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from workbench.control.compare import soc_correction_factor
from workbench.control.simulator import Simulator
from workbench.errors import InputError
from workbench.learn.dataset import Dataset, Split, dataset, load_dataset, optimum_task, replay_actions
from workbench.learn.features import PREVIEW_FEATURES, RoadHistory, feature_names, road_table, route_profile
from workbench.models.cycle import DriveCycle
from workbench.models.vehicle import Vehicle
from workbench.solvers.settings import Settings


@pytest.fixture(scope="module")
def wagon():
    return Vehicle.load("hybrid_wagon_cng")


@pytest.fixture(scope="module")
def parts():
    nedc = DriveCycle.load("NEDC")
    a = nedc.part(0, 200)
    b = dataclasses.replace(DriveCycle.load("UDDS").part(0, 300), name="UDDS 300 s")
    c = dataclasses.replace(DriveCycle.load("WLTC_3b").part(0, 250), name="WLTC 250 s")
    return a, b, c


def _hilly(cycle, height_of_m, name):
    """``cycle`` on a road whose height over distance is ``height_of_m`` (one road for any speeds)."""
    d = cycle.cumulative_distance_m
    return DriveCycle(cycle.time_s, cycle.speed_mps, elevation_m=height_of_m(d), name=name)


def test_the_features_are_causal_and_the_same_in_the_loop(wagon):
    """Row t of the road table is made of steps 0..t and of the road's geometry ahead: the same
    road driven at other speeds after step 600 (the later half another cycle's speeds) has the
    same rows before it, the route ahead included; the route's grade ahead is the height gained
    over the next 1 and 5 km; and the controller's row a step at a time is the table's row."""
    nedc = DriveCycle.load("NEDC")
    k = 600
    other = DriveCycle.load("WLTC_3b")
    road = lambda d: 40.0 * np.sin(d / 1500.0) + 0.004 * d  # noqa: E731  (hills 1.5 km apart, +0.4 % on average)
    plain = _hilly(nedc, road, "hilly NEDC")
    spliced = _hilly(DriveCycle(nedc.time_s, np.concatenate([nedc.speed_mps[:k], other.speed_mps[k:len(nedc.time_s)]]),
                                name="spliced"), road, "spliced")
    s = Settings()
    a, b = Simulator(wagon, plain, s), Simulator(wagon, spliced, s)
    ra = road_table(a.req, a.driveable, wagon, route_profile(plain))
    rb = road_table(b.req, b.driveable, wagon, route_profile(spliced))
    n_same = 2 * (k - 1) - 1  # the steps whose both ends lie before the splice (mean kinematics)
    names = feature_names(wagon.n_gears)
    ahead = [names.index(n) for n in PREVIEW_FEATURES]
    past = [j for j in range(ra.shape[1]) if j not in ahead]
    # (the grade comes from the height profile by differences: equal to rounding, not bit for bit)
    np.testing.assert_allclose(ra[:n_same][:, past], rb[:n_same][:, past], rtol=0, atol=1e-6)
    # the route ahead: the same road, so the same grade ahead (to the height profile's resolution)
    np.testing.assert_allclose(ra[:n_same][:, ahead], rb[:n_same][:, ahead], rtol=0, atol=2e-3)
    assert np.ptp(ra[:, ahead[0]]) > 0.3  # it varies: the hills are seen coming
    assert not np.allclose(ra[n_same + 40], rb[n_same + 40])
    # the grade ahead is the height gained over the next 1 and 5 km (x 10) from the distance driven
    # before the step (the odometer at its start), on the route's own height profile; and, to its
    # resolution, on the road the cycle was made from
    distance_m, height_m = route_profile(plain)
    position_m = np.concatenate([[0.0], np.cumsum(a.req.speed_mps * s.step_s)])
    for t in (700, 1500):
        assert position_m[t] == pytest.approx(np.interp(t * s.step_s, plain.time_s, plain.cumulative_distance_m), abs=1e-6)
        for column, ahead_m in zip(ahead, (1000.0, 5000.0)):
            gained = np.interp(position_m[t] + ahead_m, distance_m, height_m) - np.interp(position_m[t], distance_m, height_m)
            assert ra[t, column] == pytest.approx(gained / ahead_m * 10, abs=1e-12)
            assert ra[t, column] == pytest.approx((road(position_m[t] + ahead_m) - road(position_m[t])) / ahead_m * 10, abs=2e-3)
    history = RoadHistory(wagon, s.step_s, route_profile(plain))
    rows = np.array([history.row(a.view(t, 0.6, 0)).copy() for t in range(a.req.n_steps)])
    np.testing.assert_allclose(rows, ra, rtol=0, atol=1e-9)
    assert ra.shape[1] + 4 == len(feature_names(wagon.n_gears))


def test_the_dps_decisions_are_actions_that_replay_to_its_co2(wagon, parts):
    """Each DP decision becomes a (gear, engine flag, split) action and back to the same command:
    the replay through the simulator reaches the DP's CO2 and SoC with no request refused."""
    for cycle in parts[:2]:
        optimum, replayed, missed = replay_actions(wagon, cycle)
        assert missed == 0
        assert replayed.co2_g == pytest.approx(optimum.co2_g, rel=1e-9)
        assert replayed.soc[-1] == pytest.approx(optimum.soc[-1], abs=1e-9)


def test_the_costate_is_the_optimums_price_of_charge(wagon):
    """The price the DP's interior torques show is, over the NEDC, the optimum's marginal cost of
    the final SoC within 10 % (1121 against 1072 g per unit of SoC, measured)."""
    s = Settings(error_estimate=False)
    rec = optimum_task((wagon, DriveCycle.load("NEDC"), s))
    lam = np.array([np.nan if x is None else x for x in rec["costate_g_per_soc"]])
    shown = np.isfinite(lam)
    assert shown.sum() > 200
    assert np.all(lam[shown] > 0)   # charge is worth CO2: a sign error makes it negative
    marginal = soc_correction_factor(wagon, DriveCycle.load("NEDC"), s)
    assert abs(np.median(lam[shown]) / marginal - 1) < 0.10


@pytest.fixture(scope="module")
def small(wagon, parts, tmp_path_factory):
    store = tmp_path_factory.mktemp("optima")
    return dataset(wagon, cycles=parts[:2], held_out=[parts[2]], synthetic=1, synthetic_duration_s=300, seed=5,
                   store=store, scheduler="synchronous", progress=False), store


def test_the_held_out_cycles_never_enter_training(wagon, parts, small):
    ds, _ = small
    held = parts[2]
    assert set(ds.cycle) == {parts[0].name, parts[1].name, "synthetic-5"}
    assert held.name not in set(ds.cycle)
    assert ds.cycles.is_trained_on(held) is None and [n for n, _ in ds.cycles.held_out] == [held.name]
    assert ds.cycles.is_trained_on(parts[0]) == parts[0].name
    # the validation cycles (synthetic, the next seeds' draws) are solved but not trained on
    assert [c.name for c, _ in ds.validation] == ["validation-6", "validation-7"]
    assert all(ds.cycles.is_trained_on(c) is None and rec["status"] == "ok" for c, rec in ds.validation)
    # the rows are those of the training optima, step by step: each cycle from SoC 0.6, 0.57 and 0.63
    assert len(ds.optima) == 9 and all(o["status"] == "ok" for o in ds.optima.values())
    steps = {c.name: Simulator(wagon, c).req.n_steps for c in parts[:2]}
    steps["synthetic-5"] = ds.optima["synthetic-5"]["steps"]
    assert len(ds) == 3 * sum(steps.values())
    assert ds.optima["NEDC[0-200] from SoC 0.570"]["soc_final"] >= 0.6 - 1e-6   # back to the SoC to sustain
    assert np.isfinite(ds.features).all() and ds.features.shape[1] == len(ds.feature_names)
    # a held-out cycle among the training cycles is refused, by its numbers (a renamed copy too)
    for leak in (held, dataclasses.replace(held, name="a renamed copy")):
        with pytest.raises(InputError, match="both trained on and held out"):
            dataset(wagon, cycles=[parts[0], leak], held_out=[held], synthetic=0, progress=False)
    with pytest.raises(InputError, match="both trained on and held out"):
        Split.of([parts[0], held], [held])


def test_a_held_out_cycle_that_shares_a_stretch_with_a_training_cycle_is_refused():
    """WLTC 3a and 3b share 90 % of their seconds: 3b is not held out if 3a is trained on; a
    cycle and an unrelated one share nothing; a copy shifted in time is found at its offset."""
    from workbench.learn.dataset import shared_stretch_s

    a, b = DriveCycle.load("WLTC_3a"), DriveCycle.load("WLTC_3b")
    assert shared_stretch_s(a, b) > 300
    assert shared_stretch_s(DriveCycle.load("NEDC"), DriveCycle.load("HWFET")) == 0.0
    nedc = DriveCycle.load("NEDC")
    late = DriveCycle(np.concatenate([np.arange(0.0, 100.0), nedc.time_s + 100.0]),
                      np.concatenate([np.zeros(100), nedc.speed_mps]), name="NEDC, 100 s later")
    assert shared_stretch_s(nedc, late) >= 100
    with pytest.raises(InputError, match="shares .* s of its speed trace with the training cycle 'WLTC_3a'"):
        dataset(cycles=["NEDC", "WLTC_3a"], held_out=["WLTC_3b"], synthetic=0, progress=False)


def test_a_second_call_solves_nothing_and_the_file_round_trips(wagon, parts, small, tmp_path):
    ds, store = small
    again = dataset(wagon, cycles=parts[:2], held_out=[parts[2]], synthetic=1, synthetic_duration_s=300, seed=5,
                    store=store, scheduler="synchronous", progress=False)
    assert all(o["from_store"] for o in again.optima.values())
    np.testing.assert_array_equal(again.features, ds.features)
    path = ds.save(tmp_path / "data.npz")
    back = load_dataset(path, wagon)
    np.testing.assert_array_equal(back.features, ds.features)
    np.testing.assert_array_equal(back.slot_class, ds.slot_class)
    assert back.cycles == ds.cycles
    for (a, ra), (b, rb) in zip(ds.validation, back.validation):
        np.testing.assert_array_equal(a.speed_mps, b.speed_mps)
        assert a.name == b.name and ra["co2_g"] == rb["co2_g"]
    with pytest.raises(InputError, match="never overwritten"):
        ds.save(path)
    other = Vehicle.load("plugin_wagon_cng")
    with pytest.raises(InputError, match="made for"):
        load_dataset(path, other)
    (tmp_path / "junk.npz").write_bytes(b"not a dataset")
    with pytest.raises(InputError, match="not a workbench dataset"):
        load_dataset(tmp_path / "junk.npz", wagon)


def test_an_empty_dataset_and_nan_features_are_refused(small):
    ds, _ = small
    empty = dataclasses.replace(ds, features=ds.features[:0], slot_class=ds.slot_class[:0], split=ds.split[:0],
                                costate_g_per_soc=ds.costate_g_per_soc[:0], cycle=ds.cycle[:0])
    with pytest.raises(InputError, match="empty"):
        empty.check()
    bad = ds.features.copy()
    bad[7, 3] = np.nan
    with pytest.raises(InputError, match="row 7 .*standstill.*not a finite"):
        dataclasses.replace(ds, features=bad).check()
    stray = ds.cycle.copy()
    stray[0] = "WLTC 250 s"
    with pytest.raises(InputError, match="does not list as training"):
        dataclasses.replace(ds, cycle=stray).check()
    assert isinstance(ds, Dataset)


def test_a_controllers_state_row_is_the_tables():
    """The state features of one step (a controller in the loop, written in place) are the table's
    row for the same numbers; a NaN is 0 and an infinite value the bound, as in the table."""
    from workbench.learn.features import OBS_BOUND, state_row

    socs = np.array([0.6, 0.553, np.nan, 0.64])
    slots, gears = np.array([4, 9, 3, 10]), np.array([2, 5, 0, 1])
    table = state_row(socs, 0.6, slots, gears, 5)
    out = np.empty(4)
    for k in range(len(socs)):
        np.testing.assert_allclose(state_row(float(socs[k]), 0.6, int(slots[k]), int(gears[k]), 5, out=out), table[k],
                                   rtol=0, atol=1e-15)
    assert (table[2, :2] == 0).all()
    assert state_row(np.inf, 0.6, 0, 0, 5)[0] == OBS_BOUND
