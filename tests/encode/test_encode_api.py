"""Encodings as scikit-learn transformers and torch modules: API, dtypes, devices, errors.

Numerics against pyts are in test_encode_oracle.py; these tests need no oracle.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.pipeline import make_pipeline

from assemblykit.encode import (
    GramianAngularField,
    GramianAngularFieldModule,
    MarkovTransitionField,
    MarkovTransitionFieldModule,
    PAAModule,
    PiecewiseAggregateApproximation,
    RecurrencePlot,
    RecurrencePlotModule,
)
from assemblykit.registry import ENCODINGS

TRANSFORMERS = {
    "paa": lambda: PiecewiseAggregateApproximation(window_size=None, output_size=10),
    "rp": lambda: RecurrencePlot(dimension=2, time_delay=2, threshold="distance", percentage=25),
    "gasf": lambda: GramianAngularField(image_size=12, sample_range=(0, 1)),
    "gadf": lambda: GramianAngularField(image_size=0.4, method="difference", overlapping=True),
    "mtf": lambda: MarkovTransitionField(image_size=9, n_bins=5, strategy="uniform"),
}


@pytest.fixture
def series() -> np.ndarray:
    return np.cumsum(np.random.default_rng(0).normal(size=(6, 2, 30)), axis=-1)


def test_registry_files_every_encoding_with_its_kind():
    assert ENCODINGS.list(kind="image") == ["gadf", "gasf", "mtf", "rp"]
    assert ENCODINGS.list(kind="series") == ["paa"]
    assert isinstance(ENCODINGS.create("gasf"), GramianAngularField)
    assert ENCODINGS.create("gasf", image_size=8).get_params()["method"] == "summation"
    assert ENCODINGS.create("gadf").get_params()["method"] == "difference"
    assert isinstance(ENCODINGS.create("rp", threshold="point"), RecurrencePlot)
    assert isinstance(ENCODINGS.create("mtf", n_bins=4), MarkovTransitionField)
    assert isinstance(ENCODINGS.create("paa", window_size=3), PiecewiseAggregateApproximation)


@pytest.mark.parametrize("name", sorted(TRANSFORMERS))
def test_transformer_follows_sklearn_conventions(name, series):
    est = TRANSFORMERS[name]()
    params = est.get_params()
    assert clone(est).get_params() == params
    with pytest.raises(NotFittedError):
        est.transform(series)
    assert est.fit(series) is est
    assert (est.n_channels_in_, est.n_timestamps_in_) == (2, 30)
    out = est.transform(series)
    assert out.dtype == np.float32
    side = est.output_size_
    assert out.shape == ((6, 2, side) if name == "paa" else (6, 2, side, side))
    # the module from to_module computes the same thing, in the input's dtype
    module = est.to_module()
    ours = module(torch.from_numpy(series))
    assert ours.dtype == torch.float64
    np.testing.assert_array_equal(out, ours.numpy().astype(np.float32))
    # a seed-000 style pipeline
    np.testing.assert_array_equal(make_pipeline(clone(est)).fit_transform(series), out)


@pytest.mark.parametrize("name", sorted(TRANSFORMERS))
def test_init_only_stores_and_keyword_only(name):
    cls = type(TRANSFORMERS[name]())
    with pytest.raises(TypeError):
        cls(3)
    first = next(iter(cls().get_params()))
    est = cls(**{first: "not-a-valid-value"})  # no validation in __init__
    assert est.get_params()[first] == "not-a-valid-value"
    with pytest.raises(ValueError, match=first):
        est.fit(np.zeros((2, 20)))


@pytest.mark.parametrize("name", sorted(TRANSFORMERS))
def test_univariate_input_is_one_channel(name, series):
    est = TRANSFORMERS[name]()
    uni = est.fit_transform(series[:, 0])
    multi = clone(est).fit_transform(series)
    assert uni.shape[1] == 1
    np.testing.assert_array_equal(uni[:, 0], multi[:, 0])


@pytest.mark.parametrize("name", sorted(TRANSFORMERS))
def test_float32_input_is_computed_in_float32(name, series):
    module = TRANSFORMERS[name]().to_module()
    x64 = torch.from_numpy(series)
    out32 = module(x64.float())
    out64 = module(x64)
    assert out32.dtype == torch.float32 and out64.dtype == torch.float64
    scale = float(out64.abs().max())
    torch.testing.assert_close(out32.double(), out64, rtol=0, atol=1e-4 * scale)


@pytest.mark.parametrize("name", sorted(TRANSFORMERS))
def test_batch_result_equals_row_by_row(name, series):
    module = TRANSFORMERS[name]().to_module()
    x = torch.from_numpy(series)
    batch = module(x)
    rows = torch.cat([module(x[i : i + 1]) for i in range(len(x))])
    torch.testing.assert_close(batch, rows, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", sorted(TRANSFORMERS))
def test_module_follows_its_input_device(name, series):
    module = TRANSFORMERS[name]().to_module()
    x = torch.from_numpy(series)
    expected = module(x)
    assert module.to("cpu")(x).device.type == "cpu"
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    out = module.to("cuda")(x.to("cuda"))
    assert out.device.type == "cuda"
    torch.testing.assert_close(out.cpu(), expected, rtol=0, atol=1e-10)


def test_gramian_fields_are_bounded_and_antisymmetric(series):
    x = torch.from_numpy(series)
    gasf = GramianAngularFieldModule(method="summation")(x)
    gadf = GramianAngularFieldModule(method="difference")(x)
    assert float(gasf.abs().max()) <= 1 + 1e-12
    torch.testing.assert_close(gadf, -gadf.transpose(-1, -2))
    torch.testing.assert_close(gasf, gasf.transpose(-1, -2))
    # GASF diagonal is cos(2 phi) = 2 x^2 - 1 of the scaled series
    scaled = (x - x.amin(-1, keepdim=True)) / (x.amax(-1, keepdim=True) - x.amin(-1, keepdim=True))
    torch.testing.assert_close(
        torch.diagonal(gasf, dim1=-2, dim2=-1), 2 * (2 * scaled - 1) ** 2 - 1
    )


def test_markov_rows_are_transition_probabilities():
    x = torch.from_numpy(np.random.default_rng(2).normal(size=(4, 40)))
    module = MarkovTransitionFieldModule(n_bins=4)
    field = module(x)[:, 0]
    # With image_size = L the field holds W[s_i, s_j]; a state's row of W sums to 1 when the
    # state is left at least once (occurs before the last point), else to 0.
    assert float(field.min()) >= 0 and float(field.max()) <= 1
    from assemblykit.encode._markov import bin_edges, digitize

    states = digitize(x, *bin_edges(x, 4, "quantile"))
    for r in range(4):
        firsts = [int(torch.nonzero(states[r] == q)[0]) for q in range(4)]
        rowsums = field[r][firsts][:, firsts].sum(dim=1)
        left = torch.tensor([bool((states[r, :-1] == q).any()) for q in range(4)])
        torch.testing.assert_close(rowsums, left.to(torch.float64))


def test_recurrence_plot_point_threshold_keeps_percentage_of_points():
    x = torch.from_numpy(np.random.default_rng(4).normal(size=(3, 60)))
    rp = RecurrencePlotModule(dimension=3, time_delay=2, threshold="point", percentage=30)(x)
    assert rp.shape == (3, 1, 56, 56)
    np.testing.assert_allclose(rp.mean(dim=(1, 2, 3)).numpy(), 0.3, atol=0.02)


def test_paa_window_one_is_identity_and_means_are_exact():
    x = torch.arange(12.0, dtype=torch.float64).reshape(1, 12)
    assert torch.equal(PAAModule(window_size=1)(x)[:, 0], x)
    torch.testing.assert_close(
        PAAModule(window_size=4)(x)[0, 0], torch.tensor([1.5, 5.5, 9.5], dtype=torch.float64)
    )
    # 12 points in 5 overlapping windows of 3
    assert PAAModule(window_size=None, output_size=5)(x).shape == (1, 1, 5)


# ------------------------------------------------------------------------------ errors

BAD_PARAMS = [
    (PiecewiseAggregateApproximation, dict(window_size=0), "window_size"),
    (PiecewiseAggregateApproximation, dict(window_size=1.5), "window_size"),
    (PiecewiseAggregateApproximation, dict(window_size=None, output_size=None), "output_size"),
    (PiecewiseAggregateApproximation, dict(window_size=None, output_size=-2), "output_size"),
    (PiecewiseAggregateApproximation, dict(overlapping="yes"), "overlapping"),
    (RecurrencePlot, dict(dimension=0), "dimension"),
    (RecurrencePlot, dict(time_delay=-1.0), "time_delay"),
    (RecurrencePlot, dict(threshold="points"), "threshold"),
    (RecurrencePlot, dict(threshold=-0.5), "threshold"),
    (RecurrencePlot, dict(threshold="point", percentage=120), "percentage"),
    (GramianAngularField, dict(image_size=0.0), "image_size"),
    (GramianAngularField, dict(image_size="big"), "image_size"),
    (GramianAngularField, dict(sample_range=(1, 0)), "sample_range"),
    (GramianAngularField, dict(sample_range=(0, 2)), "sample_range"),
    (GramianAngularField, dict(method="sum"), "method"),
    (MarkovTransitionField, dict(n_bins=1), "n_bins"),
    (MarkovTransitionField, dict(n_bins=3.0), "n_bins"),
    (MarkovTransitionField, dict(strategy="kmeans"), "strategy"),
    (MarkovTransitionField, dict(image_size=True), "image_size"),
]


@pytest.mark.parametrize(("cls", "params", "name"), BAD_PARAMS)
def test_bad_parameter_raises_one_value_error_naming_it(cls, params, name):
    est = cls(**params)
    with pytest.raises(ValueError, match=name) as info:
        est.fit(np.zeros((2, 20)))
    value = repr(next(v for k, v in params.items() if k == name))
    assert value in str(info.value)


@pytest.mark.parametrize(
    ("est", "X", "match"),
    [
        (RecurrencePlot(), np.zeros(20), "shape"),
        (RecurrencePlot(), np.zeros((2, 2, 2, 20)), "shape"),
        (GramianAngularField(), np.array([[0.0, np.nan, 1.0]]), "NaN"),
        (MarkovTransitionField(), np.array([[0.0, np.inf, 1.0]]), "NaN or infinite"),
        (RecurrencePlot(dimension=4, time_delay=5), np.zeros((2, 10)), "too short"),
        (RecurrencePlot(time_delay=30), np.zeros((2, 20)), "time_delay=30"),
        (GramianAngularField(image_size=30), np.zeros((2, 20)), "image_size=30"),
        (PiecewiseAggregateApproximation(), np.zeros((2, 1)), "at least 2"),
        (GramianAngularField(), np.array([["a", "b"]]), "real numbers"),
    ],
)
def test_bad_input_raises_one_value_error(est, X, match):
    with pytest.raises(ValueError, match=match):
        est.fit_transform(X)


def test_transform_checks_geometry_seen_in_fit(series):
    est = RecurrencePlot().fit(series)
    with pytest.raises(ValueError, match="fitted on 2 channels of length 30"):
        est.transform(series[:, :1])


def test_modules_reject_bad_tensors():
    module = GramianAngularFieldModule()
    with pytest.raises(ValueError, match="float32 or float64"):
        module(torch.zeros(2, 10, dtype=torch.int64))
    with pytest.raises(ValueError, match="shape"):
        module(torch.zeros(10))
    with pytest.raises(ValueError, match="NaN"):
        module(torch.full((2, 10), float("nan")))
    with pytest.raises(ValueError, match="sample_range=None"):
        GramianAngularFieldModule(sample_range=None)(torch.full((1, 10), 2.0))
    with pytest.raises(ValueError, match="n_bins"):
        MarkovTransitionFieldModule(n_bins=0)


@pytest.mark.parametrize("n", [1, 2, 3, 10, 101])
def test_percentile_equals_numpy_bit_for_bit(n):
    from assemblykit.encode._base import percentile_last_axis

    rng = np.random.default_rng(n)
    x = np.concatenate([rng.normal(size=(4, n)), rng.integers(0, 3, size=(4, n))]).astype(float)
    percents = np.linspace(0, 100, 41)
    many = percentile_last_axis(torch.from_numpy(x), percents).numpy()
    np.testing.assert_array_equal(many, np.percentile(x, percents, axis=1).T)
    for p in [0, 0.5, 10, 33.3, 50, 99.9, 100]:
        one = percentile_last_axis(torch.from_numpy(x), np.array([p])).numpy()[:, 0]
        np.testing.assert_array_equal(one, np.percentile(x, p, axis=1))


@pytest.mark.parametrize("name", sorted(TRANSFORMERS))
def test_modules_accept_inputs_that_require_grad(name, series):
    module = TRANSFORMERS[name]().to_module()
    x = torch.from_numpy(series)
    expected = module(x)
    out = module(x.clone().requires_grad_(True))
    torch.testing.assert_close(out.detach(), expected, rtol=0, atol=1e-12)
