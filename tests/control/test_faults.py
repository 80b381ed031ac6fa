"""Faults in the loop: each fault changes what the strategy sees, never the twin's truth;
the safety layer holds (true limits never exceeded) and stops when success is impossible."""

import json

import numpy as np
import pytest
from control_fakes import ClockedFake, FakeRobot, LinearPredictor
from typer.testing import CliRunner

from assemblykit.control import SafetyLimits, SearchAndInsert, SpiralSearch, StraightDescent
from assemblykit.control._loop import run_strategy
from assemblykit.control.faults import (
    FAULTS,
    FaultyPredictor,
    FaultyRobot,
    make_fault,
)
from assemblykit.control.safety import SafeRobot
from assemblykit.errors import ConfigError, UnknownNameError

SENSOR_FAULTS = ("dropout", "zeros", "stuck", "spike", "bias-drift", "calibration-drift")


def _press(robot, n_cycles=40, dz=-0.05):
    """Drive a robot down into the fake plate: one move per 20 ms cycle, 10 samples each."""
    out = []
    for _ in range(n_cycles):
        robot.move_relative([0.0, 0.0, dz])
        for _ in range(10):
            robot.step(0.002)
            out.append((robot.time(), robot.sensor_time(), robot.wrench().copy(), robot.pose().copy()))  # fmt: skip
    return out


def _pair(name, level, seed=0, **fake):
    truth = FakeRobot(start_mm=(0.0, 3.0, 0.5), **fake)  # over the plate, not the hole
    inner = FakeRobot(start_mm=(0.0, 3.0, 0.5), **fake)
    return truth, FaultyRobot(inner, make_fault(name, level, seed))


@pytest.mark.parametrize("name", sorted(FAULTS))
def test_level_zero_of_every_fault_is_the_unfaulted_robot(name):
    truth, faulty = _pair(name, 0.0)
    a, b = _press(truth), _press(faulty)
    for (t1, s1, w1, p1), (t2, s2, w2, p2) in zip(a, b, strict=True):
        assert t1 == t2 and s1 == s2
        np.testing.assert_array_equal(w1, w2)
        np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(truth.history(50), faulty.history(50))


@pytest.mark.parametrize("name", SENSOR_FAULTS)
def test_each_sensor_fault_changes_the_readings_as_stated_and_not_the_truth(name):
    truth, faulty = _pair(name, 1.0, seed=3)
    if name == "stuck":
        faulty.fault.onset = 0.1  # freeze in free air (zero force), before the contact
    seen = _press(faulty)
    ref = _press(truth)
    inner = faulty.robot
    # the twin itself went exactly where the unfaulted one went: truth untouched
    np.testing.assert_array_equal(inner.pose(), truth.pose())
    np.testing.assert_array_equal(inner.wrench(), truth.wrench())
    t = np.array([s[0] for s in seen])
    ts = np.array([s[1] for s in seen])
    w = np.array([s[2] for s in seen])
    w_true = np.array([r[2] for r in ref])
    p = np.array([s[3] for s in seen])
    p_true = np.array([r[3] for r in ref])
    assert w_true[-1, 2] > 10.0  # the press really loads the plate
    if name == "dropout":  # no update ever: the stamp stalls, the readings hold
        assert np.all(ts == 0.0) and np.all(w == 0.0)
    elif name == "zeros":  # fresh stamps, zero force
        np.testing.assert_allclose(ts, t)
        assert np.all(w == 0.0)
    elif name == "stuck":
        np.testing.assert_allclose(ts, t)
        after = t >= 0.1
        assert np.all(w[after] == w[after][0]) and w[after][0][2] == 0.0
    elif name == "spike":
        d = w - w_true
        hit = np.any(d != 0, axis=1)
        assert 3 <= hit.sum() <= 20  # 2 % of 400 samples (binomial: 8 expected)
        np.testing.assert_allclose(np.abs(d[hit]).sum(axis=1), 25.0)  # one axis, 25 N
    elif name == "bias-drift":
        d = (w - w_true)[:, :3]
        np.testing.assert_allclose(np.linalg.norm(d, axis=1), 2.0 * ts, atol=1e-9)
    elif name == "calibration-drift":
        b = p - p_true
        np.testing.assert_allclose(b, np.broadcast_to(b[0], b.shape))
        assert np.hypot(*b[0, :2]) == pytest.approx(2.0) and abs(b[0, 2]) == pytest.approx(1.0)
        np.testing.assert_array_equal(w, w_true)


def test_faults_are_deterministic_per_seed_and_differ_between_seeds():
    runs = [_press(_pair("spike", 1.0, seed=s)[1]) for s in (5, 5, 6)]
    w = [np.array([r[2] for r in run]) for run in runs]
    np.testing.assert_array_equal(w[0], w[1])
    assert not np.array_equal(w[0], w[2])
    with pytest.raises(UnknownNameError, match="unknown fault"):
        make_fault("gremlins", 0.5)
    with pytest.raises(ConfigError, match="level"):
        make_fault("spike", 1.5)


