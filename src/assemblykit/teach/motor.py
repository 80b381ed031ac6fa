"""Motor layer of the teaching arm: CubeMars AK units, homing and teaching mode.

Everything here talks to a small joint-level interface, :class:`JointBus` (read joint
states, command a duty cycle / current / position, zero an encoder), so the same homing
and teaching routines drive the twin (:class:`SimJointBus`) or a real driver. The CAN
framing of the AK drivers (servo and MIT mode) and a :class:`JointBus` over python-can are in
:mod:`assemblykit.teach.can` (``CanJointBus``; ``VirtualAkMotor`` answers on a virtual bus).

Unit conversions (seed 004 §2.3.1): the AK drivers take and report velocity in electrical
RPM of the motor rotor, ``ERPM = RPM_output * gear_ratio * pole_pairs``; the seed's driver
converts commands from output-shaft RPM and feedback back. Output torque from the q-axis
current is ``tau = gear_ratio * kt * I`` (``kt`` the rotor-side torque constant, 1 / Kv).

Motor table (CubeMars datasheets; pole pairs and kt as the open-source AK drivers use them):

========  =====  ==========  ===========  ==================
model     gear   pole pairs  kt (N m/A)   rated / peak (N m)
========  =====  ==========  ===========  ==================
AK80-64   64     21          0.119        48 / 120
AK70-10   10     21          0.095        8.3 / 24.8
AK60-6    6      14          0.068        3 / 9
========  =====  ==========  ===========  ==================

Homing (§2.3.3): each joint in turn is driven at low duty toward its mechanical stop; the
stop is detected when the measured speed stays below a threshold for a few samples after
the joint has moved; the joint then moves by a predefined offset (stop -> zero) and that
position becomes the origin. A joint that never stops within the timeout, never starts
moving, or ends away from zero raises :class:`HomingError`.

Teaching mode (§2.3.4): brake currents 0.3, 0.3, 0.2, 0.15 A on joints 3-6 resist the
operator's motion; joints 1-2 (64:1) hold by their own gear friction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from assemblykit.errors import ConfigError, SafetyError


@dataclass(frozen=True)
class MotorSpec:
    """One CubeMars AK model."""

    model: str
    gear_ratio: float
    pole_pairs: int
    kt: float  # rotor-side torque constant, N m / A
    rated_torque: float  # output side, N m
    peak_torque: float


AK_MOTORS: dict[str, MotorSpec] = {
    m.model: m
    for m in (
        MotorSpec("AK80-64", 64.0, 21, 0.119, 48.0, 120.0),
        MotorSpec("AK70-10", 10.0, 21, 0.095, 8.3, 24.8),
        MotorSpec("AK60-6", 6.0, 14, 0.068, 3.0, 9.0),
    )
}
#: Joint -> motor model (seed 004 §2.2.1).
JOINT_MOTORS = ("AK80-64", "AK80-64", "AK70-10", "AK70-10", "AK60-6", "AK60-6")
#: Teaching-mode brake currents per joint, A (seed 004 §2.3.4).
BRAKE_CURRENTS = (0.0, 0.0, 0.3, 0.3, 0.2, 0.15)


def motor(name_or_joint: str | int) -> MotorSpec:
    """The :class:`MotorSpec` of a model name or a joint index (0-based)."""
    if isinstance(name_or_joint, int | np.integer):
        return AK_MOTORS[JOINT_MOTORS[int(name_or_joint)]]
    try:
        return AK_MOTORS[name_or_joint]
    except KeyError:
        raise ConfigError(f"unknown motor {name_or_joint!r}; known: {sorted(AK_MOTORS)}") from None


def rpm_to_erpm(rpm: np.ndarray | float, spec: MotorSpec) -> np.ndarray | float:
    """Output-shaft RPM -> electrical RPM of the rotor."""
    return rpm * (spec.gear_ratio * spec.pole_pairs)


def erpm_to_rpm(erpm: np.ndarray | float, spec: MotorSpec) -> np.ndarray | float:
    """Electrical RPM of the rotor -> output-shaft RPM."""
    return erpm / (spec.gear_ratio * spec.pole_pairs)


def rad_s_to_rpm(omega: np.ndarray | float) -> np.ndarray | float:
    return np.asarray(omega) * 60.0 / (2 * math.pi)


def rpm_to_rad_s(rpm: np.ndarray | float) -> np.ndarray | float:
    return np.asarray(rpm) * 2 * math.pi / 60.0


def current_to_torque(current: np.ndarray | float, spec: MotorSpec) -> np.ndarray | float:
    """q-axis current (A) -> output torque (N m)."""
    return np.asarray(current) * spec.kt * spec.gear_ratio


def torque_to_current(torque: np.ndarray | float, spec: MotorSpec) -> np.ndarray | float:
    """Output torque (N m) -> q-axis current (A)."""
    return np.asarray(torque) / (spec.kt * spec.gear_ratio)


# ---------------------------------------------------------------------- joint interface


@dataclass
class JointState:
    """What the drivers report for every joint: output-side rad, rad/s and A."""

    position: np.ndarray
    velocity: np.ndarray
    current: np.ndarray


class JointBus(Protocol):
    """The joint-level door to motors (a CAN driver on the robot, :class:`SimJointBus` here)."""

    n_joints: int

    def read(self) -> JointState: ...

    def command_duty(self, joint: int, duty: float) -> None: ...

    def command_current(self, joint: int, current: float) -> None: ...

    def command_position(self, joint: int, position: float) -> None: ...

    def set_zero(self, joint: int) -> None: ...

    def wait(self, seconds: float) -> None:
        """Let ``seconds`` pass (real time on hardware, simulated time on the twin)."""
        ...


@dataclass
class SimJointBus:
    """Joint-level twin: per-joint rotor dynamics with hard mechanical stops.

    Each joint is an output inertia with viscous friction driven by a duty-cycle speed
    loop (no-load speed proportional to duty), a current (torque) command or a stiff
    position loop; the mechanical stops sit ``stop_margin`` beyond the URDF limits. The
    encoder reads ``true position - offset`` where ``offset`` (unknown at power-up) is what
    homing must find.

    Parameters
    ----------
    lower, upper : array of shape (n,)
        Joint limits (rad); stops at ``lower - stop_margin`` / ``upper + stop_margin``.
    offset : array of shape (n,)
        Encoder offset at power-up (rad).
    has_stop : array of bool, optional
        False simulates a joint whose stop is never reached (broken bracket, free spin).
    dt : float
        Integration step (s).
    """

    lower: np.ndarray
    upper: np.ndarray
    offset: np.ndarray
    has_stop: np.ndarray | None = None
    stop_margin: float = math.radians(5.0)
    dt: float = 0.001
    no_load_speed: float = 2.0  # rad/s at duty 1
    time: float = 0.0
    _q: np.ndarray = field(init=False)
    _v: np.ndarray = field(init=False)
    _i: np.ndarray = field(init=False)
    _mode: list = field(init=False)
    _cmd: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.lower = np.asarray(self.lower, float)
        self.upper = np.asarray(self.upper, float)
        self.offset = np.asarray(self.offset, float)
        self.n_joints = len(self.lower)
        self.has_stop = (
            np.ones(self.n_joints, bool) if self.has_stop is None else np.asarray(self.has_stop)
        )
        self._q = np.zeros(self.n_joints)
        self._v = np.zeros(self.n_joints)
        self._i = np.zeros(self.n_joints)
        self._mode = ["position"] * self.n_joints
        self._cmd = np.zeros(self.n_joints)

    @property
    def true_position(self) -> np.ndarray:
        return self._q.copy()

    def read(self) -> JointState:
        return JointState(self._q - self.offset, self._v.copy(), self._i.copy())

    def command_duty(self, joint: int, duty: float) -> None:
        self._mode[joint], self._cmd[joint] = "duty", float(np.clip(duty, -1, 1))

    def command_current(self, joint: int, current: float) -> None:
        self._mode[joint], self._cmd[joint] = "current", float(current)

    def command_position(self, joint: int, position: float) -> None:
        self._mode[joint], self._cmd[joint] = "position", float(position) + self.offset[joint]

    def set_zero(self, joint: int) -> None:
        self.offset[joint] = self._q[joint]

    def wait(self, seconds: float) -> None:
        for _ in range(max(1, round(seconds / self.dt))):
            self._step()

    def _step(self) -> None:
        dt = self.dt
        for j in range(self.n_joints):
            spec = motor(j)
            mode, cmd = self._mode[j], self._cmd[j]
            if mode == "duty":  # speed loop: first-order toward duty * no-load speed
                target_v = cmd * self.no_load_speed
                self._v[j] += (target_v - self._v[j]) * min(1.0, dt / 0.02)
                self._i[j] = 2.0 * (target_v - self._v[j]) + 0.2 * cmd
            elif mode == "current":
                tau = current_to_torque(cmd, spec)
                self._v[j] += (tau - 0.5 * self._v[j]) * dt / 0.05
                self._i[j] = cmd
            else:  # stiff position loop with a speed cap
                err = cmd - self._q[j]
                self._v[j] = float(np.clip(err / 0.05, -self.no_load_speed, self.no_load_speed))
                self._i[j] = 0.5 * err
            q = self._q[j] + self._v[j] * dt
            if self.has_stop[j]:
                lo, hi = self.lower[j] - self.stop_margin, self.upper[j] + self.stop_margin
                if q <= lo or q >= hi:  # hard stop: the rotor stalls, current rises
                    q = min(max(q, lo), hi)
                    self._v[j] = 0.0
                    self._i[j] = 3.0 * np.sign(cmd) if mode == "duty" else self._i[j]
            self._q[j] = q
        self.time += dt


# ---------------------------------------------------------------------- homing


class HomingError(SafetyError):
    """Homing of a joint failed (timeout, no motion, wrong final position)."""


@dataclass(frozen=True)
class HomingConfig:
    """Parameters of the homing routine (seed 004 §2.3.3).

    Parameters
    ----------
    duty : float
        Duty cycle toward the stop (signed: negative drives toward the lower stop).
    velocity_threshold : float
        |speed| (rad/s) under which the joint counts as stopped.
    stop_samples : int
        Consecutive samples under the threshold that confirm the stop.
    min_travel : float
        The joint must first move faster than the threshold (rad/s), else it is stuck.
    period : float
        Control period (s), 10 ms as the seed's command thread.
    timeout : float
        Seconds per joint before giving up.
    position_tolerance : float
        Allowed |position| after moving to zero (rad).
    """

    duty: float = -0.08
    velocity_threshold: float = 0.02
    stop_samples: int = 5
    min_travel: float = 0.05
    period: float = 0.01
    timeout: float = 30.0
    position_tolerance: float = math.radians(0.5)


@dataclass
class HomingResult:
    joint: int
    stop_position: float  # encoder reading at the detected stop (before re-zeroing)
    seconds: float


def home_joint(
    bus: JointBus, joint: int, offset_to_zero: float, config: HomingConfig = HomingConfig()
) -> HomingResult:
    """Home one joint: drive to the stop, detect it, move ``offset_to_zero``, set zero.

    Parameters
    ----------
    bus : JointBus
    joint : int
    offset_to_zero : float
        Signed angle (rad) from the mechanical stop to the joint's zero.
    config : HomingConfig

    Raises
    ------
    HomingError
        The joint never moved, never stopped before ``timeout``, or missed zero.
    """
    t = 0.0
    moved = False
    still = 0
    bus.command_duty(joint, config.duty)
    while True:
        bus.wait(config.period)
        t += config.period
        v = float(bus.read().velocity[joint])
        if abs(v) > config.velocity_threshold:
            moved, still = True, 0
        elif moved:
            still += 1
            if still >= config.stop_samples:
                break
        if t >= config.timeout:
            bus.command_duty(joint, 0.0)
            why = "never stopped" if moved else "never started moving"
            raise HomingError(
                f"homing joint {joint + 1}: {why} within {config.timeout:.1f} s "
                f"(|speed| threshold {config.velocity_threshold} rad/s)"
            )
        if not moved and t >= min(config.timeout, 2.0):
            bus.command_duty(joint, 0.0)
            raise HomingError(
                f"homing joint {joint + 1}: no motion after 2 s at duty {config.duty}; "
                "check power, brake and wiring"
            )
    stop = float(bus.read().position[joint])
    bus.set_zero(joint)  # origin provisionally at the stop
    bus.command_position(joint, offset_to_zero)
    settle = 0.0
    while abs(float(bus.read().position[joint]) - offset_to_zero) > config.position_tolerance:
        bus.wait(config.period)
        settle += config.period
        if settle > config.timeout:
            raise HomingError(f"homing joint {joint + 1}: did not reach the zero offset")
    bus.wait(0.2)
    bus.set_zero(joint)
    bus.command_position(joint, 0.0)
    pos = float(bus.read().position[joint])
    if abs(pos) > config.position_tolerance:
        raise HomingError(f"homing joint {joint + 1}: {pos:.4f} rad from zero after homing")
    return HomingResult(joint, stop, t + settle)


def home_all(
    bus: JointBus,
    offsets_to_zero: np.ndarray,
    config: HomingConfig = HomingConfig(),
    order: tuple[int, ...] | None = None,
) -> list[HomingResult]:
    """Home the joints one after the other (seed 004: sequentially), wrist first by default
    so that the distal links are folded before the heavy base joints move."""
    order = order or tuple(reversed(range(bus.n_joints)))
    return [home_joint(bus, j, float(offsets_to_zero[j]), config) for j in order]


# ---------------------------------------------------------------------- teaching mode


def brake_current(
    velocity: np.ndarray, brakes: tuple[float, ...] = BRAKE_CURRENTS, v0: float = 0.02
) -> np.ndarray:
    """Per-joint brake current opposing the motion (A); smooth sign with scale ``v0`` rad/s."""
    return -np.asarray(brakes) * np.tanh(np.asarray(velocity) / v0)


@dataclass
class TeachingMode:
    """Teaching mode over a :class:`JointBus`: brake currents on, record states at 100 Hz.

    ``enable()`` switches joints with a brake current to current control; each ``update()``
    (one 10 ms period) refreshes the brake against the measured velocity and appends the
    joint state; ``disable()`` returns to the home pose with position commands.
    """

    bus: JointBus
    brakes: tuple[float, ...] = BRAKE_CURRENTS
    period: float = 0.01
    active: bool = False
    log: list = field(default_factory=list)

    def enable(self) -> None:
        self.active = True
        self.log = []

    def update(self) -> JointState:
        state = self.bus.read()
        if self.active:
            cmd = brake_current(state.velocity, self.brakes)
            for j, b in enumerate(self.brakes):
                if b > 0:
                    self.bus.command_current(j, float(cmd[j]))
            self.log.append(state)
        self.bus.wait(self.period)
        return state

    def disable(self, home: np.ndarray | None = None) -> None:
        self.active = False
        home = np.zeros(self.bus.n_joints) if home is None else np.asarray(home)
        for j in range(self.bus.n_joints):
            self.bus.command_position(j, float(home[j]))


__all__ = [
    "AK_MOTORS",
    "BRAKE_CURRENTS",
    "JOINT_MOTORS",
    "HomingConfig",
    "HomingError",
    "HomingResult",
    "JointBus",
    "JointState",
    "MotorSpec",
    "SimJointBus",
    "TeachingMode",
    "brake_current",
    "current_to_torque",
    "erpm_to_rpm",
    "home_all",
    "home_joint",
    "motor",
    "rad_s_to_rpm",
    "rpm_to_erpm",
    "rpm_to_rad_s",
    "torque_to_current",
]
