"""The peg twin behind the Robot protocol: sensing, motion, and the baselines on it."""

import numpy as np
import pytest

from assemblykit.control import Robot, SafetyLimits, SpiralSearch, StraightDescent
from assemblykit.control._loop import run_strategy
from assemblykit.control.twin_robot import PegTwinRobot
from assemblykit.sim.peg import EQ1_CHANNELS, PegConfig

CFG = PegConfig(hold_ms=200.0)


def test_twin_is_a_robot_and_is_tared_in_free_air():
    r = PegTwinRobot(CFG, episode=5, start_mm=(3.0, -2.0), max_seconds=2)
    assert isinstance(r, Robot)
    assert r.channel_names == EQ1_CHANNELS and r.history(10).shape == (20, 10)
    np.testing.assert_allclose(r.pose()[:3], [3.0, -2.0, 2.0], atol=0.01)
    assert np.abs(r.wrench()[:3]).max() < 0.5  # tared on the settle window
    # the true error is the command plus the random hole and grasp errors (0.2 mm std)
    assert np.abs(r.start_error_mm - [3.0, -2.0]).max() < 1.5


def test_pressing_on_the_plate_reads_the_contact_force():
    r = PegTwinRobot(CFG, episode=5, start_mm=(8.0, 8.0), max_seconds=3)
    for _ in range(100):  # 2 mm + 1.5 mm at 20 N/mm: 30 N
        r.move_relative([0, 0, -0.035])
        r.step(0.02)
    r.step(0.3)
    assert r.wrench()[2] == pytest.approx(30.0, abs=3.0)
    assert abs(r.pose()[2]) < 0.05  # the plate holds the peg at the surface


def test_straight_descent_inserts_inside_the_capture_range():
    r = PegTwinRobot(CFG, episode=5, start_mm=(0.1, 0.0), max_seconds=4)
    res = run_strategy(r, StraightDescent(), time_limit_s=3.0)
    assert res.success and r.pose()[2] <= -2.5


def test_spiral_baseline_finds_the_hole_on_the_twin():
    r = PegTwinRobot(CFG, episode=5, start_mm=(1.5, -1.0), max_seconds=9)
    res = run_strategy(
        r, SpiralSearch(search_force_n=20.0), limits=SafetyLimits(), time_limit_s=8.0
    )
    assert res.success, res.status
    assert np.hypot(*r.true_error_mm()) < 0.2  # in the 0.1 mm-per-side clearance
    assert res.peak_force < 40.0 and sum(res.safety_counts.values()) == 0
