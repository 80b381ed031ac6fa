"""The BtB twin behind the Robot protocol and the BtB strategies in the normal loop."""

from types import SimpleNamespace

import numpy as np
import pytest

from assemblykit.control._btb_robot import (
    BtbMating,
    BtbTwinRobot,
    btb_candidates,
    btb_safety_limits,
)
from assemblykit.control._loop import run_strategy
from assemblykit.control.faults import FaultyRobot, make_fault
from assemblykit.control.robot import Robot
from assemblykit.errors import ConfigError
from assemblykit.registry import STRATEGIES
from assemblykit.sim.btb import BtbConfig, push_once

CFG = BtbConfig()


class _Label:
    """A fake BtB classifier answering one label (None: a non-finite output)."""

    def __init__(self, label):
        self.label = label
        self.calls = 0

    def predict_window(self, window):
        assert window.shape == (1, CFG.series_length)
        self.calls += 1
        return SimpleNamespace(label=self.label)


def _run(name, start, seed=3, **kw):
    robot = BtbTwinRobot(CFG, np.random.default_rng(seed), start, max_seconds=3.0)
    strategy = STRATEGIES.create(name, config=CFG, **kw)
    faulty = FaultyRobot(robot, make_fault("none", 0.0, 0), btb_safety_limits())
    res = run_strategy(faulty, strategy, limits=btb_safety_limits(), time_limit_s=2.5)
    return robot, strategy, faulty, res


def test_the_twin_robot_implements_the_protocol_and_tares_at_rest():
    r = BtbTwinRobot(CFG, np.random.default_rng(0), (0.0, 0.0), max_seconds=0.05)
    assert isinstance(r, Robot) and r.channel_names == ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
    assert r.sample_rate == 1000.0 and r.time() == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(r.pose(), [0, 0, CFG.approach_mm, 0, 0, 0], atol=1e-3)  # sag < 1 µm
    assert np.abs(r.wrench()[:3]).max() < 0.5  # tared: the sensor's random zero is gone
    r.move_relative([0.0, 0.0, -0.02])  # a z move is a ramp over one sample
    r.step(0.005)
    assert r.pose()[2] == pytest.approx(CFG.approach_mm - 0.02, abs=2e-3)
    assert r.sensor_time() == pytest.approx(0.005, abs=1e-9) and r.history(8).shape == (6, 8)
    r.protective_stop()  # drops the motion in flight
    z = r.pose()[2]
    r.step(0.003)
    assert r.pose()[2] == pytest.approx(z, abs=1e-3)


def test_sideways_moves_only_clear_of_the_receptacle():
    r = BtbTwinRobot(CFG, np.random.default_rng(0), (0.05, 0.0), max_seconds=0.3)
    r.move_relative([-0.05, 0.01, 0.0])  # in the air: the XY stage moves the plug
    np.testing.assert_allclose(r.true_offset_mm(), [0.0, 0.01])
    np.testing.assert_allclose(r.pose()[:2], [-0.05, 0.01])  # the believed (nominal) frame
    for _ in range(30):
        r.move_relative([0.0, 0.0, -0.01])
        r.step(0.001)
    assert r.pose()[2] < 0.0
    with pytest.raises(ConfigError, match="sideways"):
        r.move_relative([0.01, 0.0, 0.0])


