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
