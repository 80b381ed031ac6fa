"""The Robot protocol: the only door through which a strategy reaches a robot.

A robot here is what a strategy needs of a force-controlled arm at its control cycle, in
the **task frame** (origin at the nominal top centre of the hole or receptacle, axes
parallel to the plate, z up), lengths in mm:

- ``pose()`` -> ``(6,)``: TCP position x, y, z [mm] and rotation vector rx, ry, rz [rad];
- ``move_relative(delta_mm)``: shift the commanded TCP position by ``(dx, dy, dz)`` [mm]
  (the arm's own Cartesian impedance follows it; a real driver would send a relative
  Cartesian motion);
- ``wrench()`` -> ``(6,)``: tared Fx, Fy, Fz [N], Mx, My, Mz [N·m] that the environment
  applies to the tool, so pressing down reads ``Fz > 0``;
- ``joint_torques()`` -> ``(tau_ext (7,), tau_in (7,))`` [N·m];
- ``history(n)`` -> ``(len(channel_names), n)``: the newest ``n`` sensor samples, newest
  last (what a windowed predictor needs);
- ``time()`` [s] and ``sensor_time()`` [s] (time stamp of the newest sensor sample, which
  the safety watchdog compares with ``time()``);
- ``step(seconds)``: let the robot run for that long (the twin integrates its physics; a
  real driver would wait for the next cycle).

The twin implements it (:mod:`assemblykit.control.twin_robot`); a real driver would too.
Safety limits are not the robot's job: :class:`assemblykit.control.safety.SafeRobot` sits
between every strategy and the robot.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Robot", "history_window"]


@runtime_checkable
class Robot(Protocol):
    """A force-controlled arm as the strategies see it (see the module docstring)."""

    #: Names of the rows of :meth:`history` (e.g. seed 001 Eq. 1's 20 channels).
    channel_names: tuple[str, ...]
    #: Sensor samples per second.
    sample_rate: float

    def pose(self) -> np.ndarray: ...

    def wrench(self) -> np.ndarray: ...

    def joint_torques(self) -> tuple[np.ndarray, np.ndarray]: ...

    def history(self, n: int) -> np.ndarray: ...

    def time(self) -> float: ...

    def sensor_time(self) -> float: ...

    def move_relative(self, delta_mm: np.ndarray) -> None: ...

    def step(self, seconds: float) -> None: ...


def history_window(rows: Iterable[np.ndarray], n: int) -> np.ndarray:
    """The last ``n`` sensor rows as ``(channels, n)`` for :meth:`Robot.history`; with fewer
    rows (right after the start) the oldest one is repeated at the front."""
    n = int(n)
    h = np.array(list(rows)[-n:]).T
    if h.shape[1] < n:
        h = np.concatenate([np.repeat(h[:, :1], n - h.shape[1], axis=1), h], axis=1)
    return h
