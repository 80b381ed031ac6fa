"""Networks of the zoo: shapes, learning, repeatability, checkpointing and the L2-SVM loss."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from assemblykit.errors import ConfigError, DataError
from assemblykit.models import SeriesNetClassifier, squared_hinge
from assemblykit.models._torch_base import QUICK_MAX_EPOCHS, SquaredHinge
from assemblykit.registry import MODELS

torch.set_num_threads(1)

# Small widths so that every network trains in well under a second on a busy CPU.
TINY: dict[str, dict] = {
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
}
NETWORKS = sorted(TINY)


def _tiny(name: str, **params) -> SeriesNetClassifier:
    return MODELS.create(name, **{**TINY[name], "random_state": 0, "device": "cpu", **params})


def _sinusoids(n: int = 48, length: int = 32, seed: int = 0):
    """Two classes of noisy sinusoids, 1 vs 3 periods, random phase: a learnable toy problem."""
    rng = np.random.default_rng(seed)
    y = np.arange(n) % 2
    t = np.linspace(0, 1, length)
    phase = rng.uniform(0, 2 * np.pi, (n, 1))
    X = np.sin(2 * np.pi * (1 + 2 * y[:, None]) * t + phase) + 0.1 * rng.standard_normal(
        (n, length)
    )
    return X[:, None, :].astype(np.float32), y


def test_registry_builds_every_network_of_the_zoo():
    for name in NETWORKS:
        est = MODELS.create(name)
        assert isinstance(est, SeriesNetClassifier)
        assert est.registry_name() == name


@pytest.mark.parametrize("name", NETWORKS)
def test_graph_maps_series_to_class_scores(name):
    est = _tiny(name)
    graph = est.build_graph(2, 32, 3)
    scores = graph(torch.randn(5, 2, 32))
    members = est.n_ensemble if name == "inceptiontime" else None
    assert tuple(scores.shape) == ((5, members, 3) if members else (5, 3))


@pytest.mark.parametrize("name", NETWORKS)
def test_training_loss_decreases_on_sinusoids(name):
    X, y = _sinusoids()
    est = _tiny(name, max_epochs=15, lr=1e-2, batch_size=8, valid_fraction=0.0, patience=None)
    est.fit(X, y)
    losses = [row["train_loss"] for row in est.history_]
    assert len(losses) == 15
    assert min(losses[-5:]) < 0.5 * losses[0], losses
    proba = est.predict_proba(X)
    assert proba.shape == (len(X), 2)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0, rtol=1e-6)
    assert set(est.predict(X)) <= {0, 1}


@pytest.mark.parametrize("name", ["rp-cnn", "lstm", "inceptiontime"])
def test_same_random_state_repeats_exactly_on_cpu(name):
    X, y = _sinusoids(n=24)
    a = _tiny(name, max_epochs=3).fit(X, y)
    b = _tiny(name, max_epochs=3).fit(X, y)
    np.testing.assert_array_equal(a.predict_proba(X), b.predict_proba(X))
    assert [r["train_loss"] for r in a.history_] == [r["train_loss"] for r in b.history_]


def test_best_validation_weights_are_restored():
    X, y = _sinusoids(n=40)
    est = _tiny("cnn1d", max_epochs=12, lr=3e-2, monitor="valid_loss", valid_fraction=0.25)
    est.fit(X, y)
    seed = int(np.random.RandomState(0).randint(np.iinfo(np.int32).max))
    _, valid = est._split(y.astype(np.int64), seed)
    best = min(row["valid_loss"] for row in est.history_)
    assert est.loss(X[valid], y[valid]) == pytest.approx(best, rel=1e-5)


def test_history_records_learning_curves():
    X, y = _sinusoids(n=40)
    est = _tiny("gru", max_epochs=3, patience=None).fit(X, y)
    assert [row["epoch"] for row in est.history_] == [1, 2, 3]
    for row in est.history_:
        assert set(row) == {
            "epoch",
            "train_loss",
            "valid_loss",
            "train_acc",
            "valid_acc",
            "lr",
            "dur",
        }
        assert 0 <= row["train_acc"] <= 1 and 0 <= row["valid_acc"] <= 1
        assert row["lr"] == pytest.approx(1e-3)


def test_quick_caps_epochs_but_keeps_the_paper_default():
    est = MODELS.create("rp-cnn", quick=True, patience=None)
    assert est.max_epochs == 420  # seed 000 Table 7
    assert est._effective_schedule() == (QUICK_MAX_EPOCHS, 5)


def test_paper_configurations_are_the_defaults():
    assert MODELS.create("gadf-cnn").get_params()["batch_size"] == 20  # seed 000 Table 4
    assert MODELS.create("mtf-cnn").get_params()["max_epochs"] == 350  # seed 000 Table 5
    sgd = MODELS.create("rp-cnn", head="l2svm", optimizer="sgd")
    assert (sgd.batch_size, sgd.max_epochs) == (20, 600)  # seed 000 Table 7, 2nd tuning
    bilstm = MODELS.create("bilstm-attention").get_params()
    assert (bilstm["hidden_size"], bilstm["batch_size"], bilstm["clip_norm"]) == (128, 16, 1.0)


def test_two_dimensional_input_is_one_channel():
    X, y = _sinusoids(n=24)
    est = _tiny("cnn1d", max_epochs=2).fit(X[:, 0], y)
    np.testing.assert_array_equal(est.predict_proba(X[:, 0]), est.predict_proba(X))
    with pytest.raises(DataError, match="expecting 32 features"):
        est.predict(X[:, :, :16])


def test_bad_parameter_is_named():
    X, y = _sinusoids(n=24)
    with pytest.raises(ConfigError, match="head must be one of 'softmax', 'l2svm'"):
        _tiny("rp-cnn", head="svm").fit(X, y)


def test_squared_hinge_hand_value():
    scores = torch.tensor([[0.5, -2.0, 1.5]])
    # targets +1, -1, -1: max(0, 1 - 0.5)^2 + max(0, 1 - 2)^2 + max(0, 1 + 1.5)^2 = 0.25 + 0 + 6.25
    assert float(squared_hinge(scores, torch.tensor([0]))) == pytest.approx(6.5 / 3)
    assert float(SquaredHinge()(torch.tensor([[0.0, 3.0]]), torch.tensor([1]))) == 0.5
    one_hot = torch.tensor([[1.0, 0.0, 0.0]])  # Keras maps 0/1 targets to -1/+1
    assert float(squared_hinge(scores, one_hot)) == pytest.approx(6.5 / 3)


@pytest.mark.parametrize("head, layer", [("l2svm", "output"), ("softmax", "dense")])
def test_l2_kernel_regulariser_is_part_of_the_loss(head, layer):
    X, y = _sinusoids(n=24)
    est = _tiny("rp-cnn", head=head, max_epochs=1).fit(X, y)
    cnn = est.net_.module_.eval().backbone
    with torch.no_grad():
        scores = est.net_.module_(torch.as_tensor(X))
        data = squared_hinge if head == "l2svm" else torch.nn.functional.cross_entropy
        weight = cnn.output.weight if layer == "output" else cnn.dense[-3].weight
        expected = data(scores, torch.as_tensor(y)) + 0.01 * weight.square().sum()
    assert est.loss(X, y) == pytest.approx(float(expected), rel=1e-5)
    assert float(cnn.penalty().detach()) > 0


def test_image_cnn_contains_its_encoding():
    X, y = _sinusoids(n=24)
    est = _tiny("gasf-cnn", max_epochs=1).fit(X, y)
    graph = est.net_.module_
    assert type(graph.encoder).__name__ == "GramianAngularFieldModule"
    images = graph.encoder(graph.standardize(torch.as_tensor(X)))
    assert tuple(images.shape) == (24, 1, 16, 16)  # PAA to half the length (25 for 50 steps)


@pytest.mark.parametrize("name", ["cnn1d", "lstm", "inceptiontime"])
def test_small_batches_skip_the_dataloader_with_the_same_outputs(name, monkeypatch):
    from assemblykit.models import _torch_base

    X, y = _sinusoids(n=24)
    est = _tiny(name, max_epochs=2, batch_size=8, valid_fraction=0.0, patience=None).fit(X, y)
    fast = est.predict_proba(X[:1])
    calls = []
    orig = type(est.net_).predict_proba
    monkeypatch.setattr(type(est.net_), "predict_proba",
                        lambda self, Z: calls.append(len(Z)) or orig(self, Z))  # fmt: skip
    assert np.array_equal(est.predict_proba(X[:1]), fast) and calls == []  # no DataLoader
    monkeypatch.setattr(_torch_base, "SMALL_BATCH", 0)  # force skorch's path
    slow = est.predict_proba(X[:1])
    assert calls == [1]
    np.testing.assert_allclose(fast, slow, rtol=1e-6, atol=1e-7)
    assert est.net_.module_.training is False


def test_dnn_regressor_small_batch_path_equals_skorch(monkeypatch):
    from assemblykit.models import _torch_base

    rng = np.random.default_rng(0)
    X = rng.standard_normal((30, 3, 10)).astype(np.float32)
    Y = np.stack([X[:, 0].mean(1), X[:, 1].mean(1)], axis=1)
    est = MODELS.create("dnn-regression", max_epochs=3, random_state=0, device="cpu").fit(X, Y)
    fast = est.predict(X[:2])
    monkeypatch.setattr(_torch_base, "SMALL_BATCH", 0)
    np.testing.assert_allclose(fast, est.predict(X[:2]), rtol=1e-6, atol=1e-7)
    assert fast.shape == (2, 2)
