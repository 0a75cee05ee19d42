"""Which gear can drive a step is one rule, the power train's windows (models/powertrain.py): the
driveability table, the torque summary's driveable share, the per-gear limits of an error message
and the prescribed-gear check read it, so they never disagree with what the solvers allow.

In this P2 hybrid the motor sits on the gearbox input and turns with it in every moving mode
(the engine-alone and braking modes included): a gear that over-speeds the motor has no mode,
even where the engine alone could turn and give the torque."""

import numpy as np
import pytest

from workbench import DriveCycle, InfeasibleError, driveability, required_torques, torque_summary
from workbench.models.design import variant
from workbench.models.longitudinal import gear_limits
from workbench.models.powertrain import prescribe_gears, windows
from conftest import constant_cycle


def _agree(vehicle, req):
    win = windows(vehicle, req)
    G = req.n_gears
    d = driveability(vehicle, req)
    moving = ~req.standstill
    np.testing.assert_array_equal(d.driveable[moving], win.allowed[moving, :G].any(axis=-1))
    assert d.driveable[req.standstill].all()  # clutch2 open: every gear at standstill
    np.testing.assert_array_equal(d.motor_ok, win.motor_turns[:, :G])
    np.testing.assert_array_equal(d.engine_ok, win.engine_turns[:, :G])
    return win, d


def test_a_gear_that_overspeeds_the_motor_is_undriveable_even_where_the_engine_alone_could_drive(hybrid):
    fast_motor = variant(hybrid, {"motor.ratio": 2.0})
    req = required_torques(fast_motor, constant_cycle([20.0] * 3))
    win, d = _agree(fast_motor, req)
    assert list(win.allowed[0, :5].any(axis=-1)) == [False, False, True, True, True]
    assert list(d.driveable[0]) == [False, False, True, True, True]
    # the engine could turn in gear 2 (below its 6000 rpm) but the motor on its shaft, at twice the speed, cannot
    assert d.engine_ok[0, 1] and not d.motor_ok[0, 1] and d.max_torque_nm[0, 1] == 0.0
    limits = gear_limits(fast_motor, req, 0)
    assert [why is not None for why in limits] == [True, True, False, False, False]
    motor_rpm = 2.0 * req.speed_radps[0, 1] * 60 / (2 * np.pi)
    assert motor_rpm > 8500 > req.speed_radps[0, 1] * 60 / (2 * np.pi)
    assert limits[1] == f"the motor would turn at {motor_rpm:.0f} rpm, above its 8500 rpm"
    summary = torque_summary(fast_motor, req)
    assert list(summary["driveable_share_of_moving_time"]) == [0.0, 0.0, 1.0, 1.0, 1.0]


@pytest.mark.parametrize("changes", [{}, {"motor.ratio": 2.0}, {"engine.min_speed_rpm": 1200.0}])
@pytest.mark.parametrize("cycle", ["NEDC", "WLTC_3b", "US06"])
def test_driveability_and_the_gear_limits_are_the_windows_on_whole_cycles(hybrid, cycle, changes):
    vehicle = variant(hybrid, changes)
    req = required_torques(vehicle, DriveCycle.load(cycle), 0.5)
    win, d = _agree(vehicle, req)
    # gear_limits names a limit exactly where the windows allow no mode (moving steps)
    moving = np.nonzero(~req.standstill)[0]
    forbidden = ~win.allowed[:, :req.n_gears].any(axis=-1)
    for k in moving[forbidden[moving].any(axis=1)]:
        assert [why is not None for why in gear_limits(vehicle, req, int(k))] == list(forbidden[k]), k
    for k in moving[~forbidden[moving].any(axis=1)][::97]:  # a sample of the steps every gear drives
        assert gear_limits(vehicle, req, int(k)) == [None] * req.n_gears
    if changes:
        assert forbidden[moving].any()  # the variants have gears the motor or the engine cannot turn


def test_a_prescribed_gear_that_overspeeds_the_motor_names_the_motor_speed(hybrid):
    fast_motor = variant(hybrid, {"motor.ratio": 2.0})
    req = required_torques(fast_motor, constant_cycle([20.0] * 3))
    win = windows(fast_motor, req)
    motor_rpm = 2.0 * req.speed_radps[0, 1] * 60 / (2 * np.pi)
    with pytest.raises(InfeasibleError, match=rf"prescribed gear 2 cannot drive it: the motor would turn at {motor_rpm:.0f} rpm, above its 8500 rpm"):
        prescribe_gears(win, np.full(2, 2), "test", req.time_s)


def test_the_conventional_cars_driveability_is_the_rule_its_co2_uses_the_launch_slip_included(conventional):
    from workbench.models.conventional import engine_limits

    req = required_torques(conventional, DriveCycle.load("US06"), 0.5)
    ok, t_max, _ = engine_limits(conventional, req)
    d = driveability(conventional, req)
    np.testing.assert_array_equal(d.driveable, (ok & (req.torque_nm <= t_max)) | req.standstill[:, None])
    for k in np.nonzero(~d.driveable.all(axis=1))[0][:50]:
        assert [why is not None for why in gear_limits(conventional, req, int(k))] == list(~d.driveable[k])
