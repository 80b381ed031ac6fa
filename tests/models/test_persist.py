"""Saving and loading models without pickle: safetensors + JSON, skops with an allowlist."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
import skops.io as sio
import torch
from sklearn.base import BaseEstimator, ClassifierMixin

from assemblykit.errors import FormatError
from assemblykit.models import load_model, save_model
from assemblykit.models._persist import CONFIG_FILE, SKOPS_FILE, WEIGHTS_FILE
from assemblykit.registry import MODELS

torch.set_num_threads(1)

_NET = dict(max_epochs=2, random_state=0, device="cpu")
TINY: dict[str, dict] = {
    "rp-cnn": dict(conv_channels=(2, 4), dense_units=(8, 8), head="l2svm", **_NET),
    "gasf-cnn": dict(conv_channels=(2, 4), dense_units=(8, 8), **_NET),
    "gadf-cnn": dict(conv_channels=(2, 4), dense_units=(8, 8), **_NET),
    "mtf-cnn": dict(conv_channels=(2, 4, 4), dense_units=(8, 8), **_NET),
    "lstm": dict(hidden_size=4, dense_units=(4, 4), **_NET),
    "bilstm-attention": dict(hidden_size=4, attention_units=4, dense_units=(4, 4), **_NET),
    "gru": dict(hidden_size=4, dense_units=(4,), **_NET),
    "cnn1d": dict(filters=(4, 4, 4), dense_units=4, **_NET),
    "tcn": dict(channels=(4, 4), **_NET),
    "inceptiontime": dict(n_ensemble=2, depth=3, filters=2, bottleneck=2, **_NET),
    "lstm-fcn": dict(lstm_units=2, filters=(4, 4, 4), **_NET),
    "minirocket": dict(n_kernels=84, random_state=0),
    "random-forest": dict(n_estimators=5, random_state=0),
    "knn-dtw": dict(k=3, window=0.2, n_jobs=1),
}


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((30, 2, 24)).astype(np.float32)
    X[::3] += 1.0
    y = np.array(["left", "centre", "right"] * 10)
    return X, y


@pytest.fixture(scope="module")
def fitted(data):
    X, y = data
    return {name: MODELS.create(name, **params).fit(X, y) for name, params in TINY.items()}


@pytest.mark.parametrize("name", list(TINY))
def test_reloaded_model_predicts_identically(name, fitted, data, tmp_path):
    X, _ = data
    est = fitted[name]
    save_model(est, tmp_path / "m")
    loaded = load_model(tmp_path / "m")
    assert type(loaded) is type(est)
    assert loaded.get_params() == est.get_params()
    np.testing.assert_array_equal(loaded.classes_, est.classes_)
    np.testing.assert_array_equal(loaded.predict_proba(X), est.predict_proba(X))
    np.testing.assert_array_equal(loaded.predict(X), est.predict(X))
    assert not list((tmp_path / "m").glob("*.tmp"))


def test_network_config_holds_name_classes_normalisation_and_checksum(fitted, tmp_path):
    est = fitted["lstm"]
    save_model(est, tmp_path)
    config = json.loads((tmp_path / CONFIG_FILE).read_text())
    assert config["name"] == "lstm" and config["kind"] == "torch"
    assert config["classes"] == ["centre", "left", "right"]
    assert len(config["sha256"]) == 64
    mean = est.net_.module_.standardize.mean.flatten().tolist()
    assert config["normalization"]["mean"] == pytest.approx(mean)
    assert config["history"] == est.history_
    assert not (tmp_path / SKOPS_FILE).exists()


def test_tampered_weights_are_refused(fitted, data, tmp_path):
    save_model(fitted["cnn1d"], tmp_path)
    raw = bytearray((tmp_path / WEIGHTS_FILE).read_bytes())
    raw[-1] ^= 0xFF
    (tmp_path / WEIGHTS_FILE).write_bytes(bytes(raw))
    with pytest.raises(FormatError, match="SHA-256 .* does not match"):
        load_model(tmp_path)


def test_skops_file_with_untrusted_type_is_refused(fitted, tmp_path):
    save_model(fitted["random-forest"], tmp_path)
    config = json.loads((tmp_path / CONFIG_FILE).read_text())
    sio.dump(_Intruder(), tmp_path / SKOPS_FILE)
    config["sha256"] = hashlib.sha256((tmp_path / SKOPS_FILE).read_bytes()).hexdigest()
    (tmp_path / CONFIG_FILE).write_text(json.dumps(config))
    with pytest.raises(FormatError, match="untrusted types .*_Intruder"):
        load_model(tmp_path)


def test_missing_or_foreign_config_is_a_format_error(tmp_path):
    with pytest.raises(FormatError, match="model.json: missing"):
        load_model(tmp_path)
    (tmp_path / CONFIG_FILE).write_text(json.dumps({"format": "other"}))
    with pytest.raises(FormatError, match="field 'format'"):
        load_model(tmp_path)


class _Intruder(ClassifierMixin, BaseEstimator):
    """A type no allowlist names."""
