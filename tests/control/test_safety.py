"""The safety layer stops and retracts on every kind of violation, and counts it."""

import numpy as np
import pytest
from control_fakes import ClockedFake, FakeRobot

from assemblykit.control import SafeRobot, SafetyLimits
from assemblykit.errors import ConfigError, SafetyError


def test_step_longer_than_limit_is_refused_not_clipped():
    robot = FakeRobot()
    safe = SafeRobot(robot, SafetyLimits(max_step_mm=1.0))
    with pytest.raises(SafetyError, match="max_step_mm"):
        safe.move_relative([1.5, 0.0, 0.0])
    assert robot.cmd[0] == 0.0  # nothing of the move was sent
    assert robot.cmd[2] == pytest.approx(2.0 + 3.0, abs=0.03)  # retracted 3 mm up
    assert safe.counts()["step"] == 1 and safe.stopped
    with pytest.raises(SafetyError):
        safe.move_relative([0.0, 0.0, 0.1])


def test_workspace_bound():
    safe = SafeRobot(FakeRobot(), SafetyLimits(workspace_mm=((-5, 5), (-5, 5), (-5, 10))))
    safe.move_relative([1.0, 0, 0])
    for _ in range(3):
        safe.move_relative([1.0, 0, 0])
    with pytest.raises(SafetyError, match="workspace"):
        safe.move_relative([1.5, 0, 0])
    assert safe.events[0].kind == "workspace" and safe.events[0].value == pytest.approx(5.5)


def test_force_limit_checked_at_every_sample():
    # the reactive check alone (no margin, no look-ahead): 38 N passes, 42 N stops
    robot = FakeRobot(start_mm=(5.0, 0.0, 0.0))  # on the plate, away from the hole
    limits = SafetyLimits(max_force_n=40.0, force_margin_n=0.0, force_predict_samples=0)
    safe = SafeRobot(robot, limits)
    safe.move_relative([0, 0, -1.9])  # 38 N: allowed
    safe.step(0.02)
    assert safe.peak_force == pytest.approx(38.0)
    safe.move_relative([0, 0, -0.2])  # 42 N
    with pytest.raises(SafetyError, match="40"):
        safe.step(0.02)
    ev = safe.events[0]
    assert ev.kind == "force" and ev.value == pytest.approx(42.0) and ev.limit == 40.0
    assert robot.wrench()[2] == 0.0  # retracted off the plate


def test_protective_force_stop_acts_before_the_limit():
    # default limits: the stop extrapolates the last rise one sample ahead against
    # max_force_n - 1.5 N, so a press rising 2 N per command never reaches 40 N
    robot = FakeRobot(start_mm=(5.0, 0.0, 0.0))
    safe = SafeRobot(robot, SafetyLimits(max_force_n=40.0))
    with pytest.raises(SafetyError, match="protective stop"):
        for _ in range(30):
            safe.move_relative([0, 0, -0.1])  # +2 N
            safe.step(0.01)
    ev = safe.events[0]
    assert ev.kind == "force" and ev.limit == pytest.approx(38.5)
    assert 36.0 <= ev.value <= 38.5  # rising 2 N a command: the next would pass 38.5 N
    assert safe.peak_force <= 40.0  # the true limit was never passed
    # a slow press to 37 N (0.5 N per sample) and a steady 37 N do not stop
    robot = FakeRobot(start_mm=(5.0, 0.0, 0.0))
    safe = SafeRobot(robot, SafetyLimits(max_force_n=40.0))
    for _ in range(74):
        safe.move_relative([0, 0, -0.025])
        safe.step(0.002)
    safe.step(0.1)
    assert not safe.stopped and safe.peak_force == pytest.approx(37.0)


def test_force_prediction_limits_are_validated():
    with pytest.raises(ConfigError, match="force_predict_samples"):
        SafetyLimits(force_predict_samples=-1)
    with pytest.raises(ConfigError, match="force_margin_n"):
        SafetyLimits(force_margin_n=40.0)


def test_nan_command_and_nan_reading_stop():
    safe = SafeRobot(FakeRobot())
    with pytest.raises(SafetyError, match="not finite"):
        safe.move_relative([np.nan, 0, 0])
    assert safe.counts()["non_finite"] == 1
    safe = SafeRobot(FakeRobot(nan_wrench_after_s=0.01))
    with pytest.raises(SafetyError, match="wrench"):
        safe.step(0.05)