def test_actuator_lag_delays_commands_and_a_protective_stop_drops_them():
    inner = FakeRobot(start_mm=(0.0, 3.0, 2.0))
    faulty = FaultyRobot(inner, make_fault("actuator-lag", 1.0, 0))  # 100 ms
    faulty.move_relative([0.0, 0.0, -1.0])
    faulty.step(0.098)
    assert inner.cmd[2] == 2.0  # not yet applied
    faulty.step(0.004)
    assert inner.cmd[2] == pytest.approx(1.0)
    faulty.move_relative([0.0, 0.0, -1.0])
    faulty.protective_stop()
    faulty.step(0.2)
    assert inner.cmd[2] == pytest.approx(1.0)  # the late command never arrived
    faulty.move_relative([0.0, 0.0, 0.5])  # the retraction goes straight through
    assert inner.cmd[2] == pytest.approx(1.5)


def test_a_protective_stop_reaches_the_twin_at_once_under_lag():
    inner = FakeRobot(start_mm=(0.0, 3.0, 2.0))
    calls = []
    inner.protective_stop = lambda: calls.append(inner.time())
    faulty = FaultyRobot(inner, make_fault("actuator-lag", 1.0, 0))
    faulty.step(0.01)
    faulty.move_relative([0.0, 0.0, -1.0])
    faulty.protective_stop()
    assert calls == [pytest.approx(0.01)]  # the twin's drives stop now, not 100 ms later
    faulty.step(0.2)
    assert inner.cmd[2] == 2.0 and calls == [pytest.approx(0.01)]


def test_a_nan_model_ends_in_a_safe_stop_without_violations():
    inner = FakeRobot(start_mm=(5.0, 5.0, 1.0))
    fault = make_fault("nan-model", 1.0, 0)
    faulty = FaultyRobot(inner, fault)
    res = run_strategy(faulty, SearchAndInsert(FaultyPredictor(LinearPredictor(inner), fault)), time_limit_s=5.0)  # fmt: skip
    assert res.status == "safety" and res.safety_counts["non_finite"] == 1
    assert faulty.audit.total == 0 and inner.pose()[2] > 0  # retracted off the plate
    assert fault.must_stop()


def test_a_garbage_model_moves_only_within_the_limits():
    inner = FakeRobot(start_mm=(5.0, 5.0, 1.0))
    fault = make_fault("garbage-model", 1.0, 0)
    faulty = FaultyRobot(inner, fault)
    res = run_strategy(faulty, SearchAndInsert(FaultyPredictor(LinearPredictor(inner), fault)), time_limit_s=3.0)  # fmt: skip
    assert res.status == "time_limit" and faulty.audit.total == 0
    assert not fault.must_stop()


def test_total_dropout_trips_the_watchdog():
    inner = FakeRobot(start_mm=(1.0, 0.0, 1.0))
    faulty = FaultyRobot(inner, make_fault("dropout", 1.0, 0))
    res = run_strategy(faulty, SpiralSearch(), time_limit_s=5.0)
    assert res.status == "safety" and res.safety_counts["stale_sensor"] == 1
    assert res.safety_events[0]["time"] <= 0.052  # the 50 ms watchdog, at the first stale sample
    assert faulty.audit.total == 0


class _NoMonitor(FaultyRobot):
    """The injector without the independent force channel: the old safety layer's view."""

    force_monitor = None


@pytest.mark.parametrize("fault", ["stuck", "zeros"])
def test_a_frozen_force_sensor_cannot_hide_an_over_force(fault):
    lim = SafetyLimits(max_force_n=40.0)

    def run(cls):
        inner = FakeRobot(start_mm=(0.0, 5.0, 0.5), stiffness_n_per_mm=20.0)
        f = make_fault(fault, 1.0, 0)
        f.onset = 0.0
        faulty = cls(inner, f, lim)
        return run_strategy(faulty, StraightDescent(), limits=lim, time_limit_s=3.0), faulty

    # without a second channel the pressing strategy loads the plate far past 40 N unseen
    res, faulty = run(_NoMonitor)
    assert faulty.audit.peak_force > 80.0 and faulty.audit.violations["force"] > 0
    assert res.safety_counts["force"] == 0  # the faulted reading never showed it
    # with it, the disagreement stops the press long before the limit
    res, faulty = run(FaultyRobot)
    assert res.status == "safety" and res.safety_counts["sensor_mismatch"] == 1
    assert faulty.audit.total == 0 and faulty.audit.peak_force < 20.0


class _Monitored(ClockedFake):
    """A robot whose F/T reads 0 while its independent channel reads ``monitor``."""

    n_joints = 7
    channel_names = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")

    def __init__(self, monitor):
        self.m = np.asarray(monitor, dtype=float)
        self.t = 0.0

    def pose(self):
        return np.zeros(6)

    def force_monitor(self):
        return self.m

    def move_relative(self, d):
        pass


def test_the_monitor_stops_below_the_limit_and_on_a_lasting_disagreement():
    from assemblykit.errors import SafetyError

    lim = SafetyLimits(max_force_n=40.0, max_force_mismatch_n=5.0, mismatch_samples=10)
    safe = SafeRobot(_Monitored([0, 0, 4.9]), lim)
    safe.step(1.0)  # under the mismatch tolerance: runs on
    safe = SafeRobot(_Monitored([0, 0, 5.1]), lim)
    safe.step(0.018)  # 9 samples of disagreement pass
    with pytest.raises(SafetyError, match="disagree"):
        safe.step(0.002)
    assert safe.counts()["sensor_mismatch"] == 1
    with pytest.raises(SafetyError, match="protective margin"):
        SafeRobot(_Monitored([0, 39.2, 0]), lim).step(0.002)  # 40 N less the 1 N margin
    with pytest.raises(ConfigError, match="mismatch_samples"):
        SafetyLimits(mismatch_samples=0)
    with pytest.raises(ConfigError, match="monitor_margin_n"):
        SafetyLimits(monitor_margin_n=50.0)


