"""Strategies on the fake robot: they find the hole, and unsafe ones are stopped."""

import numpy as np
import pytest
from control_fakes import FakeRobot, LinearPredictor

from assemblykit.control import SafetyLimits, SearchAndInsert, SpiralSearch, StraightDescent
from assemblykit.control._loop import run_strategy
from assemblykit.control.strategies import AREA_CORRECTION
from assemblykit.registry import STRATEGIES


def test_spiral_finds_a_hole_on_a_tiny_config():
    robot = FakeRobot(start_mm=(1.7, -1.2, 1.0))
    res = run_strategy(robot, SpiralSearch(pitch_mm=1.0, speed_mm_s=20), time_limit_s=5.0)
    assert res.success, res.status
    assert robot.pose()[2] <= -2.5
    assert np.hypot(*robot.pose()[:2]) <= 0.6
    assert res.peak_force <= 32.0 and sum(res.safety_counts.values()) == 0


def test_straight_descent_only_succeeds_inside_capture():
    assert run_strategy(
        FakeRobot(start_mm=(0.3, 0.0, 1.0)), StraightDescent(), time_limit_s=2
    ).success
    res = run_strategy(FakeRobot(start_mm=(3.0, 0.0, 1.0)), StraightDescent(), time_limit_s=2)
    assert not res.success and res.status == "time_limit"


def test_search_and_insert_with_an_exact_regressor_is_fast():
    robot = FakeRobot(start_mm=(12.0, -9.0, 1.0))
    strat = SearchAndInsert(LinearPredictor(robot))
    res = run_strategy(robot, strat, time_limit_s=8.0)
    assert res.success
    # 15 mm at the 0.1 mm-per-cycle (5 mm/s) speed limit: 3 s of search, plus approach/insert
    assert 3.0 < res.seconds < 4.5


def test_nan_predictions_stop_safely_and_retract():
    robot = FakeRobot(start_mm=(5.0, 5.0, 1.0))
    res = run_strategy(robot, SearchAndInsert(LinearPredictor(robot, nan=True)), time_limit_s=5.0)
    assert res.status == "safety" and not res.success
    assert res.safety_counts["non_finite"] == 1
    assert robot.wrench()[2] == 0.0 and robot.pose()[2] > 0  # off the plate


class _Presser(StraightDescent):
    """Ignores its force loop: keeps pressing down (would exceed 40 N)."""

    def select_action(self, obs):
        action = super().select_action(obs)
        action.move_mm[2] = -0.2
        return action


def test_a_strategy_that_would_exceed_40n_is_stopped():
    robot = FakeRobot(start_mm=(5.0, 0.0, 0.5))
    res = run_strategy(robot, _Presser(), limits=SafetyLimits(max_force_n=40.0), time_limit_s=5)
    assert res.status == "safety" and res.safety_counts["force"] == 1
    # the protective stop fires before the limit: at 36-38 N the next 0.2 mm step (4 N)
    # would pass 39 N, so the true force never exceeds 40 N
    assert 36.0 <= res.peak_force <= 40.0


def test_classifier_directions_point_against_the_error():
    # error area E (peg at +x of the hole) -> move -x; N -> move -y
    assert np.allclose(AREA_CORRECTION["E"], [-1, 0])
    assert np.allclose(AREA_CORRECTION["N"], [0, -1], atol=1e-12)
    assert np.allclose(AREA_CORRECTION["SW"], [np.sqrt(0.5), np.sqrt(0.5)])


def test_strategies_are_registered():
    assert {"search-and-insert", "spiral", "straight-descent"} <= set(STRATEGIES.list())
    assert isinstance(STRATEGIES.create("spiral", pitch_mm=0.5), SpiralSearch)


@pytest.mark.parametrize("bad", [{"cycle_s": 0}, {"drop_fraction": 1.5}, {"stall_cycles": 0},
                                 {"stall_cycles": 2.5}, {"stall_cycles": True}])  # fmt: skip
def test_bad_parameters_are_refused(bad):
    from assemblykit.errors import ConfigError

    with pytest.raises(ConfigError):
        StraightDescent(**bad)


class _SectorClassifier:
    """An exact error-area 'classifier' of the fake robot (seed 001's 8 areas + center)."""

    kind = "classifier"
    window = 1
    class_names = ("E", "NE", "N", "NW", "W", "SW", "S", "SE", "center")

    def __init__(self, robot):
        self.robot = robot

    def __call__(self, history, channel_names):
        from assemblykit.control import Prediction
        from assemblykit.sim.peg import error_area

        e = self.robot.pose()[:2] - self.robot.hole
        k = int(error_area(e[None], 1.0)[0])
        proba = np.eye(9)[k]
        return Prediction("classifier", label=self.class_names[k], proba=proba)