def test_watchdog_on_stale_sensor_data():
    safe = SafeRobot(FakeRobot(stale_after_s=0.01), SafetyLimits(max_sensor_age_s=0.02))
    with pytest.raises(SafetyError, match="old"):
        safe.step(0.1)
    ev = safe.events[0]
    assert ev.kind == "stale_sensor" and 0.02 < ev.value < 0.03


def test_limits_validate():
    with pytest.raises(ConfigError, match="max_force_n"):
        SafetyLimits(max_force_n=-1)
    with pytest.raises(ConfigError, match="workspace_mm"):
        SafetyLimits(workspace_mm=((0, 1), (1, 0), (0, 1)))


class _Scripted(ClockedFake):
    """F/T |Fz| and the independent monitor's |Fz| scripted per sample (then the last)."""

    channel_names = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")

    def __init__(self, ft, monitor):
        self.ft, self.mon, self.t, self.k = list(ft), list(monitor), 0.0, 0

    def step(self, seconds):
        self.t += seconds
        self.k += 1

    def _at(self, seq):
        return np.array([0, 0, seq[min(self.k, len(seq)) - 1], 0, 0, 0], dtype=float)

    def wrench(self):
        return self._at(self.ft)

    def force_monitor(self):
        return self._at(self.mon)

    def pose(self):
        return np.zeros(6)

    def move_relative(self, d):
        pass


def test_a_single_ft_spike_the_monitor_contradicts_is_an_outlier_not_a_stop():
    press = [30.0] * 5
    # one 55 N sample (a 25 N spike on a 30 N press), the monitor steady at 30 N: skipped
    safe = SafeRobot(_Scripted(press + [55.0] + press, [30.0]))
    safe.step(0.022)
    assert not safe.stopped and safe.outliers == 1
    # the sample after the spike is no "rise" against the spike, nor is a later spike one
    safe = SafeRobot(_Scripted(press + [55.0, 30.0, 30.0, 55.0, 30.0], [30.0]))
    safe.step(0.02)
    assert not safe.stopped and safe.outliers == 2
    # two in a row pass (outlier_samples=2), the third stops; with outlier_samples=1 the second
    safe = SafeRobot(_Scripted(press + [55.0, 55.0] + press, [30.0]))
    safe.step(0.02)
    assert not safe.stopped and safe.outliers == 2
    for n in (1, 2):
        safe = SafeRobot(_Scripted(press + [55.0] * (n + 1), [30.0]), SafetyLimits(outlier_samples=n))
        with pytest.raises(SafetyError, match="exceeds max_force_n"):
            safe.step(0.02)
        assert safe.outliers == n and safe.counts()["force"] == 1
    # the monitor agrees (a real over-force loads both channels): stop at once
    safe = SafeRobot(_Scripted(press + [55.0], [30.0] * 5 + [52.0]))
    with pytest.raises(SafetyError):
        safe.step(0.02)
    assert safe.outliers == 0 and safe.counts()["force"] == 1
    # the monitor near its own stop level (39 N) is no contradiction, even though the two differ
    safe = SafeRobot(_Scripted(press + [46.0], [30.0] * 5 + [39.5]))
    with pytest.raises(SafetyError):
        safe.step(0.02)
    assert safe.outliers == 0
    # a spike the monitor explains within max_force_mismatch_n (5 N) is not an outlier
    safe = SafeRobot(_Scripted(press + [39.0], [30.0] * 5 + [35.0]))
    with pytest.raises(SafetyError, match="protective stop"):
        safe.step(0.02)
    # no second channel, or outlier_samples=0: every reading over the stop level stops
    for limits, robot in ((SafetyLimits(outlier_samples=0), _Scripted(press + [55.0], [30.0])),
                          (SafetyLimits(), FakeRobot(start_mm=(5.0, 0.0, -2.1)))):  # fmt: skip
        safe = SafeRobot(robot, limits)
        with pytest.raises(SafetyError):
            safe.step(0.02)
        assert safe.outliers == 0
    with pytest.raises(ConfigError, match="outlier_samples"):
        SafetyLimits(outlier_samples=-1)


