"""HV-DSSN (seed 002): shapes, gates, modality isolation, causality, learning, persistence,
ONNX parity, parameter counts and the bench path."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from assemblykit.errors import ConfigError, DataError, FormatError
from assemblykit.models._hvdssn import (
    CONFIGS,
    IMAGE_LAYOUT,
    HVDSSNOnnxStep,
    HVDSSNRegressor,
    HVDSSNState,
    export_step_onnx,
    load_hvdssn,
    parameter_counts,
    save_hvdssn,
)
from assemblykit.registry import MODELS

torch.set_num_threads(1)

S = 32  # image side of the tiny tests
COMMON = dict(config="tiny", random_state=0, device="cpu")


def _images(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, 18, S, S), dtype=np.uint8)


@pytest.fixture(scope="module")
def data():
    X = _images(24, 0)
    y = np.random.default_rng(1).standard_normal((24, 6)).astype(np.float32)
    y *= np.array([1, 2, 3, 0.5, 0.5, 0.5], dtype=np.float32)
    groups = np.repeat(np.arange(6), 4)
    return X, y, groups


@pytest.fixture(scope="module")
def fitted(data):
    X, y, groups = data
    est = MODELS.create("hvdssn", max_epochs=2, **COMMON)
    return est.fit(X, y, sequence_ids=groups)


def _fit(name: str, data, **params):
    X, y, groups = data
    return MODELS.create(name, max_epochs=1, **COMMON, **params).fit(X, y, sequence_ids=groups)


def test_shapes_and_registry(fitted, data):
    X, _, groups = data
    assert fitted.predict(X).shape == (24, 6)
    assert fitted.predict(X, sequence_ids=groups).shape == (24, 6)
    assert fitted.gates(X).shape == (24, 2)
    pred, state = fitted.predict_step(X[0])
    assert pred.shape == (6,) and isinstance(state, HVDSSNState)
    assert fitted.predict_step(X[:1], state)[0].shape == (6,)
    assert len(IMAGE_LAYOUT) == 18 and IMAGE_LAYOUT[12] == "ref/tactile/R"
    names = set(MODELS.list(seed="002", input="images", kind="regressor"))
    assert {
        "hvdssn", "hv-vgg16-fc", "hv-dt-vgg16-lstm", "dssn-convnext-lstm",
        "dssn-convnext-bilstm", "dssn-resnet50-bilstm", "dssn-seresnet50-bilstm",
        "hvdssn-vision-only", "hvdssn-tactile-only", "hvdssn-equal", "hvdssn-concat",
    } <= names  # fmt: skip
    for name in names:
        assert MODELS.create(name).registry_name() == name


def test_gates_are_in_unit_interval_and_follow_the_context(fitted, data):
    X, _, groups = data
    free = fitted.gates(X)  # zero context everywhere
    seq = fitted.gates(X, sequence_ids=groups)  # autoregressive context after each start
    assert np.all((free > 0) & (free < 1)) and np.all((seq > 0) & (seq < 1))
    starts = np.r_[True, groups[1:] != groups[:-1]]
    np.testing.assert_allclose(seq[starts], free[starts], atol=1e-6)
    assert np.abs(seq[~starts] - free[~starts]).max() > 1e-5
    # the graph's gates move with the deviation fed in
    module = fitted.net_.module_
    x = torch.as_tensor(X[:4])
    with torch.no_grad():
        _, g0 = module.step(x, torch.zeros(4, 6))
        _, g1 = module.step(x, 3 * module.target_scale.repeat(4, 1))
    assert (g0 - g1).abs().max() > 1e-4


def test_unimodal_fusions_ignore_the_other_modality(data):
    X = data[0]
    changed_touch, changed_vision = X.copy(), X.copy()
    changed_touch[:, 12:] = 255 - changed_touch[:, 12:]
    changed_vision[:, :12] = 255 - changed_vision[:, :12]
    vision = _fit("hvdssn-vision-only", data)
    np.testing.assert_array_equal(vision.predict(changed_touch), vision.predict(X))
    assert vision.net_.module_.tactile is None
    touch = _fit("hvdssn-tactile-only", data)
    np.testing.assert_array_equal(touch.predict(changed_vision), touch.predict(X))
    np.testing.assert_array_equal(touch.gates(X), np.tile([0.0, 1.0], (len(X), 1)))
    both = _fit("hvdssn", data)  # the positive control: gated fusion reads both
    assert np.abs(both.predict(changed_touch) - both.predict(X)).max() > 1e-6
    assert np.abs(both.predict(changed_vision) - both.predict(X)).max() > 1e-6


@pytest.mark.parametrize("name", ["hvdssn", "dssn-convnext-lstm", "hv-vgg16-fc"])
def test_predict_step_is_the_causal_chain(name, data, fitted):
    X, _, groups = data
    est = fitted if name == "hvdssn" else _fit(name, data)
    # one step from no state == predict on sequences of one
    single = est.predict(X[:5])
    for i in range(5):
        np.testing.assert_allclose(est.predict_step(X[i])[0], single[i], rtol=1e-5, atol=1e-5)
    # chained steps == predict(causal=True); each context is the previous prediction
    causal = est.predict(X, sequence_ids=groups, causal=True)
    for g in np.unique(groups):
        state = None
        for i in np.flatnonzero(groups == g):
            pred, state = est.predict_step(X[i], state)
            np.testing.assert_allclose(pred, causal[i], rtol=1e-5, atol=1e-5)
            np.testing.assert_array_equal(state.prediction, pred)
    # a raw previous deviation as the state is the same context as the carried state
    pred1, state = est.predict_step(X[0])
    np.testing.assert_allclose(
        est.predict_step(X[1], state)[0], est.predict_step(X[1], pred1)[0], rtol=1e-5, atol=1e-6
    )


def test_training_contexts_are_the_models_own_previous_predictions(fitted, data):
    """The training pass gates each step with the model's own previous length-1
    prediction (zeros at the start), whatever ``context`` holds: the training graph is the
    one predict(sequence_ids=...) and the run-time steps evaluate (no teacher forcing)."""
    X, _, groups = data
    module = fitted.net_.module_
    assert module.own_context
    seq = np.flatnonzero(groups == 0)  # one sequence of 4 steps
    images = torch.as_tensor(X[seq][None])
    lengths = torch.tensor([len(seq)])
    ctx_a = torch.zeros(1, len(seq), 6)
    ctx_b = torch.randn(1, len(seq), 6) * 5
    with torch.no_grad():
        out_a, out_b = module(images, lengths, ctx_a), module(images, lengths, ctx_b)
        np.testing.assert_array_equal(out_a.numpy(), out_b.numpy())  # context ignored
        causal = fitted.predict(X[seq], sequence_ids=groups[seq], causal=True)
        offline = fitted.predict(X[seq], sequence_ids=groups[seq])
        np.testing.assert_allclose(out_a[0, :, 1].numpy(), causal, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(out_a[0, :, 0].numpy(), offline, rtol=1e-5, atol=1e-5)
        module.own_context = False  # teacher forcing: the given context is used
        try:
            assert not np.allclose(module(images, lengths, ctx_b).numpy(), out_a.numpy())
        finally:
            module.own_context = True
    with pytest.raises(ConfigError, match="train_context"):
        _fit("hvdssn", data, train_context="truth")


def test_offline_bilstm_uses_the_whole_sequence(fitted, data):
    X, _, groups = data
    offline = fitted.predict(X, sequence_ids=groups)
    changed = X.copy()
    changed[3] = 255 - changed[3]  # last step of the first sequence
    moved = fitted.predict(changed, sequence_ids=groups)
    assert np.abs(moved[0] - offline[0]).max() > 1e-6  # backward direction sees step 3
    np.testing.assert_allclose(moved[4:], offline[4:], atol=1e-6)  # other sequences untouched
    causal = fitted.predict(changed, sequence_ids=groups, causal=True)
    np.testing.assert_allclose(causal[:3], fitted.predict(X, sequence_ids=groups, causal=True)[:3])


def test_softmax_output_spans_at_most_five_dimensions(fitted):
    pred = fitted.predict(_images(40, 5))
    sv = np.linalg.svd(pred - pred.mean(axis=0), compute_uv=False)
    assert sv[-1] < 1e-4 * sv[0]  # the affine image of the 5-simplex (module docstring)


def _synthetic(n: int, seed: int):
    """A bright square at column a in the cur camera images and at row b in the cur tactile
    image (the reference channels are fixed) -> six targets, functions of (a, b)."""
    rng = np.random.default_rng(seed)
    a, b = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    X = rng.integers(30, 60, (n, 18, S, S)).astype(np.uint8)
    X[:, 0:6, 11:21, 11:21] = 220
    X[:, 12:15, 11:21, 11:21] = 220
    for i in range(n):
        col, row = int(round(a[i] * (S - 10))), int(round(b[i] * (S - 10)))
        X[i, 6:12, 11:21, col : col + 10] = 220
        X[i, 15:18, row : row + 10, 11:21] = 220
    y = np.stack([2 * a, -b, a + b, a - b, 0.5 * a, b], axis=1).astype(np.float32)
    return X, y


def test_a_tiny_model_learns_an_image_function():
    # The FC head without the softmax: with the softmax as written (§3.3) the tiny model's
    # logits saturate and it learns far slower (seen: 0.78 of the mean predictor's RMSE
    # after 30 epochs, against 0.13 here); the module docstring says why.
    X, y = _synthetic(64, 0)
    Xt, yt = _synthetic(32, 1)
    est = HVDSSNRegressor(
        head="fc", softmax_output=False, max_epochs=20, lr=3e-3, batch_size=8,
        valid_fraction=0.0, **COMMON,
    )  # fmt: skip
    est.fit(X, y)
    rmse = np.sqrt(((est.predict(Xt) - yt) ** 2).mean())
    baseline = np.sqrt(((y.mean(axis=0) - yt) ** 2).mean())
    assert rmse < 0.4 * baseline, (rmse, baseline)


@pytest.mark.parametrize("head", ["bilstm", "fc"])
def test_untrained_graph_predicts_about_the_target_mean(head):
    # The output projection's bias is centred (module docstring, "Initialisation of the
    # output projection"): with PyTorch's default bias the untrained output sat a constant
    # ~0.3 standardised units off the target mean, and on caec data the first Adam steps
    # spent on that offset left the ConvNeXt model with a constant output for good.
    torch.manual_seed(0)
    graph = HVDSSNRegressor(config="tiny", head=head).build_graph()
    graph.target_mean.copy_(torch.tensor([1.0, -2.0, 0.5, 0.0, 3.0, -1.0]))
    graph.target_scale.copy_(torch.tensor([2.0, 1.0, 0.5, 1.0, 1.0, 4.0]))
    images = torch.as_tensor(_images(6, 11)).reshape(2, 3, 18, S, S)
    with torch.no_grad():
        out = graph(images, torch.tensor([3, 2]), torch.zeros(2, 3, 6))  # (2, 3, 2, 6)
    offset = (out - graph.target_mean) / graph.target_scale
    assert offset.abs().max() < 0.02, offset.abs().max()
    assert offset.std(dim=(0, 1)).max() > 0  # still input dependent (random weights)


def test_save_load_round_trip_is_exact(fitted, data, tmp_path):
    X, _, groups = data
    save_hvdssn(fitted, tmp_path / "m")
    doc = json.loads((tmp_path / "m" / "model.json").read_text())
    assert doc["kind"] == "torch-hvdssn" and doc["name"] == "hvdssn"
    assert doc["parameter_counts"]["total"] == fitted.n_parameters()
    loaded = load_hvdssn(tmp_path / "m")
    np.testing.assert_array_equal(
        loaded.predict(X, sequence_ids=groups), fitted.predict(X, sequence_ids=groups)
    )
    np.testing.assert_array_equal(loaded.predict_step(X[0])[0], fitted.predict_step(X[0])[0])
    weights = tmp_path / "m" / "weights.safetensors"
    weights.write_bytes(weights.read_bytes()[:-8] + b"\0" * 8)
    with pytest.raises(FormatError, match="SHA-256"):
        load_hvdssn(tmp_path / "m")


def test_a_refit_with_the_same_seed_saves_the_same_bytes(fitted, data, tmp_path):
    """`faults`/`assemble` journals key on the model directory's content digest, so a run
    resumes after a retrain only if the same seed gives the same weights: it does (CPU, one
    thread), and another seed does not."""
    from assemblykit._resume import content_digest

    X, y, groups = data
    again = MODELS.create("hvdssn", max_epochs=2, **COMMON).fit(X, y, sequence_ids=groups)
    other = MODELS.create("hvdssn", max_epochs=2, **{**COMMON, "random_state": 1})
    other.fit(X, y, sequence_ids=groups)
    for name, est in (("a", fitted), ("b", again), ("c", other)):
        save_hvdssn(est, tmp_path / name)
    weights = [(tmp_path / n / "weights.safetensors").read_bytes() for n in "abc"]
    assert weights[0] == weights[1] and weights[0] != weights[2]
    digests = [content_digest(tmp_path / n) for n in "abc"]
    assert digests[0] == digests[1] != digests[2]


def test_onnx_step_graph_matches_torch(fitted, data, tmp_path):
    X, _, groups = data
    path = export_step_onnx(fitted, tmp_path / "model.onnx", example=X[:3])
    model = HVDSSNOnnxStep(path)
    assert model.info["parity"]["prediction_max_rel_error"] <= 1e-4
    ctx = np.random.default_rng(3).standard_normal((5, 6)).astype(np.float32)
    pred, gates = model.step(X[5:10], ctx)
    with torch.no_grad():
        want_p, want_g = fitted.net_.module_.step(torch.as_tensor(X[5:10]), torch.as_tensor(ctx))
    tol = 1e-4 * max(1.0, float(want_p.abs().max()))
    np.testing.assert_allclose(pred, want_p.numpy(), atol=tol)
    np.testing.assert_allclose(gates, want_g.numpy(), atol=1e-4)
    state_t = state_o = None
    for i in range(4):  # the carried context agrees too
        p_t, state_t = fitted.predict_step(X[i], state_t)
        p_o, state_o = model.predict_step(X[i], state_o)
        np.testing.assert_allclose(p_o, p_t, atol=tol)


def test_paper_config_parameter_counts_are_the_timm_trunks():
    import timm

    def count(name):
        return sum(p.numel() for p in timm.create_model(name, num_classes=0).parameters())

    with torch.device("meta"):  # shapes only: no memory, no initialisation
        graph = HVDSSNRegressor(config="paper").build_graph()
        convnext, seresnet = count("convnext_base"), count("seresnet50")
    counts = parameter_counts(graph)
    trunk_v = sum(p.numel() for p in graph.visual.trunk.parameters())
    trunk_h = sum(p.numel() for p in graph.tactile.trunk.parameters())
    assert trunk_v == convnext and 86e6 < convnext < 89e6  # ConvNeXt-B ~88 M with its classifier
    assert trunk_h == seresnet and 25e6 < seresnet < 29e6  # SE-ResNet-50 ~28 M with its fc
    # + projections 2 x 2048 x 1024, gates 2 x 2054 x 1024, BiLSTM 2048-1024-512, FC head
    assert counts["total"] == 158_228_096
    assert CONFIGS["paper"].n_features == 1024 and CONFIGS["paper"].image_size == 256


def test_validation_errors(data):
    X, y, _ = data
    with pytest.raises(DataError, match="18"):
        HVDSSNRegressor(**COMMON).fit(X[:, :12], y)
    with pytest.raises(ConfigError, match="fusion"):
        HVDSSNRegressor(fusion="sum", **COMMON).fit(X, y)
    with pytest.raises(ConfigError, match="config"):
        HVDSSNRegressor(config="huge", random_state=0).fit(X, y)


def test_bench_runs_on_an_18_channel_dataset(tmp_path):
    from typer.testing import CliRunner

    from assemblykit.cli import app
    from assemblykit.data import Dataset

    n = 24
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (n, 18, S, S), dtype=np.uint8)
    targets = np.stack([np.linspace(-1, 1, n)] * 6, axis=1).astype(np.float32)
    ds = Dataset(
        X=rng.standard_normal((n, 4, 8)).astype(np.float32),
        targets=targets,
        target_names=("dx", "dy", "dz", "rx", "ry", "rz"),
        target_units=("mm", "mm", "mm", "deg", "deg", "deg"),
        images=images,
        groups=np.repeat(np.arange(6), 4),
        meta={"image_layout": list(IMAGE_LAYOUT)},
    )
    ds.save(tmp_path / "d.h5")
    result = CliRunner().invoke(
        app,
        [
            "bench", "--dataset", str(tmp_path / "d.h5"), "--model",
            "hvdssn:config=tiny,max_epochs=1", "--sequences", "--split", "group", "--seeds", "1",
            "--device", "cpu", "--out", str(tmp_path / "runs"), "--json",
        ],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output[result.output.index("{") :])
    (model,) = doc["models"]
    assert model["sequences"] is True
    assert "mae_dx" in json.dumps(doc)


def test_trunk_weights_come_from_a_local_safetensors_file(data, tmp_path):
    from safetensors.torch import save_file

    from assemblykit.models._hvdssn import ENCODERS

    X, y, _ = data
    torch.manual_seed(7)
    trunk = ENCODERS["convnext"](CONFIGS["tiny"])
    state = {k: v.contiguous() for k, v in trunk.state_dict().items()}
    save_file({**state, "head.fc.weight": torch.zeros(3, 16)}, str(tmp_path / "v.safetensors"))
    est = HVDSSNRegressor(
        visual_weights=str(tmp_path / "v.safetensors"), lr=1e-12, max_epochs=1, **COMMON
    ).fit(X, y)
    for key, value in est.net_.module_.visual.trunk.state_dict().items():
        if value.is_floating_point() and "running" not in key:
            np.testing.assert_allclose(value.numpy(), state[key].numpy(), atol=1e-6)
    save_file({"stem.0.weight": torch.zeros(1)}, str(tmp_path / "bad.safetensors"))
    with pytest.raises(ConfigError, match="visual_weights"):
        HVDSSNRegressor(visual_weights=str(tmp_path / "bad.safetensors"), **COMMON).fit(X, y)


def _grid_config(grid: int, **kw):
    import dataclasses

    return dataclasses.replace(CONFIGS["tiny"], pool_grid=grid, **kw)


def _tiny_graph(grid: int, size: int = 64, **kw):
    from assemblykit.models._hvdssn import HVDSSNGraph

    torch.manual_seed(0)
    return HVDSSNGraph(
        "convnext", "seresnet50", "bilstm", "gated", _grid_config(grid, **kw),
        n_features=16, image_size=size,
    )  # fmt: skip


def test_pool_grid_keeps_where_the_features_are():
    # tiny ConvNeXt at 64 px: a 2 x 2 last feature map (stride 32)
    gap, grid = _tiny_graph(1), _tiny_graph(2)
    assert gap.visual.grid == 1 and grid.visual.grid == 2
    width = CONFIGS["tiny"].convnext_dims[-1]
    assert gap.visual.project.in_features == 2 * width  # two camera views
    assert grid.visual.project.in_features == 2 * width * 4
    # the grid is capped at the map's side: the SE-ResNet tactile map at 32 px is 1 x 1
    assert grid.tactile.grid == 1
    pixels = np.random.default_rng(5).integers(0, 256, (3, 3, 64, 64), dtype=np.uint8)
    x = grid.camera_preprocess(torch.as_tensor(pixels))
    with torch.no_grad():
        fmap = grid.visual._feature_map(x)
        assert tuple(fmap.shape[-2:]) == (2, 2)
        mirrored = fmap.flip(-1)  # the same features, left and right swapped
        # global pooling cannot tell the two apart; the grid can
        gap.visual.grid = 1
        np.testing.assert_allclose(
            gap.visual.pool(fmap).numpy(), gap.visual.pool(mirrored).numpy(), atol=1e-5
        )
        assert (grid.visual.pool(fmap) - grid.visual.pool(mirrored)).abs().max() > 1e-2
        # the grid's cells are the pooled quadrants, normalised like the trunk's head
        quadrant = grid.visual.trunk.head.norm(fmap[:, :, :1, 1:])  # top right
        cells = grid.visual.pool(fmap).reshape(3, 2, 2, width)
        np.testing.assert_allclose(cells[:, 0, 1].numpy(), quadrant[:, :, 0, 0].numpy(), atol=1e-5)
        # at 128 px (4 x 4 map) each cell averages a 2 x 2 window
        big = _tiny_graph(2, size=128)
        assert big.visual.grid == 2 and big.visual.window == (2, 2)
        pixels = np.random.default_rng(6).integers(0, 256, (2, 3, 128, 128), dtype=np.uint8)
        fmap = big.visual._feature_map(big.camera_preprocess(torch.as_tensor(pixels)))
        assert tuple(fmap.shape[-2:]) == (4, 4)
        window = fmap[:, :, 2:, :2].mean(dim=(-2, -1), keepdim=True)  # bottom left
        cells = big.visual.pool(fmap).reshape(2, 2, 2, width)
        np.testing.assert_allclose(
            cells[:, 1, 0].numpy(), big.visual.trunk.head.norm(window)[:, :, 0, 0].numpy(),
            atol=1e-5,
        )  # fmt: skip
        # grid 1 is exactly the trunk's own global pooling (the paper's GAP + head norm)
        np.testing.assert_allclose(
            gap.visual.pool(gap.visual._feature_map(x)).numpy(),
            gap.visual.trunk(x).numpy(), atol=1e-5,
        )  # fmt: skip


def test_saved_model_loads_with_the_config_it_was_trained_with(data, tmp_path, monkeypatch):
    import dataclasses

    from assemblykit.models import _hvdssn

    X, y, groups = data
    X64 = np.tile(X, (1, 1, 2, 2))
    monkeypatch.setitem(_hvdssn.CONFIGS, "tiny", _grid_config(2))
    est = HVDSSNRegressor(max_epochs=1, image_size=64, **COMMON).fit(X64, y, sequence_ids=groups)
    assert est.net_.module_.visual.grid == 2
    save_hvdssn(est, tmp_path / "m")
    doc = json.loads((tmp_path / "m" / "model.json").read_text())
    assert doc["config"]["pool_grid"] == 2
    # the named config's default changes afterwards: the saved sizes still rebuild the graph
    monkeypatch.setitem(_hvdssn.CONFIGS, "tiny", _grid_config(1))
    loaded = load_hvdssn(tmp_path / "m")
    assert loaded.net_.module_.visual.grid == 2 and loaded.config_.pool_grid == 2
    np.testing.assert_array_equal(loaded.predict(X64), est.predict(X64))
    onnx = HVDSSNOnnxStep(export_step_onnx(est, tmp_path / "grid.onnx", example=X64[:2]))
    assert onnx.info["parity"]["prediction_max_rel_error"] <= 1e-4
    # a model.json written before the field existed loads with the old (GAP) behaviour
    gap = HVDSSNRegressor(max_epochs=1, image_size=64, **COMMON).fit(X64, y)
    save_hvdssn(gap, tmp_path / "old")
    old = json.loads((tmp_path / "old" / "model.json").read_text())
    for key in ("pool_grid", "convnext_output_stride", "step_input"):
        del old["config"][key]
    (tmp_path / "old" / "model.json").write_text(json.dumps(old))
    monkeypatch.setitem(_hvdssn.CONFIGS, "tiny", _grid_config(2))
    back = load_hvdssn(tmp_path / "old")
    assert back.net_.module_.visual.grid == 1
    np.testing.assert_array_equal(back.predict(X64), gap.predict(X64))
    bad = dict(old, config={**old["config"], "no_such_field": 1})
    (tmp_path / "old" / "model.json").write_text(json.dumps(bad))
    with pytest.raises(FormatError, match="config"):
        load_hvdssn(tmp_path / "old")
    assert dataclasses.asdict(CONFIGS["paper"])["pool_grid"] == 1


def test_difference_step_input_is_cur_minus_ref_then_ref(data, tmp_path, monkeypatch):
    from assemblykit.models import _hvdssn

    concat, diff = _tiny_graph(1), _tiny_graph(1, step_input="difference")
    diff.load_state_dict(concat.state_dict())  # the same weights: only the step input differs
    X, y, groups = data
    ref, cur = concat.encode(torch.as_tensor(X[:4]))
    ctx = torch.zeros(4, 6)
    with torch.no_grad():
        a, ga = concat.pair(ref, cur, ctx)
        b, gb = diff.pair(ref, cur, ctx)
    k = concat.n_features
    np.testing.assert_allclose(b[:, :k].numpy(), (a[:, :k] - a[:, k:]).numpy(), atol=1e-6)
    np.testing.assert_array_equal(b[:, k:].numpy(), a[:, k:].numpy())
    np.testing.assert_array_equal(ga.numpy(), gb.numpy())  # the gates see the same context
    with pytest.raises(ConfigError, match="step_input"):
        _grid_config(1, step_input="sum")
    # saved and loaded with it (model.json records it)
    monkeypatch.setitem(_hvdssn.CONFIGS, "tiny", _grid_config(1, step_input="difference"))
    est = HVDSSNRegressor(max_epochs=1, **COMMON).fit(X, y, sequence_ids=groups)
    save_hvdssn(est, tmp_path / "d")
    monkeypatch.setitem(_hvdssn.CONFIGS, "tiny", _grid_config(1))
    back = load_hvdssn(tmp_path / "d")
    assert back.net_.module_.difference and back.config_.step_input == "difference"
    np.testing.assert_array_equal(back.predict(X, sequence_ids=groups), est.predict(X, sequence_ids=groups))


def test_recurrent_head_starts_from_the_fc_warm_up(data, monkeypatch):
    # the encoders and the fusion first train through a per-step FC head; the (Bi)LSTM head
    # then starts from exactly those weights (module docstring, "Warm-up")
    X, y, groups = data
    calls = []
    train = HVDSSNRegressor._train

    def spy(self, module, epochs, *args):
        start = {k: v.clone() for k, v in module.state_dict().items()}
        net = train(self, module, epochs, *args)
        calls.append((type(module.head).__name__, epochs, start, net.module_.state_dict()))
        return net

    monkeypatch.setattr(HVDSSNRegressor, "_train", spy)
    est = HVDSSNRegressor(max_epochs=3, warmup_epochs=2, **COMMON).fit(X, y, sequence_ids=groups)
    assert [(c[0], c[1]) for c in calls] == [("FCHead", 2), ("RecurrentHead", 1)]
    (_, _, _, warm_end), (_, _, bilstm_start, _) = calls
    shared = [k for k in bilstm_start if not k.startswith("head.")]
    assert shared and all(torch.equal(bilstm_start[k], warm_end[k]) for k in shared)
    assert [(r["epoch"], r["head"]) for r in est.history_] == [(1, "fc"), (2, "fc"), (3, "bilstm")]
    assert type(est.net_.module_.head).__name__ == "RecurrentHead"

    calls.clear()  # "auto": half the epochs; the FC head has none; one epoch has none
    HVDSSNRegressor(max_epochs=4, **COMMON).fit(X, y, sequence_ids=groups)
    assert [(c[0], c[1]) for c in calls] == [("FCHead", 2), ("RecurrentHead", 2)]
    calls.clear()
    HVDSSNRegressor(head="fc", max_epochs=2, warmup_epochs=1, **COMMON).fit(X, y)
    assert [(c[0], c[1]) for c in calls] == [("FCHead", 2)]
    calls.clear()
    HVDSSNRegressor(max_epochs=1, **COMMON).fit(X, y)
    assert [(c[0], c[1]) for c in calls] == [("RecurrentHead", 1)]

    def stopped_early(self, module, epochs, *args):
        net = train(self, module, epochs, *args)
        if type(module.head).__name__ == "FCHead":
            del net.history[1:]  # as if early stopping had ended the warm-up after one epoch
        return net

    monkeypatch.setattr(HVDSSNRegressor, "_train", stopped_early)
    est = HVDSSNRegressor(max_epochs=4, warmup_epochs=3, **COMMON).fit(X, y, sequence_ids=groups)
    assert [(r["epoch"], r["head"]) for r in est.history_] == [(1, "fc"), (2, "bilstm")]

    with pytest.raises(ConfigError, match="warmup_epochs=3 leaves no epoch"):
        HVDSSNRegressor(max_epochs=3, warmup_epochs=3, **COMMON).fit(X, y)
    # quick caps max_epochs at 20: a warm-up the cap leaves no room for is scaled with it
    quick = HVDSSNRegressor(max_epochs=40, warmup_epochs=30, quick=True)
    assert quick._warmup(20) == 15 and quick.set_params(warmup_epochs=5)._warmup(20) == 5
    with pytest.raises(ConfigError, match="warmup_epochs=40 leaves no epoch"):
        quick.set_params(warmup_epochs=40)._warmup(20)
    with pytest.raises(ConfigError, match="warmup_epochs"):
        HVDSSNRegressor(warmup_epochs=-1, **COMMON).fit(X, y)


def test_a_tiny_bilstm_model_learns_an_image_function_after_the_warm_up():
    # the same synthetic task as the FC test above, as sequences of 4 steps through the
    # BiLSTM head, with the default warm-up (half the epochs through the FC head)
    X, y = _synthetic(64, 0)
    Xt, yt = _synthetic(32, 1)
    groups = np.repeat(np.arange(16), 4)
    est = HVDSSNRegressor(
        softmax_output=False, max_epochs=40, lr=3e-3, batch_size=8, valid_fraction=0.0,
        **COMMON,
    )  # fmt: skip
    est.fit(X, y, sequence_ids=groups)
    assert [r["head"] for r in est.history_] == ["fc"] * 20 + ["bilstm"] * 20
    pred = est.predict(Xt, sequence_ids=np.repeat(np.arange(8), 4))
    rmse = np.sqrt(((pred - yt) ** 2).mean())
    baseline = np.sqrt(((y.mean(axis=0) - yt) ** 2).mean())
    assert rmse < 0.3 * baseline, (rmse, baseline)  # seen: 0.21
