"""CAEC closed loop (seed 002): servo law, 6-DoF safety, stop rule, buckling iterations, trials."""

import math

import numpy as np
import pytest
from control_fakes import ClockedFake
from scipy.spatial.transform import Rotation

from assemblykit.control.caec import (
    CaecAssembly,
    CaecTwinRobot,
    PoseSafeRobot,
    PoseSafetyLimits,
    converged,
    run_caec_strategy,
    servo_increment,
    summarise_caec_trials,
    two_sample_tests,
)
from assemblykit.errors import ConfigError, SafetyError
from assemblykit.registry import STRATEGIES


class KinematicCaec(ClockedFake):
    """Test double: a 6-DoF point TCP over a receptacle, no physics engine.

    The TCP is at its command (believed frame: the start pose is the origin); the target sits
    at ``-disturbance``. The receptacle face is ``hover_mm`` below the target; the part goes
    in (to ``depth_mm`` below the face) when its lateral deviation is within ``capture_mm``
    and its rotation within ``capture_deg``, else the face stops it and pushes back with
    ``k`` N/mm.
    """

    sample_rate = 500.0
    channel_names = ("fx", "fy", "fz", "mx", "my", "mz")

    def __init__(self, disturbance, *, hover_mm=3.0, depth_mm=5.0, capture_mm=0.12,
                 capture_deg=1.0, k=20.0):  # fmt: skip
        d = np.asarray(disturbance, float)
        self.t_pos = -d[:3]
        # R_cur = R_t exp(rot) at the start, R_cur = I  =>  R_t = exp(rot)^-1
        self.r_t = Rotation.from_rotvec(np.radians(d[3:])).inv()
        self.cmd = np.zeros(3)
        self.rot = Rotation.identity()
        self.hover, self.depth, self.cap, self.cap_deg, self.k = hover_mm, depth_mm, capture_mm, capture_deg, k  # fmt: skip
        self.t = 0.0
        self.max_step = np.zeros(2)

    def true_deviation(self):
        pos = self._z_pos()
        rot = (self.r_t.inv() * self.rot).as_rotvec()
        return np.concatenate([pos - self.t_pos, np.degrees(rot)])

    def _floor(self):
        lat = np.hypot(*(self.cmd[:2] - self.t_pos[:2]))
        rot = np.degrees((self.r_t.inv() * self.rot).magnitude())
        face = self.t_pos[2] - self.hover
        return face - self.depth if (lat <= self.cap and rot <= self.cap_deg) else face

    def _z_pos(self):
        return np.array([*self.cmd[:2], max(self.cmd[2], self._floor())])

    def pose(self):
        return np.concatenate([self._z_pos(), self.rot.as_rotvec()])

    def wrench(self):
        return np.array([0, 0, self.k * max(0.0, self._floor() - self.cmd[2]), 0, 0, 0])

    def move_relative(self, delta):
        self.move_pose_relative(np.concatenate([delta, np.zeros(3)]))

    def move_pose_relative(self, d):
        d = np.asarray(d, float)
        self.max_step = np.maximum(self.max_step, [np.linalg.norm(d[:3]), np.linalg.norm(d[3:])])
        self.cmd = self.cmd + d[:3]
        self.rot = self.rot * Rotation.from_rotvec(d[3:])

    def step(self, seconds):
        self.t += seconds

    def observation(self):
        return np.zeros((18, 4, 4), np.uint8)


class Oracle:
    """predict_step from the robot's true deviation plus a fixed bias (a test double)."""

    def __init__(self, robot, bias=(0, 0, 0, 0, 0, 0)):
        self.robot, self.bias, self.calls = robot, np.asarray(bias, float), 0

    def predict_step(self, obs, state):
        assert obs.ndim == 3 and obs.shape[0] == 18
        self.calls += 1
        return self.robot.true_deviation() + self.bias, self.calls


LIMITS = PoseSafetyLimits(workspace_mm=((-15, 15), (-15, 15), (-25, 15)))


