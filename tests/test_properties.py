"""Property-based tests (hypothesis) of the loaders and the map interpolation, and fault tests of
the files the user keeps: whatever a user writes, a loader gives a valid object or an InputError
(never another exception, never a NaN inside), and a write that fails leaves the old file."""

import copy
import errno
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from workbench import DriveCycle, InputError
from workbench.files import write_text_atomically
from workbench.models.components import bilinear
from workbench.models.vehicle import vehicle_from_dict
from workbench.shipped import MAPS_DIR

SHIPPED = tomllib.loads((MAPS_DIR / "hybrid_wagon_cng.toml").read_text())
KEYS = [(s, k) for s, table in SHIPPED.items() if isinstance(table, dict) and s != "sources" for k in table]
ANY_VALUE = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**9, 10**9), st.booleans(), st.text(max_size=8),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=7), st.none())
FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _finite_vehicle(v):
    numbers = [v.mass_kg, v.wheel_radius_m, v.wheel_inertia_kg_m2, v.recuperation_share, v.auxiliary_power_w,
               v.standstill_charging_speed_radps, v.motor_ratio, v.extra_inertia_kg_m2]
    arrays = [v.gear_ratios, v.driveline_efficiency]
    return all(math.isfinite(x) for x in numbers) and all(np.isfinite(a).all() for a in arrays)


@FAST
@given(st.lists(st.tuples(st.sampled_from(KEYS), ANY_VALUE), min_size=1, max_size=3))
def test_a_vehicle_with_any_values_loads_valid_or_raises_an_input_error(edits):
    data = copy.deepcopy(SHIPPED)
    for (section, key), value in edits:
        if value is None:
            data[section].pop(key, None)
        else:
            data[section][key] = value
    try:
        v = vehicle_from_dict(data, MAPS_DIR / "hybrid_wagon_cng.toml")
    except InputError:
        return
    assert _finite_vehicle(v)
    assert v.mass_kg > 0 and v.wheel_radius_m > 0 and np.all(v.gear_ratios > 0)
    assert np.all((v.driveline_efficiency > 0) & (v.driveline_efficiency <= 1)) and 0 <= v.recuperation_share <= 1


@FAST
@given(st.lists(st.text(alphabet="abcdefghijklmnopqrstuvwxyz_[]= .0123456789\"", max_size=20), min_size=1, max_size=3))
def test_unknown_or_garbled_keys_never_pass_silently(names):
    data = copy.deepcopy(SHIPPED)
    for name in names:
        data["battery"][name] = 1.0
    known = set(SHIPPED["battery"]) | {"strings_in_parallel", "max_discharge_power_w", "max_charge_power_w",
                                       "coulombic_efficiency"}
    if set(names) <= known:
        return
    with pytest.raises(InputError, match=r"\[battery\] .*: (unknown key|.*not)"):
        vehicle_from_dict(data, MAPS_DIR / "hybrid_wagon_cng.toml")


CELL = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32).map(repr), st.text(alphabet="0123456789.-e", max_size=6),
                 st.just(""))


@FAST
@given(st.lists(st.tuples(CELL, CELL), min_size=0, max_size=8))
def test_a_cycle_file_with_any_cells_loads_valid_or_raises_an_input_error(tmp_path_factory, rows):
    p = tmp_path_factory.mktemp("c") / "c.csv"
    p.write_text("time_s,speed_mps\n" + "".join(f"{a},{b}\n" for a, b in rows))
    try:
        c = DriveCycle.load(p)
    except InputError:
        return
    assert len(c.time_s) >= 2 and np.all(np.diff(c.time_s) > 0)
    assert np.isfinite(c.speed_mps).all() and (c.speed_mps >= 0).all() and np.isfinite(c.grade_m_per_m).all()


@FAST
@given(st.floats(-1e4, 1e5), st.floats(-1e3, 1e3))
def test_the_map_interpolation_stays_within_the_map_and_is_exact_on_its_nodes(speed, torque):
    from workbench import Vehicle

    e = Vehicle.load().engine
    v = bilinear(e.speed_radps, e.torque_nm, e.co2_g_per_s, speed, torque)
    assert e.co2_g_per_s.min() - 1e-12 <= v <= e.co2_g_per_s.max() + 1e-12
    i = int(abs(speed)) % len(e.speed_radps)
    j = int(abs(torque)) % len(e.torque_nm)
    assert bilinear(e.speed_radps, e.torque_nm, e.co2_g_per_s, e.speed_radps[i], e.torque_nm[j]) == pytest.approx(
        e.co2_g_per_s[i, j], rel=1e-12, abs=1e-12)


# ------------------------------------------------------------------------------------------
# Faults: a write that fails (a full disk) leaves the old file and no temporary one
# ------------------------------------------------------------------------------------------
def _disk_full_after(monkeypatch, n_bytes):
    real = Path.write_text

    def write_text(self, text, *args, **kwargs):
        real(self, text[:n_bytes], *args, **kwargs)   # part of it reaches the disk ...
        raise OSError(errno.ENOSPC, "No space left on device", str(self))
    monkeypatch.setattr(Path, "write_text", write_text)


def test_a_full_disk_leaves_the_previous_file_whole(tmp_path, monkeypatch):
    p = tmp_path / "result.json"
    p.write_text('{"old": true}')
    _disk_full_after(monkeypatch, 3)
    with pytest.raises(OSError):
        write_text_atomically(p, '{"new": true, "much": "more"}')
    monkeypatch.undo()
    assert p.read_text() == '{"old": true}' and sorted(x.name for x in tmp_path.iterdir()) == ["result.json"]


def test_the_cli_reports_a_full_disk_in_one_line_and_leaves_no_truncated_file(tmp_path, monkeypatch, capsys):
    from workbench.cli import main

    out = tmp_path / "r.json"
    _disk_full_after(monkeypatch, 100)
    code = main(["optimize", "--json", str(out), "--quiet", "--no-paper-grid"])
    monkeypatch.undo()
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "No space left on device" in err, err
    assert not out.exists() and not list(tmp_path.iterdir())


def test_a_report_whose_disk_fills_keeps_the_index_of_earlier_runs(tmp_path, monkeypatch):
    from workbench.report import runner

    def execute(nb, params, run_dir, kernel_name="python3"):
        (run_dir / f"{nb}.html").write_text("<p>page</p>")
        return {"co2_g_per_km": 80.0}
    monkeypatch.setattr(runner, "execute", execute)
    out = tmp_path / "r"
    runner.run_report({}, {"CYCLE": ["NEDC"]}, ["04_optimal_operation"], out, progress=lambda s: None)
    index = (out / "index.html").read_text()
    _disk_full_after(monkeypatch, 10)
    with pytest.raises(OSError):
        runner.run_report({}, {"CYCLE": ["UDDS"]}, ["04_optimal_operation"], out, progress=lambda s: None)
    monkeypatch.undo()
    assert (out / "index.html").read_text() == index and not list(out.rglob(".*.partial"))
    assert (out / "CYCLE=NEDC" / "04_optimal_operation.html").read_text() == "<p>page</p>"