@pytest.mark.parametrize("kind", ["regressor", "classifier"])
def test_search_and_hop_predicts_at_rest_and_hops_to_the_hole(kind):
    from assemblykit.control import SearchAndHop

    robot = FakeRobot(start_mm=(-14.0, 11.0, 1.0))
    pred = LinearPredictor(robot) if kind == "regressor" else _SectorClassifier(robot)
    strat = SearchAndHop(pred)
    res = run_strategy(robot, strat, time_limit_s=15.0, record=True)
    assert res.success, res.status
    assert res.peak_force < 32.0  # never slid under load
    # hops (0.4 mm per cycle) happen in the air; on the plate only the fine spiral slides
    tr = res.trace
    step = np.hypot(np.diff(tr["x"]), np.diff(tr["y"]))
    assert strat.hops >= 1 and (step > 0.15).any()
    assert all(tr["z"][i] > 0.2 for i in np.flatnonzero(step > 0.15))


class _WayOff:
    """A regressor that always says the peg is 100 mm at -x of the hole (move +x)."""

    window = 10
    kind = "regressor"

    def __call__(self, history, channel_names):
        from assemblykit.control import Prediction

        return Prediction("regressor", error_mm=np.array([-100.0, 0.0]))


@pytest.mark.parametrize("cls", ["SearchAndInsert", "SearchAndHop"])
def test_a_wrong_model_keeps_the_search_inside_its_region(cls):
    import assemblykit.control as C

    robot = FakeRobot(start_mm=(20.0, 3.0, 1.0))
    strat = getattr(C, cls)(_WayOff(), search_region_mm=25.0)
    res = run_strategy(robot, strat, limits=SafetyLimits(), time_limit_s=4.0, record=True)
    assert res.status == "time_limit" and sum(res.safety_counts.values()) == 0
    assert max(res.trace["x"]) == pytest.approx(25.0, abs=1e-6)


def test_a_force_above_the_backoff_lifts_instead_of_moving():
    strat = SpiralSearch(backoff_force_n=36.0)
    strat.phase, strat.contact_z = "search", 0.0
    obs = {"pose": np.zeros(6), "wrench": np.array([0.0, 0.0, 37.0, 0, 0, 0]), "history": None,
           "channel_names": (), "time": 0.0}  # fmt: skip
    a = strat.select_action(obs)
    assert np.allclose(a.move_mm, [0.0, 0.0, strat.max_dz_mm]) and strat.n_backoffs == 1
    obs["wrench"][2] = 30.0
    a = strat.select_action(obs)
    assert np.hypot(*a.move_mm[:2]) > 0  # below it the spiral goes on


@pytest.mark.parametrize("cls", [StraightDescent, SpiralSearch])
def test_the_following_error_gate_keeps_the_force_loop_stable_under_actuator_lag(cls):
    from assemblykit.control.faults import FaultyRobot, make_fault

    def run(max_following_mm):
        robot = FakeRobot(start_mm=(3.0, 0.0, 1.0))  # outside the capture: a press on the plate
        faulty = FaultyRobot(robot, make_fault("actuator-lag", 1.0, 0))  # 100 ms = 5 cycles
        strat = cls(max_following_mm=max_following_mm)
        res = run_strategy(faulty, strat, limits=SafetyLimits(), time_limit_s=3.0)
        return res, faulty.audit.peak_force, strat

    res, peak, strat = run(0.15)
    # at most 0.15 mm of unexecuted downward motion on a 20 N/mm contact: <= 3 N overshoot
    assert res.status == "time_limit" and peak <= 33.5 and strat.n_gated > 0
    res, peak, strat = run(None)  # without the gate the 30 N loop swings up to the stop
    assert res.status == "safety" and peak > 36.0 and strat.n_gated == 0


def test_the_following_error_gate_leaves_an_unlagged_press_alone():
    robot = FakeRobot(start_mm=(3.0, 0.0, 1.0))
    strat = StraightDescent()
    res = run_strategy(robot, strat, limits=SafetyLimits(), time_limit_s=2.0, record=True)
    assert strat.n_gated == 0 and res.peak_force == pytest.approx(30.0, abs=1.0)
    # cmd_z is the integral of every command: the fake arm's target is exactly that
    assert strat.cmd_z == pytest.approx(robot.cmd[2], abs=1e-9)


@pytest.mark.parametrize("bad", [{"max_following_mm": 0.0}, {"arm_compliance_mm_per_n": -1.0},
                                 {"arm_compliance_mm_per_n": float("nan")},
                                 {"max_lateral_force_n": 0.0}, {"max_yield_mm": -0.1},
                                 {"insert_lateral_force_n": -1.0}])  # fmt: skip
