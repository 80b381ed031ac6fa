"""Seed 003's Siamese aligner: SE-D attention in timm's ResNet, shared encoder, learning a
shift, autoencoder pre-training, persistence, causal LSTM steps and input checks."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from torch import nn

from assemblykit.errors import ConfigError, DataError, FormatError
from assemblykit.models import DSNNRegressor
from assemblykit.models._persist import CONFIG_FILE, WEIGHTS_FILE
from assemblykit.models._siamese import (
    CONFIGS,
    DepthwiseSeparable1x1,
    ImageEncoder,
    ImagePreprocess,
    SEDModule,
    load_siamese,
    measure_response_time,
    parameter_counts,
    pretrain_autoencoder,
    save_siamese,
)
from assemblykit.registry import MODELS

torch.set_num_threads(1)

TABLE_1 = ["vgg16-fc", "dsnn-resnet50-fc", "dsnn-resnet50-lstm", "dsnn-resnetsed50-lstm"]
_TINY = dict(config="tiny", random_state=0, device="cpu", batch_size=8)


def shifted_pairs(n: int, *, size: int = 32, max_shift: int = 4, seed: int = 0):
    """Images ``(n, 12, size, size)``: the reference is a centred Gaussian spot, the deviation
    image the same spot shifted by ``(dx, dy)`` pixels (both cameras); targets ``(dx, dy)``."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:size, :size]
    c = size // 2
    shifts = rng.integers(-max_shift, max_shift + 1, (n, 2))
    ref = np.exp(-((xx - c) ** 2 + (yy - c) ** 2) / 18.0)
    X = np.empty((n, 12, size, size), np.uint8)
    for i, (dx, dy) in enumerate(shifts):
        dev = np.exp(-((xx - c - dx) ** 2 + (yy - c - dy) ** 2) / 18.0)
        noise = 0.05 * rng.random((12, size, size))
        X[i, :6] = np.clip(255 * (ref + noise[:6]), 0, 255)
        X[i, 6:] = np.clip(255 * (dev + noise[6:]), 0, 255)
    return X, shifts.astype(np.float32)


@pytest.fixture(scope="module")
def sequences():
    """Six alignment sequences of four steps each, ids interleaved in the arrays."""
    X, y = shifted_pairs(24, seed=3)
    ids = np.tile(np.arange(6), 4)  # sample i belongs to sequence i % 6; steps in array order
    return X, y, ids


@pytest.fixture(scope="module")
def fitted_lstm(sequences):
    X, y, ids = sequences
    est = MODELS.create("dsnn-resnetsed50-lstm", **_TINY, max_epochs=3, pretrain_epochs=1)
    return est.fit(X, y, sequence_ids=ids)


# --------------------------------------------------------------------------- SE-D


def test_sed_layer_keeps_shape_and_gates_channels():
    torch.manual_seed(0)
    se = SEDModule(32).train()
    x = torch.randn(4, 32, 5, 5)
    out = se(x)
    assert out.shape == x.shape
    # a sigmoid gate per (sample, channel): |out| <= |x| and the ratio is constant over H, W
    ratio = out / x
    assert bool((ratio > 0).all() and (ratio < 1).all())
    torch.testing.assert_close(ratio, ratio[..., :1, :1].expand_as(ratio))


def test_sed_fc_layers_are_depthwise_separable_1x1_convs_with_bn_and_relu():
    se = SEDModule(64, rd_ratio=1 / 16)
    assert not any(isinstance(m, nn.Linear) for m in se.modules())
    for fc, (c_in, c_out) in ((se.fc1, (64, 8)), (se.fc2, (8, 64))):
        assert isinstance(fc, DepthwiseSeparable1x1)
        assert fc.depthwise.kernel_size == (1, 1) and fc.depthwise.groups == c_in
        assert fc.depthwise.in_channels == fc.depthwise.out_channels == c_in
        assert fc.pointwise.kernel_size == (1, 1) and fc.pointwise.groups == 1
        assert (fc.pointwise.in_channels, fc.pointwise.out_channels) == (c_in, c_out)
        assert isinstance(fc.bn, nn.BatchNorm2d) and fc.bn.num_features == c_out
    assert isinstance(se.fc1.act, nn.ReLU)
    assert isinstance(se.fc2.act, nn.Identity)  # the sigmoid gate follows the second


def test_resnetsed50_is_timms_resnet50_with_sed_in_every_bottleneck():
    import timm
    from timm.models.resnet import Bottleneck, ResNet

    sed = ImageEncoder("resnetsed50", CONFIGS["paper"], 1024).trunk
    plain = ImageEncoder("resnet50", CONFIGS["paper"], 1024).trunk
    assert isinstance(sed, ResNet)  # timm's class, not a fork
    blocks = [m for m in sed.modules() if isinstance(m, Bottleneck)]
    assert len(blocks) == 16  # ResNet-50: 3 + 4 + 6 + 3
    assert all(isinstance(b.se, SEDModule) for b in blocks)
    assert all(b.se is None for b in plain.modules() if isinstance(b, Bottleneck))
    reference = timm.create_model("resnet50", pretrained=False, num_classes=0)
    n = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
    assert n(plain) == n(reference)
    assert n(sed) > n(plain)


