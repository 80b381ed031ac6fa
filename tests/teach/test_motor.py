"""CubeMars AK units, homing against the twin's stops, teaching-mode brakes."""

import math

import numpy as np
import pytest

from assemblykit.teach.arm import load_arm
from assemblykit.teach.motor import (
    AK_MOTORS,
    BRAKE_CURRENTS,
    JOINT_MOTORS,
    HomingConfig,
    HomingError,
    SimJointBus,
    TeachingMode,
    current_to_torque,
    erpm_to_rpm,
    home_all,
    home_joint,
    motor,
    rpm_to_erpm,
    torque_to_current,
)

ARM = load_arm()
FAST = HomingConfig(duty=-0.5, timeout=8.0)


def _bus(seed=0, **kw):
    rng = np.random.default_rng(seed)
    bus = SimJointBus(
        lower=ARM.lower, upper=ARM.upper, offset=rng.uniform(-0.4, 0.4, 6), dt=0.002, **kw
    )
    bus._q[:] = rng.uniform(0.3 * ARM.lower, 0.3 * ARM.upper)
    return bus


def test_erpm_conversion_round_trip_and_known_values():
    assert JOINT_MOTORS == ("AK80-64", "AK80-64", "AK70-10", "AK70-10", "AK60-6", "AK60-6")
    # ERPM = output RPM * gear ratio * pole pairs
    assert rpm_to_erpm(1.0, AK_MOTORS["AK80-64"]) == pytest.approx(64 * 21)
    assert rpm_to_erpm(10.0, AK_MOTORS["AK70-10"]) == pytest.approx(2100)
    assert rpm_to_erpm(10.0, AK_MOTORS["AK60-6"]) == pytest.approx(840)
    rpm = np.random.default_rng(0).uniform(-30, 30, 100)
    for j in range(6):
        assert erpm_to_rpm(rpm_to_erpm(rpm, motor(j)), motor(j)) == pytest.approx(rpm, rel=1e-12)
    tau = current_to_torque(2.0, AK_MOTORS["AK80-64"])
    assert tau == pytest.approx(2.0 * 0.119 * 64)
    assert torque_to_current(tau, AK_MOTORS["AK80-64"]) == pytest.approx(2.0)


def test_homing_stops_at_the_mechanical_limit_and_finds_the_encoder_offset():
    bus = _bus()
    power_up_offset = bus.offset.copy()
    stop = ARM.lower[2] - bus.stop_margin
    res = home_joint(bus, 2, -stop, FAST)
    # the detected stop is the mechanical stop, seen through the unknown power-up offset
    assert res.stop_position + power_up_offset[2] == pytest.approx(stop, abs=1e-3)
    assert bus.read().position[2] == pytest.approx(0.0, abs=1e-9)
    assert bus.true_position[2] == pytest.approx(0.0, abs=math.radians(0.5))


def test_homing_all_joints_sequentially_zeroes_every_encoder():
    bus = _bus(seed=3)
    results = home_all(bus, -(ARM.lower - bus.stop_margin), FAST)
    assert [r.joint for r in results] == [5, 4, 3, 2, 1, 0]
    assert np.abs(bus.true_position).max() < math.radians(0.5)


def test_homing_times_out_when_the_joint_never_stops():
    bus = _bus(has_stop=np.array([True, True, True, False, True, True]))
    with pytest.raises(HomingError, match="never stopped within"):
        home_joint(bus, 3, 1.0, HomingConfig(duty=-0.5, timeout=3.0))


def test_homing_refuses_a_joint_that_never_moves():
    bus = _bus()
    bus.no_load_speed = 0.0  # no power / brake engaged
    with pytest.raises(HomingError, match="no motion|never started"):
        home_joint(bus, 1, 1.0, FAST)


def test_teaching_mode_brakes_oppose_motion_on_joints_3_to_6():
    assert BRAKE_CURRENTS == (0.0, 0.0, 0.3, 0.3, 0.2, 0.15)
    bus = _bus()
    for j in range(6):
        bus.command_current(j, 0.0)
    bus._v[:] = 0.5  # the operator pushes every joint forward
    tm = TeachingMode(bus)
    tm.enable()
    tm.update()
    assert bus._cmd[2:] == pytest.approx(-np.array(BRAKE_CURRENTS[2:]), rel=1e-3)
    assert bus._cmd[:2] == pytest.approx([0.0, 0.0])
    assert len(tm.log) == 1
    tm.disable()
    assert bus._mode == ["position"] * 6
