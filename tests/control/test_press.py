"""The force-limited press/lift shared by the MPCC and CAEC strategies, and its slip catch."""

import math

import pytest

from assemblykit.control._press import ForceLimitedPress
from assemblykit.errors import ConfigError


def _press(**kw):
    p = dict(speed_mm_s=2.0, block_force_n=10.0, stall_s=0.1, cycle_s=0.02, backoff_mm_per_n=0.05)
    p.update(kw)
    return ForceLimitedPress(**p)


def test_press_descends_backs_off_and_blocks():
    p = _press()
    p.start(0.0)
    assert p.step(0.0, 0.0, 2.0) == pytest.approx(-0.04)  # 2 mm/s x 20 ms down
    assert p.step(-0.04, -0.08, 14.0) == pytest.approx(0.04)  # 4 N over: capped back-off
    assert p.step(-0.04, -0.04, 10.4) == pytest.approx(0.02)  # 0.05 mm/N x 0.4 N
    p.step(-0.1, -0.1, 9.0)  # depth gained: the stall timer restarts
    # no depth gained for stall_s (5 cycles) at >= block / 2: blocked
    out = [p.step(-0.1, -0.1, 9.0) for _ in range(5)]
    assert out[-1] is None and all(v is not None for v in out[:-1])


def test_slip_catch_reanchors_the_command():
    p = _press()
    p.start(0.0)
    p.step(-1.0, -3.0, 9.9)  # stuck at 1 mm, the command 2 mm below (spring loaded)
    dz = p.step(-1.3, -3.04, 3.0)  # 0.3 mm in 20 ms = 15 mm/s > 1.5 x 2 mm/s: a slip
    assert dz == pytest.approx(1.5)  # toward the part, at most max_catch_mm
    assert p.catches == 1
    # descending at the press speed is no slip
    q = _press()
    q.start(0.0)
    q.step(0.0, -0.1, 1.0)
    assert q.step(-0.04, -0.14, 1.0) == pytest.approx(-0.04)


def test_lift_pulls_up_limited_by_the_pull_and_never_blocks():
    p = _press(direction=1)
    p.start(-2.0)
    assert p.step(-2.0, -2.0, 0.0) == pytest.approx(0.04)  # up
    assert p.step(-2.0, -1.0, 12.0) == pytest.approx(-0.04)  # pulling 12 N: give way
    assert all(p.step(-2.0, -1.0, 9.0) is not None for _ in range(50))  # never blocked
    p.step(-2.0, -1.0, 9.0)
    assert p.step(-1.6, -1.0, 1.0) == pytest.approx(-0.6)  # shot up 20 mm/s: catch down


@pytest.mark.parametrize("bad", [{"speed_mm_s": 0}, {"cycle_s": math.nan}, {"direction": 0}])
def test_bad_parameters_are_refused(bad):
    with pytest.raises(ConfigError):
        _press(**bad)


def _stick_slip_peak(press, *, shoulder_mm=3.5):
    """1-D part under a Cartesian impedance (4000 N/m, 300 N s/m, 2 kg), pressed into a
    sticky band at 3.0-3.1 mm (breakaway 6 N, kinetic 1 N) above a stiff shoulder
    (2e6 N/m); commands interpolated over each 20 ms cycle. Returns the peak shoulder
    force [N]."""
    k, b, m, ks, fs, fk = 4000.0, 300.0, 2.0, 2e6, 6.0, 1.0
    dt, cycle = 1e-4, 0.02
    sticky, shoulder = (3.0e-3, 3.1e-3), shoulder_mm * 1e-3
    x = v = cmd = rate = 0.0
    left, ticks, peak, stuck = 0, int(round(cycle / dt)), 0.0, False
    press.start(0.0)
    for i in range(int(6.0 / dt)):
        if i % ticks == 0:
            dz = press.step(-x * 1e3, -cmd * 1e3, k * (cmd - x))  # heights = -depth [mm]
            if dz is None:
                break
            rate, left = -dz * 1e-3 / ticks, ticks
        if left > 0:
            cmd, left = cmd + rate, left - 1
        f = k * (cmd - x) - b * v
        f_stop = ks * (x - shoulder) if x > shoulder else 0.0
        peak = max(peak, f_stop)
        if sticky[0] <= x <= sticky[1] and abs(v) < 1e-6 and abs(f) <= fs:
            v = 0.0
            continue
        fric = -math.copysign(fk, v) if abs(v) > 1e-9 else 0.0
        v += (f - f_stop + fric) / m * dt
        x += v * dt
        if not stuck and v > 0 and sticky[0] <= x < sticky[0] + 2e-5:
            v, stuck = 0.0, True
    return peak


def test_slip_catch_softens_the_impact_after_a_stick_slip():
    # physical sanity on a stick-slip model: without the catch the released spring drives
    # the part into the shoulder 0.4 mm below at speed; with it the impact is far smaller
    free = _stick_slip_peak(_press(stall_s=0.6, slip_factor=1e9))
    caught = _stick_slip_peak(_press(stall_s=0.6))
    assert free > 15.0
    assert caught < 0.6 * free