# ------------------------------------------------------------------------ the graph


@pytest.mark.parametrize("name", TABLE_1)
def test_graph_maps_image_stacks_to_offsets(name):
    graph = MODELS.create(name, config="tiny").build_graph()
    x = torch.randint(0, 256, (3, 12, 32, 32), dtype=torch.uint8)
    assert graph(x).shape == (3, 2)
    seq = torch.stack([x, x], dim=1)  # (B, T, 12, H, W)
    assert graph(seq, torch.tensor([2, 1, 2])).shape == (3, 2, 2)


def test_one_shared_encoder_sees_reference_and_deviation_images():
    graph = MODELS.create("dsnn-resnet50-lstm", config="tiny").build_graph().eval()
    assert sum(isinstance(m, ImageEncoder) for m in graph.modules()) == 1
    seen = []
    graph.encoder.register_forward_hook(lambda mod, inp, out: seen.append(inp[0].shape[0]))
    x = torch.randint(0, 256, (5, 12, 32, 32), dtype=torch.uint8)
    with torch.no_grad():
        graph(x)
        x_same = torch.cat([x[:, :6], x[:, :6]], dim=1)  # deviation == reference
        z = graph.features(x_same).reshape(5, 2, 2, -1)  # (n, camera, [dev, ref], K)
    assert seen[0] == 4 * 5  # 2 cameras x (reference, deviation), one call
    torch.testing.assert_close(z[:, :, 0], z[:, :, 1])


def test_a_tiny_siamese_net_learns_the_shift_between_reference_and_deviation():
    X, y = shifted_pairs(64, seed=0)
    X_test, y_test = shifted_pairs(48, seed=1)
    est = MODELS.create(
        "vgg16-fc", **_TINY, n_features=64, max_epochs=15, lr=3e-3, valid_fraction=0.0
    )
    est.fit(X, y)
    mae = np.abs(est.predict(X_test) - y_test).mean(axis=0)
    assert est.predict(X_test).shape == (48, 2)
    assert (mae < 0.3 * y_test.std(axis=0)).all(), (mae, y_test.std(axis=0))


def test_autoencoder_pretraining_reduces_reconstruction_error():
    X, _ = shifted_pairs(16, seed=2)
    images = X.reshape(-1, 3, 32, 32)
    torch.manual_seed(0)
    encoder = ImageEncoder("resnetsed50", CONFIGS["tiny"], 32)
    before = {k: v.clone() for k, v in encoder.state_dict().items()}
    losses = pretrain_autoencoder(
        images, encoder, preprocess=ImagePreprocess(32), decoder_channels=(16, 8, 8, 4, 4),
        epochs=8, batch_size=16, lr=3e-3, random_state=0,
    )  # fmt: skip
    assert len(losses) == 8
    assert losses[-1] < 0.6 * losses[0], losses
    assert any(not torch.equal(before[k], v) for k, v in encoder.state_dict().items())


def test_estimator_runs_pretraining_before_siamese_training(fitted_lstm):
    assert len(fitted_lstm.pretrain_history_) == 1
    assert len(fitted_lstm.history_) == 3
    assert fitted_lstm.config_.name == "tiny"


# -------------------------------------------------------------- sequences and steps


def test_causal_predict_step_equals_the_offline_lstm(sequences, fitted_lstm):
    X, _, ids = sequences
    offline = fitted_lstm.predict(X, sequence_ids=ids)
    assert offline.shape == (len(X), 2)
    for seq in range(6):
        state = None
        for i in np.flatnonzero(ids == seq):
            pred, state = fitted_lstm.predict_step(X[i, :6], X[i, 6:], state)
            np.testing.assert_allclose(pred, offline[i], rtol=1e-5, atol=1e-5)
    # the state matters: later steps differ from the same images seen as a first step
    first_steps = fitted_lstm.predict(X)
    assert not np.allclose(first_steps[6:], offline[6:], atol=1e-6)
    np.testing.assert_allclose(first_steps[:6], offline[:6], rtol=1e-5, atol=1e-6)


def test_predict_step_accepts_a_batch_and_the_fc_head_keeps_no_state():
    X, y = shifted_pairs(8, seed=4)
    est = MODELS.create("dsnn-resnet50-fc", **_TINY, max_epochs=1).fit(X, y)
    pred, state = est.predict_step(X[:3, :6], X[:3, 6:])
    assert pred.shape == (3, 2) and state is None
    np.testing.assert_allclose(pred, est.predict(X[:3]), rtol=1e-5, atol=1e-6)


# ---------------------------------------------------------------------- persistence


