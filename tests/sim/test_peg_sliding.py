"""A peg pressed on the plate and slid sideways keeps its contact force (no contact chatter).

With MuJoCo's contact time constant at 2–4 ms on the 25 parallel tip contacts the pressed
peg bounced in a period-3 limit cycle while sliding (21–36 N at a 20 N set point, peaks
above 50 N at 30 N), which made every search strategy trip a 40 N safety limit.
"""

import numpy as np
import pytest

from assemblykit.control.twin_robot import PegTwinRobot
from assemblykit.sim.peg import PegConfig


def _slide(cfg, *, set_n=30.0, speed_mm_s=2.0, seconds=2.0):
    r = PegTwinRobot(cfg, episode=0, start_mm=(-15.0, 12.0), max_seconds=seconds + 5.0)
    while r.wrench()[2] < set_n:
        r.move_relative([0.0, 0.0, -0.05])
        r.step(0.02)
    z0 = r.pose()[2]
    rows = []
    for _ in range(int(seconds / 0.02)):
        dz = float(np.clip(0.02 * (r.wrench()[2] - set_n), -0.1, 0.1))
        r.move_relative([speed_mm_s * 0.02, 0.0, dz])
        r.step(0.02)
        rows.append(r.history(10))
    h = np.concatenate(rows, axis=1)
    return h[list(r.channel_names).index("Fz")][50:], r.pose()[0], z0


def test_sliding_peg_holds_its_contact_force():
    cfg = PegConfig(sensor_noise=False)
    fz, x_end, _ = _slide(cfg)
    assert x_end > -15.0 + 3.0  # it really slid (not stuck in static friction)
    assert fz.max() < 36.0
    assert np.median(fz) == pytest.approx(30.0, abs=1.0)
    # single-sample slips are allowed, sustained chatter is not
    assert np.mean(np.abs(fz - 30.0) > 5.0) < 0.05


def test_stiff_contacts_chatter_when_sliding():
    # the old default (2–4 ms) shows the limit cycle the default avoids
    cfg = PegConfig(sensor_noise=False, contact_timeconst=(0.002, 0.004))
    fz, _, _ = _slide(cfg, seconds=1.0)
    assert fz.max() > 40.0
    assert np.mean(np.abs(fz - 30.0) > 5.0) > 0.2