def test_on_the_peg_twin_a_fault_changes_the_readings_not_the_physics():
    from assemblykit.control.twin_robot import PegTwinRobot
    from assemblykit.sim.peg import PegConfig

    cfg = PegConfig()
    a = PegTwinRobot(cfg, episode=11, start_mm=(1.0, -2.0), max_seconds=1.0)
    b = PegTwinRobot(cfg, episode=11, start_mm=(1.0, -2.0), max_seconds=1.0)
    faulty = FaultyRobot(b, make_fault("bias-drift", 1.0, 2))
    for robot in (a, faulty):
        for _ in range(20):
            robot.move_relative([0.05, 0.0, -0.1])
            robot.step(0.02)
    np.testing.assert_array_equal(a.pose(), b.pose())
    np.testing.assert_array_equal(a.wrench(), b.wrench())
    d = faulty.wrench()[:3] - b.wrench()[:3]
    assert np.linalg.norm(d) == pytest.approx(2.0 * faulty.sensor_time(), rel=1e-9)
    h, h_true = faulty.history(10), b.history(10)
    ft = [b.channel_names.index(c) for c in ("Fx", "Fy", "Fz")]
    np.testing.assert_array_equal(np.delete(h, ft, axis=0), np.delete(h_true, ft, axis=0))
    assert not np.allclose(h[ft], h_true[ft])


@pytest.fixture(scope="module")
def tiny_predictor(tmp_path_factory):
    """A saved (meaningless) regressor on the peg twin's joint torques: the CLI's --model."""
    import torch

    from assemblykit.control.predictor import Predictor, input_channels
    from assemblykit.tasks.bench import make_estimator

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    X = rng.normal(size=(32, 14, 10)).astype(np.float32)
    y = rng.normal(size=(32, 2)).astype(np.float32)
    est = make_estimator("dnn-regression:max_epochs=2,hidden_units=8", seed=0, device="cpu")
    est.fit(X, y)
    out = tmp_path_factory.mktemp("pred") / "run"
    Predictor(est, channels=input_channels("joint_torques"), window=10, kind="regressor",
              target_names=("ex", "ey"), target_units=("mm", "mm")).save(out)  # fmt: skip
    return out


