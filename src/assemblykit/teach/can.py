"""CAN framing of the CubeMars AK-series drivers (servo and MIT modes) over python-can.

The teaching arm of seed 004 (§2.2.4, §2.3.1) drives six AK units over CAN at 1 Mbps, two
motors per bus. This module is the frame layer under :class:`~assemblykit.teach.motor.JointBus`:

* codecs for the **servo mode** frames (commands and the motor's status frame) and the
  **MIT ("motion control") mode** frames, as pure functions of numbers <-> ``can.Message``;
* :class:`CanJointBus`, a :class:`~assemblykit.teach.motor.JointBus` over one or several
  ``can.BusABC`` (python-can), so :func:`~assemblykit.teach.motor.home_joint`,
  :func:`~assemblykit.teach.motor.home_all` and
  :class:`~assemblykit.teach.motor.TeachingMode` run over CAN unchanged;
* :class:`VirtualAkMotor`, the motor end of a bus: it decodes the frames a host sends,
  applies them to a joint twin (:class:`~assemblykit.teach.motor.SimJointBus`) and answers
  with status frames, so the whole path runs over python-can's ``interface="virtual"``.

Servo mode (AK manual, "servo mode" control and upload protocol)
----------------------------------------------------------------
Extended 29-bit identifier ``(mode << 8) | driver_id``; payloads big-endian signed integers:

======================  ====  ====================================  ==========================
mode                    code  payload                               scale
======================  ====  ====================================  ==========================
duty cycle              0     int32                                 duty x 100 000
current loop            1     int32                                 A x 1 000 (mA)
current brake           2     int32                                 A x 1 000 (mA)
velocity (ERPM)         3     int32                                 ERPM x 1
position                4     int32                                 deg x 10 000
set origin              5     uint8 (0 temporary, 1 permanent)      --
position-velocity loop  6     int32 pos, int16 speed, int16 accel   deg x 10 000, ERPM / 10,
                                                                    ERPM/s / 10
======================  ====  ====================================  ==========================

Status frame sent by the motor: extended identifier ``(0x29 << 8) | driver_id``, 8 bytes:
position int16 (x 0.1 deg, output shaft), speed int16 (x 10 ERPM, rotor electrical RPM),
current int16 (x 0.01 A), temperature int8 (deg C), error code uint8.

MIT mode
--------
Standard 11-bit identifier = driver id, 8 bytes packing ``p_des`` (16 bit), ``v_des``,
``kp``, ``kd``, ``t_ff`` (12 bit each) as unsigned integers over the model's ranges
(:data:`MIT_LIMITS`); the special frames ``FF x7`` + ``FC`` (enter motor mode), ``FD``
(exit), ``FE`` (set the current position as zero). The reply (standard id of the host,
first byte the driver id) packs position (16 bit), velocity (12) and torque (12), then the
temperature (uint8, deg C + 40) and an error code.

What is certain and what is not
-------------------------------
Certain (the manual's listings and every open driver agree): the servo mode identifiers and
codes, the command scale factors, the status frame layout and scales, the MIT bit packing
and special frames, the AK80-9 MIT ranges quoted in the manual (P +-12.5 rad, V +-50 rad/s,
T +-18 N m, kp 0..500, kd 0..5).

Not certain, and chosen here:

* **Rounding.** The manual's C code truncates (``(int32_t)(duty * 100000.0)``) and, in MIT
  mode, scales by ``2**bits / span`` on the way out but by ``(2**bits - 1)`` on the way in
  (so ``x_max`` overflows to 0). Here every float is *rounded to the nearest* integer and MIT
  values use ``(2**bits - 1) / span`` both ways (the original MIT Cheetah code), so a
  round trip errs by at most half a step, ``span / (2 (2**bits - 1))``. Frames differ from the
  manual's code by at most one LSB.
* **Status identifier** ``0x29 << 8 | id``: not in the manual's listing; it is what AK
  firmware sends according to open drivers (e.g. ``epicallypowerful``, ``TMotorCANControl``
  diagnostics). :func:`decode_servo_status` accepts the 0x29 packet type only.
* **Set origin** payload: the manual's listing transmits with length 0; open drivers send the
  origin mode in the first byte. One byte is sent; 0-8 bytes are accepted.
* **Position-velocity speed/acceleration** as ``value / 10`` in int16: the manual's listing;
  at least one open driver sends them unscaled.
* **MIT ranges** other than the AK80-9: from the open-source TMotorCANControl table
  ("thresholds from the datasheets"); firmware V3 units have other ranges -- pass your own
  :class:`MitLimits`. The MIT reply's third field is decoded over the torque range ``+-T_max``
  (the manual calls it torque data; its code uses a current range ``I_MAX``).
* **MIT reply temperature** ``uint8 - 40`` (manual v1 listing); byte 7 as an error code
  (later manuals; a 6-byte reply from older firmware is accepted with both missing).
* **Error codes** (:data:`SERVO_ERRORS`): the manual's servo-mode table as remembered here
  (0 none, 1 motor over-temperature, 2 over-current, 3 over-voltage, 4 under-voltage,
  5 encoder, 6 MOSFET over-temperature, 7 motor stall); firmware versions differ and other
  codes read as ``unknown fault N``.
* In servo mode the reported current is signed "braking/assisting" on some firmware rather
  than by direction (``epicallypowerful`` notes); :class:`CanJointBus` reports it as sent.

Units towards :class:`~assemblykit.teach.motor.JointBus` are output-side rad, rad/s and A:
positions convert deg <-> rad, velocities ERPM <-> rad/s through the gear ratio and pole pairs
of :mod:`assemblykit.teach.motor` (:func:`~assemblykit.teach.motor.rpm_to_erpm`).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from enum import IntEnum

import can
import numpy as np

from assemblykit.errors import AssemblyKitError, DataError, FormatError, SafetyError
from assemblykit.teach.motor import (
    JointState,
    MotorSpec,
    erpm_to_rpm,
    motor,
    rad_s_to_rpm,
    rpm_to_erpm,
    rpm_to_rad_s,
)

# ---------------------------------------------------------------------- errors


class CanTimeoutError(AssemblyKitError, TimeoutError):
    """No (fresh) status frame arrived from a driver within the timeout."""


class MotorFaultError(SafetyError):
    """A driver reported a non-zero error code in its status frame."""


# ---------------------------------------------------------------------- servo mode


class ServoMode(IntEnum):
    """Servo-mode packet types (the ``mode`` in ``(mode << 8) | driver_id``)."""

    DUTY = 0
    CURRENT = 1
    CURRENT_BRAKE = 2
    VELOCITY = 3
    POSITION = 4
    SET_ORIGIN = 5
    POSITION_VELOCITY = 6


#: Packet type of the motor's status frame (identifier ``0x29 << 8 | driver_id``).
STATUS_PACKET = 0x29
DUTY_SCALE = 100_000.0  # duty -> int32
CURRENT_SCALE = 1_000.0  # A -> mA
ERPM_SCALE = 1.0  # ERPM -> int32
POSITION_SCALE = 10_000.0  # deg -> int32
POS_SPD_SCALE = 0.1  # ERPM (and ERPM/s) -> int16 in the position-velocity frame
STATUS_POSITION_LSB = 0.1  # deg
STATUS_SPEED_LSB = 10.0  # ERPM
STATUS_CURRENT_LSB = 0.01  # A
#: Command ranges of the manual (duty, A, ERPM, deg).
SERVO_LIMITS = {
    ServoMode.DUTY: 1.0,
    ServoMode.CURRENT: 60.0,
    ServoMode.CURRENT_BRAKE: 60.0,
    ServoMode.VELOCITY: 100_000.0,
    ServoMode.POSITION: 36_000.0,
}
SERVO_ERRORS = {
    0: "no fault",
    1: "motor over-temperature",
    2: "over-current",
    3: "over-voltage",
    4: "under-voltage",
    5: "encoder fault",
    6: "MOSFET over-temperature",
    7: "motor stall",
}
_SCALES = {
    ServoMode.DUTY: DUTY_SCALE,
    ServoMode.CURRENT: CURRENT_SCALE,
    ServoMode.CURRENT_BRAKE: CURRENT_SCALE,
    ServoMode.VELOCITY: ERPM_SCALE,
    ServoMode.POSITION: POSITION_SCALE,
}
_UNITS = {
    ServoMode.DUTY: "",
    ServoMode.CURRENT: " A",
    ServoMode.CURRENT_BRAKE: " A",
    ServoMode.VELOCITY: " ERPM",
    ServoMode.POSITION: " deg",
}


def _round(x: float) -> int:
    """Nearest integer, halves away from zero (deterministic, unlike banker's rounding)."""
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


def _int_bytes(value: int, n: int, what: str) -> bytes:
    try:
        return value.to_bytes(n, "big", signed=True)
    except OverflowError:
        raise DataError(f"{what} = {value} does not fit a signed {8 * n}-bit field") from None


def _check_driver_id(driver_id: int) -> int:
    if not (isinstance(driver_id, int | np.integer) and 0 <= int(driver_id) <= 0xFF):
        raise DataError(f"driver id must be an integer 0..255, got {driver_id!r}")
    return int(driver_id)


def servo_arbitration_id(mode: int, driver_id: int) -> int:
    """Extended identifier ``(mode << 8) | driver_id`` of a servo-mode frame."""
    return (int(mode) << 8) | _check_driver_id(driver_id)


def _servo_frame(mode: ServoMode, driver_id: int, payload: bytes) -> can.Message:
    return can.Message(
        arbitration_id=servo_arbitration_id(mode, driver_id), data=payload, is_extended_id=True
    )


def encode_servo(mode: ServoMode | int, driver_id: int, value: float) -> can.Message:
    """A servo-mode command with one int32 value: duty, current, brake, ERPM or position.

    Parameters
    ----------
    mode : ServoMode
        ``DUTY`` (fraction), ``CURRENT`` / ``CURRENT_BRAKE`` (A), ``VELOCITY`` (ERPM) or
        ``POSITION`` (output degrees).
    driver_id : int
        The driver's CAN id, 0..255.
    value : float
        In the unit of ``mode``; must lie within :data:`SERVO_LIMITS`.

    Raises
    ------
    DataError
        ``value`` outside the manual's range, or ``mode`` takes another payload.
    """
    mode = ServoMode(mode)
    if mode not in _SCALES:
        raise DataError(f"encode_servo takes modes {[m.name for m in _SCALES]}, got {mode.name}")
    limit = SERVO_LIMITS[mode]
    if not (math.isfinite(value) and abs(value) <= limit):
        raise DataError(
            f"servo {mode.name.lower()} command {value!r}{_UNITS[mode]} outside "
            f"[-{limit:g}, {limit:g}]"
        )
    raw = _round(value * _SCALES[mode])
    return _servo_frame(mode, driver_id, _int_bytes(raw, 4, mode.name.lower()))


def encode_duty(driver_id: int, duty: float) -> can.Message:
    """Duty-cycle command (``-1..1``; int32 ``duty x 100000``)."""
    return encode_servo(ServoMode.DUTY, driver_id, duty)


def encode_current(driver_id: int, current: float) -> can.Message:
    """Current-loop command in A (int32 mA)."""
    return encode_servo(ServoMode.CURRENT, driver_id, current)


def encode_current_brake(driver_id: int, current: float) -> can.Message:
    """Current-brake command in A (int32 mA)."""
    return encode_servo(ServoMode.CURRENT_BRAKE, driver_id, current)


def encode_velocity(driver_id: int, erpm: float) -> can.Message:
    """Velocity-loop command in electrical RPM (int32)."""
    return encode_servo(ServoMode.VELOCITY, driver_id, erpm)


def encode_position(driver_id: int, degrees: float) -> can.Message:
    """Position-loop command in output degrees (int32 ``deg x 10000``)."""
    return encode_servo(ServoMode.POSITION, driver_id, degrees)


def encode_origin(driver_id: int, permanent: bool = False) -> can.Message:
    """Set-origin command: the present position becomes zero (1 byte: 0 temporary, 1
    permanent)."""
    return _servo_frame(ServoMode.SET_ORIGIN, driver_id, bytes([1 if permanent else 0]))


def encode_position_velocity(
    driver_id: int, degrees: float, erpm: float, erpm_per_s: float
) -> can.Message:
    """Position-velocity loop: target (deg), speed limit (ERPM), acceleration (ERPM/s).

    Payload: int32 ``deg x 10000``, int16 ``ERPM / 10``, int16 ``(ERPM/s) / 10``.
    """
    limit = SERVO_LIMITS[ServoMode.POSITION]
    if not (math.isfinite(degrees) and abs(degrees) <= limit):
        raise DataError(f"servo position {degrees!r} deg outside [-{limit:g}, {limit:g}]")
    payload = (
        _int_bytes(_round(degrees * POSITION_SCALE), 4, "position")
        + _int_bytes(_round(erpm * POS_SPD_SCALE), 2, "speed / 10 (ERPM)")
        + _int_bytes(_round(erpm_per_s * POS_SPD_SCALE), 2, "acceleration / 10 (ERPM/s)")
    )
    return _servo_frame(ServoMode.POSITION_VELOCITY, driver_id, payload)


@dataclass(frozen=True)
class ServoCommand:
    """A decoded servo-mode command (what a driver receives).

    ``value``: duty, A, ERPM or degrees by ``mode``; for ``SET_ORIGIN`` the origin mode
    (0 temporary, 1 permanent); for ``POSITION_VELOCITY`` the position, with ``speed``
    (ERPM) and ``acceleration`` (ERPM/s).
    """

    driver_id: int
    mode: ServoMode
    value: float
    speed: float = 0.0
    acceleration: float = 0.0


def _check_frame(msg: can.Message, what: str, *, extended: bool) -> None:
    if msg.is_error_frame or msg.is_remote_frame:
        kind = "an error frame" if msg.is_error_frame else "a remote frame"
        raise FormatError(f"{what}: got {kind} (id 0x{msg.arbitration_id:X}), expected data")
    if bool(msg.is_extended_id) != extended:
        want = "an extended (29-bit)" if extended else "a standard (11-bit)"
        raise FormatError(f"{what}: id 0x{msg.arbitration_id:X} is not {want} identifier")


def _need(msg: can.Message, n: int, what: str) -> bytes:
    data = bytes(msg.data)
    if len(data) < n:
        raise FormatError(
            f"{what} (id 0x{msg.arbitration_id:X}): {len(data)} data bytes "
            f"({data.hex(' ') or 'none'}), expected {n}"
        )
    return data


def decode_servo_command(msg: can.Message) -> ServoCommand:
    """Decode a servo-mode command frame (the driver's side of :func:`encode_servo`).

    Raises
    ------
    FormatError
        Not an extended data frame, unknown packet type, or too few data bytes.
    """
    _check_frame(msg, "servo command", extended=True)
    code, driver_id = msg.arbitration_id >> 8, msg.arbitration_id & 0xFF
    try:
        mode = ServoMode(code)
    except ValueError:
        raise FormatError(
            f"servo command: packet type {code} in id 0x{msg.arbitration_id:X} is not one of "
            f"{[int(m) for m in ServoMode]} ({', '.join(m.name.lower() for m in ServoMode)})"
        ) from None
    what = f"servo {mode.name.lower()} frame"
    if mode is ServoMode.SET_ORIGIN:
        data = bytes(msg.data)
        return ServoCommand(driver_id, mode, float(data[0]) if data else 0.0)
    if mode is ServoMode.POSITION_VELOCITY:
        data = _need(msg, 8, what)
        pos = int.from_bytes(data[0:4], "big", signed=True) / POSITION_SCALE
        spd = int.from_bytes(data[4:6], "big", signed=True) / POS_SPD_SCALE
        acc = int.from_bytes(data[6:8], "big", signed=True) / POS_SPD_SCALE
        return ServoCommand(driver_id, mode, pos, spd, acc)
    data = _need(msg, 4, what)
    return ServoCommand(
        driver_id, mode, int.from_bytes(data[0:4], "big", signed=True) / _SCALES[mode]
    )


@dataclass(frozen=True)
class ServoStatus:
    """The status a driver reports in servo mode (output degrees, ERPM, A, deg C)."""

    driver_id: int
    position: float  # output shaft, deg
    speed: float  # rotor, electrical RPM
    current: float  # A
    temperature: int  # deg C
    error_code: int

    @property
    def error(self) -> str:
        return SERVO_ERRORS.get(self.error_code, f"unknown fault {self.error_code}")


def _clip_int(x: float, bits: int) -> int:
    hi = (1 << (bits - 1)) - 1
    return int(min(max(_round(x), -hi - 1), hi))


def encode_servo_status(
    driver_id: int,
    position: float,
    speed: float,
    current: float,
    temperature: int = 25,
    error_code: int = 0,
) -> can.Message:
    """The status frame a driver sends (used by :class:`VirtualAkMotor`).

    Values beyond the int16 fields (+-3276.7 deg, +-327670 ERPM, +-327.67 A) saturate.
    """
    data = (
        _clip_int(position / STATUS_POSITION_LSB, 16).to_bytes(2, "big", signed=True)
        + _clip_int(speed / STATUS_SPEED_LSB, 16).to_bytes(2, "big", signed=True)
        + _clip_int(current / STATUS_CURRENT_LSB, 16).to_bytes(2, "big", signed=True)
        + _clip_int(temperature, 8).to_bytes(1, "big", signed=True)
        + bytes([int(error_code) & 0xFF])
    )
    return can.Message(
        arbitration_id=servo_arbitration_id(STATUS_PACKET, driver_id),
        data=data,
        is_extended_id=True,
    )


def decode_servo_status(msg: can.Message) -> ServoStatus:
    """Decode a driver's servo-mode status frame.

    Raises
    ------
    FormatError
        Not an extended data frame of packet type 0x29, or fewer than 8 data bytes.
    """
    _check_frame(msg, "servo status", extended=True)
    if msg.arbitration_id >> 8 != STATUS_PACKET:
        raise FormatError(
            f"servo status: id 0x{msg.arbitration_id:X} is not a status frame "
            f"(expected 0x{STATUS_PACKET:02X}<<8 | driver id)"
        )
    data = _need(msg, 8, "servo status frame")
    return ServoStatus(
        driver_id=msg.arbitration_id & 0xFF,
        position=int.from_bytes(data[0:2], "big", signed=True) * STATUS_POSITION_LSB,
        speed=int.from_bytes(data[2:4], "big", signed=True) * STATUS_SPEED_LSB,
        current=int.from_bytes(data[4:6], "big", signed=True) * STATUS_CURRENT_LSB,
        temperature=int.from_bytes(data[6:7], "big", signed=True),
        error_code=data[7],
    )


# ---------------------------------------------------------------------- MIT mode


@dataclass(frozen=True)
class MitLimits:
    """Ranges of the MIT-mode fields: ``[-p_max, p_max]`` rad, ``[-v_max, v_max]`` rad/s,
    ``[-t_max, t_max]`` N m, ``[0, kp_max]``, ``[0, kd_max]``."""

    p_max: float = 12.5
    v_max: float = 50.0
    t_max: float = 18.0
    kp_max: float = 500.0
    kd_max: float = 5.0


#: Per-model MIT ranges. AK80-9: the manual; the others: TMotorCANControl's table (firmware
#: before V3; see the module docstring).
MIT_LIMITS: dict[str, MitLimits] = {
    "AK80-9": MitLimits(12.5, 50.0, 18.0),
    "AK10-9": MitLimits(12.5, 50.0, 65.0),
    "AK80-6": MitLimits(12.5, 76.0, 12.0),
    "AK80-64": MitLimits(12.5, 8.0, 144.0),
    "AK70-10": MitLimits(12.5, 50.0, 25.0),
    "AK60-6": MitLimits(12.5, 50.0, 15.0),
}
MIT_ENTER = bytes([0xFF] * 7 + [0xFC])
MIT_EXIT = bytes([0xFF] * 7 + [0xFD])
MIT_ZERO = bytes([0xFF] * 7 + [0xFE])
MIT_SPECIAL = {"enter": MIT_ENTER, "exit": MIT_EXIT, "zero": MIT_ZERO}
MIT_TEMPERATURE_OFFSET = 40  # reply byte 6 = deg C + 40


def float_to_uint(x: float, x_min: float, x_max: float, bits: int) -> int:
    """Map ``x`` (clipped to ``[x_min, x_max]``) linearly onto ``0 .. 2**bits - 1``, rounded."""
    span = x_max - x_min
    x = min(max(float(x), x_min), x_max)
    return int(math.floor((x - x_min) * ((1 << bits) - 1) / span + 0.5))


def uint_to_float(x_int: int, x_min: float, x_max: float, bits: int) -> float:
    """Inverse of :func:`float_to_uint` (as the manual's ``uint_to_float``)."""
    return x_int * (x_max - x_min) / ((1 << bits) - 1) + x_min


def _mit_limits(limits: MitLimits | str) -> MitLimits:
    if isinstance(limits, MitLimits):
        return limits
    try:
        return MIT_LIMITS[limits]
    except KeyError:
        raise DataError(
            f"no MIT ranges for motor {limits!r}; known: {sorted(MIT_LIMITS)} "
            "(or pass MitLimits(...))"
        ) from None


@dataclass(frozen=True)
class MitCommand:
    """An MIT-mode command: ``tau = kp (p_des - p) + kd (v_des - v) + t_ff``."""

    driver_id: int
    position: float  # rad
    velocity: float  # rad/s
    kp: float
    kd: float
    torque: float  # N m


def encode_mit_command(
    driver_id: int,
    position: float,
    velocity: float,
    kp: float,
    kd: float,
    torque: float,
    limits: MitLimits | str = "AK80-9",
) -> can.Message:
    """Pack an MIT-mode command (values outside the ranges are clipped, as the manual does).

    Bytes: ``p[15:8] p[7:0] v[11:4] v[3:0]|kp[11:8] kp[7:0] kd[11:4] kd[3:0]|t[11:8] t[7:0]``.
    """
    lim = _mit_limits(limits)
    p = float_to_uint(position, -lim.p_max, lim.p_max, 16)
    v = float_to_uint(velocity, -lim.v_max, lim.v_max, 12)
    kp_i = float_to_uint(kp, 0.0, lim.kp_max, 12)
    kd_i = float_to_uint(kd, 0.0, lim.kd_max, 12)
    t = float_to_uint(torque, -lim.t_max, lim.t_max, 12)
    data = bytes(
        [
            p >> 8,
            p & 0xFF,
            v >> 4,
            ((v & 0xF) << 4) | (kp_i >> 8),
            kp_i & 0xFF,
            kd_i >> 4,
            ((kd_i & 0xF) << 4) | (t >> 8),
            t & 0xFF,
        ]
    )
    return can.Message(arbitration_id=_check_driver_id(driver_id), data=data, is_extended_id=False)


def encode_mit_special(driver_id: int, which: str) -> can.Message:
    """``"enter"`` (``FF..FC``), ``"exit"`` (``FF..FD``) or ``"zero"`` (``FF..FE``)."""
    if which not in MIT_SPECIAL:
        raise DataError(f"MIT special frame must be one of {sorted(MIT_SPECIAL)}, got {which!r}")
    return can.Message(
        arbitration_id=_check_driver_id(driver_id), data=MIT_SPECIAL[which], is_extended_id=False
    )


def mit_special_kind(msg: can.Message) -> str | None:
    """``"enter"`` / ``"exit"`` / ``"zero"`` for a special frame, else None."""
    data = bytes(msg.data)
    return next((k for k, v in MIT_SPECIAL.items() if data == v), None)


def decode_mit_command(msg: can.Message, limits: MitLimits | str = "AK80-9") -> MitCommand:
    """Unpack an MIT-mode command (the driver's side of :func:`encode_mit_command`).

    Raises
    ------
    FormatError
        Not a standard data frame of 8 bytes, or a special (enter/exit/zero) frame.
    """
    _check_frame(msg, "MIT command", extended=False)
    data = _need(msg, 8, "MIT command frame")
    if (kind := mit_special_kind(msg)) is not None:
        raise FormatError(f"MIT command: frame is the special {kind!r} frame, not a command")
    lim = _mit_limits(limits)
    p = (data[0] << 8) | data[1]
    v = (data[2] << 4) | (data[3] >> 4)
    kp = ((data[3] & 0xF) << 8) | data[4]
    kd = (data[5] << 4) | (data[6] >> 4)
    t = ((data[6] & 0xF) << 8) | data[7]
    return MitCommand(
        driver_id=msg.arbitration_id,
        position=uint_to_float(p, -lim.p_max, lim.p_max, 16),
        velocity=uint_to_float(v, -lim.v_max, lim.v_max, 12),
        kp=uint_to_float(kp, 0.0, lim.kp_max, 12),
        kd=uint_to_float(kd, 0.0, lim.kd_max, 12),
        torque=uint_to_float(t, -lim.t_max, lim.t_max, 12),
    )


@dataclass(frozen=True)
class MitReply:
    """A driver's MIT-mode reply (rad, rad/s, N m; temperature / error None when absent)."""

    driver_id: int
    position: float
    velocity: float
    torque: float
    temperature: int | None
    error_code: int | None


def encode_mit_reply(
    driver_id: int,
    position: float,
    velocity: float,
    torque: float,
    limits: MitLimits | str = "AK80-9",
    temperature: int = 25,
    error_code: int = 0,
    host_id: int = 0,
) -> can.Message:
    """The 8-byte reply a driver sends in MIT mode (to the host's id ``host_id``)."""
    lim = _mit_limits(limits)
    p = float_to_uint(position, -lim.p_max, lim.p_max, 16)
    v = float_to_uint(velocity, -lim.v_max, lim.v_max, 12)
    t = float_to_uint(torque, -lim.t_max, lim.t_max, 12)
    temp = min(max(int(temperature) + MIT_TEMPERATURE_OFFSET, 0), 255)
    data = bytes(
        [
            _check_driver_id(driver_id),
            p >> 8,
            p & 0xFF,
            v >> 4,
            ((v & 0xF) << 4) | (t >> 8),
            t & 0xFF,
            temp,
            int(error_code) & 0xFF,
        ]
    )
    return can.Message(arbitration_id=host_id, data=data, is_extended_id=False)


def decode_mit_reply(msg: can.Message, limits: MitLimits | str = "AK80-9") -> MitReply:
    """Unpack a driver's MIT-mode reply (6 bytes, or 8 with temperature and error code).

    Raises
    ------
    FormatError
        Not a standard data frame, or fewer than 6 data bytes.
    """
    _check_frame(msg, "MIT reply", extended=False)
    data = _need(msg, 6, "MIT reply frame")
    lim = _mit_limits(limits)
    p = (data[1] << 8) | data[2]
    v = (data[3] << 4) | (data[4] >> 4)
    t = ((data[4] & 0xF) << 8) | data[5]
    long = len(data) >= 8
    return MitReply(
        driver_id=data[0],
        position=uint_to_float(p, -lim.p_max, lim.p_max, 16),
        velocity=uint_to_float(v, -lim.v_max, lim.v_max, 12),
        torque=uint_to_float(t, -lim.t_max, lim.t_max, 12),
        temperature=data[6] - MIT_TEMPERATURE_OFFSET if long else None,
        error_code=data[7] if long else None,
    )


# ---------------------------------------------------------------------- unit helpers


def erpm_to_rad_s(erpm: float, spec: MotorSpec) -> float:
    """Rotor electrical RPM -> output rad/s (through :func:`~assemblykit.teach.motor.erpm_to_rpm`)."""
    return float(rpm_to_rad_s(erpm_to_rpm(erpm, spec)))


def rad_s_to_erpm(omega: float, spec: MotorSpec) -> float:
    """Output rad/s -> rotor electrical RPM."""
    return float(rpm_to_erpm(rad_s_to_rpm(omega), spec))


def _buses_per_joint(bus, n: int) -> list[can.BusABC]:
    if isinstance(bus, can.BusABC):
        return [bus] * n
    buses = list(bus)
    if len(buses) != n:
        raise DataError(f"give one CAN bus, or one per joint ({n}); got {len(buses)}")
    return buses


def _unique(buses: list[can.BusABC]) -> list[can.BusABC]:
    out: list[can.BusABC] = []
    for b in buses:
        if all(b is not o for o in out):
            out.append(b)
    return out


# ---------------------------------------------------------------------- host side


class CanJointBus:
    """:class:`~assemblykit.teach.motor.JointBus` over CubeMars AK drivers in servo mode.

    Commands go out as servo-mode frames (duty, current, position, set origin; velocity,
    current brake and position-velocity as extra methods); :meth:`read` returns the latest
    status frame of every joint, converted to output rad, rad/s and A.

    Parameters
    ----------
    bus : can.BusABC or sequence of can.BusABC
        One bus for all joints, or one per joint (the seed splits six motors over three
        buses; the same bus object may repeat).
    driver_ids : sequence of int
        CAN id of each joint's driver.
    models : sequence of str, optional
        AK model of each joint (gear ratio and pole pairs for the ERPM conversion);
        default :data:`~assemblykit.teach.motor.JOINT_MOTORS`.
    timeout : float
        Wall-clock seconds :meth:`read` waits for a missing or stale status frame before
        raising :class:`CanTimeoutError`.
    max_age : float
        A status older than this (bus time, s) counts as stale.
    wait_hook : callable, optional
        ``wait_hook(seconds)`` replaces the real-time sleep of :meth:`wait`: lockstep with a
        simulated motor (e.g. :meth:`VirtualAkMotor.advance`); bus time then advances by the
        waited seconds. ``wait_hook(0)`` is called when a fresh status is needed at once.
    check_faults : bool
        Raise :class:`MotorFaultError` when a status reports a non-zero error code.
    origin_guard : float
        Real time only: status frames received within this many seconds after
        :meth:`set_zero` are ignored (they may have left the driver before the new origin).
    """

    def __init__(
        self,
        bus: can.BusABC | Sequence[can.BusABC],
        driver_ids: Sequence[int],
        *,
        models: Sequence[str] | None = None,
        timeout: float = 0.1,
        max_age: float = 0.1,
        wait_hook: Callable[[float], None] | None = None,
        check_faults: bool = True,
        origin_guard: float = 0.02,
    ):
        self.driver_ids = [_check_driver_id(i) for i in driver_ids]
        if len(set(self.driver_ids)) != len(self.driver_ids):
            raise DataError(f"driver ids must be distinct, got {self.driver_ids}")
        self.n_joints = len(self.driver_ids)
        self.specs = (
            [motor(j) for j in range(self.n_joints)]
            if models is None
            else [motor(m) for m in models]
        )
        if len(self.specs) != self.n_joints:
            raise DataError(f"{len(self.specs)} motor models for {self.n_joints} driver ids")
        self.buses = _buses_per_joint(bus, self.n_joints)
        self.timeout = float(timeout)
        self.max_age = float(max_age)
        self.wait_hook = wait_hook
        self.check_faults = check_faults
        self.origin_guard = float(origin_guard)
        self.status: list[ServoStatus | None] = [None] * self.n_joints
        self.sent: Counter = Counter()  # frames sent per ServoMode
        self._joint_of = {d: j for j, d in enumerate(self.driver_ids)}
        self._rx_time = np.full(self.n_joints, -np.inf)
        self._rx_seq = np.zeros(self.n_joints, int)
        self._valid_after = np.zeros(self.n_joints, int)
        self._valid_from = np.full(self.n_joints, -np.inf)
        self._seq = 0
        self._sim_time = 0.0

    # -- time and reception
    def now(self) -> float:
        """Bus time: simulated seconds with a ``wait_hook``, else the monotonic clock."""
        return self._sim_time if self.wait_hook is not None else time.monotonic()

    def _take(self, msg: can.Message | None) -> None:
        if msg is None or not msg.is_extended_id or msg.arbitration_id >> 8 != STATUS_PACKET:
            return  # other traffic on the bus (other hosts' commands, MIT frames)
        joint = self._joint_of.get(msg.arbitration_id & 0xFF)
        if joint is None:
            return
        status = decode_servo_status(msg)
        self._seq += 1
        self.status[joint] = status
        self._rx_time[joint] = self.now()
        self._rx_seq[joint] = self._seq

    def drain(self) -> None:
        """Take every frame already received (non-blocking)."""
        for b in _unique(self.buses):
            while (msg := b.recv(timeout=0.0)) is not None:
                self._take(msg)

    def _stale(self) -> list[int]:
        now = self.now()
        return [
            j
            for j in range(self.n_joints)
            if self.status[j] is None
            or self._rx_seq[j] <= self._valid_after[j]
            or now - self._rx_time[j] > self.max_age
            or self._rx_time[j] < self._valid_from[j]
        ]

    def _await_fresh(self) -> None:
        self.drain()
        missing = self._stale()
        if missing and self.wait_hook is not None:
            self.wait_hook(0.0)
            self.drain()
            missing = self._stale()
        deadline = time.monotonic() + self.timeout
        while missing:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                ids = ", ".join(f"{self.driver_ids[j]} (joint {j + 1})" for j in missing)
                raise CanTimeoutError(
                    f"no fresh servo status frame from driver id {ids} within "
                    f"{self.timeout:g} s on {self.buses[missing[0]].channel_info}; check power, "
                    "wiring, termination, the 1 Mbps bitrate, the driver ids and that the "
                    "drivers are in servo mode with status upload enabled"
                )
            for b in _unique([self.buses[j] for j in missing]):
                self._take(b.recv(timeout=min(remaining, 0.01)))
            self.drain()
            missing = self._stale()

    # -- JointBus
    def read(self) -> JointState:
        """Latest status of every joint (output rad, rad/s, A).

        Raises
        ------
        CanTimeoutError
            A joint sent no fresh status within ``timeout``.
        MotorFaultError
            A driver reports a fault (``check_faults``).
        """
        self._await_fresh()
        st = [s for s in self.status if s is not None]
        if self.check_faults:
            bad = [(j, s) for j, s in enumerate(st) if s.error_code]
            if bad:
                raise MotorFaultError(
                    "; ".join(
                        f"joint {j + 1} (driver {s.driver_id}): {s.error} (code {s.error_code})"
                        for j, s in bad
                    )
                )
        return JointState(
            position=np.radians([s.position for s in st]),
            velocity=np.array(
                [erpm_to_rad_s(s.speed, spec) for s, spec in zip(st, self.specs, strict=True)]
            ),
            current=np.array([s.current for s in st]),
        )

    def _send(self, joint: int, msg: can.Message) -> None:
        self.buses[joint].send(msg)
        self.sent[ServoMode(msg.arbitration_id >> 8)] += 1

    def command_duty(self, joint: int, duty: float) -> None:
        self._send(joint, encode_duty(self.driver_ids[joint], float(duty)))

    def command_current(self, joint: int, current: float) -> None:
        self._send(joint, encode_current(self.driver_ids[joint], float(current)))

    def command_position(self, joint: int, position: float) -> None:
        """Position loop to ``position`` rad (output side)."""
        self._send(joint, encode_position(self.driver_ids[joint], math.degrees(position)))

    def set_zero(self, joint: int) -> None:
        """Set the present position as the (temporary) origin; earlier status frames of the
        joint are no longer used."""
        self._send(joint, encode_origin(self.driver_ids[joint], permanent=False))
        self._valid_after[joint] = self._seq
        if self.wait_hook is None:  # frames already on the wire may predate the new origin
            self._valid_from[joint] = time.monotonic() + self.origin_guard

    def wait(self, seconds: float) -> None:
        """Let ``seconds`` pass: ``wait_hook`` in lockstep, else sleep while receiving."""
        if self.wait_hook is not None:
            self.wait_hook(float(seconds))
            self._sim_time += float(seconds)
            self.drain()
            return
        deadline = time.monotonic() + seconds
        while (remaining := deadline - time.monotonic()) > 0:
            for b in _unique(self.buses):
                self._take(b.recv(timeout=min(remaining, 0.005)))
        self.drain()

    # -- beyond JointBus
    def command_velocity(self, joint: int, velocity: float) -> None:
        """Velocity loop at ``velocity`` rad/s (output), sent as ERPM."""
        erpm = rad_s_to_erpm(velocity, self.specs[joint])
        self._send(joint, encode_velocity(self.driver_ids[joint], erpm))

    def command_brake(self, joint: int, current: float) -> None:
        """Current brake of ``|current|`` A."""
        self._send(joint, encode_current_brake(self.driver_ids[joint], abs(float(current))))

    def command_position_velocity(
        self, joint: int, position: float, velocity: float, acceleration: float
    ) -> None:
        """Position-velocity loop (the seed's ros2_control mode): rad, rad/s, rad/s^2."""
        spec = self.specs[joint]
        self._send(
            joint,
            encode_position_velocity(
                self.driver_ids[joint],
                math.degrees(position),
                rad_s_to_erpm(velocity, spec),
                rad_s_to_erpm(acceleration, spec),
            ),
        )


# ---------------------------------------------------------------------- motor side


class VirtualAkMotor:
    """AK drivers in servo mode at the far end of a CAN bus, answering from a joint twin.

    Poll-driven (deterministic): :meth:`poll` applies the frames received so far to the twin;
    :meth:`advance` polls, steps the twin in ``feedback_period`` chunks and sends every
    served joint's status frame after each chunk (``advance(0)``: poll and report now).

    Frame -> twin: duty -> ``command_duty``, current -> ``command_current``, current brake ->
    a current opposing the present velocity, velocity (ERPM) -> the twin's duty speed loop
    (``duty = omega / no_load_speed``; :class:`~assemblykit.teach.motor.SimJointBus` only),
    position and position-velocity -> ``command_position`` (the twin ignores the speed and
    acceleration limits), set origin -> ``set_zero``. Malformed frames and frames for other
    ids are not applied; malformed ones are kept in :attr:`rejected` as (frame, reason).

    Parameters
    ----------
    bus : can.BusABC
    twin : JointBus
        The simulated joints (normally a :class:`~assemblykit.teach.motor.SimJointBus`).
    driver_ids : sequence of int, or mapping joint -> driver id
        A sequence maps twin joint ``i`` to ``driver_ids[i]``; a mapping serves only the
        joints it names (one object per bus when joints are split over buses).
    models : sequence of str, optional
        AK model per twin joint, default :data:`~assemblykit.teach.motor.JOINT_MOTORS`.
    feedback_period : float
        Status upload period (s).
    temperature : int
        Reported temperature (deg C).
    """

    def __init__(
        self,
        bus: can.BusABC,
        twin,
        driver_ids: Sequence[int] | Mapping[int, int],
        *,
        models: Sequence[str] | None = None,
        feedback_period: float = 0.01,
        temperature: int = 30,
    ):
        self.bus = bus
        self.twin = twin
        items = driver_ids.items() if isinstance(driver_ids, Mapping) else enumerate(driver_ids)
        self.joint_of = {_check_driver_id(d): int(j) for j, d in items}
        self.specs = {
            j: motor(j) if models is None else motor(models[j]) for j in self.joint_of.values()
        }
        self.feedback_period = float(feedback_period)
        self.temperature = int(temperature)
        self.error_codes = dict.fromkeys(self.joint_of.values(), 0)
        self.muted = False  # True: receive and apply, but send no status (a dead uplink)
        self.received: Counter = Counter()  # applied frames per ServoMode
        self.rejected: list[tuple[can.Message, str]] = []

    def apply(self, msg: can.Message) -> bool:
        """Apply one frame to the twin; False when it is not for this driver set."""
        if not msg.is_extended_id or (msg.arbitration_id & 0xFF) not in self.joint_of:
            return False
        if msg.arbitration_id >> 8 == STATUS_PACKET:
            return False  # another driver's status
        try:
            cmd = decode_servo_command(msg)
        except FormatError as exc:
            self.rejected.append((msg, str(exc)))
            return False
        j = self.joint_of[cmd.driver_id]
        twin, mode = self.twin, cmd.mode
        if mode is ServoMode.DUTY:
            twin.command_duty(j, cmd.value)
        elif mode is ServoMode.CURRENT:
            twin.command_current(j, cmd.value)
        elif mode is ServoMode.CURRENT_BRAKE:
            v = float(twin.read().velocity[j])
            twin.command_current(j, -math.copysign(abs(cmd.value), v) if v else 0.0)
        elif mode is ServoMode.VELOCITY:
            speed = getattr(twin, "no_load_speed", None)
            if not speed:
                self.rejected.append((msg, "the twin has no speed loop for velocity mode"))
                return False
            twin.command_duty(j, erpm_to_rad_s(cmd.value, self.specs[j]) / speed)
        elif mode in (ServoMode.POSITION, ServoMode.POSITION_VELOCITY):
            twin.command_position(j, math.radians(cmd.value))
        else:  # SET_ORIGIN
            twin.set_zero(j)
        self.received[mode] += 1
        return True

    def poll(self) -> int:
        """Apply every frame received so far; the number applied."""
        n = 0
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            n += self.apply(msg)
        return n

    def send_status(self) -> None:
        """Send one status frame per served joint (unless :attr:`muted`)."""
        if self.muted:
            return
        state = self.twin.read()
        for d, j in self.joint_of.items():
            self.bus.send(
                encode_servo_status(
                    d,
                    math.degrees(float(state.position[j])),
                    rad_s_to_erpm(float(state.velocity[j]), self.specs[j]),
                    float(state.current[j]),
                    self.temperature,
                    self.error_codes[j],
                )
            )

    def advance(self, seconds: float) -> None:
        """Poll, then step the twin ``seconds`` in feedback periods, reporting after each."""
        self.poll()
        if seconds <= 0:
            self.send_status()
            return
        n = max(1, round(seconds / self.feedback_period))
        for _ in range(n):
            self.twin.wait(seconds / n)
            self.send_status()


__all__ = [
    "MIT_ENTER",
    "MIT_EXIT",
    "MIT_LIMITS",
    "MIT_ZERO",
    "SERVO_ERRORS",
    "SERVO_LIMITS",
    "STATUS_PACKET",
    "CanJointBus",
    "CanTimeoutError",
    "MitCommand",
    "MitLimits",
    "MitReply",
    "MotorFaultError",
    "ServoCommand",
    "ServoMode",
    "ServoStatus",
    "VirtualAkMotor",
    "decode_mit_command",
    "decode_mit_reply",
    "decode_servo_command",
    "decode_servo_status",
    "encode_current",
    "encode_current_brake",
    "encode_duty",
    "encode_mit_command",
    "encode_mit_reply",
    "encode_mit_special",
    "encode_origin",
    "encode_position",
    "encode_position_velocity",
    "encode_servo",
    "encode_servo_status",
    "encode_velocity",
    "erpm_to_rad_s",
    "float_to_uint",
    "mit_special_kind",
    "rad_s_to_erpm",
    "servo_arbitration_id",
    "uint_to_float",
]
