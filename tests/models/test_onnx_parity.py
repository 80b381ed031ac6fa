"""ONNX export: every registered network runs in ONNX Runtime as it does in torch.

Tolerances (those of :mod:`assemblykit.models._export`): class probabilities agree within
``PROBA_ATOL = 1e-4`` absolute; regression outputs (dnn-regression, DSNN offsets) within
``REGRESSION_RTOL = 1e-4`` of ``max(1, max |torch output|)``. They are checked on inputs that
were not the tracing example and at other batch sizes (5 and 1; the graph was traced with 4),
so the dynamic batch axis is pinned too. Each network is a tiny configuration fitted for one
epoch on random data: the weights are arbitrary, which is all parity needs.

Non-networks (kNN-DTW, MiniRocket, random forest) have no graph to export; that they are
refused, and that no registered model is left out of either list, is tested as well.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from assemblykit.errors import FormatError
from assemblykit.models._export import (
    ONNX_FILE,
    PROBA_ATOL,
    REGRESSION_RTOL,
    OnnxExportError,
    OnnxModel,
    export_onnx,
    info_path,
)
from assemblykit.registry import MODELS

torch.set_num_threads(1)

C, L = 2, 20  # series geometry of the tiny fits
IMAGES = (12, 40, 40)  # two cameras, resized to the tiny config's 32 px inside the graph

SERIES_TINY: dict[str, dict] = {
    "rp-cnn": dict(conv_channels=(4, 8), dense_units=(16, 16)),
    "gasf-cnn": dict(conv_channels=(4, 8), dense_units=(16, 16)),
    "gadf-cnn": dict(conv_channels=(4, 8), dense_units=(16, 16)),
    "mtf-cnn": dict(conv_channels=(4, 8, 8), dense_units=(16, 16)),
    "lstm": dict(hidden_size=8, dense_units=(8, 8)),
    "bilstm-attention": dict(hidden_size=8, attention_units=8, dense_units=(8, 8)),
    "gru": dict(hidden_size=8, dense_units=(8,)),
    "cnn1d": dict(filters=(8, 8, 8), dense_units=8),
    "tcn": dict(channels=(8, 8)),
    "inceptiontime": dict(n_ensemble=2, depth=3, filters=4, bottleneck=4),
    "lstm-fcn": dict(filters=(8, 8, 8)),
    "dnn-classifier": dict(hidden_units=(8, 8)),
    "dnn-regression": dict(hidden_units=(8, 8)),
}
SIAMESE = ("vgg16-fc", "dsnn-resnet50-fc", "dsnn-resnet50-lstm", "dsnn-resnetsed50-lstm", "dsnn")
NON_NETWORKS = ("knn-dtw", "minirocket", "random-forest")
NETWORKS = sorted([*SERIES_TINY, *SIAMESE])
#: Seed 002's visuo-tactile family: exported as its causal step graph (images + context).
HVDSSN = sorted(n for n in MODELS.list() if MODELS.get(n).tags.get("family") == "hvdssn")

_FITTED: dict[str, object] = {}


def _fitted(name: str):
    """One tiny fit per network and test session (1 epoch, random data)."""
    if name not in _FITTED:
        rng = np.random.default_rng(0)
        common = dict(random_state=0, device="cpu", quick=True, max_epochs=1)
        if name in SIAMESE:
            X = rng.integers(0, 256, (6, *IMAGES), dtype=np.uint8)
            y = rng.standard_normal((6, 2)).astype(np.float32)
            est = MODELS.create(name, config="tiny", batch_size=4, pretrain_epochs=0, **common)
        else:
            X = rng.standard_normal((12, C, L)).astype(np.float32)
            y = rng.standard_normal((12, 2)) if name == "dnn-regression" else np.arange(12) % 3
            est = MODELS.create(name, **SERIES_TINY[name], **common)
        _FITTED[name] = est.fit(X, y)
    return _FITTED[name]


def _inputs(name: str, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if name in SIAMESE:
        return rng.integers(0, 256, (n, *IMAGES), dtype=np.uint8)
    return (1.5 * rng.standard_normal((n, C, L)) + 0.3).astype(np.float32)


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.abs(a - b).max() / max(1.0, np.abs(b).max()))


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("onnx")
    cache: dict[str, OnnxModel] = {}

    def get(name: str) -> OnnxModel:
        if name not in cache:
            path = export_onnx(_fitted(name), root / name / ONNX_FILE, example=_inputs(name, 4, 1))
            cache[name] = OnnxModel(path)
        return cache[name]

    return get


def test_every_registered_model_is_either_exported_or_refused_by_name():
    assert len(HVDSSN) == 11
    assert sorted(MODELS.list()) == sorted([*NETWORKS, *HVDSSN, *NON_NETWORKS])


@pytest.mark.parametrize("name", HVDSSN)
def test_hvdssn_step_graph_in_onnx_runtime_equals_torch(name, tmp_path):
    from assemblykit.models._hvdssn import HVDSSNOnnxStep

    rng = np.random.default_rng(0)
    X = rng.integers(0, 256, (8, 18, 32, 32), dtype=np.uint8)
    y = rng.standard_normal((8, 6)).astype(np.float32)
    est = MODELS.create(name, config="tiny", max_epochs=1, random_state=0, device="cpu")
    est.fit(X, y, sequence_ids=np.repeat(np.arange(4), 2))
    path = export_onnx(est, tmp_path / ONNX_FILE, example=X[:3])  # dispatches to the step
    model = HVDSSNOnnxStep(path)
    assert model.info["parity"]["prediction_max_rel_error"] <= REGRESSION_RTOL
    Xn = rng.integers(0, 256, (5, 18, 32, 32), dtype=np.uint8)  # not the tracing example
    state_t = state_o = None
    for i in range(5):  # the carried context (the previous prediction) agrees step by step
        p_t, state_t = est.predict_step(Xn[i], state_t)
        p_o, state_o = model.predict_step(Xn[i], state_o)
        assert p_o.shape == p_t.shape == (6,)
        assert _rel(p_o, p_t) <= REGRESSION_RTOL


@pytest.mark.parametrize("name", NETWORKS)
def test_onnx_runtime_output_equals_torch_output(name, exported):
    est, model = _fitted(name), exported(name)
    assert model.info["parity"]["error"] <= model.info["parity"]["tolerance"]
    for n, seed in ((5, 7), (1, 8)):
        X = _inputs(name, n, seed)
        if model.kind == "classifier":
            want, got = est.predict_proba(X), model.predict_proba(X)
            assert got.shape == want.shape == (n, 3)
            np.testing.assert_allclose(got, want, rtol=0, atol=PROBA_ATOL)
            top2 = np.sort(want, axis=1)[:, -2:]
            clear = top2[:, 1] - top2[:, 0] > 10 * PROBA_ATOL
            np.testing.assert_array_equal(model.predict(X)[clear], est.predict(X)[clear])
        else:
            want, got = est.predict(X), model.predict(X)
            assert got.shape == want.shape == (n, 2)
            assert _rel(got, want) <= REGRESSION_RTOL
    # The input-dependent part agrees too, to 1 % of its spread over the samples (a tiny
    # random network's outputs vary little, the DSNN's by ~1e-5 of their value: the absolute
    # tolerance alone could miss a wrong preprocessing there).
    X = _inputs(name, 5, 7)
    if model.kind == "classifier":
        want, got = est.predict_proba(X), model.predict_proba(X)
    else:
        want, got = est.predict(X), model.predict(X)
    spread = want.std(axis=0).max()
    assert spread > 1e-6
    centred = (got - got.mean(axis=0)) - (want - want.mean(axis=0))
    assert np.abs(centred).max() <= 0.01 * spread


@pytest.mark.parametrize("name", [n for n in SIAMESE if "lstm" in n or n == "dsnn"])
def test_lstm_head_steps_carry_the_state_as_torch_does(name, exported):
    est, model = _fitted(name), exported(name)
    assert [i["name"] for i in model.info["inputs"]] == ["images", "h1", "c1", "h2", "c2"]
    X = _inputs(name, 3, 9)
    torch_state = onnx_state = None
    preds = []
    for _ in range(3):
        want, torch_state = est.predict_step(X[:, :6], X[:, 6:], torch_state)
        got, onnx_state = model.predict_step(X[:, :6], X[:, 6:], onnx_state)
        assert _rel(got, want) <= REGRESSION_RTOL
        preds.append(want)
    assert np.abs(preds[2] - preds[0]).max() > 1e-6  # the state changes the answer
    single, _ = model.predict_step(X[0, :6], X[0, 6:])
    assert single.shape == (2,)


def test_export_record_names_opset_inputs_and_the_measured_parity(exported):
    model = exported("rp-cnn")
    info = json.loads(info_path(model.path).read_text())
    assert info["opset"] >= 17
    assert info["inputs"] == [{"name": "x", "dtype": "tensor(float)", "shape": ["batch", C, L]}]
    assert info["outputs"][0]["name"] == "proba"
    assert info["parity"]["metric"] == "max_abs_error_proba"
    assert 0 <= info["parity"]["error"] <= PROBA_ATOL
    assert info["metadata"]["classes"] == [0, 1, 2]


def test_exported_image_cnn_contains_its_encoding(exported):
    # the graph takes raw series: no encoder outside it is needed (DESIGN "encodings live in
    # the graph"); its operators include the recurrence plot's pairwise differences
    import onnx

    graph = onnx.load(exported("rp-cnn").path).graph
    ops = {node.op_type for node in graph.node}
    assert {"Sub", "Abs", "Conv", "Softmax"} <= ops
    assert graph.input[0].type.tensor_type.shape.dim[2].dim_value == L


def _copy_export(model: OnnxModel, tmp_path):
    dest = tmp_path / ONNX_FILE
    dest.write_bytes(model.path.read_bytes())
    info_path(dest).write_text(info_path(model.path).read_text())
    return dest


def test_truncated_or_tampered_onnx_is_refused_with_format_error(exported, tmp_path):
    path = _copy_export(exported("cnn1d"), tmp_path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(FormatError, match="SHA-256 .* does not match"):
        OnnxModel(path)
    flipped = bytearray(data)
    flipped[-20] ^= 0xFF
    path.write_bytes(bytes(flipped))
    with pytest.raises(FormatError, match="changed or is damaged"):
        OnnxModel(path)
    # a truncated file whose record was rewritten to match still fails to parse
    import hashlib

    info = json.loads(info_path(path).read_text())
    path.write_bytes(data[: len(data) // 2])
    info["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    info_path(path).write_text(json.dumps(info))
    with pytest.raises(FormatError, match="not a valid ONNX model"):
        OnnxModel(path)
    info_path(path).unlink()
    with pytest.raises(FormatError, match="model.onnx.json: missing"):
        OnnxModel(path)


def test_wrong_input_geometry_is_refused(exported):
    model = exported("lstm")
    with pytest.raises(ValueError, match=r"shape \(n, 2, 20\)"):
        model.predict_proba(np.zeros((1, 3, 20), np.float32))
    with pytest.raises(ValueError, match="NaN"):
        model.predict_proba(np.full((1, C, L), np.nan, np.float32))
    dsnn = exported("vgg16-fc")
    with pytest.raises(ValueError, match="uint8"):
        dsnn.predict(np.zeros((1, *IMAGES), np.float32))


@pytest.mark.parametrize("name", NON_NETWORKS)
def test_non_network_models_are_refused_by_name(name, tmp_path):
    with pytest.raises(OnnxExportError, match="is not a network"):
        export_onnx(MODELS.create(name), tmp_path / "m.onnx")
    assert not (tmp_path / "m.onnx").exists()


def test_cli_exports_a_train_run_directory(tmp_path):
    from assemblykit.cli import app
    from assemblykit.models import save_model

    run = save_model(_fitted("gasf-cnn"), tmp_path / "run")
    result = CliRunner().invoke(app, ["export", str(run), "--onnx", "--json"])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert info["path"] == str(run / ONNX_FILE) and info["opset"] == 18
    model = OnnxModel(run)
    X = _inputs("gasf-cnn", 3, 4)
    np.testing.assert_allclose(
        model.predict_proba(X), _fitted("gasf-cnn").predict_proba(X), atol=PROBA_ATOL
    )
    missing = CliRunner().invoke(app, ["export", str(tmp_path), "--onnx"])
    assert missing.exit_code == 2 and "neither a saved model" in missing.output
    no_format = CliRunner().invoke(app, ["export", str(run)])
    assert no_format.exit_code == 2 and "--onnx" in no_format.output


def _peg_predictor(tmp_path, name: str):
    from assemblykit.control.predictor import INPUT_GROUPS, Predictor

    channels = INPUT_GROUPS["tcp_ft"][:C]
    kind = "regressor" if name == "dnn-regression" else "classifier"
    names = dict(target_names=("dx", "dy"), target_units=("mm", "mm"))
    if kind == "classifier":
        names = dict(class_names=("left", "centre", "right"))
    pred = Predictor(_fitted(name), channels=channels, window=L, kind=kind, **names)
    return pred.save(tmp_path / name)


@pytest.mark.parametrize("name", ["cnn1d", "dnn-regression"])
def test_onnx_predictor_answers_as_the_torch_predictor(name, tmp_path):
    from assemblykit.cli import app
    from assemblykit.control._onnx import load_predictor, onnx_predictor
    from assemblykit.control.predictor import Predictor

    run = _peg_predictor(tmp_path, name)
    assert load_predictor(run).info.get("backend") is None  # auto, nothing exported: torch
    with pytest.raises(FormatError, match="assemblykit export"):
        onnx_predictor(run)
    result = CliRunner().invoke(app, ["export", str(run), "--onnx"])
    assert result.exit_code == 0, result.output
    assert (run / "model" / ONNX_FILE).is_file()
    torch_pred, onnx_pred = Predictor.load(run), onnx_predictor(run)
    assert load_predictor(run).info["backend"] == "onnxruntime"
    assert load_predictor(run, "torch").info.get("backend") is None
    names = ("Mz", *onnx_pred.channels, "Fz")  # the robot's history has more channels
    history = np.random.default_rng(3).standard_normal((len(names), L + 7)).astype(np.float32)
    want, got = torch_pred(history, names), onnx_pred(history, names)
    assert got.kind == want.kind
    if want.kind == "classifier":
        np.testing.assert_allclose(got.proba, want.proba, atol=PROBA_ATOL)
        assert got.label == want.label
    else:
        assert _rel(got.error_mm, want.error_mm) <= REGRESSION_RTOL


def test_stale_export_is_refused_after_retraining(tmp_path):
    from assemblykit.control._onnx import load_predictor, onnx_predictor
    from assemblykit.models._export import export_run_dir

    run = _peg_predictor(tmp_path, "lstm")
    export_run_dir(run)
    retrained = MODELS.create("lstm", **SERIES_TINY["lstm"], random_state=1, device="cpu",
                              max_epochs=1)  # fmt: skip
    rng = np.random.default_rng(5)
    retrained.fit(rng.standard_normal((12, C, L)).astype(np.float32), np.arange(12) % 3)
    from assemblykit.models import save_model

    save_model(retrained, run / "model")
    with pytest.raises(FormatError, match="exported from other weights"):
        onnx_predictor(run)
    assert load_predictor(run).info.get("backend") is None  # auto falls back to torch
