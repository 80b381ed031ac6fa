"""CubeMars AK CAN framing (servo + MIT mode) and homing over python-can's virtual bus."""

import math
import uuid

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assemblykit.errors import FormatError
from assemblykit.teach.arm import load_arm
from assemblykit.teach.can import (
    MIT_LIMITS,
    CanJointBus,
    CanTimeoutError,
    MitLimits,
    MotorFaultError,
    ServoMode,
    VirtualAkMotor,
    decode_mit_command,
    decode_mit_reply,
    decode_servo_command,
    decode_servo_status,
    encode_current,
    encode_current_brake,
    encode_duty,
    encode_mit_command,
    encode_mit_reply,
    encode_mit_special,
    encode_origin,
    encode_position,
    encode_position_velocity,
    encode_servo_status,
    encode_velocity,
    erpm_to_rad_s,
    float_to_uint,
    mit_special_kind,
    uint_to_float,
)
from assemblykit.teach.motor import (
    BRAKE_CURRENTS,
    HomingConfig,
    HomingError,
    SimJointBus,
    TeachingMode,
    home_all,
    home_joint,
    motor,
    rpm_to_erpm,
)

ARM = load_arm()
FAST = HomingConfig(duty=-0.5, timeout=8.0)
IDS = (11, 12, 21, 22, 31, 32)
AK80_9 = MIT_LIMITS["AK80-9"]


# ---------------------------------------------------------------------- exact frames


def test_servo_frames_match_hand_computed_bytes():
    # duty -0.08 to driver 3: id (0 << 8) | 3 = 0x003; -0.08 * 100000 = -8000
    # = 2**32 - 8000 = 0xFFFFE0C0 (two's complement, big-endian)
    m = encode_duty(3, -0.08)
    assert (m.arbitration_id, m.is_extended_id, bytes(m.data)) == (
        0x003,
        True,
        bytes.fromhex("ffffe0c0"),
    )
    # current 0.3 A to driver 4: id (1 << 8) | 4 = 0x104; 0.3 A = 300 mA = 0x0000012C
    m = encode_current(4, 0.3)
    assert (m.arbitration_id, bytes(m.data)) == (0x104, bytes.fromhex("0000012c"))
    # brake 2 A to driver 4: id 0x204; 2000 mA = 0x000007D0
    assert bytes(encode_current_brake(4, 2.0).data) == bytes.fromhex("000007d0")
    assert encode_current_brake(4, 2.0).arbitration_id == 0x204
    # 1000 ERPM to driver 7: id 0x307; 1000 = 0x000003E8
    m = encode_velocity(7, 1000)
    assert (m.arbitration_id, bytes(m.data)) == (0x307, bytes.fromhex("000003e8"))
    # position 90 deg to driver 5: id 0x405; 90 * 10000 = 900000 = 0x000DBBA0
    m = encode_position(5, 90.0)
    assert (m.arbitration_id, bytes(m.data)) == (0x405, bytes.fromhex("000dbba0"))
    # origin (temporary) to driver 0x68: id (5 << 8) | 0x68 = 0x568, one byte 0
    m = encode_origin(0x68)
    assert (m.arbitration_id, bytes(m.data)) == (0x568, b"\x00")
    assert bytes(encode_origin(0x68, permanent=True).data) == b"\x01"
    # pos-spd to driver 1: id 0x601; -45.5 deg -> -455000 = 0xFFF90EA8;
    # 12000 ERPM / 10 = 1200 = 0x04B0; 30000 ERPM/s / 10 = 3000 = 0x0BB8
    m = encode_position_velocity(1, -45.5, 12000, 30000)
    assert (m.arbitration_id, bytes(m.data)) == (0x601, bytes.fromhex("fff90ea8 04b0 0bb8"))


def test_servo_status_frame_matches_hand_computed_bytes():
    # driver 2 status id (0x29 << 8) | 2 = 0x2902; 12.3 deg / 0.1 = 123 = 0x007B;
    # -1500 ERPM / 10 = -150 = 0xFF6A; 1.25 A / 0.01 = 125 = 0x007D; 31 C = 0x1F; error 0
    m = encode_servo_status(2, 12.3, -1500, 1.25, 31, 0)
    assert (m.arbitration_id, bytes(m.data)) == (0x2902, bytes.fromhex("007b ff6a 007d 1f 00"))
    s = decode_servo_status(
        can.Message(arbitration_id=0x2902, data=bytes.fromhex("ff9c0064fff6e203"))
    )
    # 0xFF9C = -100 -> -10.0 deg; 0x0064 = 100 -> 1000 ERPM; 0xFFF6 = -10 -> -0.1 A;
    # 0xE2 = -30 C as int8; error 3 = over-voltage
    assert (s.driver_id, s.position, s.speed, s.current, s.temperature, s.error_code) == (
        2, pytest.approx(-10.0), 1000.0, pytest.approx(-0.1), -30, 3,
    )  # fmt: skip
    assert s.error == "over-voltage"


