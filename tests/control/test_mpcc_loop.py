"""MPCC closed loop (seed 003): start states, Algorithm 1, buckling search, ring, trials."""

import json

import numpy as np
import pytest

from assemblykit.control._mpcc_robot import mpcc_safety_limits
from assemblykit.control.mpcc import (
    CALIBRATION_ERROR_MEAN_MM,
    SPIRAL_DIRECTIONS,
    MpccAssembly,
    MpccTwinRobot,
    buckling_points,
    draw_calibration_errors,
    half_normal_sigma_for_mean,
    run_mpcc_strategy,
)
from assemblykit.control.safety import SafeRobot, SafetyLimits
from assemblykit.errors import ConfigError
from assemblykit.registry import STRATEGIES
from assemblykit.sim.mpcc import MpccConfig, MpccScene, scale_offsets

LIMITS = mpcc_safety_limits()


@pytest.fixture(scope="module")
def scene():
    # friction 0.1: with the collection default 0.3 the pins stick and slip in the holes
    # when an axis offset exceeds the 0.25 mm clearance (see the report)
    return MpccScene(MpccConfig(friction=0.1))


def test_calibration_errors_have_the_papers_means_and_range():
    e = draw_calibration_errors(200_000, 0)
    np.testing.assert_allclose(np.abs(e).mean(axis=0), CALIBRATION_ERROR_MEAN_MM, atol=0.01)
    assert np.abs(e).max() <= 2.6
    assert 0.45 < (e > 0).mean() < 0.55  # random sign
    s = half_normal_sigma_for_mean(1.31)
    clipped = np.minimum(np.abs(np.random.default_rng(1).normal(0, s, 400_000)), 2.6)
    assert clipped.mean() == pytest.approx(1.31, abs=0.01)
    with pytest.raises(ConfigError):
        half_normal_sigma_for_mean(1.31, cap_mm=1.0)


def test_buckling_points_walk_the_papers_spiral():
    p = buckling_points(10, 0.1)
    np.testing.assert_allclose(p[0], [0, 0])
    np.testing.assert_allclose(p[1:5], [[0, 0.1], [-0.1, 0], [0, -0.1], [0.1, 0]], atol=1e-12)
    np.testing.assert_allclose(np.hypot(*p[1:9].T), 0.1)  # ring 1: 8 directions at 0.1 mm
    np.testing.assert_allclose(p[9], [0, 0.2])  # ring 2 starts upwards
    assert len(SPIRAL_DIRECTIONS) == 8 and set(STRATEGIES.list(scene="mpcc")) == {
        "calibration-only",
        "iterative-alignment",
    }
    with pytest.raises(ConfigError, match="aligner"):
        STRATEGIES.create("iterative-alignment")


def test_calibration_only_mates_a_small_error_and_not_a_2mm_error(scene):
    robot = MpccTwinRobot(scene, episode=7, calibration_error_mm=(0.3, 0.0), render=False)
    np.testing.assert_allclose(robot.pose()[:3], [0, 0, scene.config.hover_mm], atol=0.05)
    np.testing.assert_allclose(robot.start_offset_mm[:2], [0.3, 0.0], atol=0.02)
    res = run_mpcc_strategy(robot, STRATEGIES.create("calibration-only"), limits=LIMITS)
    assert res.status == "success" and res.mated and res.attempts == 1
    assert res.final_offset_mm[2] < -9.4  # pins 10 mm long, fully in
    assert abs(res.ring_angle_deg - 90.0) <= 3.0  # the fastening turn
    assert res.peak_force < 40 and sum(res.safety_counts.values()) == 0
    assert res.aligned_offset_mm == pytest.approx([0.3, 0.0], abs=0.05)  # no alignment

    robot = MpccTwinRobot(scene, episode=7, calibration_error_mm=(2.0, 0.0), render=False)
    res = run_mpcc_strategy(robot, MpccAssembly(max_attempts=3), limits=LIMITS)
    assert res.status == "blocked" and not res.mated and res.attempts == 3
    assert res.final_offset_mm[2] > -0.3  # pin tips on the female's face
    assert abs(res.ring_angle_deg) < 1.0  # never fastened
    assert res.peak_force < 12  # the force-limited press stays far below 40 N


class _Oracle:
    """predict_step from the robot's true offset (scaled as the dataset's targets)."""

    def __init__(self, robot, fn):
        self.robot, self.fn, self.calls = robot, fn, 0

    def predict_step(self, ref, dev, state):
        assert ref.shape == dev.shape == (6, 8, 8)
        self.calls += 1
        d = self.fn(self.robot.true_offset_mm()[:2], self.calls)
        return scale_offsets(d, 2.6), (state or 0) + 1