def test_save_load_round_trip_predicts_identically(tmp_path, sequences, fitted_lstm):
    X, _, ids = sequences
    save_siamese(fitted_lstm, tmp_path / "m")
    loaded = load_siamese(tmp_path / "m")
    assert isinstance(loaded, DSNNRegressor)
    np.testing.assert_array_equal(loaded.predict(X), fitted_lstm.predict(X))
    np.testing.assert_array_equal(
        loaded.predict(X, sequence_ids=ids), fitted_lstm.predict(X, sequence_ids=ids)
    )
    config = json.loads((tmp_path / "m" / CONFIG_FILE).read_text())
    assert config["name"] == "dsnn-resnetsed50-lstm" and config["kind"] == "torch-siamese"
    assert config["config"]["name"] == "tiny" and config["n_features"] == 32
    assert config["parameter_counts"]["total"] == fitted_lstm.n_parameters()
    assert loaded.pretrain_history_ == fitted_lstm.pretrain_history_


def test_load_refuses_changed_weights(tmp_path, fitted_lstm):
    save_siamese(fitted_lstm, tmp_path)
    with open(tmp_path / WEIGHTS_FILE, "r+b") as fh:
        fh.seek(-4, 2)
        fh.write(b"\0\0\0\0")
    with pytest.raises(FormatError, match="SHA-256"):
        load_siamese(tmp_path)


# ------------------------------------------------------------------- registry, sizes


def test_table_1_models_are_registered_as_image_regressors():
    assert set(TABLE_1) <= set(MODELS.list(kind="regressor", input="images", seed="003"))
    for name in TABLE_1:
        assert MODELS.create(name).registry_name() == name


def test_quick_picks_the_cpu_config_and_caps_the_schedule():
    est = MODELS.create("dsnn-resnetsed50-lstm", quick=True)
    assert est._resolved() == (CONFIGS["cpu"], 128, 96)
    assert est._schedule() == (20, 5, 5)
    assert MODELS.create("dsnn-resnetsed50-lstm")._resolved() == (CONFIGS["paper"], 1024, 224)


def test_parameter_counts_and_response_time(fitted_lstm, sequences):
    graph = MODELS.create("dsnn-resnetsed50-lstm", config="tiny").build_graph()
    counts = parameter_counts(graph)
    assert counts["total"] == counts["encoder"] + counts["head"] == fitted_lstm.n_parameters()
    # LSTM 4K -> K -> K/2 for two cameras (K = 32)
    k = 32
    lstm = 4 * (k * (4 * k + k) + 2 * k) + 4 * (k // 2 * (k + k // 2) + k)
    assert sum(p.numel() for n, p in graph.head.named_parameters() if "lstm" in n) == lstm
    timing = measure_response_time(fitted_lstm, sequences[0], repeats=3, warmup=1)
    assert timing["mean_ms"] > 0 and timing["device"] == "cpu"


# ---------------------------------------------------------------------- bad inputs


def test_bad_image_shapes_give_clear_errors(fitted_lstm):
    est = MODELS.create("dsnn-resnet50-fc", **_TINY, max_epochs=1)
    X, y = shifted_pairs(4)
    with pytest.raises(DataError, match=r"\(n, 6\*m, H, W\)"):
        est.fit(X[:, :11], y)
    with pytest.raises(DataError, match=r"\(n, 6\*m, H, W\)"):
        est.fit(X[:, 0], y)
    with pytest.raises(DataError, match=r"y must have shape \(4, d\)"):
        est.fit(X, y[:3])
    with pytest.raises(DataError, match=r"fitted on \(12, 32, 32\)"):
        fitted_lstm.predict(np.zeros((2, 12, 40, 40), np.uint8))
    with pytest.raises(DataError, match="ref and dev"):
        fitted_lstm.predict_step(X[0, :6], X[0, 6:9])
    with pytest.raises(DataError, match="sequence_ids"):
        fitted_lstm.predict(X, sequence_ids=[0, 1])


def test_bad_settings_are_refused():
    X, y = shifted_pairs(4)
    with pytest.raises(ConfigError, match="encoder"):
        DSNNRegressor(encoder="alexnet").fit(X, y)
    with pytest.raises(ConfigError, match="config"):
        DSNNRegressor(config="huge").fit(X, y)
    with pytest.raises(ConfigError, match="n_features"):
        DSNNRegressor(config="tiny", n_features=6).fit(X, y)


def test_image_input_checks_refuse_empty_and_out_of_range_images():
    from assemblykit.models._siamese import check_images

    ok = np.random.default_rng(0).random((2, 12, 8, 8)).astype(np.float32)
    assert check_images(ok).dtype == np.float32
    with pytest.raises(DataError, match="empty"):
        check_images(ok[:0])
    with pytest.raises(DataError, match="empty"):
        check_images(np.zeros((2, 12, 0, 8), np.uint8))
    with pytest.raises(DataError, match=r"in \[0, 1\].*uint8"):
        check_images(ok * 255.0)  # 0-255 as float: meaningless to the network
    with pytest.raises(DataError, match="dtype bool"):
        check_images(ok > 0.5)
    assert check_images((ok * 255).astype(np.uint8)).dtype == np.uint8