def test_mit_frames_match_hand_computed_bytes():
    # AK80-9, p=1 rad, v=-2 rad/s, kp=100, kd=1, t=0.5 N m, steps (2**bits - 1) / span:
    # p: (1 + 12.5) * 65535 / 25 = 35388.9 -> 35389 = 0x8A3D
    # v: (-2 + 50) * 4095 / 100 = 1965.6 -> 1966 = 0x7AE
    # kp: 100 * 4095 / 500 = 819 = 0x333;  kd: 1 * 4095 / 5 = 819 = 0x333
    # t: (0.5 + 18) * 4095 / 36 = 2104.375 -> 2104 = 0x838
    # bytes: 8A 3D | 7A | E<<4|3 = E3 | 33 | 33 | 3<<4|8 = 38 | 38
    m = encode_mit_command(1, 1.0, -2.0, 100.0, 1.0, 0.5, "AK80-9")
    assert (m.arbitration_id, m.is_extended_id) == (1, False)
    assert bytes(m.data) == bytes.fromhex("8a3d 7a e3 33 33 38 38")
    # all zero: p = 12.5 * 65535 / 25 = 32767.5 -> 32768 = 0x8000; v = t = 2047.5 -> 0x800
    assert bytes(encode_mit_command(1, 0, 0, 0, 0, 0).data) == bytes.fromhex(
        "8000 80 00 00 00 08 00"
    )
    assert bytes(encode_mit_special(1, "enter").data) == bytes.fromhex("ffffffffffffff fc")
    assert bytes(encode_mit_special(1, "exit").data) == bytes.fromhex("ffffffffffffff fd")
    assert bytes(encode_mit_special(1, "zero").data) == bytes.fromhex("ffffffffffffff fe")
    assert mit_special_kind(encode_mit_special(9, "zero")) == "zero"
    # reply: id byte, p 0x8A3D, v 0x7AE, torque 0x838, temperature 35 + 40 = 0x4B, error 0
    r = encode_mit_reply(1, 1.0, -2.0, 0.5, "AK80-9", temperature=35)
    assert bytes(r.data) == bytes.fromhex("01 8a3d 7a e8 38 4b 00")
    rep = decode_mit_reply(r, "AK80-9")
    assert (rep.driver_id, rep.temperature, rep.error_code) == (1, 35, 0)
    assert rep.position == pytest.approx(35389 * 25 / 65535 - 12.5)


# ---------------------------------------------------------------------- round trips


LIMIT_KEYS = st.sampled_from(sorted(MIT_LIMITS))


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-1e3, 1e3),
    st.floats(0.1, 1e3),
    st.sampled_from([8, 12, 16]),
    st.floats(0, 1),
)
def test_float_uint_round_trip_error_is_at_most_half_a_step(lo, span, bits, frac):
    hi = lo + span
    x = lo + frac * span
    k = float_to_uint(x, lo, hi, bits)
    assert 0 <= k <= (1 << bits) - 1
    err = abs(uint_to_float(k, lo, hi, bits) - x)
    assert err <= span / (2 * ((1 << bits) - 1)) * (1 + 1e-9) + 1e-12
    assert err < span / (1 << bits)


@settings(max_examples=200, deadline=None)
@given(LIMIT_KEYS, *[st.floats(0, 1)] * 5, st.integers(0, 255))
def test_mit_command_pack_unpack_round_trip_over_the_ranges(name, fp, fv, fkp, fkd, ft, did):
    lim = MIT_LIMITS[name]
    p, v = (2 * fp - 1) * lim.p_max, (2 * fv - 1) * lim.v_max
    kp, kd, t = fkp * lim.kp_max, fkd * lim.kd_max, (2 * ft - 1) * lim.t_max
    cmd = decode_mit_command(encode_mit_command(did, p, v, kp, kd, t, name), name)
    assert cmd.driver_id == did
    for got, want, span, bits in [
        (cmd.position, p, 2 * lim.p_max, 16),
        (cmd.velocity, v, 2 * lim.v_max, 12),
        (cmd.kp, kp, lim.kp_max, 12),
        (cmd.kd, kd, lim.kd_max, 12),
        (cmd.torque, t, 2 * lim.t_max, 12),
    ]:
        assert abs(got - want) <= span / 2**bits


