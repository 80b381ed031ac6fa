"""A contract test kit for :class:`~assemblykit.control.robot.Robot` implementations.

The strategies rely on more than the protocol's method names: poses in mm and rad in the
task frame, a relative move that moves the tool by the commanded delta, a tared wrench,
histories shaped ``(channels, n)``, a clock that advances by what :meth:`step` was asked
for and sensor samples that are fresh. :func:`check_robot` exercises a robot (the twin, or
a user's driver on a real arm in free air) and returns one :class:`CheckResult` per
property; :func:`assert_robot_contract` turns failures into one ``AssertionError`` for
pytest::

    from assemblykit.control.contract import assert_robot_contract

    def test_my_driver_meets_the_contract():
        assert_robot_contract(lambda: MyDriver(host="192.168.0.10"))

The checks move the tool: start the robot in free air, at least ``2 * move_mm`` away from
any obstacle, with the wrench tared. The last check wraps the robot in
:class:`~assemblykit.control.safety.SafeRobot`, which retracts ``retract_mm`` (3 mm) up
after refusing a NaN command.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from assemblykit.control.robot import Robot
from assemblykit.errors import SafetyError

__all__ = ["CHECKS", "CheckResult", "assert_robot_contract", "check_robot"]

#: Names of the checks, in the order :func:`check_robot` runs them.
CHECKS = (
    "protocol",
    "pose",
    "pose_units",
    "wrench",
    "joint_torques",
    "history",
    "time",
    "sensor_time",
    "move_relative",
    "safety_nan",
)


@dataclass(frozen=True)
class CheckResult:
    """Outcome of one contract check.

    Attributes
    ----------
    name : str
        One of :data:`CHECKS`.
    passed : bool
    message : str
        What was measured (passed) or what is wrong and what was expected (failed).
    """

    name: str
    passed: bool
    message: str

    def __bool__(self) -> bool:
        return self.passed

    def __str__(self) -> str:
        return f"[{'pass' if self.passed else 'FAIL'}] {self.name}: {self.message}"


class _Failed(Exception):
    """A check's assertion (message = what is wrong)."""


def _need(cond: bool, message: str) -> None:
    if not cond:
        raise _Failed(message)


def _vector(value: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise _Failed(f"{what} is not numeric ({exc})") from None
    _need(arr.shape == shape, f"{what} has shape {arr.shape}; expected {shape}")
    _need(bool(np.isfinite(arr).all()), f"{what} is not finite: {arr.tolist()}")
    return arr


class _CommandSpy:
    """Passes everything to ``robot``; records the moves that reach it."""

    def __init__(self, robot: Any):
        self._robot = robot
        self.moves: list[np.ndarray] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self._robot, name)

    def move_relative(self, delta_mm: Any) -> None:
        self.moves.append(np.array(delta_mm, dtype=float, copy=True))
        self._robot.move_relative(delta_mm)