class _Pushed(ClockedFake):
    """A TCP that follows its commands exactly but is pushed along x at ``push_mm_s`` from
    ``push_at_s`` on (a contact, or an arm straying from its reference), and that a
    protective stop brings to rest only after coasting ``coast_s`` at that speed."""

    def __init__(self, push_mm_s=5.0, push_at_s=0.1, coast_s=0.02):
        self.t = 0.0
        self.cmd = np.zeros(3)
        self.offset = 0.0
        self.push, self.push_at, self.coast = push_mm_s, push_at_s, coast_s
        self.stopped_at = None
        self.true_max_x = 0.0

    def pose(self):
        return np.array([self.cmd[0] + self.offset, self.cmd[1], self.cmd[2], 0, 0, 0])

    def move_relative(self, d):
        self.cmd = self.cmd + np.asarray(d, dtype=float)

    def protective_stop(self):
        self.stopped_at = self.t

    def step(self, seconds):
        self.t += seconds
        moving = self.t > self.push_at and (self.stopped_at is None or self.t <= self.stopped_at + self.coast)  # fmt: skip
        if moving:
            self.offset += self.push * seconds
        self.true_max_x = max(self.true_max_x, float(self.pose()[0]))


def test_the_measured_pose_stop_catches_a_push_past_a_command_inside_the_workspace():
    ws = ((-5.0, 5.0), (-5.0, 5.0), (-5.0, 10.0))
    commands = SafetyLimits(workspace_mm=ws)  # the commanded target alone
    watched = SafetyLimits(workspace_mm=ws, workspace_margin_mm=0.4, stop_horizon_s=0.05)
    outcome = {}
    for name, lim in (("commands", commands), ("watched", watched)):
        robot = _Pushed()
        safe = SafeRobot(robot, lim)
        for _ in range(3):
            safe.move_relative([1.5, 0, 0])  # 4.5 mm, inside both: 4.5 <= 5 - 0.4
        try:
            safe.step(0.5)  # pushed 5 mm/s from 0.1 s on: 4.5 mm + 2 mm
        except SafetyError as e:
            outcome[name] = str(e)
        assert safe.target[0] == pytest.approx(4.5)
        outcome[name + "_x"] = robot.true_max_x
    assert "commands" not in outcome and outcome["commands_x"] > 6.0  # the old failure
    assert "protective stop: measured x" in outcome["watched"]
    # it stops when x + 5 mm/s * 0.05 s passes 5 - 0.2 mm and coasts 0.1 mm: inside 5 mm
    assert 4.5 < outcome["watched_x"] <= 5.0 - 0.2 + 0.1 + 1e-6


def test_commands_keep_the_workspace_margin_inside_the_limit():
    lim = SafetyLimits(workspace_mm=((-5, 5), (-5, 5), (-5, 10)), workspace_margin_mm=0.5)
    assert lim.commanded_workspace() == ((-4.5, 4.5), (-4.5, 4.5), (-4.5, 9.5))
    safe = SafeRobot(FakeRobot(), lim)
    safe.move_relative([1.5, 0, 0])
    safe.move_relative([1.5, 0, 0])
    safe.move_relative([1.5, 0, 0])  # 4.5: on the commanded bound
    with pytest.raises(SafetyError, match="less the 0.5 mm margin"):
        safe.move_relative([0.1, 0, 0])
    assert safe.events[0].value == pytest.approx(4.6) and safe.events[0].limit == 4.5
    for bad in (-0.1, 5.0, True, "1"):
        with pytest.raises(ConfigError, match="workspace_margin_mm"):
            SafetyLimits(workspace_mm=((-5, 5), (-5, 5), (-5, 10)), workspace_margin_mm=bad)
    for bad in (-1.0, float("inf"), True):
        with pytest.raises(ConfigError, match="stop_horizon_s"):
            SafetyLimits(stop_horizon_s=bad)


def test_a_non_finite_measured_pose_stops_when_the_pose_is_watched():
    class NanPose(_Pushed):
        def pose(self):
            return np.full(6, np.nan) if self.t > 0.01 else super().pose()

    safe = SafeRobot(NanPose(), SafetyLimits(stop_horizon_s=0.05))
    with pytest.raises(SafetyError, match="measured pose is not finite"):
        safe.step(0.1)
    assert safe.counts()["non_finite"] == 1