@settings(max_examples=100, deadline=None)
@given(*[st.floats(0, 1)] * 3, st.integers(-40, 215), st.integers(0, 255))
def test_mit_reply_round_trip(fp, fv, ft, temp, err):
    lim = AK80_9
    p, v, t = (2 * fp - 1) * 12.5, (2 * fv - 1) * 50.0, (2 * ft - 1) * 18.0
    r = decode_mit_reply(encode_mit_reply(7, p, v, t, lim, temp, err), lim)
    assert (r.driver_id, r.temperature, r.error_code) == (7, temp, err)
    assert abs(r.position - p) <= 25 / 2**16
    assert abs(r.velocity - v) <= 100 / 2**12
    assert abs(r.torque - t) <= 36 / 2**12


def test_mit_command_clips_out_of_range_values_to_the_range_ends():
    lim = MitLimits(12.5, 50.0, 18.0)
    cmd = decode_mit_command(encode_mit_command(1, 99.0, -99.0, 1e4, -1.0, 1e3, lim), lim)
    assert (cmd.position, cmd.velocity, cmd.kp, cmd.kd, cmd.torque) == pytest.approx(
        (12.5, -50.0, 500.0, 0.0, 18.0)
    )


@settings(max_examples=200, deadline=None)
@given(
    st.sampled_from(
        [
            (ServoMode.DUTY, 1.0, 1e-5),
            (ServoMode.CURRENT, 60.0, 1e-3),
            (ServoMode.CURRENT_BRAKE, 60.0, 1e-3),
            (ServoMode.VELOCITY, 1e5, 1.0),
            (ServoMode.POSITION, 36000.0, 1e-4),
        ]
    ),
    st.floats(-1, 1),
    st.integers(0, 255),
)
def test_servo_command_round_trip_within_half_an_lsb(case, frac, did):
    mode, limit, lsb = case
    encode = {
        ServoMode.DUTY: encode_duty,
        ServoMode.CURRENT: encode_current,
        ServoMode.CURRENT_BRAKE: encode_current_brake,
        ServoMode.VELOCITY: encode_velocity,
        ServoMode.POSITION: encode_position,
    }[mode]
    msg = encode(did, frac * limit)
    assert msg.arbitration_id == (int(mode) << 8) | did
    cmd = decode_servo_command(msg)
    assert (cmd.mode, cmd.driver_id) == (mode, did)
    assert abs(cmd.value - frac * limit) <= lsb / 2 + 1e-9 * limit


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-3276.7, 3276.7),
    st.floats(-327670, 327670),
    st.floats(-327.67, 327.67),
    st.integers(-128, 127),
    st.integers(0, 255),
)
def test_servo_status_round_trip_within_half_an_lsb(pos, spd, cur, temp, err):
    s = decode_servo_status(encode_servo_status(42, pos, spd, cur, temp, err))
    assert (s.driver_id, s.temperature, s.error_code) == (42, temp, err)
    assert abs(s.position - pos) <= 0.05 + 1e-9
    assert abs(s.speed - spd) <= 5.0 + 1e-6
    assert abs(s.current - cur) <= 0.005 + 1e-9


def test_out_of_range_servo_commands_are_refused():
    with pytest.raises(ValueError, match=r"duty command 1.5 outside \[-1, 1\]"):
        encode_duty(1, 1.5)
    with pytest.raises(ValueError, match="current command"):
        encode_current(1, 61.0)
    with pytest.raises(ValueError, match="driver id"):
        encode_position(256, 0.0)


# ---------------------------------------------------------------------- malformed frames


