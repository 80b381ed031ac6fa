"""A fake Robot: a point TCP over a rigid plate with a round hole (no physics engine).

The commanded target moves by exactly the commanded deltas; the TCP follows it except
where the plate stops it (z = 0 outside the hole's capture radius, the floor at
``-hole_depth`` inside); the contact force is the impedance ``stiffness * penetration``.
History channels are Eq.-1-like: 7 "joint torques" linear in the TCP position (so a linear
model can predict the error from them) and the wrench.
"""

from __future__ import annotations

import numpy as np

CHANNELS = tuple(f"tau_in{i + 1}" for i in range(7)) + ("Fx", "Fy", "Fz", "Mx", "My", "Mz")


class ClockedFake:
    """What the small fake robots share: a clock that ``step`` advances, sensor data that
    is always fresh, and zero F/T, joint-torque and history readings (override as needed)."""

    sample_rate = 500.0
    n_joints = 6

    def time(self):
        return self.t

    def sensor_time(self):
        return self.t

    def step(self, seconds):
        self.t += seconds

    def wrench(self):
        return np.zeros(6)

    def joint_torques(self):
        return np.zeros(self.n_joints), np.zeros(self.n_joints)

    def history(self, n):
        return np.zeros((6, n))


class FakeRobot:
    sample_rate = 500.0
    channel_names = CHANNELS

    def __init__(
        self,
        start_mm=(0.0, 0.0, 2.0),
        hole_mm=(0.0, 0.0),
        *,
        capture_mm: float = 0.6,
        hole_depth_mm: float = 3.0,
        stiffness_n_per_mm: float = 20.0,
        stale_after_s: float | None = None,
        nan_wrench_after_s: float | None = None,
    ):
        self.cmd = np.asarray(start_mm, dtype=float).copy()
        self.hole = np.asarray(hole_mm, dtype=float)
        self.capture = capture_mm
        self.depth = hole_depth_mm
        self.k = stiffness_n_per_mm
        self.t = 0.0
        self.t_sensor = 0.0
        self.stale_after = stale_after_s
        self.nan_after = nan_wrench_after_s
        self.mix = np.random.default_rng(0).normal(size=(7, 2))
        self._hist = [self._row()]

    # ---- physics -------------------------------------------------------------------------
    def _floor(self) -> float:
        over = np.hypot(*(self.cmd[:2] - self.hole)) <= self.capture
        return -self.depth if over else 0.0

    def pose(self):
        return np.array([self.cmd[0], self.cmd[1], max(self.cmd[2], self._floor()), 0, 0, 0])

    def wrench(self):
        if self.nan_after is not None and self.t >= self.nan_after:
            return np.full(6, np.nan)
        fz = self.k * max(0.0, self._floor() - self.cmd[2])
        return np.array([0.0, 0.0, fz, 0.0, 0.0, 0.0])

    def joint_torques(self):
        tau = self.mix @ (self.pose()[:2] - self.hole)
        return tau.copy(), tau.copy()

    def _row(self):
        return np.concatenate([self.joint_torques()[1], self.wrench()])

    def history(self, n):
        h = np.array(self._hist[-n:]).T
        if h.shape[1] < n:
            h = np.concatenate([np.repeat(h[:, :1], n - h.shape[1], axis=1), h], axis=1)
        return h

    def time(self):
        return self.t

    def sensor_time(self):
        return self.t_sensor

    def move_relative(self, delta):
        self.cmd = self.cmd + np.asarray(delta, dtype=float)

    def step(self, seconds):
        self.t += seconds
        if self.stale_after is None or self.t < self.stale_after:
            self.t_sensor = self.t
        self._hist.append(self._row())
        del self._hist[:-64]


class LinearPredictor:
    """A 'regressor' that inverts the fake robot's joint-torque mix exactly (or returns NaN)."""

    kind = "regressor"
    window = 1

    def __init__(self, robot: FakeRobot, *, nan: bool = False, scale: float = 1.0):
        self.pinv = np.linalg.pinv(robot.mix)
        self.nan = nan
        self.scale = scale

    def __call__(self, history, channel_names):
        from assemblykit.control import Prediction

        if self.nan:
            return Prediction("regressor", error_mm=np.array([np.nan, np.nan]))
        return Prediction("regressor", error_mm=self.scale * (self.pinv @ history[:7, -1]))