def test_bad_gate_parameters_are_refused(bad):
    from assemblykit.errors import ConfigError

    with pytest.raises(ConfigError):
        SpiralSearch(**bad)


def _executed(strat, obs):
    """The arm has executed every XY command: the TCP sits ``F * compliance`` off it."""
    strat.cmd_xy = np.asarray(obs["pose"][:2], float) - np.asarray(obs["wrench"][:2], float) * 0.05


def test_a_lateral_jam_yields_along_the_push_instead_of_searching_on():
    strat = SpiralSearch(max_lateral_force_n=20.0)
    strat.phase, strat.contact_z = "search", 0.0
    obs = {"pose": np.zeros(6), "wrench": np.array([0.0, 16.0, 30.0, 0, 0, 0]), "history": None,
           "channel_names": (), "time": 0.0}  # fmt: skip
    _executed(strat, obs)
    sliding = strat.select_action(obs).move_mm  # 16 N of friction: the spiral goes on
    assert strat.n_yields == 0 and np.hypot(*sliding[:2]) > 0
    obs["wrench"][:2] = [-15.0, 20.0]  # 25 N: caught on an edge
    _executed(strat, obs)
    a = strat.select_action(obs)
    # the XY target yields along the push by (25 - 10) N * 0.05 mm/N = 0.75 mm, capped at 0.5
    np.testing.assert_allclose(a.move_mm[:2], [-0.3, 0.4], atol=1e-12)
    assert strat.n_yields == 1
    # on the plate the next yield does not wait for it (nothing to overshoot into)
    np.testing.assert_allclose(strat.select_action(obs).move_mm[:2], [-0.3, 0.4], atol=1e-12)
    assert strat.n_yields_held == 0
    obs["wrench"][:3] = [-18.0, 24.0, 30.0]  # |F| 43.3 N > backoff: lift and yield together
    _executed(strat, obs)
    a = strat.select_action(obs)
    np.testing.assert_allclose(a.move_mm, [-0.3, 0.4, strat.max_dz_mm], atol=1e-12)
    off = SpiralSearch(max_lateral_force_n=None)
    off.phase, off.contact_z = "search", 0.0
    obs["wrench"][:3] = [-15.0, 20.0, 30.0]
    assert np.hypot(*off.select_action(obs).move_mm[:2]) < 0.2 and off.n_yields == 0


def test_an_insert_does_not_keep_a_wall_loaded():
    # in the hole a lateral force is a wall pushing back on the XY target: yield from 5 N
    strat = StraightDescent()
    strat.phase, strat.insert_z, strat.cmd_z = "insert", -0.4, -0.4
    obs = {"pose": np.array([0, 0, -1.0, 0, 0, 0.0]), "wrench": np.array([12.0, -9.0, 20.0, 0, 0, 0]),
           "history": None, "channel_names": (), "time": 0.0}  # fmt: skip
    _executed(strat, obs)
    a = strat.select_action(obs)
    # 15 N: along the push by (15 - 2.5) N * 0.05 mm/N = 0.625 mm, capped at 0.5 mm
    np.testing.assert_allclose(a.move_mm[:2], [0.4, -0.3], atol=1e-12)
    assert a.phase == "insert" and a.move_mm[2] < 0 and strat.n_yields == 1
    # the next cycle reads the same: that yield is still in flight (a late arm), so this
    # one waits for it (holds still) instead of stacking another 0.5 mm across the hole
    a = strat.select_action(obs)
    assert np.all(a.move_mm[:2] == 0) and strat.n_yields_held == 1 and strat.n_yields == 2
    obs["pose"][:2] += [0.16, -0.12]  # 0.2 of the 0.5 mm executed: 0.2 mm more may go
    np.testing.assert_allclose(strat.select_action(obs).move_mm[:2], [0.16, -0.12], atol=1e-12)
    assert strat.n_yields_held == 2
    obs["wrench"][:2] = [3.0, -4.0]  # 5 N: at the threshold, left alone
    _executed(strat, obs)
    assert np.all(strat.select_action(obs).move_mm[:2] == 0) and strat.n_yields == 3
    # the same 15 N in the search is sliding friction (under max_lateral_force_n): no yield
    strat.phase, strat.contact_z = "search", 0.0
    obs["wrench"][:3] = [12.0, -9.0, 30.0]
    obs["pose"][2] = 0.0
    assert strat.select_action(obs).phase == "search" and strat.n_yields == 3
    # None leaves the insert to max_lateral_force_n (20 N)
    off = StraightDescent(insert_lateral_force_n=None)
    off.phase, off.insert_z, off.cmd_z = "insert", -0.4, -0.4
    obs["pose"][2], obs["wrench"][:3] = -1.0, [12.0, -9.0, 20.0]
    assert np.all(off.select_action(obs).move_mm[:2] == 0) and off.n_yields == 0


