"""Seed 001 learning on a tiny twin collection: inputs, windows, MAE, moved hole, loop."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from assemblykit.control.predictor import INPUT_GROUPS, Predictor, input_channels
from assemblykit.errors import ConfigError
from assemblykit.sim.peg import PegConfig, simulate_peg
from assemblykit.tasks.peg import generalisation, peg_windows, split_positions, train_predictor

# 7 x 7 positions, 4 mm apart over ±12 mm, short hold: ~10 s of simulation on one core
TINY = dict(grid_half_mm=12.0, grid_step_mm=4.0, descent_speed_mm_s=2.0, hold_ms=200.0)
SPEC = "dnn-regression:hidden_units=128,activation=tanh,lr=0.01,max_epochs=80,batch_size=64"


@pytest.fixture(scope="module")
def peg_ds(tmp_path_factory):
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("peg") / "tiny.h5"
    return simulate_peg(PegConfig(**TINY), out, progress=False, verbose=False)


@pytest.fixture(scope="module")
def regressor(peg_ds):
    tr, va, te = split_positions(peg_ds, random_state=0)
    pred = train_predictor(
        peg_ds, SPEC, inputs="joint_torques", train_idx=np.concatenate([tr, va]), device="cpu"
    )
    return pred, te


def test_input_selection_by_channel_groups():
    assert (
        input_channels("all")
        == INPUT_GROUPS["tau_ext"] + INPUT_GROUPS["tau_in"] + INPUT_GROUPS["tcp_ft"]
    )
    assert input_channels("tcp_ft") == ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
    assert input_channels("tau_in+Fz") == (*INPUT_GROUPS["tau_in"], "Fz")
    with pytest.raises(ConfigError, match="unknown input"):
        input_channels("elbow")


def test_windows_keep_groups_and_labels(peg_ds):
    w = peg_windows(peg_ds, inputs="tcp_ft", window=10, per_episode=3)
    assert w.X.shape == (3 * len(peg_ds), 6, 10)
    assert np.array_equal(w.groups, np.repeat(peg_ds.groups, 3))
    assert np.array_equal(w.targets, np.repeat(peg_ds.targets, 3, axis=0))
    assert w.channel_names == ("Fx", "Fy", "Fz", "Mx", "My", "Mz")


def test_regression_mae_on_held_out_positions_is_below_the_grid_step(peg_ds, regressor):
    pred, te = regressor
    test = peg_windows(peg_ds.subset(te), inputs="joint_torques", per_episode=5, random_state=3)
    err = np.asarray(pred.model.predict(test.X)) - test.targets
    mae = np.abs(err).mean()
    trivial = np.abs(test.targets - test.targets.mean(axis=0)).mean()
    assert mae < 4.0  # the 4 mm grid step (seed 001 reaches 0.79 mm on its robot)
    assert mae < 0.4 * trivial  # far better than predicting the mean error


def test_predictor_round_trip_predicts_the_same(regressor, peg_ds, tmp_path):
    pred, te = regressor
    pred.save(tmp_path / "run")
    doc = json.loads((tmp_path / "run" / "predictor.json").read_text())
    assert doc["kind"] == "regressor" and doc["window"] == 10 and len(doc["channels"]) == 14
    back = Predictor.load(tmp_path / "run")
    hist = peg_ds.X[te[0], :, :30]
    a = pred(hist, peg_ds.channel_names).error_mm
    b = back(hist, peg_ds.channel_names).error_mm
    np.testing.assert_allclose(a, b, rtol=1e-6)


def test_moving_the_hole_breaks_a_joint_torque_model(peg_ds, tmp_path):
    # the hole 30 mm further out in x; errors are relative to the moved hole
    moved = simulate_peg(
        PegConfig(**{**TINY, "grid_half_mm": 4.0, "hole_xyz_m": (0.58, 0.0, 0.20)}),
        progress=False, verbose=False,
    )  # fmt: skip
    rows = generalisation(
        peg_ds, {"x+30mm": moved}, [SPEC], input_sets=["joint_torques"], device="cpu"
    )
    same = next(r for r in rows if r["protocol"].startswith("same"))
    far = next(r for r in rows if r["protocol"].startswith("moved"))
    assert same["mae_mm"] < 4.0
    # the model learned where the arm is, not where the peg is relative to the hole
    assert far["mae_mm"] > same["mae_mm"] + 5.0


def test_bench_peg_ablation_reports_every_input_set_with_ci(peg_ds, tmp_path):
    from typer.testing import CliRunner

    from assemblykit.cli import app

    path = tmp_path / "tiny.h5"
    peg_ds.save(path)
    spec = "dnn-regression:hidden_units=32,lr=0.01,max_epochs=15,batch_size=64"
    res = CliRunner().invoke(app, [
        "bench", "--dataset", str(path), "--protocol", "peg-ablation", "--model", spec,
        "--seeds", "2", "--device", "cpu", "--out", str(tmp_path / "runs"), "--json",
    ])  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    rows = {r["inputs"]: r for r in doc["rows"]}
    assert set(rows) == {"all", "tcp_ft", "joint_torques"}
    for r in rows.values():
        assert r["metric"] == "mae_mm" and len(r["mae_mm_per_seed"]) == 2
        lo, hi = r["mae_mm_ci95"]
        assert 0.0 <= lo <= r["mae_mm"] <= hi
    written = {p.name for p in Path(doc["run_dir"]).iterdir()}
    assert {"report.md", "results.csv", "metrics.json", "mae_mm_ci.png"} <= written


def test_bench_peg_generalisation_needs_a_moved_collection(tmp_path):
    from assemblykit.errors import ConfigError as CE
    from assemblykit.tasks.bench import BenchConfig

    with pytest.raises(CE, match="moved"):
        BenchConfig(dataset="x.h5", models=["dnn-regression"], moved=["m.h5"])
    with pytest.raises(CE, match="protocol must be one of"):
        BenchConfig(dataset="x.h5", models=["dnn-regression"], protocol="nope")


# ---- the seed-001 dense networks against scikit-learn's estimator checks ----------------------
from sklearn.utils.estimator_checks import parametrize_with_checks  # noqa: E402

from assemblykit.registry import MODELS  # noqa: E402

_TINY_NET = dict(hidden_units=(8,), max_epochs=2, quick=True, random_state=0, device="cpu")
_TRAIN = "trained 2 epochs to keep the checks fast; learning is pinned by the MAE test above"


@parametrize_with_checks(
    [MODELS.create("dnn-classifier", **_TINY_NET), MODELS.create("dnn-regression", **_TINY_NET)],
    expected_failed_checks=lambda est: {
        "check_classifiers_train": _TRAIN,
        "check_regressors_train": _TRAIN,
    },
)
def test_dnn_models_follow_the_sklearn_api(estimator, check):
    check(estimator)


def test_dnn_models_are_registered_with_their_kind():
    assert "dnn-regression" in MODELS.list(kind="regressor")
    assert "dnn-classifier" in MODELS.list(kind="classifier")
    est = MODELS.create("dnn-regression", hidden_units="64-32")
    assert est.build_graph(20, 10, 2).backbone.layers[0].out_features == 64


def test_train_cli_fits_a_peg_regressor_on_its_error_targets(peg_ds, tmp_path):
    from typer.testing import CliRunner

    from assemblykit.cli import app

    path = tmp_path / "peg.h5"
    peg_ds.save(path)
    res = CliRunner().invoke(app, ["train", "--dataset", str(path), "--out", str(tmp_path / "m"),
                                   "--model", SPEC.replace("max_epochs=80", "max_epochs=2")])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["kind"] == "regressor"
    pred = Predictor.load(tmp_path / "m")  # the directory `assemble peg --model` runs
    assert pred.kind == "regressor" and pred.target_names == tuple(peg_ds.target_names)
    out = pred.predict_window(np.zeros((len(pred.channels), pred.window), np.float32))
    assert out.error_mm.shape == (2,)
    # a regressor on a dataset without error targets is refused, not fitted on class ids
    res = CliRunner().invoke(app, ["train", "--dataset", "GunPoint", "--model", "dnn-regression",
                                   "--out", str(tmp_path / "g")])  # fmt: skip
    assert res.exit_code != 0 and "is a regressor" in res.output