def _robot_without_gl(scene, error):
    robot = MpccTwinRobot(scene, episode=3, calibration_error_mm=error, render=False)
    robot.reference = np.zeros((6, 8, 8), np.uint8)
    robot.images = lambda: np.zeros((6, 8, 8), np.uint8)
    return robot


def test_iterative_alignment_follows_algorithm_1(scene):
    robot = _robot_without_gl(scene, (2.0, -1.6))
    oracle = _Oracle(robot, lambda e, k: 0.5 * e)  # sees half the error: halves it per move
    st = MpccAssembly(oracle, max_attempts=1, carry_state=True)
    res = run_mpcc_strategy(robot, st, limits=LIMITS, time_limit_s=2.0)
    # t=0: Δ = (1.0, -0.8) outside D = 0.8 -> move; t=1: Δ = (0.5, -0.4) inside -> stop
    assert res.iterations == 1 and len(res.alignment) == 2 and oracle.calls == 2
    np.testing.assert_allclose(res.alignment[0]["true_mm"], [2.0, -1.6], atol=0.03)
    np.testing.assert_allclose(res.alignment[1]["true_mm"], [1.0, -0.8], atol=0.05)
    # the buckling search starts at the point the last prediction names
    np.testing.assert_allclose(st.centre, [-1.5, 1.2], atol=0.05)  # believed frame: -(Δ0 + Δ1)
    np.testing.assert_allclose(res.aligned_offset_mm, [0.5, -0.4], atol=0.06)
    assert st._state == 2  # the LSTM state is carried from image to image
    reset = MpccAssembly(_Oracle(robot, lambda e, k: 0.5 * e), max_attempts=1)
    run_mpcc_strategy(_robot_without_gl(scene, (2.0, -1.6)), reset, limits=LIMITS, time_limit_s=2.0)
    assert reset._state == 1  # default: every image starts from a fresh state

    robot = _robot_without_gl(scene, (0.5, 0.5))
    flip = _Oracle(robot, lambda e, k: np.array([1.0, 0.0]) * (-1) ** k)  # never inside D
    res = run_mpcc_strategy(robot, MpccAssembly(flip), limits=LIMITS, time_limit_s=6.0)
    assert res.iterations == 7 and len(res.alignment) == 8  # T = 7 moves, then mate

    robot = _robot_without_gl(scene, (0.5, 0.5))
    nan = _Oracle(robot, lambda e, k: np.array([np.nan, 0.0]))
    res = run_mpcc_strategy(robot, MpccAssembly(nan), limits=LIMITS, time_limit_s=2.0)
    assert res.status == "safety" and res.safety_counts["non_finite"] == 1


def _tiny_dataset_and_model(tmp):
    from assemblykit.control.mpcc import train_mpcc_aligner
    from assemblykit.sim.mpcc import simulate_mpcc

    cfg = MpccConfig(n_episodes=3, samples_per_episode=4, height=32, width=32, friction=0.1)
    simulate_mpcc(cfg, tmp / "d.h5", progress=False, verbose=False)
    spec = "dsnn-resnetsed50-lstm:config=tiny,max_epochs=1,pretrain_epochs=0,batch_size=4"
    return train_mpcc_aligner(tmp / "d.h5", spec, tmp / "aligner", quick=True, device="cpu")