def test_a_search_in_the_holes_mouth_yields_to_the_chamfer_as_the_insert_does():
    # below the surface by more than drop_depth_mm while Fz still holds (no drop yet): the
    # peg sits on the hole's chamfer, and the chamfer's push points to the hole centre
    strat = SpiralSearch()
    strat.phase, strat.contact_z, strat.cmd_z = "search", 0.0, -0.75
    obs = {"pose": np.array([-0.55, 0.0, -0.75, 0, 0, 0]), "wrench": np.array([12.0, 0.0, 27.0, 0, 0, 0]),
           "history": None, "channel_names": (), "time": 0.0}  # fmt: skip
    _executed(strat, obs)
    a = strat.select_action(obs)
    # 12 N (under the plate's 20 N yield): along the push by (12 - 2.5) * 0.05 = 0.475 mm
    np.testing.assert_allclose(a.move_mm[:2], [0.475, 0.0], atol=1e-12)
    assert a.phase == "search" and strat.n_yields == 1
    a = strat.select_action(obs)  # that yield is still in flight: only 0.025 mm more may go
    np.testing.assert_allclose(a.move_mm[:2], [0.025, 0.0], atol=1e-12)
    assert strat.n_yields_held == 1
    # on the plate (within drop_depth_mm of the contact height) the same 12 N is friction
    obs["pose"][2] = -0.2
    _executed(strat, obs)
    a = strat.select_action(obs)
    assert strat.n_yields == 2 and np.hypot(*a.move_mm[:2]) > 0  # the spiral goes on


def test_an_insert_that_stalls_on_the_floor_unloads_and_ends_blocked():
    # the floor 2 mm down lies above the 2.5 mm target: what a misjudged depth looks like
    robot = FakeRobot(start_mm=(0.0, 0.0, 1.0), hole_depth_mm=2.0)
    strat = StraightDescent()
    res = run_strategy(robot, strat, limits=SafetyLimits(), time_limit_s=5.0, record=True)
    assert res.status == "blocked" and not res.success
    assert strat.n_stalled == strat.stall_cycles == 10
    assert robot.pose()[2] == pytest.approx(-2.0)  # it got in, to the floor
    assert robot.wrench()[2] < strat.approach_slow_n  # unloaded before it ended
    assert 4 in res.trace["phase"] and res.seconds < 1.5
    # the insert is held at the search force, not pressed on towards the 36 N back-off
    assert res.peak_force <= strat.search_force_n + 1.0 and sum(res.safety_counts.values()) == 0
    # without the stall rule the same insert holds the press on the floor until the time limit
    robot = FakeRobot(start_mm=(0.0, 0.0, 1.0), hole_depth_mm=2.0)
    strat = StraightDescent(stall_cycles=None)
    res = run_strategy(robot, strat, time_limit_s=3.0)
    assert res.status == "time_limit" and robot.wrench()[2] >= 0.9 * strat.search_force_n
    assert res.peak_force <= strat.search_force_n + 1.0


def test_the_stall_count_restarts_when_the_insert_gains_depth_again():
    strat = StraightDescent(stall_cycles=3)
    strat.phase, strat.insert_z, strat.cmd_z = "insert", -0.4, -0.4
    obs = {"pose": np.array([0, 0, -1.0, 0, 0, 0.0]), "wrench": np.array([0, 0, 31.0, 0, 0, 0]),
           "history": None, "channel_names": (), "time": 0.0}  # fmt: skip
    acts = [strat.select_action(obs) for _ in range(3)]  # 1st sets the depth, 2 counted
    assert [a.phase for a in acts] == ["insert"] * 3 and strat.n_stalled == 2
    # at 31 N the insert runs the force loop (a small lift), it does not press on
    assert all(a.move_mm[2] == pytest.approx(strat.force_gain_mm_per_n * 1.0) for a in acts)
    obs["pose"][2] = -1.06  # 0.06 mm deeper: progress, the count starts again
    assert strat.select_action(obs).phase == "insert" and strat.n_stalled == 0
    obs["wrench"][2] = 20.0  # under the search force: not counted
    assert strat.select_action(obs).phase == "insert" and strat.n_stalled == 0
    obs["wrench"][2] = 31.0
    assert [strat.select_action(obs).phase for _ in range(3)] == ["insert", "insert", "blocked"]
    a = strat.select_action(obs)  # still loaded: lift
    assert a.phase == "blocked" and not a.done and a.move_mm[2] == pytest.approx(strat.max_dz_mm)
    obs["wrench"][2] = 1.0
    a = strat.select_action(obs)
    assert a.done and a.phase == "blocked"