@pytest.mark.parametrize(
    ("decode", "msg", "match"),
    [
        (decode_servo_status, can.Message(arbitration_id=0x2901, data=b"\x00\x7b\xff"), "3 data bytes.*expected 8"),
        (decode_servo_status, can.Message(arbitration_id=0x2901, data=bytes(8), is_extended_id=False), "not an extended"),
        (decode_servo_status, can.Message(arbitration_id=0x0401, data=bytes(8)), "not a status frame"),
        (decode_servo_command, can.Message(arbitration_id=0x0701, data=bytes(4)), "packet type 7"),
        (decode_servo_command, can.Message(arbitration_id=0x0401, data=b"\x01\x02"), "position frame.*2 data bytes"),
        (decode_servo_command, can.Message(arbitration_id=0x0401, is_remote_frame=True), "remote frame"),
        (decode_mit_reply, can.Message(arbitration_id=0, data=b"\x01\x02\x03\x04", is_extended_id=False), "4 data bytes.*expected 6"),
        (decode_mit_command, can.Message(arbitration_id=1, data=bytes(5), is_extended_id=False), "expected 8"),
        (decode_mit_command, encode_mit_special(1, "enter"), "special 'enter'"),
    ],
)  # fmt: skip
def test_malformed_frames_raise_a_clear_format_error(decode, msg, match):
    with pytest.raises(FormatError, match=match):
        decode(msg)


# ---------------------------------------------------------------------- over the virtual bus


def _twin(seed=0, **kw):
    rng = np.random.default_rng(seed)
    twin = SimJointBus(
        lower=ARM.lower, upper=ARM.upper, offset=rng.uniform(-0.4, 0.4, 6), dt=0.002, **kw
    )
    twin._q[:] = rng.uniform(0.3 * ARM.lower, 0.3 * ARM.upper)
    return twin


@pytest.fixture
def channel():
    """A fresh virtual channel and its buses, shut down afterwards."""
    name, opened = f"ak-{uuid.uuid4().hex}", []

    def open_bus():
        b = can.Bus(interface="virtual", channel=name)
        opened.append(b)
        return b

    yield open_bus
    for b in opened:
        b.shutdown()


def _pair(channel, twin, **kw):
    motor_end = VirtualAkMotor(channel(), twin, IDS)
    host = CanJointBus(channel(), IDS, wait_hook=motor_end.advance, **kw)
    return host, motor_end


def test_status_over_the_virtual_bus_is_the_twin_state_in_output_units(channel):
    twin = _twin()
    twin._v[:] = [0.3, -0.2, 0.5, -0.5, 1.0, -1.0]
    host, _ = _pair(channel, twin)
    state, truth = host.read(), twin.read()
    np.testing.assert_allclose(state.position, truth.position, atol=math.radians(0.05) + 1e-12)
    # speed travels as ERPM in steps of 10: at most 5 ERPM off, seen through gear x pole pairs
    for j in range(6):
        per_erpm = 2 * math.pi / 60 / (motor(j).gear_ratio * motor(j).pole_pairs)
        assert abs(state.velocity[j] - truth.velocity[j]) <= 5 * per_erpm + 1e-12
    # AK60-6 (6:1, 14 pole pairs): 1 rad/s = 9.549 rpm = 9.549 * 84 = 802.1 ERPM, sent as 800
    assert rpm_to_erpm(60 / (2 * math.pi), motor(4)) == pytest.approx(802.1409, abs=1e-4)
    assert erpm_to_rad_s(800.0, motor(4)) == pytest.approx(800 / 84 * 2 * math.pi / 60)


def test_homing_over_the_virtual_bus_stops_at_the_mechanical_limit(channel):
    twin = _twin()
    host, motor_end = _pair(channel, twin)
    power_up_offset = twin.offset.copy()
    stop = ARM.lower[2] - twin.stop_margin
    res = home_joint(host, 2, -stop, FAST)
    # the detected stop is the mechanical stop through the unknown offset (0.1 deg status LSB)
    assert res.stop_position + power_up_offset[2] == pytest.approx(stop, abs=math.radians(0.1))
    assert twin.true_position[2] == pytest.approx(0.0, abs=math.radians(0.5))
    assert abs(host.read().position[2]) <= math.radians(0.5)
    # it went over CAN: duty frames toward the stop, two origins, position targets
    assert motor_end.received[ServoMode.DUTY] >= 1
    assert motor_end.received[ServoMode.SET_ORIGIN] == 2
    assert motor_end.received[ServoMode.POSITION] >= 2
    assert motor_end.rejected == []
    assert host.sent == motor_end.received


