"""The Robot contract kit: the peg twin and the fake pass it; broken drivers fail it, each
with a message that names what is wrong."""

from __future__ import annotations

import re

import numpy as np
import pytest
from control_fakes import FakeRobot

from assemblykit.control.contract import CHECKS, assert_robot_contract, check_robot
from assemblykit.control.twin_robot import PegTwinRobot
from assemblykit.sim.peg import PegConfig


def _failed(results) -> dict[str, str]:
    return {r.name: r.message for r in results if not r.passed}


def test_peg_twin_passes_the_contract():
    results = assert_robot_contract(
        lambda: PegTwinRobot(PegConfig(hold_ms=200.0), episode=1, start_mm=(3.0, -2.0),
                             max_seconds=3)
    )  # fmt: skip
    assert [r.name for r in results] == list(CHECKS)
    assert all(results)


def test_fake_robot_passes_the_contract():
    assert len(assert_robot_contract(FakeRobot)) == len(CHECKS)


class PoseInMetres(FakeRobot):
    def pose(self):
        p = super().pose()
        p[:3] /= 1000.0
        return p


class FrozenClock(FakeRobot):
    def step(self, seconds):
        t = self.t
        super().step(seconds)
        self.t = self.t_sensor = t


class StaleSensor(FakeRobot):
    def sensor_time(self):
        return self.t - 0.2


class UntaredWrench(FakeRobot):
    def wrench(self):
        return super().wrench() + np.array([0.0, 0.0, -9.81, 0.0, 0.0, 0.0])


class DegreesAndMetresMove(FakeRobot):
    def pose(self):
        p = super().pose()
        p[3:] = [180.0, 0.0, 0.0]  # degrees
        return p

    def move_relative(self, delta):
        super().move_relative(np.asarray(delta, dtype=float) * 1000.0)


class ShortHistory(FakeRobot):
    def history(self, n):
        return super().history(n)[:, -1:]


@pytest.mark.parametrize(
    "robot_cls, check, words",
    [
        (PoseInMetres, "move_relative", "metres"),
        (FrozenClock, "time", "does not advance"),
        (StaleSensor, "sensor_time", "ms old"),
        (UntaredWrench, "wrench", "tared"),
        (DegreesAndMetresMove, "pose_units", "not degrees"),
        (DegreesAndMetresMove, "move_relative", "1000x more"),
        (ShortHistory, "history", "expected (len(channel_names), n)"),
    ],
)
def test_broken_driver_fails_with_a_clear_message(robot_cls, check, words):
    failed = _failed(check_robot(robot_cls()))
    assert check in failed, failed
    assert words in failed[check]
    with pytest.raises(AssertionError, match=f"{check}: .*{re.escape(words[:12])}"):
        assert_robot_contract(robot_cls)


def test_metre_pose_fails_only_the_motion_check():
    # a pose in metres passes shape and range checks; only the move exposes the unit
    assert set(_failed(check_robot(PoseInMetres()))) == {"move_relative"}


def test_driver_exception_is_a_failed_check():
    class BusTimeout(FakeRobot):
        def sensor_time(self):
            raise RuntimeError("bus timeout")

    failed = _failed(check_robot(BusTimeout()))
    assert failed == {"sensor_time": "raised RuntimeError: bus timeout"}


def test_missing_method_is_named():
    class NoHistory:
        def __init__(self):
            self._robot = FakeRobot()

        def __getattr__(self, name):
            if name == "history":
                raise AttributeError(name)
            return getattr(self._robot, name)

    failed = _failed(check_robot(NoHistory(), safety=False))
    assert "missing members" in failed["protocol"] and "history" in failed["protocol"]