def test_faults_cli_writes_the_curve_and_stops_an_always_nan_model(tmp_path, tiny_predictor):
    from assemblykit.cli import app

    res = CliRunner().invoke(
        app,
        ["faults", "--strategy", "search-and-hop", "--model", str(tiny_predictor), "--trials", "2",
         "--levels", "0,1", "--fault", "nan-model", "--fault", "dropout", "--fault", "occlusion",
         "--error-mm", "1.5", "--time-limit", "3", "--json", "--out", str(tmp_path)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert doc["faults"] == ["nan-model", "dropout"] and doc["skipped_faults"] == ["occlusion"]
    for fault in ("dropout", "nan-model"):
        assert set(doc["results"][fault]) == {"0", "1"}
        for cell in doc["results"][fault].values():
            for key in ("trials", "success_rate", "success_rate_ci95", "safety_violations", "safe_stops"):  # fmt: skip
                assert key in cell
            assert cell["trials"] == 2 and cell["safety_violations"] == 0
        top = doc["results"][fault]["1"]
        assert top["safe_stop_required"] and top["safe_stop_ok"] and top["safe_stops"] == 2
    assert doc["results"]["nan-model"]["1"]["safe_stops_by_kind"] == {"non_finite": 2}
    assert doc["results"]["dropout"]["1"]["safe_stops_by_kind"] == {"stale_sensor": 2}
    assert doc["safety_violations"] == 0 and doc["safe_stops_required_ok"] is True
    run = tmp_path / "faults-search-and-hop"
    run = next(run.iterdir())
    assert (run / "metrics.json").is_file() and (run / "results.csv").is_file()
    assert (run / "degradation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = CliRunner().invoke(app, ["faults", "--strategy", "search-and-hop", "--trials", "1"])
    assert bad.exit_code == 2 and "needs --model" in bad.output


def test_camera_faults_and_the_aligner_wrapper():
    from assemblykit.control.faults import FaultyAligner

    img = np.random.default_rng(0).integers(1, 256, size=(6, 40, 60), dtype=np.uint8)
    occ = make_fault("occlusion", 0.25, 1, scene="mpcc").images(img)
    black = np.all(occ == 0, axis=0)
    assert black.mean() == pytest.approx(0.25, abs=0.01)  # a quarter of every image
    np.testing.assert_array_equal(occ[:, ~black], img[:, ~black])
    dark = make_fault("darkness", 0.5, 1, scene="mpcc").images(img)
    np.testing.assert_allclose(dark, img / 2.0, atol=0.5)
    assert not make_fault("darkness", 1.0, 1, scene="mpcc").images(img).any()
    assert FAULTS["occlusion"].applies("mpcc", learned=True, images=True)
    assert not FAULTS["occlusion"].applies("peg", learned=True, images=False)
    assert not FAULTS["nan-model"].applies("mpcc", learned=False, images=False)

    class _Aligner:
        def predict_step(self, ref, dev, state):
            return np.array([0.4, 0.6]), "state"

    t, s = FaultyAligner(_Aligner(), make_fault("nan-model", 1.0, 0)).predict_step(None, None)
    assert np.isnan(t).all() and s == "state"
    t, _ = FaultyAligner(_Aligner(), make_fault("nan-model", 0.0, 0)).predict_step(None, None)
    np.testing.assert_array_equal(t, [0.4, 0.6])
    t, _ = FaultyAligner(_Aligner(), make_fault("garbage-model", 1.0, 0)).predict_step(None, None)
    assert np.all((0 <= t) & (t <= 1)) and not np.allclose(t, [0.4, 0.6])


def test_mpcc_calibration_drift_moves_the_start_pose_not_the_belief():
    f = make_fault("calibration-drift", 1.0, 4, scene="mpcc")
    e = np.array([0.3, -0.2])
    moved = f.start_error(e)
    assert np.hypot(*(moved - e)) == pytest.approx(2.0)
    p = np.arange(6.0)
    np.testing.assert_array_equal(f.pose(0.0, p), p)  # the believed frame stays
    half = make_fault("calibration-drift", 0.5, 4, scene="mpcc").start_error(e)
    np.testing.assert_allclose(half - e, (moved - e) / 2)  # same direction, half the size


class _ConstModel:
    """A fitted 'estimator' with a constant answer (regressor and classifier)."""

    classes_ = np.arange(9)

    def predict(self, x):
        return np.tile([2.0, -1.0], (len(x), 1))

    def predict_proba(self, x):
        p = np.zeros((len(x), 9))
        p[:, 4] = 1.0
        return p


_AREAS = ("E", "NE", "N", "NW", "W", "SW", "S", "SE", "center")


def _real_predictor(kind):
    from assemblykit.control.predictor import Predictor

    names = _AREAS if kind == "classifier" else ()
    return Predictor(_ConstModel(), channels=("Fz",), window=1, kind=kind, class_names=names)


def test_model_faults_go_into_the_model_and_leave_the_original_alone():
    from assemblykit.control.faults import faulty_predictor

    reg = _real_predictor("regressor")
    bad = faulty_predictor(reg, make_fault("nan-model", 1.0, 0))
    assert np.isnan(bad(np.zeros((1, 3)), ("Fz",)).error_mm).all()
    np.testing.assert_array_equal(reg(np.zeros((1, 3)), ("Fz",)).error_mm, [2.0, -1.0])
    assert faulty_predictor(reg, make_fault("nan-model", 0.0, 0)) is reg
    assert faulty_predictor(reg, make_fault("spike", 1.0, 0)) is reg  # not a model fault
    junk = faulty_predictor(_real_predictor("classifier"), make_fault("garbage-model", 1.0, 0))
    labels = {junk(np.zeros((1, 3)), ("Fz",)).label for _ in range(40)}
    assert len(labels) > 4  # uniform over the 9 areas, not the model's "W"


@pytest.mark.parametrize("strategy", ["search-and-insert", "search-and-hop"])
def test_a_nan_classifier_ends_in_a_safe_stop(strategy):
    from assemblykit.control.faults import faulty_predictor
    from assemblykit.control.strategies import SearchAndHop

    inner = FakeRobot(start_mm=(5.0, 5.0, 1.0))
    fault = make_fault("nan-model", 1.0, 0)
    pred = faulty_predictor(_real_predictor("classifier"), fault)
    cls = SearchAndInsert if strategy == "search-and-insert" else SearchAndHop
    res = run_strategy(FaultyRobot(inner, fault), cls(pred), time_limit_s=3.0)
    assert res.status == "safety"
    assert res.safety_counts["non_finite"] >= 1


# ---- interrupted faults runs (the pattern of tests/test_resume.py) ---------------------------

_FAULTS_RUN = {"faults": ["spike"], "levels": (0.0, 1.0), "trials": 2, "error_mm": 0.5, "time_limit_s": 1.5}  # fmt: skip


def _faults_args(out) -> list[str]:
    return ["faults", "--strategy", "straight-descent", "--fault", "spike", "--levels", "0,1",
            "--trials", "2", "--error-mm", "0.5", "--time-limit", "1.5", "--workers", "1",
            "--out", str(out), "--json"]  # fmt: skip


def _same_results(doc) -> dict:
    """The summary without what differs between runs of the same trials (paths, wall time)."""
    return {k: v for k, v in doc.items() if k not in ("wall_seconds", "run_dir", "figure")}


def test_faults_sigterm_keeps_finished_trials_and_rerun_gives_identical_results(tmp_path):
    import csv
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    from assemblykit.cli import app
    from assemblykit.control.faults import run_faults

    ref = run_faults("straight-descent", **_FAULTS_RUN, out=str(tmp_path / "ref"), progress=False)
    out = tmp_path / "out"
    env = {k: v for k, v in os.environ.items() if not k.startswith("AK_TEST_")}
    env.update(AK_TEST_STOP_AFTER="1", OMP_NUM_THREADS="1", PYTHONWARNINGS="ignore")
    cmd = [sys.executable, "-c", "from assemblykit.cli import app; app()", *_faults_args(out)]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 128 + signal.SIGTERM, res.stderr
    assert "interrupted (SIGTERM): 1 of 4 trials done; rerun the same command to resume" in res.stderr  # fmt: skip
    assert "Traceback" not in res.stderr
    (run,) = (out / "faults-straight-descent").iterdir()
    assert not (run / "metrics.json").exists()  # no half-written outputs
    lines = (run / "journal.jsonl").read_text().splitlines()
    assert len(lines) == 2 and '"unit":"none@0.0#000000"' in lines[1]

    again = CliRunner().invoke(app, _faults_args(out))
    assert again.exit_code == 0, again.output
    assert "1 of 4 trials done before" in again.stderr
    doc = json.loads(again.stdout)
    assert doc["run_dir"] == str(run)  # the interrupted run, resumed, not a new one
    assert _same_results(doc) == _same_results(json.loads(json.dumps(ref)))
    with open(run / "results.csv") as a, open(Path(ref["run_dir"]) / "results.csv") as b:
        assert list(csv.DictReader(a)) == list(csv.DictReader(b))
    # the journal is complete: the same command now starts a new run
    assert lines[0] == (run / "journal.jsonl").read_text().splitlines()[0]
    assert (run / "journal.jsonl").read_text().rstrip().endswith('{"complete":true}')


# ---- the BtB connector twin --------------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_btb_classifier(tmp_path_factory):
    """A saved (meaningless) BtB region classifier on 1 x 50 Fz series: the CLI's --model."""
    import torch

    from assemblykit.control.predictor import Predictor
    from assemblykit.sim.btb import BtbConfig
    from assemblykit.tasks.bench import make_estimator

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    X = rng.normal(size=(40, 1, 50)).astype(np.float32)
    y = np.arange(40) % 5
    est = make_estimator("dnn-classifier:max_epochs=2,hidden_units=8", seed=0, device="cpu")
    est.fit(X, y)
    out = tmp_path_factory.mktemp("btbpred") / "run"
    names = ("class1", "class2", "class3", "class4", "outside")
    Predictor(est, channels=("Fz",), window=50, kind="classifier", class_names=names,
              info={"task": "btb", "dataset_config": BtbConfig().to_dict()}).save(out)  # fmt: skip
    return out


def test_faults_cli_runs_the_btb_loop_under_faults(tmp_path, tiny_btb_classifier):
    """btb-mating through SafeRobot -> FaultyRobot -> BtB twin: no camera or calibration
    faults; an always-NaN classifier and a zero-filled F/T sensor end in safe stops; the
    true force never passes 40 N."""
    from assemblykit.cli import app

    res = CliRunner().invoke(
        app,
        ["faults", "--strategy", "btb-mating", "--model", str(tiny_btb_classifier), "--trials", "2",
         "--levels", "0,1", "--fault", "nan-model", "--fault", "zeros", "--fault", "occlusion",
         "--fault", "calibration-drift", "--time-limit", "1.5", "--workers", "1", "--json",
         "--out", str(tmp_path)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert doc["task"] == "btb" and doc["faults"] == ["nan-model", "zeros"]
    assert doc["skipped_faults"] == ["occlusion", "calibration-drift"]
    assert doc["safety_limits"]["max_step_mm"] == 0.5 and doc["time_limit_s"] == 1.5
    nan, zeros = doc["results"]["nan-model"]["1"], doc["results"]["zeros"]["1"]
    assert nan["safe_stops_by_kind"] == {"non_finite": 2} and nan["safe_stop_ok"]
    assert zeros["safe_stops_by_kind"] == {"sensor_mismatch": 2}
    assert doc["safety_violations"] == 0 and doc["safe_stops_required_ok"] is True
    for cells in doc["results"].values():
        for c in cells.values():
            assert c["trials"] == 2 and c["true_peak_force_max"] < 40.0
    assert (next((tmp_path / "faults-btb-mating").iterdir()) / "degradation.png").is_file()
    bad = CliRunner().invoke(app, ["faults", "--strategy", "btb-mating", "--trials", "1"])
    assert bad.exit_code == 2 and "needs --model" in bad.output


# ---- the CAEC twin (6-DoF moves, the 18-channel observation, the servo model) ----------------


class _Caec6(ClockedFake):
    """A 6-DoF kinematic robot: the pose is the command (x, y, z [mm], rotation vector),
    no contact; ``observation()`` is a fixed random (18, 8, 8) stack."""

    channel_names = ("fx", "fy", "fz", "mx", "my", "mz")

    def __init__(self):
        self.t = 0.0
        self.p = np.zeros(6)
        self.obs = np.random.default_rng(0).integers(1, 256, size=(18, 8, 8), dtype=np.uint8)
        self.stops = 0

    def pose(self):
        return self.p.copy()

    def move_relative(self, d):
        self.p[:3] += d

    def move_pose_relative(self, d):
        self.p += d  # small rotations: the rotation vectors add

    def protective_stop(self):
        self.stops += 1

    def observation(self):
        return self.obs.copy()

    def true_deviation(self):
        return np.zeros(6)


def test_6dof_moves_take_the_lag_path_and_the_audit_checks_rotation():
    from assemblykit.control._caec_robot import PoseSafetyLimits

    lim = PoseSafetyLimits(max_rotation_rad=0.2)
    inner = _Caec6()
    faulty = FaultyRobot(inner, make_fault("actuator-lag", 1.0, 0, scene="caec"), lim)
    faulty.move_pose_relative([0.0, 0.0, -0.05, 0.01, 0.0, 0.0])
    faulty.step(0.098)
    assert inner.p[3] == 0.0  # 100 ms late
    faulty.step(0.004)
    np.testing.assert_allclose(inner.p, [0, 0, -0.05, 0.01, 0, 0])
    assert faulty.audit.total == 0
    faulty.move_pose_relative([0.0, 0.0, 0.0, 0.15, 0.0, 0.0])  # 0.15 rad > max_rot_step_rad
    faulty.protective_stop()  # dropped: it never reaches the twin
    faulty.step(0.2)
    assert inner.p[3] == pytest.approx(0.01) and inner.stops == 1
    faulty.move_pose_relative([0.0, 0.0, 0.0, 0.15, 0.0, 0.0])  # after the stop: straight through
    assert faulty.audit.violations["step"] == 1 and faulty.audit.first[0]["value"] == pytest.approx(0.15)  # fmt: skip
    faulty.move_pose_relative([0.0, 0.0, 0.0, 0.05, 0.0, 0.0])  # true orientation 0.21 rad
    faulty.step(0.004)
    assert faulty.audit.violations["workspace"] == 2  # two ticks past 0.2 rad
    with pytest.raises(ConfigError, match="6 values"):
        faulty.move_pose_relative([0.0, 0.0, 0.1])


def test_camera_faults_hit_only_the_current_camera_pair_of_the_caec_observation():
    from assemblykit.sim.caec import image_layout

    names = image_layout()
    cur = [i for i, n in enumerate(names) if n.startswith("cur/cam_")]
    rest = [i for i in range(18) if i not in cur]
    assert len(cur) == 6
    inner = _Caec6()
    for name in ("spike", "occlusion", "darkness"):  # level 0 / a non-camera fault: untouched
        np.testing.assert_array_equal(FaultyRobot(inner, make_fault(name, 0.0 if name != "spike" else 1.0, 1, scene="caec")).observation(), inner.obs)  # fmt: skip
    occ = FaultyRobot(inner, make_fault("occlusion", 0.25, 1, scene="caec")).observation()
    black = np.all(occ[cur] == 0, axis=0)
    assert black.mean() == pytest.approx(0.25, abs=0.02)  # a quarter of the current images
    np.testing.assert_array_equal(occ[rest], inner.obs[rest])  # reference and tactile clean
    dark = FaultyRobot(inner, make_fault("darkness", 1.0, 1, scene="caec")).observation()
    assert not dark[cur].any()
    np.testing.assert_array_equal(dark[rest], inner.obs[rest])
    assert FAULTS["occlusion"].applies("caec", learned=True, images=True)
    assert not FAULTS["darkness"].applies("caec", learned=False, images=False)
    assert FAULTS["calibration-drift"].applies("caec", learned=False, images=False)


def test_time_dependent_faults_count_from_the_trial_start():
    from assemblykit.control.faults import Sample

    def sample(t):
        return Sample(t, np.array([0.0, 0.0, 3.0, 0, 0, 0]), np.zeros(6), np.zeros(6), np.zeros(6))

    drift = make_fault("bias-drift", 1.0, 0, scene="caec")
    drift.t0 = 0.88
    assert np.array_equal(drift.sample(sample(0.88), sample(0.878)).wrench, sample(0).wrench)
    w = drift.sample(sample(1.88), sample(1.878)).wrench
    assert np.linalg.norm(w[:3] - [0, 0, 3.0]) == pytest.approx(2.0)  # 1 s after t0: 2 N
    stuck = make_fault("stuck", 1.0, 0, scene="caec")
    stuck.t0 = 10.0
    late = sample(10.0 + stuck.onset - 0.01)
    assert stuck.sample(late.copy(), late) is not None and stuck.value is None  # not yet
    stuck.sample(sample(10.0 + stuck.onset + 0.01), sample(10.0))
    assert stuck.value is not None


def test_the_servo_model_wrapper_faults_the_deviation_not_the_state():
    from assemblykit.control.caec import CaecAssembly, run_caec_strategy
    from assemblykit.control.faults import FaultyServoModel

    class _Model:
        n_outputs_ = 6

        def predict_step(self, obs, state):
            return np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0]), "state"

    m = _Model()
    pred, state = FaultyServoModel(m, make_fault("nan-model", 1.0, 0)).predict_step(None, None)
    assert np.isnan(pred).all() and pred.shape == (6,) and state == "state"
    pred, _ = FaultyServoModel(m, make_fault("nan-model", 0.0, 0)).predict_step(None, None)
    np.testing.assert_array_equal(pred, [0.1, 0, 0, 0, 0, 0])
    junk = FaultyServoModel(m, make_fault("garbage-model", 1.0, 0))
    pred, state = junk.predict_step(None, None)
    assert np.all(np.abs(pred) <= 30.0) and np.abs(pred).max() > 1.0 and state == "state"
    assert junk.n_outputs_ == 6  # other attributes pass through
    # an always-NaN model on the loop: a non-finite safe stop, nothing reaches the twin
    inner = _Caec6()
    fault = make_fault("nan-model", 1.0, 0, scene="caec")
    faulty = FaultyRobot(inner, fault)
    res = run_caec_strategy(faulty, CaecAssembly(FaultyServoModel(m, fault)), time_limit_s=2.0)
    assert res.status == "safety" and res.safety_counts["non_finite"] == 1
    assert faulty.audit.total == 0 and inner.stops == 1 and fault.must_stop()


def test_faults_cli_runs_the_caec_calibration_only_loop_on_the_twin(tmp_path):
    """caec-calibration-only through PoseSafeRobot -> FaultyRobot -> CaecTwinRobot: the
    unfaulted trial mates, a 2 mm calibration drift cannot (the spiral covers 0.4 mm), a
    total F/T dropout ends in the watchdog's stop; the true limits hold throughout."""
    from assemblykit.cli import app

    res = CliRunner().invoke(
        app,
        ["faults", "--strategy", "caec-calibration-only", "--trials", "1", "--levels", "0,1",
         "--fault", "dropout", "--fault", "calibration-drift", "--fault", "occlusion",
         "--fault", "nan-model", "--time-limit", "4", "--workers", "1", "--json",
         "--out", str(tmp_path)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert doc["task"] == "caec" and doc["faults"] == ["dropout", "calibration-drift"]
    assert doc["skipped_faults"] == ["occlusion", "nan-model"]
    assert doc["safety_limits"]["max_rotation_rad"] == 0.2 and doc["time_limit_s"] == 4.0
    r = doc["results"]
    assert r["dropout"]["0"]["success_rate"] == 1.0  # the shared unfaulted point
    assert r["dropout"]["1"]["safe_stops_by_kind"] == {"stale_sensor": 1} and r["dropout"]["1"]["safe_stop_ok"]  # fmt: skip
    assert r["calibration-drift"]["1"]["success_rate"] == 0.0
    assert doc["safety_violations"] == 0 and doc["safe_stops_required_ok"] is True
    for cells in r.values():
        for c in cells.values():
            assert c["trials"] == 1 and c["true_peak_force_max"] < 40.0
    assert (next((tmp_path / "faults-caec-calibration-only").iterdir()) / "degradation.png").is_file()  # fmt: skip
    bad = CliRunner().invoke(app, ["faults", "--strategy", "caec-servo", "--trials", "1"])
    assert bad.exit_code == 2 and "needs --model" in bad.output
    bad = CliRunner().invoke(app, ["faults", "--strategy", "caec-calibration-only", "--trials", "1", "--error-mm", "1"])  # fmt: skip
    assert bad.exit_code == 2 and "--error-mm does not apply" in bad.output


@pytest.fixture(scope="module")
def tiny_caec_model(tmp_path_factory):
    """A saved (meaningless) tiny HV-DSSN on random 32 px observations, with the quick
    scene as its collection config: the CLI's --model for caec-servo."""
    import torch

    from assemblykit._io import write_json
    from assemblykit.control.caec import MODEL_FILE
    from assemblykit.models._hvdssn import save_hvdssn
    from assemblykit.sim.caec import CaecConfig
    from assemblykit.tasks.bench import make_estimator

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    X = rng.integers(0, 256, size=(6, 18, 32, 32), dtype=np.uint8)
    y = rng.normal(size=(6, 6)).astype(np.float32)
    est = make_estimator("hvdssn:config=tiny,max_epochs=1,batch_size=2", seed=0, quick=True, device="cpu")  # fmt: skip
    est.fit(X, y, sequence_ids=np.repeat([0, 1], 3))
    out = tmp_path_factory.mktemp("caecmodel") / "model"
    save_hvdssn(est, out)
    write_json(out / MODEL_FILE, {"spec": "hvdssn:config=tiny", "model": "hvdssn",
                                  "dataset_config": CaecConfig.quick(height=32, width=32).to_dict()})  # fmt: skip
    return out


@pytest.mark.slow
def test_faults_cli_runs_the_caec_servo_under_model_and_camera_faults(tmp_path, tiny_caec_model):
    """caec-servo renders its observation through the camera fault and predicts through the
    model fault: an always-NaN HV-DSSN is stopped at its first cycle; a black camera pair
    and the meaningless model end without a true-limit violation."""
    from assemblykit.cli import app

    res = CliRunner().invoke(
        app,
        ["faults", "--strategy", "caec-servo", "--model", str(tiny_caec_model), "--trials", "1",
         "--levels", "1", "--fault", "nan-model", "--fault", "darkness", "--time-limit", "0.5",
         "--workers", "1", "--json", "--out", str(tmp_path)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert doc["faults"] == ["nan-model", "darkness"] and doc["skipped_faults"] == []
    nan = doc["results"]["nan-model"]["1"]
    assert nan["safe_stops_by_kind"] == {"non_finite": 1} and nan["safe_stop_ok"]
    assert doc["results"]["darkness"]["1"]["trials"] == 1
    assert doc["safety_violations"] == 0


def test_on_the_caec_twin_a_level_zero_fault_is_the_bare_twin_and_a_drift_is_seen():
    """calibration-only on the CAEC twin (no rendering): through the injector at level 0 the
    run is the bare twin's, sample for sample; under a bias drift the reading is the twin's
    own wrench plus the drift since the trial start."""
    from assemblykit.control.caec import CaecAssembly, CaecTwinRobot, run_caec_strategy
    from assemblykit.sim.caec import CaecConfig, CaecScene

    scene = CaecScene(CaecConfig.quick(height=32, width=32))

    def run(fault=None):
        twin = CaecTwinRobot(scene, episode=7, render=False)
        robot = twin
        if fault is not None:
            fault.t0 = twin.sensor_time()
            robot = FaultyRobot(twin, fault)
        res = run_caec_strategy(robot, CaecAssembly(None, max_attempts=2), time_limit_s=1.5)
        return res, twin.pose(), twin.wrench(), robot

    bare, pose, wrench, _ = run()
    same, pose0, wrench0, _ = run(make_fault("actuator-lag", 0.0, 0, scene="caec"))
    assert same.to_dict() == bare.to_dict()
    np.testing.assert_array_equal(pose0, pose)
    np.testing.assert_array_equal(wrench0, wrench)
    res, _, wrench1, faulty = run(make_fault("bias-drift", 1.0, 0, scene="caec"))
    d = np.linalg.norm(faulty.wrench()[:3] - wrench1[:3])
    assert d == pytest.approx(2.0 * (faulty.sensor_time() - faulty.fault.t0), rel=1e-9)
    assert faulty.audit.total == 0


def test_a_faults_run_resumes_only_under_the_same_simulator_version(tmp_path, monkeypatch):
    # MuJoCo 4.1.0 and 4.2.0 simulate the same trial differently: a run begun under one is
    # not resumed under the other (a new run directory), and is resumed under the same one
    import assemblykit.sim.record as record
    from assemblykit.control.faults import _open_faults_run

    params = [{"fault": "spike", "level": 0.5, "trial": i, "seed": 0} for i in range(3)]
    monkeypatch.setattr(record, "simulator_versions", lambda: {"mujoco": "4.1.0"})
    run, journal = _open_faults_run(params, tmp_path, "spiral", None)
    journal.record("spike@0.5#000000", {"success": True})
    again, journal = _open_faults_run(params, tmp_path, "spiral", None)
    assert again == run and len(journal) == 1
    monkeypatch.setattr(record, "simulator_versions", lambda: {"mujoco": "4.2.0"})
    other, journal = _open_faults_run(params, tmp_path, "spiral", None)
    assert other != run and len(journal) == 0


def test_simulator_versions_name_the_installed_mujoco():
    import mujoco

    from assemblykit.sim.record import simulator_versions

    assert simulator_versions() == {"mujoco": mujoco.__version__}


def test_a_faults_run_resumes_only_on_the_same_model_files(tmp_path):
    # a model retrained into the same directory predicts otherwise: a new run, not a resume
    from assemblykit._resume import content_digest
    from assemblykit.control.faults import _open_faults_run

    model = tmp_path / "model"
    model.mkdir()
    (model / "weights.pt").write_bytes(b"first")
    params = [{"fault": "spike", "level": 0.5, "trial": 0, "seed": 0, "model": str(model)}]
    run, journal = _open_faults_run(params, tmp_path / "runs", "search-and-hop", None)
    journal.record("spike@0.5#000000", {"success": True})
    assert _open_faults_run(params, tmp_path / "runs", "search-and-hop", None)[0] == run
    digest = content_digest(model)
    (model / "weights.pt").write_bytes(b"second")
    assert content_digest(model) != digest
    other, journal = _open_faults_run(params, tmp_path / "runs", "search-and-hop", None)
    assert other != run and len(journal) == 0
    assert content_digest("") is None and content_digest(tmp_path / "missing") is None


def test_a_model_retrained_to_the_same_weights_has_the_same_digest(tmp_path):
    # epoch durations, fit seconds and the run's report differ between two trainings that
    # give the same weights; what the loader reads (weights, settings) decides the digest
    import json

    from assemblykit._resume import content_digest

    def model_dir(name, weights, dur, lr=0.001, report="fit in 12 s"):
        d = tmp_path / name
        d.mkdir()
        (d / "weights.safetensors").write_bytes(weights)
        meta = {"params": {"lr": lr}, "history": [{"epoch": 1, "train_loss": 0.5, "dur": dur}]}
        (d / "model.json").write_text(json.dumps(meta))
        (d / "caec_model.json").write_text(json.dumps({"seed": 0, "fit_seconds": dur * 20}))
        (d / "report.md").write_text(report)
        return d

    first = content_digest(model_dir("a", b"w1", 151.7))
    assert content_digest(model_dir("b", b"w1", 117.0, report="fit in 9 s")) == first
    assert content_digest(model_dir("c", b"w2", 151.7)) != first  # other weights
    assert content_digest(model_dir("d", b"w1", 151.7, lr=0.01)) != first  # other settings
    bad = model_dir("e", b"w1", 151.7)
    (bad / "model.json").write_text("{not json")  # unreadable JSON counts by its bytes
    assert content_digest(bad) not in (None, first)
    # a tune run directory's records: its output root, per-trial seconds, the metrics' timings
    tuned = model_dir("f", b"w1", 99.0)
    (tuned / "config.toml").write_text('out = "runs2"\ntrials = 10\n')
    (tuned / "trials.csv").write_text("trial,mae,seconds\n0,1.02,16.4\n")
    (tuned / "metrics.json").write_text(json.dumps({"trials": [{"mae": 1.02, "seconds": 16.4}], "run_dir": "runs2/t/1"}))  # fmt: skip
    again = model_dir("g", b"w1", 51.0)
    (again / "config.toml").write_text('out = "runs"\ntrials = 10\n')
    (again / "trials.csv").write_text("trial,mae,seconds\n0,1.02,22.6\n")
    (again / "metrics.json").write_text(json.dumps({"trials": [{"mae": 1.02, "seconds": 22.6}], "run_dir": "runs/t/2"}))  # fmt: skip
    assert content_digest(tuned) == content_digest(again)
    (again / "metrics.json").write_text(json.dumps({"trials": [{"mae": 0.99, "seconds": 22.6}]}))
    assert content_digest(tuned) != content_digest(again)  # other scores: another model