def test_servo_increment_clamps_to_the_speed_limits_and_damps_near_the_target():
    far = servo_increment([2.0, -1.0, 0.5, 2.0, 0.0, -1.0], damping_mm=1.0, damping_deg=1.0)
    # at 125 Hz, 10 mm/s and 1.5 rad/s bind before 0.5 mm / 0.1 rad: 0.08 mm, 0.012 rad
    assert np.linalg.norm(far[:3]) == pytest.approx(0.08)
    assert np.linalg.norm(far[3:]) == pytest.approx(0.012)
    np.testing.assert_allclose(far[:3] / 0.08, -np.array([2, -1, 0.5]) / math.sqrt(5.25))
    # with a slow cycle the per-cycle increments bind instead
    slow = servo_increment([5.0, 0, 0, 30.0, 0, 0], cycle_s=0.2, damping_deg=1.0)
    np.testing.assert_allclose(slow, [-0.5, 0, 0, -0.1, 0, 0])
    # damping: below damping_mm the step limit falls linearly with the deviation norm
    half = servo_increment([0.5, 0, 0, 0, 0, 0], damping_mm=1.0)
    np.testing.assert_allclose(half[:3], [-0.04, 0, 0])
    floor = servo_increment([0.01, 0, 0, 0, 0, 0], damping_mm=1.0, min_damping=0.1)
    np.testing.assert_allclose(floor[:3], [-0.008, 0, 0])  # never below min_damping * limit
    tiny = servo_increment([0.001, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(tiny[:3], [-0.001, 0, 0])  # a step shorter than the cap is kept
    assert not np.isfinite(servo_increment([np.nan, 0, 0, 0, 0, 0])[:3]).all()


def test_stop_rule_needs_both_thresholds():
    assert converged([0.3, 0.3, 0.0, 0.1, 0.1, 0.1])  # 0.42 mm, 0.17 deg
    assert not converged([0.4, 0.4, 0.0, 0.1, 0.1, 0.1])  # 0.57 mm
    assert converged([0.1, 0.0, 0.0, 0.2, 0.2, 0.0])  # 0.28 deg: under 0.3
    assert not converged([0.1, 0.0, 0.0, 0.2, 0.25, 0.0])  # 0.32 deg > 0.3


def test_pose_safety_refuses_steps_and_speeds_and_keeps_the_force_limit():
    def fresh():
        return PoseSafeRobot(KinematicCaec(np.zeros(6)), LIMITS)

    ok = fresh()
    ok.move_pose_relative([0.08, 0, 0, 0.012, 0, 0])  # exactly at the speed limits
    ok.step(0.008)
    ok.move_relative([0, 0.05, 0])  # translation-only moves still work
    assert ok.counts()["speed"] == 0 and ok.target[1] == pytest.approx(0.05)
    for move, kind in (
        ([0.6, 0, 0, 0, 0, 0], "step"),  # > 0.5 mm in a cycle
        ([0, 0, 0, 0.11, 0, 0], "step"),  # > 0.1 rad in a cycle
        ([0.1, 0, 0, 0, 0, 0], "speed"),  # 12.5 mm/s
        ([0, 0, 0, 0, 0.02, 0], "speed"),  # 2.5 rad/s
    ):
        s = fresh()
        with pytest.raises(SafetyError):
            s.move_pose_relative(move)
        assert s.counts()[kind] == 1 and s.stopped
        assert s.robot.cmd[2] == pytest.approx(3.0)  # retracted straight up
    s = fresh()  # two commands in one cycle add up
    s.move_pose_relative([0.05, 0, 0, 0, 0, 0])
    with pytest.raises(SafetyError, match="speed"):
        s.move_pose_relative([0.05, 0, 0, 0, 0, 0])
    s = fresh()  # the rotational workspace
    with pytest.raises(SafetyError, match="orientation"):
        for _ in range(20):
            s.move_pose_relative([0, 0, 0, 0.012, 0, 0])
            s.step(0.008)
    assert s.counts()["workspace"] == 1
    s = PoseSafeRobot(KinematicCaec([1.0, 0, 0, 0, 0, 0]), LIMITS)  # off the hole: blocked
    s.robot.cmd[2] = -3.0 - 2.1  # 2.1 mm into the face at 20 N/mm = 42 N: the force limit
    # is SafeRobot's, checked at every sample
    with pytest.raises(SafetyError, match="force"):
        s.step(0.008)
    with pytest.raises(ConfigError):
        PoseSafeRobot(KinematicCaec(np.zeros(6)), limits=None).move_pose_relative([0, 0, 0])
    with pytest.raises(ConfigError, match="PoseSafetyLimits"):
        from assemblykit.control.safety import SafetyLimits

        PoseSafeRobot(KinematicCaec(np.zeros(6)), SafetyLimits())


def test_servo_converges_under_the_thresholds_and_mates_in_one_iteration():
    dist = [1.5, -1.2, 0.8, 2.0, -2.5, 1.0]
    robot = KinematicCaec(dist)
    model = Oracle(robot)
    res = run_caec_strategy(robot, STRATEGIES.create("caec-servo", model=model), limits=LIMITS)
    assert res.status == "success" and res.mated and res.attempts == 1
    assert sum(res.safety_counts.values()) == 0
    # every commanded cycle within the clamps (the speed limits at 125 Hz)
    assert robot.max_step[0] <= 0.08 + 1e-9 and robot.max_step[1] <= 0.012 + 1e-9
    # at least (|Δp| - 0.5 mm) / 0.08 mm cycles; the damping adds more near the target
    assert res.servo_cycles >= math.ceil((np.linalg.norm(dist[:3]) - 0.5) / 0.08)
    assert res.servo_runs[0]["converged"]
    last = res.alignment[-1]["predicted"]
    assert np.linalg.norm(last[:3]) < 0.5 and np.linalg.norm(last[3:]) < 0.3
    # the last correction is made before the press: it starts on the target
    np.testing.assert_allclose(res.aligned_deviation, 0, atol=1e-6)
    np.testing.assert_allclose(res.start_deviation, dist, atol=1e-9)
    assert model.calls == len(res.alignment) == res.servo_cycles + 1


def test_servo_stops_at_the_iteration_limit():
    robot = KinematicCaec([2.0, 0, 0, 0, 0, 0])
    strat = CaecAssembly(Oracle(robot), max_cycles=5, max_attempts=1)
    res = run_caec_strategy(robot, strat, limits=LIMITS)
    assert res.servo_runs == [{"cycles": 5, "converged": False}]
    assert res.servo_cycles == 5 and res.attempts == 1


def test_blocked_presses_count_as_buckling_iterations_until_the_spiral_finds_the_hole():
    # the model is 0.25 mm off in y: the servo ends 0.25 mm from the hole (capture 0.12 mm);
    # each blocked press lifts, re-servos (back to the same centre) and tries the next spiral
    # point; ring 2's first point (0, +0.2) is the first within 0.12 mm: iteration 10
    robot = KinematicCaec([0.5, 0.5, 0, 0.5, 0, 0])
    strat = STRATEGIES.create("caec-servo", model=Oracle(robot, bias=[0, 0.25, 0, 0, 0, 0]))
    res = run_caec_strategy(robot, strat, limits=LIMITS, time_limit_s=60)
    assert res.status == "success" and res.attempts == 10
    np.testing.assert_allclose(res.aligned_deviation[:2], [0, -0.25], atol=1e-6)
    assert len(res.servo_runs) == 10  # a re-servo before every retry
    assert res.peak_force < 12 and sum(res.safety_counts.values()) == 0
    robot = KinematicCaec([0.5, 0.5, 0, 0.5, 0, 0])
    strat = CaecAssembly(Oracle(robot, bias=[0, 0.25, 0, 0, 0, 0]), max_attempts=5)
    res = run_caec_strategy(robot, strat, limits=LIMITS)
    assert res.status == "blocked" and res.attempts == 5 and not res.mated


def test_calibration_only_presses_the_start_pose():
    res = run_caec_strategy(KinematicCaec([0.05, 0, 0, 0.2, 0, 0]),
                            STRATEGIES.create("caec-calibration-only"), limits=LIMITS)  # fmt: skip
    assert res.status == "success" and res.attempts == 1 and res.servo_cycles == 0
    res = run_caec_strategy(KinematicCaec([1.5, 0, 0, 0, 0, 0]),
                            CaecAssembly(None, max_attempts=3), limits=LIMITS)  # fmt: skip
    assert res.status == "blocked" and res.attempts == 3
    assert set(STRATEGIES.list(scene="caec")) == {"caec-servo", "caec-calibration-only"}
    with pytest.raises(ConfigError, match="model"):
        STRATEGIES.create("caec-servo")


def test_a_nan_prediction_is_a_safety_stop():
    robot = KinematicCaec([1.0, 0, 0, 0, 0, 0])
    res = run_caec_strategy(robot, CaecAssembly(Oracle(robot, bias=[np.nan] * 6)), limits=LIMITS)
    assert res.status == "safety" and res.safety_counts["non_finite"] == 1


def _rows(rates, runs, trials):
    rows = []
    for name, per_run in rates.items():
        for r in range(runs):
            for i in range(trials):
                att = per_run[r][i]
                rows.append({"strategy": name, "run": r, "trial": i, "success": att is not None,
                             "attempts": att or 10, "safety_counts": {"force": 0},
                             "aligned_deviation": [0.1] * 6, "start_deviation": [1.0] * 6,
                             "servo_runs": [], "servo_cycles": 3, "latency_s": [0.001],
                             "peak_force": 5.0, "seconds": 1.0,
                             "status": "success" if att else "blocked"})  # fmt: skip
    return rows


def test_summary_gives_success_at_per_run_and_t_tests():
    from scipy import stats

    a = [[1, 1, 3, None], [1, 2, 6, 1], [1, 1, 1, 9]]  # attempts per trial, None = failed
    b = [[None, 4, None, None], [1, None, 7, None], [2, None, None, 1]]
    s = summarise_caec_trials(_rows({"A": a, "B": b}, 3, 4), ["A", "B"], 3)
    at = s["A"]["success_at"]
    assert at["1"]["per_run"] == [0.5, 0.5, 0.75] and at["5"]["per_run"] == [0.75, 0.75, 0.75]
    assert at["10"]["per_run"] == [0.75, 1.0, 1.0]
    assert at["1"]["mean"] == pytest.approx(np.mean([0.5, 0.5, 0.75]))
    assert at["1"]["std"] == pytest.approx(np.std([0.5, 0.5, 0.75], ddof=1))
    assert at["1"]["successes"] == 7 and at["1"]["rate"] == pytest.approx(7 / 12)
    t = two_sample_tests({k: v["per_run"] for k, v in at.items()},
                         {k: v["per_run"] for k, v in s["B"]["success_at"].items()})  # fmt: skip
    ref = stats.ttest_ind([0.5, 0.5, 0.75], s["B"]["success_at"]["1"]["per_run"])
    assert t["1"]["p_value"] == pytest.approx(ref.pvalue)
    assert t["5"]["p_value"] is not None and t["5"]["mean_difference"] > 0
    same = two_sample_tests({"1": [0.5, 0.5]}, {"1": [0.5, 0.5]})
    assert same["1"]["p_value"] is None and "identical" in same["1"]["note"]
    assert s["A"]["safety_violations"] == 0 and s["B"]["status_counts"]["blocked"] == 7


# ---- the twin and a real tiny HV-DSSN ------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A 3-episode caec dataset at 32 px and a 1-epoch tiny HV-DSSN trained on it."""
    from assemblykit.control.caec import train_caec_model
    from assemblykit.sim.caec import CaecConfig, simulate_caec
    from assemblykit.sim.mpcc import ensure_offscreen_gl

    ensure_offscreen_gl()
    tmp = tmp_path_factory.mktemp("caec")
    cfg = CaecConfig.quick(n_episodes=3, samples_per_episode=4, height=32, width=32)
    simulate_caec(cfg, tmp / "d.h5", progress=False)
    spec = "hvdssn:config=tiny,max_epochs=1,batch_size=2"
    info = train_caec_model(tmp / "d.h5", spec, tmp / "model", quick=True, device="cpu")
    return tmp, cfg, info


def _twin_checks(path: str, cfg_dict: dict) -> dict:
    """In a spawned process with offscreen GL (this process never renders)."""
    from assemblykit.control._mpcc_robot import prepare_render_process

    prepare_render_process()
    from assemblykit.data import load_dataset
    from assemblykit.sim.caec import CaecConfig, CaecScene

    cfg = CaecConfig.from_dict(cfg_dict)
    ds = load_dataset(path)
    scene = CaecScene(cfg)
    robot = CaecTwinRobot(scene, episode=1)
    first = np.flatnonzero(ds.groups == 1)[0]
    out = {
        "ref_cam_equal": bool(np.array_equal(robot.reference[:6], ds.images[first, :6])),
        "ref_tac_equal": bool(np.array_equal(robot.reference[6:], ds.images[first, 12:15])),
        "pose": robot.pose().tolist(),
        "start": robot.start_deviation.tolist(),
    }
    obs = robot.observation()
    out["obs"] = (obs.shape, str(obs.dtype), bool(np.array_equal(obs[:6], robot.reference[:6])))
    model = Oracle(robot)
    res = run_caec_strategy(robot, STRATEGIES.create("caec-servo", model=model, **_geometry(cfg)),
                            limits=LIMITS, time_limit_s=8)  # fmt: skip
    out["res"] = res.to_dict()
    out["mated"] = scene.mated()
    return out


def test_twin_robot_reference_is_the_datasets_and_the_oracle_servo_mates(tiny_run):
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    tmp, cfg, _ = tiny_run
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as ex:
        r = ex.submit(_twin_checks, str(tmp / "d.h5"), cfg.to_dict()).result()
    # the run-time reference is the dataset's "ref" of that episode, bit for bit
    assert r["ref_cam_equal"] and r["ref_tac_equal"]
    assert r["obs"] == ((18, 32, 32), "uint8", True)
    np.testing.assert_allclose(r["pose"], 0, atol=0.1)  # believed at the target (impedance lag)
    # the start is the collection's disturbance of that episode (plus the in-grasp kick,
    # at most 0.3 mm along the pad plane and 1 deg per axis)
    from assemblykit.sim.caec import caec_draw

    draw = caec_draw(cfg, 1)
    np.testing.assert_allclose(r["start"][:3], draw.start_mm, atol=0.45)
    np.testing.assert_allclose(r["start"][3:], draw.start_deg, atol=1.8)
    assert np.abs(r["start"]).max() > 0.5
    res = r["res"]
    assert res["status"] == "success" and res["attempts"] == 1 and r["mated"]
    assert np.linalg.norm(res["aligned_deviation"][:3]) < 0.7  # inside the twin's capture
    assert sum(res["safety_counts"].values()) == 0 and res["peak_force"] < 10


def _geometry(cfg):
    from assemblykit.control.caec import _press_geometry

    return _press_geometry(cfg.to_dict())


def test_assemble_caec_cli_prints_success_at_p_values_and_safety(tiny_run):
    import json

    from typer.testing import CliRunner

    from assemblykit.control._cli import app

    tmp, _, info = tiny_run
    assert info["model"] == "hvdssn" and len(info["test_mae"]) == 6
    res = CliRunner().invoke(app, ["caec", "--model", str(tmp / "model"), "--trials", "1",
                                   "--runs", "2", "--max-attempts", "1", "--max-cycles", "10",
                                   "--time-limit", "3", "--out", str(tmp / "runs"), "--json"])  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    names = ["caec-servo[hvdssn]", "caec-calibration-only"]
    assert list(doc["success_at"]) == names and doc["proposed"] == names[0]
    for name in names:
        at = doc["success_at"][name]
        assert list(at) == ["1", "5", "10"]
        assert len(at["1"]["per_run"]) == 2 and 0 <= at["1"]["mean"] <= 1
        assert at["1"]["mean"] <= at["5"]["mean"] <= at["10"]["mean"]
        assert isinstance(doc["safety_violations"][name], int)
        assert len(doc["mean_abs_error"][name]) == 6
    assert set(doc["p_values"]) == {"caec-calibration-only"}
    assert set(doc["p_values"]["caec-calibration-only"]) == {"1", "5", "10"}
    (run_dir,) = list((tmp / "runs" / "assemble-caec").iterdir())
    for f in ("config.toml", "metrics.json", "results.csv", "report.md", "success_curves.png",
              "gates.png", "tactile.png", "recording.json"):  # fmt: skip
        assert (run_dir / f).is_file(), f
    rec = json.loads((run_dir / "recording.json").read_text())
    g = np.asarray(rec["gates"])
    assert g.shape == (len(rec["t"]), 2) and ((g > 0) & (g < 1)).all()  # sigmoid gates


def test_trial_config_checks_itself_and_round_trips(tmp_path):
    from assemblykit.control.caec import CaecTrialConfig

    cfg = CaecTrialConfig(trials=3, runs=2, scene={"engage_mm": 0.5})
    cfg.to_toml(tmp_path / "c.toml")
    back = CaecTrialConfig.from_toml(tmp_path / "c.toml")
    assert back == cfg and back.limits().max_speed_mm_s == 10.0
    assert back.strategy_params()["stop_rotation_deg"] == 0.3
    for bad, match in (
        ({"runs": 0}, "runs"),
        ({"stop_rotation_deg": -1}, "stop_rotation_deg"),
        ({"calibration_only": False}, "nothing to run"),
        ({"models": [str(tmp_path)]}, "caec_model.json"),
    ):
        with pytest.raises(ConfigError, match=match):
            CaecTrialConfig(**bad)
    with pytest.raises(ConfigError, match="max_rot_step_rad"):
        PoseSafetyLimits(max_rot_step_rad=0)


def test_commands_stay_a_margin_inside_the_rotational_workspace():
    # the command check alone (a kinematic robot turns at full speed up to the commanded
    # bound; the measured-pose stop would act first, test below)
    lim = PoseSafetyLimits(workspace_mm=((-15, 15), (-15, 15), (-25, 15)), max_rotation_rad=0.2,
                           rotation_margin_rad=0.01, stop_horizon_s=None)  # fmt: skip
    s = PoseSafeRobot(KinematicCaec(np.zeros(6)), lim)
    for _ in range(15):  # 15 x 0.012 = 0.18 rad: inside 0.2 - 0.01
        s.move_pose_relative([0, 0, 0, 0.012, 0, 0])
        s.step(0.008)
    s.move_pose_relative([0, 0, 0, 0.009, 0, 0])  # 0.189 rad
    s.step(0.008)
    with pytest.raises(SafetyError, match="margin"):
        s.move_pose_relative([0, 0, 0, 0.002, 0, 0])  # 0.191 rad > 0.19
    assert s.counts()["workspace"] == 1
    assert s.rotation_target[0] == pytest.approx(0.189)
    for bad in (0.2, -0.01):
        with pytest.raises(ConfigError, match="rotation_margin_rad"):
            PoseSafetyLimits(max_rotation_rad=0.2, rotation_margin_rad=bad)


# ---- the twin without rendering: protective stop, calibration error ------------------------


@pytest.fixture(scope="module")
def caec_scene():
    from assemblykit.sim.caec import CaecConfig, CaecScene

    return CaecScene(CaecConfig.quick(height=32, width=32))


def _press(robot, past_contact_cycles=40, cycles=120):
    """Command the tool down 0.08 mm per 8 ms cycle to the contact (Fz > 1 N), then on for
    ``past_contact_cycles`` more (3.2 mm into the 1500 N/m spring: about 5 N preload)."""
    for _ in range(cycles):
        robot.move_relative([0.0, 0.0, -0.08])
        robot.step(0.008)
        if robot.wrench()[2] > 1.0:
            break
    else:
        raise AssertionError(f"the press never touched: {robot.wrench()[:3]}")
    for _ in range(past_contact_cycles):
        robot.move_relative([0.0, 0.0, -0.08])
        robot.step(0.008)


def test_a_protective_stop_during_a_press_releases_the_spring_preload(caec_scene):
    """A blocked press (2 mm off the probes) loads the face through the impedance spring:
    only dropping the motion keeps that preload pressing; the protective stop moves the
    reference to the measured tool frame (not the face, which carries the in-grasp offset)
    and the force goes."""

    def pressed():
        r = CaecTwinRobot(caec_scene, episode=6, render=False, calibration_error_mm=(2.0, 0.0))
        _press(r)
        r.move_relative([0.0, 0.0, -0.08])  # a move still in flight when the stop comes
        return r

    held = pressed()
    held._rate[:], held._left = 0.0, 0  # motion dropped, the command held (the old stop)
    held.step(0.1)
    assert held.wrench()[2] > 4.0  # the spring still presses

    r = pressed()
    before = r.pose().copy()
    r.protective_stop()
    p_cmd, R_cmd = caec_scene.commanded_pose()
    p_tool, R_tool = caec_scene.tool_pose()
    p_face, _ = caec_scene.tcp_pose()
    np.testing.assert_allclose(p_cmd, p_tool, atol=1e-6)  # anchored at the tool frame
    np.testing.assert_allclose(R_cmd, R_tool, atol=1e-6)
    assert np.linalg.norm(p_cmd - p_face) > 1e-4  # ... which is not the face
    r.step(0.1)
    assert np.linalg.norm(r.wrench()[:3]) < 0.5  # the preload is released
    assert np.linalg.norm(r.pose()[:3] - before[:3]) < 0.3  # held where it stood, no lunge
    r.move_relative([0.0, 0.0, 1.0])  # the retraction then lifts from there at once (from
    r.step(0.1)  # the held command, 3 mm below, a 1 mm lift would leave it pressing)
    assert r.pose()[2] > before[2] + 0.3


def test_calibration_error_moves_the_true_start_not_the_belief(caec_scene):
    # episode 7 starts clear of the probes (no contact force moves the face)
    a = CaecTwinRobot(caec_scene, episode=7, render=False)
    pose_a, touch_a = a.pose(), np.linalg.norm(a.contact_force())  # (the scene is shared)
    b = CaecTwinRobot(caec_scene, episode=7, render=False, calibration_error_mm=(1.0, -0.5))
    assert touch_a == 0 and np.linalg.norm(b.contact_force()) == 0
    np.testing.assert_allclose(b.start_deviation - a.start_deviation, [1.0, -0.5, 0, 0, 0, 0], atol=0.02)  # fmt: skip
    np.testing.assert_allclose(b.pose(), pose_a, atol=0.02)  # believed at the target
    with pytest.raises(ConfigError, match="calibration_error_mm"):
        CaecTwinRobot(caec_scene, episode=7, render=False, calibration_error_mm=(np.nan, 0.0))


def _turn_at_full_speed(scene, limits, episodes=16, hold_cycles=6):
    """A garbage servo on the twin: every ``hold_cycles`` cycles a new random rotation
    direction, commanded at the 1.5 rad/s limit, until the safety layer stops it; the
    largest true tilt of the tool from its start orientation over all ``episodes``
    (the stop, the retraction and 1 s of rest included) [rad]."""
    rng = np.random.default_rng(0)
    step = limits.max_rot_speed_rad_s * limits.cycle_s * (1 - 1e-6)
    worst = 0.0
    for ep in range(episodes):
        twin = CaecTwinRobot(scene, episode=ep, render=False)
        safe = PoseSafeRobot(twin, limits)
        try:
            for c in range(2000):
                if c % hold_cycles == 0:
                    a = rng.normal(size=3)
                    d = a / np.linalg.norm(a) * step
                safe.move_pose_relative(np.concatenate([np.zeros(3), d]))
                for _ in range(4):
                    safe.step(limits.cycle_s / 4)
                    worst = max(worst, float(np.linalg.norm(twin.pose()[3:])))
            raise AssertionError("the safety layer never stopped the garbage servo")
        except SafetyError:
            assert safe.events[0].kind == "workspace"
        for _ in range(500):
            twin.step(1 / twin.sample_rate)
            worst = max(worst, float(np.linalg.norm(twin.pose()[3:])))
    return worst


def test_the_measured_orientation_stop_holds_the_true_tilt_within_the_limit():
    # the faults run's finding: with the commanded bound alone (0.2 - 0.01 rad) the tool,
    # turning at full speed, coasts past the 0.2 rad limit after the stop (0.2020 rad at
    # most here); the measured-pose stop (default 0.06 s horizon, half the margin) stops it
    # in time (0.1636 rad at most)
    from assemblykit.sim.caec import CaecConfig, CaecScene

    caec_scene = CaecScene(CaecConfig())  # the collection's scene (no rendering here)
    bare = PoseSafetyLimits(workspace_mm=((-15, 15), (-15, 15), (-25, 15)), stop_horizon_s=None)
    assert _turn_at_full_speed(caec_scene, bare) > bare.max_rotation_rad
    watched = PoseSafetyLimits(workspace_mm=((-15, 15), (-15, 15), (-25, 15)))
    assert watched.stop_horizon_s == pytest.approx(0.06)
    assert _turn_at_full_speed(caec_scene, watched) < watched.max_rotation_rad - 0.005