def test_homing_all_joints_over_three_buses_as_the_seed_wires_them(channel):
    # seed 004 §2.2.4: joints 1-2, 3-4, 5-6 on three buses; one virtual driver pair per bus
    twin = _twin(seed=3)
    names = [f"ak-{uuid.uuid4().hex}" for _ in range(3)]
    motor_buses = [can.Bus(interface="virtual", channel=n) for n in names]
    host_buses = [can.Bus(interface="virtual", channel=n) for n in names]
    try:
        ends = [
            VirtualAkMotor(motor_buses[k], twin, {2 * k: IDS[2 * k], 2 * k + 1: IDS[2 * k + 1]})
            for k in range(3)
        ]

        def advance(seconds):
            # one twin, three buses: step the twin once, let every driver pair report
            for e in ends:
                e.poll()
            if seconds > 0:
                twin.wait(seconds)
            for e in ends:
                e.send_status()

        host = CanJointBus([host_buses[j // 2] for j in range(6)], IDS, wait_hook=advance)
        results = home_all(host, -(ARM.lower - twin.stop_margin), FAST)
        assert [r.joint for r in results] == [5, 4, 3, 2, 1, 0]
        assert np.abs(twin.true_position).max() < math.radians(0.5)
        assert [e.received[ServoMode.SET_ORIGIN] for e in ends] == [4, 4, 4]
    finally:
        for b in motor_buses + host_buses:
            b.shutdown()


def test_homing_over_the_bus_times_out_when_the_joint_never_stops(channel):
    twin = _twin(has_stop=np.array([True, True, True, False, True, True]))
    host, _ = _pair(channel, twin)
    with pytest.raises(HomingError, match="never stopped within"):
        home_joint(host, 3, 1.0, HomingConfig(duty=-0.5, timeout=3.0))


def test_teaching_mode_sends_the_seed_brake_currents_as_current_frames(channel):
    twin = _twin()
    host, motor_end = _pair(channel, twin)
    twin._v[:] = 0.5  # the operator moves every joint
    mode = TeachingMode(host)
    mode.enable()
    mode.update()
    # joints 3-6 get -brake * tanh(v / 0.02) ~ -brake A; joints 1-2 no current frame
    assert motor_end.received[ServoMode.CURRENT] == 4
    sent = twin._cmd[2:]
    np.testing.assert_allclose(sent, -np.array(BRAKE_CURRENTS[2:]), atol=1e-3)
    assert twin._mode[:2] == ["position", "position"]


def test_a_silent_bus_raises_a_clear_timeout(channel):
    host = CanJointBus(channel(), IDS, timeout=0.05)  # real-time mode, nobody answers
    with pytest.raises(CanTimeoutError, match=r"driver id 11 \(joint 1\).*within 0.05 s"):
        host.read()


def test_a_driver_that_stops_reporting_times_out_in_lockstep(channel):
    twin = _twin()
    host, motor_end = _pair(channel, twin, timeout=0.02)
    host.read()
    motor_end.muted = True
    host.wait(0.2)  # the last status is now older than max_age
    with pytest.raises(CanTimeoutError, match="no fresh servo status"):
        host.read()


def test_a_driver_fault_stops_the_host(channel):
    twin = _twin()
    host, motor_end = _pair(channel, twin)
    motor_end.error_codes[4] = 2
    host.wait(0.01)
    with pytest.raises(MotorFaultError, match=r"joint 5 \(driver 31\): over-current \(code 2\)"):
        host.read()


def test_velocity_and_position_velocity_commands_convert_through_gear_and_pole_pairs(channel):
    twin = _twin()
    host, motor_end = _pair(channel, twin)
    host.command_velocity(2, 0.5)  # AK70-10: 0.5 rad/s -> 0.5 * 60 / 2pi * 10 * 21 ERPM
    msg = motor_end.bus.recv(timeout=1.0)
    assert decode_servo_command(msg).value == round(0.5 * 60 / (2 * math.pi) * 210)
    motor_end.apply(msg)
    host.wait(0.5)
    assert host.read().velocity[2] == pytest.approx(0.5, abs=0.01)
    host.command_position_velocity(2, 0.25, 1.0, 4.0)
    host.wait(1.0)
    assert host.read().position[2] == pytest.approx(0.25, abs=math.radians(0.1))


def test_a_short_status_frame_on_the_bus_raises_format_error_at_the_host(channel):
    host_bus, motor_bus = channel(), channel()
    host = CanJointBus(host_bus, IDS, timeout=0.05)
    motor_bus.send(can.Message(arbitration_id=0x2900 | IDS[0], data=b"\x00\x7b\xff"))
    with pytest.raises(FormatError, match=r"servo status frame \(id 0x290B\): 3 data bytes"):
        host.read()