def test_assemble_mpcc_cli_runs_every_strategy_and_writes_the_run(tmp_path):
    from typer.testing import CliRunner

    from assemblykit.control._cli import app

    info = _tiny_dataset_and_model(tmp_path)
    assert info["dataset_config"]["height"] == 32 and len(info["test_mae_mm"]) == 2
    res = CliRunner().invoke(
        app,
        ["mpcc", "--model", str(tmp_path / "aligner"), "--trials", "2", "--seed", "1",
         "--max-attempts", "1", "--out", str(tmp_path / "runs"), "--json"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    names = ["iterative-alignment[dsnn-resnetsed50-lstm]", "calibration-only"]
    assert list(doc["success_at"]) == names
    for name in names:
        at = doc["success_at"][name]
        assert list(at) == ["1", "5", "10"]
        for v in at.values():
            assert 0 <= v["rate"] <= 1 and len(v["ci95"]) == 2
        assert at["1"]["rate"] <= at["5"]["rate"] <= at["10"]["rate"]
        assert len(doc["mean_abs_error_mm"][name]) == 2
        assert isinstance(doc["safety_violations"][name], int)
        assert doc["strategies"][name]["trials"] == 2
    # calibration-only mates from the calibrated placement: its error is the start error
    run = tmp_path / "runs" / "assemble-mpcc"
    (run_dir,) = list(run.iterdir())
    metrics = json.loads((run_dir / "metrics.json").read_text())
    base = metrics["strategies"]["calibration-only"]
    np.testing.assert_allclose(
        base["mean_abs_error_mm"], base["start_mean_abs_error_mm"], atol=0.05
    )
    assert metrics["strategies"][names[0]]["mean_iterations"] >= 0
    for f in ("config.toml", "results.csv", "report.md", "success_vs_attempts.png",
              "alignment_error.png", "vision_panel.png", "alignment.json"):  # fmt: skip
        assert (run_dir / f).is_file(), f


def test_train_cli_fits_an_image_aligner_for_assemble_mpcc(tmp_path):
    from typer.testing import CliRunner

    from assemblykit.cli import app as main_app
    from assemblykit.sim.mpcc import simulate_mpcc

    cfg = MpccConfig(n_episodes=3, samples_per_episode=4, height=32, width=32)
    simulate_mpcc(cfg, tmp_path / "d.h5", progress=False, verbose=False)
    spec = "dsnn-resnet50-fc:config=tiny,max_epochs=1,pretrain_epochs=0,batch_size=4"
    res = CliRunner().invoke(main_app, ["train", "--dataset", str(tmp_path / "d.h5"),
                                        "--model", spec, "--out", str(tmp_path / "al"),
                                        "--quick", "--device", "cpu"])  # fmt: skip
    assert res.exit_code == 0, res.output
    info = json.loads((tmp_path / "al" / "aligner.json").read_text())
    assert info["spec"] == spec and len(info["test_mae_mm"]) == 2


def _descend_at_the_edge(scene, limits, x_mm):
    """Approach x = ``x_mm`` (fast to -9 mm, then at 0.5 mm/s), descend 2.4 mm at 10 mm/s
    and settle: the most negative true x of the TCP [mm] (retraction included) and the
    stop, if any."""
    from assemblykit.errors import SafetyError

    robot = MpccTwinRobot(scene, episode=4_000_057, calibration_error_mm=(-0.71, -1.19), render=False)  # fmt: skip
    safe = SafeRobot(robot, limits)
    lowest, stop = 0.0, None

    def run(n):
        nonlocal lowest
        for _ in range(n):
            safe.step(1 / robot.sample_rate)
            lowest = min(lowest, float(robot.pose()[0]))

    try:
        for tgt, v in (((-9.0, 3.09, 3.0), 0.45), ((x_mm, 3.09, 3.0), 0.01)):
            while np.linalg.norm(np.subtract(tgt, safe.target)) > 1e-9:
                d = np.subtract(tgt, safe.target)
                safe.move_relative(d * min(1.0, v / np.linalg.norm(d)))
                run(10)
            run(200)
        for _ in range(12):
            safe.move_relative([0.0, 0.0, -0.2])
            run(10)
        run(200)
    except SafetyError as e:
        stop = str(e)
        for _ in range(300):
            robot.step(1 / robot.sample_rate)
            lowest = min(lowest, float(robot.pose()[0]))
    return lowest, stop


def test_the_cells_workspace_margin_holds_the_true_tcp_inside_while_it_descends_at_the_edge(scene):
    # the arm strays about 0.1 mm sideways while it moves up or down: a command on the
    # bound itself lets the true TCP pass it (the faults run's finding), the cell's
    # commanded margin (0.3 mm) holds it inside
    bare = SafetyLimits(workspace_mm=LIMITS.workspace_mm)
    lowest, stop = _descend_at_the_edge(scene, bare, -9.9999)
    assert stop is None and lowest < -10.0
    assert LIMITS.commanded_workspace()[0][0] == pytest.approx(-9.7)
    lowest, stop = _descend_at_the_edge(scene, LIMITS, -9.6999)
    assert stop is None and -10.0 + 0.15 < lowest < -9.7  # strayed past the command, inside
    # and a command past the commanded bound is refused
    from assemblykit.errors import SafetyError

    safe = SafeRobot(MpccTwinRobot(scene, episode=1, render=False), LIMITS)
    with pytest.raises(SafetyError, match="less the 0.3 mm margin"):
        for _ in range(5):
            safe.move_relative([-1.95, 0.0, 0.0])  # the fifth to -9.75, past -9.7
            safe.step(0.02)
    assert safe.events[0].value == pytest.approx(-9.75)