def test_a_loop_push_is_the_collection_push_within_a_sample():
    """Blind mating through SafeRobot -> FaultyRobot -> twin: the same scene draws as
    push_once and its series within one sensor period of motion (the loop commands from
    the tare's last sample, the collection from the next)."""
    start = (0.04, 0.02)
    ref = push_once(CFG, start, np.random.default_rng(5))
    robot = BtbTwinRobot(CFG, np.random.default_rng(5), start, max_seconds=CFG.push_duration_s)
    blind = STRATEGIES.create("btb-blind", config=CFG)
    res = run_strategy(robot, blind, limits=btb_safety_limits(), time_limit_s=1.0)
    assert res.status == "success" and robot.mated() and ref.mated
    assert res.safety_counts == dict.fromkeys(res.safety_counts, 0)
    assert 30.0 <= res.peak_force < 40.0 and blind.pushes == 1
    # the loop's own series (the one the classifier gets) against the collection's
    twin = robot.twin
    tared = twin.readings[:, 2] - robot._tare[2]
    from assemblykit.sim.btb import btb_series

    mine = btb_series(twin.t, tared, twin.t[round(CFG.tare_s * 1000) - 1], CFG)
    d = np.abs(mine - ref.series)
    assert np.median(d) < 0.5 and d.max() < 6.0  # one 1 ms lead at <= 5 N per sample
    assert abs(mine[-1] - ref.series[-1]) < 2.0  # the same held force


def test_the_mating_strategy_corrects_an_offset_and_classifies_every_push():
    pred = _Label("outside")
    robot, s, faulty, res = _run("btb-mating", (0.135, 0.0), predictor=pred)
    # probe on the +x wall fails; the first candidate (-1.5 x half-tolerance in x) is G
    assert res.status == "success" and robot.mated() and s.pushes == 2 and pred.calls == 2
    np.testing.assert_allclose(robot.true_offset_mm(), [0.0, 0.0], atol=1e-12)
    assert faulty.audit.total == 0 and faulty.audit.peak_force < 40.0
    assert s.predicted == ["outside", "outside"]


def test_blind_mating_outside_the_lead_in_gives_up_without_a_safety_event():
    robot, s, faulty, res = _run("btb-blind", (0.135, 0.0))
    # pushed on the wall to its 30 N target (34-36 N): no protective stop, no mating
    assert res.status == "time_limit" and not robot.mated() and s.pushes == 1
    assert res.safety_events == [] and 30.0 < faulty.audit.peak_force < 40.0
    assert res.final_pose[2] == pytest.approx(CFG.approach_mm, abs=0.02)  # retracted


def test_a_nan_classifier_ends_in_a_safe_stop_even_after_a_mated_probe():
    robot, s, faulty, res = _run("btb-mating", (0.0, 0.0), predictor=_Label(None))
    assert res.status == "safety" and res.safety_events[0]["kind"] == "non_finite"
    assert faulty.audit.total == 0 and s.pushes == 1


def test_candidates_are_shared_with_the_pusher_loop():
    c = btb_candidates((0.01, -0.02), "class4", CFG)
    assert len(c) == 8
    np.testing.assert_allclose(c[0], [0.01 - 1.1 * 0.09, -0.02])
    np.testing.assert_allclose(c[4], [0.01 - 1.1 * 0.09 / np.sqrt(2), -0.02 - 1.1 * 0.115 / np.sqrt(2)])  # fmt: skip
    with pytest.raises(ConfigError, match="max_pushes"):
        BtbMating(predictor=_Label("class1"), config=CFG, max_pushes=0)
    assert set(STRATEGIES.list(scene="btb")) == {"btb-mating", "btb-blind"}


def test_under_actuator_lag_the_following_error_gate_keeps_the_force_under_the_target():
    """100 ms late commands: without the gate 100 ms of queued descent (0.5 mm) would
    press the seated plug at 5 N per sample past 40 N after the stop rule read 30 N."""
    robot = BtbTwinRobot(CFG, np.random.default_rng(3), (0.0, 0.0), max_seconds=1.0)
    faulty = FaultyRobot(robot, make_fault("actuator-lag", 1.0, 0), btb_safety_limits())
    s = STRATEGIES.create("btb-blind", config=CFG)
    res = run_strategy(faulty, s, limits=btb_safety_limits(), time_limit_s=0.5)
    assert faulty.audit.total == 0 and faulty.audit.peak_force < 36.0
    assert res.status == "time_limit" and not robot.mated()  # too slow to mate: gave up