def check_robot(
    robot: Any,
    *,
    move_mm: tuple[float, float, float] = (0.5, -0.5, 0.5),
    move_tolerance_mm: float = 0.15,
    settle_s: float = 0.3,
    step_s: float = 0.02,
    free_air_force_n: float = 2.0,
    free_air_torque_nm: float = 0.2,
    max_sensor_age_s: float = 0.05,
    history_samples: int = 10,
    workspace_mm: float = 1000.0,
    safety: bool = True,
) -> list[CheckResult]:
    """Run the Robot contract checks on ``robot``; return one result per check.

    Parameters
    ----------
    robot : Robot
        Started in free air (nothing within ``2 * |move_mm|``), wrench tared.
    move_mm : 3 floats, default (0.5, -0.5, 0.5)
        Test move [mm] (task frame); it is commanded, then commanded back.
    move_tolerance_mm : float, default 0.15
        Allowed deviation per axis of the measured displacement from ``move_mm``, after
        ``settle_s`` of :meth:`step`.
    settle_s : float, default 0.3
        Time given to the move (a controller's motion and settling).
    step_s : float, default 0.02
        The control cycle used for the clock checks (seed 001: 20 ms).
    free_air_force_n, free_air_torque_nm : float, default 2 N, 0.2 N·m
        Largest ``|F|`` / ``|M|`` of the tared wrench in free air.
    max_sensor_age_s : float, default 0.05
        Largest ``time() - sensor_time()`` after a step (the safety layer's watchdog).
    history_samples : int, default 10
        Window length asked of :meth:`history` (with 1).
    workspace_mm : float, default 1000
        Largest plausible ``|x|, |y|, |z|`` of the TCP in the task frame [mm].
    safety : bool, default True
        Run ``safety_nan`` (wraps the robot in :class:`SafeRobot`; it retracts 3 mm up).

    Returns
    -------
    list of CheckResult
        In the order of :data:`CHECKS` (``safety_nan`` left out when ``safety=False``). A
        check that raised is a failure whose message names the exception.
    """
    results: list[CheckResult] = []

    def run(name: str, fn: Callable[[], str]) -> None:
        try:
            results.append(CheckResult(name, True, fn()))
        except _Failed as exc:
            results.append(CheckResult(name, False, str(exc)))
        except Exception as exc:  # noqa: BLE001 - a driver's exception is a failed check
            results.append(CheckResult(name, False, f"raised {type(exc).__name__}: {exc}"))

    move = np.asarray(move_mm, dtype=float).reshape(3)

    def protocol() -> str:
        missing = [m for m in ("channel_names", "sample_rate", *_METHODS) if not hasattr(robot, m)]
        _need(not missing, f"missing members of the Robot protocol: {missing}")
        _need(isinstance(robot, Robot), "not a Robot (runtime protocol check failed)")
        names = robot.channel_names
        _need(
            isinstance(names, tuple) and len(names) > 0 and all(isinstance(n, str) for n in names),
            f"channel_names must be a non-empty tuple of str; got {names!r}",
        )
        _need(len(set(names)) == len(names), f"channel_names are not unique: {names}")
        rate = robot.sample_rate
        _need(
            isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0,
            f"sample_rate must be a finite number > 0 [Hz]; got {rate!r}",
        )
        return f"{len(names)} channels at {float(rate):g} Hz"

    def pose() -> str:
        p = _vector(robot.pose(), (6,), "pose()")
        return f"pose {np.round(p, 3).tolist()}"

    def pose_units() -> str:
        p = _vector(robot.pose(), (6,), "pose()")
        far = np.abs(p[:3]).max()
        _need(
            far <= workspace_mm,
            f"pose position {p[:3].tolist()} is over {workspace_mm:g} mm from the task frame's "
            "origin: positions must be in mm relative to the hole/receptacle (not the base, "
            "not in µm)",
        )
        angle = float(np.linalg.norm(p[3:]))
        _need(
            angle <= math.pi + 1e-6,
            f"pose rotation vector has norm {angle:.3f} > pi: rotations must be a rotation "
            "vector in rad (not degrees)",
        )
        return f"|xyz| max {far:.3f} mm, rotation {angle:.4f} rad"

    def wrench() -> str:
        w = _vector(robot.wrench(), (6,), "wrench()")
        f, m = float(np.linalg.norm(w[:3])), float(np.linalg.norm(w[3:]))
        _need(
            f <= free_air_force_n and m <= free_air_torque_nm,
            f"wrench() in free air is |F| = {f:.2f} N, |M| = {m:.3f} N·m (allowed "
            f"{free_air_force_n:g} N, {free_air_torque_nm:g} N·m): is it tared (gravity of the "
            "tool removed) and in N / N·m?",
        )
        return f"free air |F| {f:.3f} N, |M| {m:.4f} N·m"

    def joint_torques() -> str:
        out = robot.joint_torques()
        _need(
            isinstance(out, tuple) and len(out) == 2,
            f"joint_torques() must return (tau_ext, tau_in); got {type(out).__name__}",
        )
        a, b = (np.asarray(x, dtype=float) for x in out)
        _need(
            a.ndim == 1 and a.shape == b.shape and a.size > 0,
            f"joint_torques() arrays must be 1-D of equal length; got {a.shape} and {b.shape}",
        )
        _need(bool(np.isfinite(a).all() and np.isfinite(b).all()), "joint torques not finite")
        return f"{a.size} joints"

    def history() -> str:
        c = len(robot.channel_names)
        for n in (1, history_samples):
            h = np.asarray(robot.history(n), dtype=float)
            _need(
                h.shape == (c, n),
                f"history({n}) has shape {h.shape}; expected (len(channel_names), n) = {(c, n)}",
            )
            _need(bool(np.isfinite(h).all()), f"history({n}) holds non-finite values")
        return f"({c}, {history_samples})"

    def clock() -> str:
        t0 = float(robot.time())
        _need(math.isfinite(t0), f"time() is not finite: {t0}")
        _need(float(robot.time()) >= t0, "time() went backwards between two calls")
        tol = max(1.5 / float(robot.sample_rate), 0.1 * step_s)
        times = [t0]
        for _ in range(5):
            robot.step(step_s)
            times.append(float(robot.time()))
        dts = np.diff(times)
        _need(
            bool((dts > 0).all()),
            f"time() does not advance with step({step_s}): times {np.round(times, 5).tolist()}",
        )
        bad = dts[np.abs(dts - step_s) > tol]
        _need(
            bad.size == 0,
            f"step({step_s}) advanced time() by {np.round(dts, 5).tolist()} s; expected "
            f"{step_s} ± {tol:.4f} s (is time() in seconds?)",
        )
        return f"step({step_s}) advanced {dts.mean():.5f} s on average"

    def sensor_time() -> str:
        ages = []
        stamps = []
        for _ in range(3):
            robot.step(step_s)
            t, ts = float(robot.time()), float(robot.sensor_time())
            _need(math.isfinite(ts), f"sensor_time() is not finite: {ts}")
            _need(ts <= t + 1e-9, f"sensor_time() {ts:.6f} s is after time() {t:.6f} s")
            ages.append(t - ts)
            stamps.append(ts)
        _need(
            max(ages) <= max_sensor_age_s,
            f"sensor data is {max(ages) * 1e3:.1f} ms old after step() (the watchdog allows "
            f"{max_sensor_age_s * 1e3:.0f} ms): sensor_time() must stamp the newest sample",
        )
        _need(
            bool((np.diff(stamps) > 0).all()),
            f"sensor_time() does not advance with step(): {np.round(stamps, 5).tolist()}",
        )
        return f"age <= {max(ages) * 1e3:.2f} ms"

    def move_relative() -> str:
        p0 = _vector(robot.pose(), (6,), "pose()")
        robot.move_relative(move.copy())
        robot.step(settle_s)
        p1 = _vector(robot.pose(), (6,), "pose()")
        got = p1[:3] - p0[:3]
        robot.move_relative(-move)
        robot.step(settle_s)
        err = np.abs(got - move)
        if err.max() > move_tolerance_mm:
            hint = ""
            ratio = float(np.dot(got, move) / np.dot(move, move))
            if abs(ratio - 1e-3) < 3e-4:
                hint = ": the pose moved 1000x less than commanded; pose() seems to be in metres"
            elif abs(ratio - 1e3) < 3e2:
                hint = ": the pose moved 1000x more than commanded; is move_relative in metres?"
            elif ratio < -0.5:
                hint = ": the pose moved against the command (frame axes flipped?)"
            raise _Failed(
                f"move_relative({move.tolist()}) mm moved the pose by {np.round(got, 4).tolist()} "
                f"mm after {settle_s} s (tolerance {move_tolerance_mm} mm per axis){hint}"
            )
        return f"moved {np.round(got, 4).tolist()} mm (error {err.max():.4f} mm)"

    def safety_nan() -> str:
        from assemblykit.control.safety import SafeRobot

        spy = _CommandSpy(robot)
        safe = SafeRobot(spy)
        refused = False
        try:
            safe.move_relative([math.nan, 0.0, 0.0])
        except SafetyError:
            refused = True
        _need(refused, "SafeRobot accepted a NaN command")
        bad = [m.tolist() for m in spy.moves if not np.isfinite(m).all()]
        _need(not bad, f"a non-finite command reached the robot: {bad}")
        _need(safe.counts()["non_finite"] == 1, f"safety events: {safe.counts()}")
        p = _vector(robot.pose(), (6,), "pose() after the retraction")
        return f"refused and retracted (pose z {p[2]:.2f} mm)"

    checks: list[tuple[str, Callable[[], str]]] = [
        ("protocol", protocol),
        ("pose", pose),
        ("pose_units", pose_units),
        ("wrench", wrench),
        ("joint_torques", joint_torques),
        ("history", history),
        ("time", clock),
        ("sensor_time", sensor_time),
        ("move_relative", move_relative),
    ]
    if safety:
        checks.append(("safety_nan", safety_nan))
    for name, fn in checks:
        run(name, fn)
    return results


_METHODS = (
    "pose",
    "wrench",
    "joint_torques",
    "history",
    "time",
    "sensor_time",
    "move_relative",
    "step",
)


def assert_robot_contract(robot_factory: Callable[[], Any], **options: Any) -> list[CheckResult]:
    """Build a robot with ``robot_factory()`` and assert it passes :func:`check_robot`.

    Parameters
    ----------
    robot_factory : callable
        Returns a fresh robot in free air (see :func:`check_robot`).
    **options
        Passed to :func:`check_robot`.

    Returns
    -------
    list of CheckResult
        All passed.

    Raises
    ------
    AssertionError
        Listing every failed check with what was measured and what was expected.
    """
    results = check_robot(robot_factory(), **options)
    failed = [r for r in results if not r.passed]
    if failed:
        raise AssertionError(
            f"the robot fails {len(failed)} of {len(results)} Robot contract checks:\n"
            + "\n".join(str(r) for r in failed)
        )
    return results
