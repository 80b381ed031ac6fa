"""Encodings equal pyts (the oracle) over random inputs and parameters.

Tolerances, relative to the largest pixel of pyts's image: 1e-6 with float64 input, 1e-4
with float32 input (pyts always computes in float64, on the same float32-rounded values).
Inputs include ties (integer-valued series) and constant rows, which exercise the percentile,
digitize and min-max edge cases.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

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

SETTINGS = settings(
    max_examples=30,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
DTYPES = [np.float64, np.float32]
TOL = {np.float64: 1e-6, np.float32: 1e-4}


def make_series(seed: int, n: int, length: int, kind: str) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if kind == "normal":
        X = rng.normal(size=(n, length)) * rng.uniform(0.01, 100)
    elif kind == "walk":
        X = np.cumsum(rng.normal(size=(n, length)), axis=1)
    else:  # integer-valued: many ties, edges and thresholds on data points
        X = rng.integers(-3, 4, size=(n, length)).astype(np.float64)
    if n > 1 and rng.random() < 0.3:
        X[rng.integers(n)] = rng.normal()  # a constant row
    return X


@st.composite
def series(draw, min_length: int = 2, max_length: int = 48) -> np.ndarray:
    n = draw(st.integers(1, 4))
    length = draw(st.integers(min_length, max_length))
    kind = draw(st.sampled_from(["normal", "walk", "integers"]))
    return make_series(draw(st.integers(0, 2**32 - 1)), n, length, kind)


def size_param(draw, length: int, kind: str) -> int | float:
    if kind == "int":
        return draw(st.integers(1, length))
    return draw(st.floats(0.01, 1.0))


def encode(module: torch.nn.Module, X: np.ndarray, dtype) -> tuple[np.ndarray, np.ndarray]:
    """Our output for ``X`` cast to ``dtype`` and the float64 view of that input for pyts."""
    Xd = X.astype(dtype)
    out = module(torch.from_numpy(Xd))
    assert out.dtype == (torch.float64 if dtype == np.float64 else torch.float32)
    return out.numpy()[:, 0].astype(np.float64), Xd.astype(np.float64)


def oracle(estimator, X: np.ndarray) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pyts warns about merged quantile bins
        return estimator.fit_transform(X)


def assert_close(ours: np.ndarray, ref: np.ndarray, dtype, scale: float | None = None) -> None:
    """``scale``: the image's value range (1 for GAF and MTF); default its largest pixel."""
    assert ours.shape == ref.shape
    if scale is None:
        scale = max(float(np.abs(ref).max()), 1e-300)
    np.testing.assert_allclose(ours, ref, rtol=0, atol=TOL[dtype] * scale)


# ------------------------------------------------------------------------------- PAA


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("overlapping", [True, False])
@pytest.mark.parametrize("mode", ["window-int", "window-float", "output-int", "output-float"])
@SETTINGS
@given(data=st.data())
def test_paa_matches_pyts(pyts_oracle, data, mode, overlapping, dtype):
    X = data.draw(series())
    length = X.shape[1]
    size = size_param(data.draw, length, mode.split("-")[1])
    window, output = (size, None) if mode.startswith("window") else (None, size)
    ref = pyts_oracle.paa(window_size=window, output_size=output, overlapping=overlapping)
    ours, Xd = encode(PAAModule(window, output, overlapping), X, dtype)
    assert_close(ours, oracle(ref, Xd), dtype)


# ------------------------------------------------------------------------ recurrence


def rp_threshold_values(dist: np.ndarray, threshold, percentage: float) -> np.ndarray:
    if threshold == "point":
        return np.percentile(dist.reshape(len(dist), -1), percentage, axis=1)[:, None, None]
    if threshold == "distance":
        return (percentage / 100 * dist.max(axis=(1, 2)))[:, None, None]
    return np.full((len(dist), 1, 1), threshold)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("threshold", [None, "point", "distance", "float"])
@SETTINGS
@given(data=st.data())
def test_recurrence_plot_matches_pyts(pyts_oracle, data, threshold, dtype):
    X = data.draw(series(min_length=4))
    length = X.shape[1]
    dimension = data.draw(st.one_of(st.integers(1, 5), st.floats(0.01, 0.2)))
    time_delay = data.draw(st.one_of(st.integers(1, 4), st.floats(0.01, 0.15)))
    dim = dimension if isinstance(dimension, int) else int(np.ceil(dimension * length))
    tau = time_delay if isinstance(time_delay, int) else int(np.ceil(time_delay * length))
    if length - (dim - 1) * tau < 1:
        dimension, time_delay = 1, 1
    if threshold == "float":
        threshold = data.draw(st.floats(0.05, 5.0))
    percentage = data.draw(st.sampled_from([0, 10, 50, 100, 33.3, 72.5]))
    params = dict(dimension=dimension, time_delay=time_delay, percentage=percentage)
    ours, Xd = encode(RecurrencePlotModule(threshold=threshold, **params), X, dtype)
    ref = oracle(pyts_oracle.rp(threshold=threshold, **params), Xd)
    if threshold is None or dtype == np.float64:
        assert_close(ours, ref, dtype)
        return
    # float32 distances may fall on the other side of a threshold they are within rounding
    # of; any disagreement must be such a pixel.
    dist = oracle(pyts_oracle.rp(threshold=None, **params), Xd)
    thresholds = rp_threshold_values(dist, threshold, percentage)
    near = np.abs(dist - thresholds) <= 1e-5 * max(float(dist.max()), 1e-300)
    assert ours.shape == ref.shape
    assert np.all((ours == ref) | near)


def test_recurrence_plot_point_threshold_is_per_sample(pyts_oracle):
    rng = np.random.default_rng(3)
    X = rng.normal(size=(3, 40)) * np.array([[0.01], [1.0], [100.0]])
    module = RecurrencePlotModule(dimension=2, time_delay=3, threshold="point", percentage=20)
    batch = module(torch.from_numpy(X)).numpy()[:, 0]
    ref = pyts_oracle.rp(dimension=2, time_delay=3, threshold="point", percentage=20)
    np.testing.assert_array_equal(batch, ref.fit_transform(X))
    # every sample keeps about 20 % of its own points, whatever its scale
    np.testing.assert_allclose(batch.mean(axis=(1, 2)), 0.2, atol=0.03)


# -------------------------------------------------------------------------- Gramian


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("sample_range", [(-1, 1), (0, 1), "random", None])
@pytest.mark.parametrize("method", ["summation", "difference"])
@SETTINGS
@given(data=st.data())
def test_gramian_angular_field_matches_pyts(pyts_oracle, data, method, sample_range, dtype):
    X = data.draw(series())
    if sample_range == "random":
        low = data.draw(st.floats(-1.0, 0.9))
        sample_range = (low, data.draw(st.floats(low + 0.05, 1.0)))
    if sample_range is None:
        # values must lie in [-1, 1]; kept 0.1 away from +-1 where sqrt(1 - x^2) is
        # ill-conditioned beyond float32 (an input property, not the encoding's)
        X = 0.9 * np.tanh(X / (np.abs(X).max() + 1e-12) * 2)
    image_size = size_param(data.draw, X.shape[1], data.draw(st.sampled_from(["int", "float"])))
    overlapping = data.draw(st.booleans())
    params = dict(image_size=image_size, sample_range=sample_range, overlapping=overlapping)
    ours, Xd = encode(GramianAngularFieldModule(method=method, **params), X, dtype)
    assert_close(ours, oracle(pyts_oracle.gaf(method=method, **params), Xd), dtype, scale=1.0)


def test_gramian_scaling_is_per_sample(pyts_oracle):
    rng = np.random.default_rng(5)
    X = rng.normal(size=(3, 30)) * np.array([[1e-3], [1.0], [1e3]]) + np.array([[5], [0], [-7]])
    module = GramianAngularFieldModule(image_size=15, sample_range=(0, 1), method="difference")
    batch = module(torch.from_numpy(X)).numpy()[:, 0]
    alone = np.stack([module(torch.from_numpy(row[None]))[0, 0].numpy() for row in X])
    np.testing.assert_allclose(batch, alone, rtol=0, atol=1e-12)
    ref = pyts_oracle.gaf(image_size=15, sample_range=(0, 1), method="difference")
    np.testing.assert_allclose(batch, ref.fit_transform(X), rtol=0, atol=1e-6)


# --------------------------------------------------------------------------- Markov


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("strategy", ["quantile", "uniform", "normal"])
@SETTINGS
@given(data=st.data())
def test_markov_transition_field_matches_pyts(pyts_oracle, data, strategy, dtype):
    X = data.draw(series(min_length=3))
    image_size = size_param(data.draw, X.shape[1], data.draw(st.sampled_from(["int", "float"])))
    n_bins = data.draw(st.integers(2, 10))
    overlapping = data.draw(st.booleans())
    params = dict(image_size=image_size, n_bins=n_bins, strategy=strategy, overlapping=overlapping)
    ours, Xd = encode(MarkovTransitionFieldModule(**params), X, dtype)
    assert_close(ours, oracle(pyts_oracle.mtf(**params), Xd), dtype, scale=1.0)


@pytest.mark.parametrize("dtype", DTYPES)
def test_mtf_quantile_edges_on_data_points_follow_pyts_digitize(pyts_oracle, dtype):
    # L = 10, 9 bins: the k/9 quantiles have float64 virtual indices just below integers,
    # so edges sit an ulp below data points; pyts (searchsorted side='left') then puts those
    # points in the upper state. A float32 edge would round onto the point and flip it.
    rng = np.random.default_rng(11)
    X = np.concatenate([rng.integers(0, 5, size=(20, 10)), rng.normal(size=(20, 10))]).astype(dtype)
    params = dict(image_size=10, n_bins=9, strategy="quantile")
    ours = MarkovTransitionFieldModule(**params)(torch.from_numpy(X)).numpy()[:, 0]
    ref = oracle(pyts_oracle.mtf(**params), X.astype(np.float64))
    np.testing.assert_allclose(ours, ref, rtol=0, atol=TOL[dtype])


# ------------------------------------------------------- transformers and channels


TRANSFORMERS = [
    (PiecewiseAggregateApproximation(window_size=4), "paa", dict(window_size=4)),
    (
        RecurrencePlot(dimension=3, time_delay=2, threshold="point", percentage=30),
        "rp",
        dict(dimension=3, time_delay=2, threshold="point", percentage=30),
    ),
    (
        GramianAngularField(image_size=0.5, method="difference", overlapping=True),
        "gaf",
        dict(image_size=0.5, method="difference", overlapping=True),
    ),
    (
        MarkovTransitionField(image_size=7, n_bins=4, strategy="quantile"),
        "mtf",
        dict(image_size=7, n_bins=4, strategy="quantile"),
    ),
]


@pytest.mark.parametrize(("transformer", "peer", "params"), TRANSFORMERS)
def test_multichannel_images_are_per_channel_pyts_images(pyts_oracle, transformer, peer, params):
    rng = np.random.default_rng(7)
    X = np.cumsum(rng.normal(size=(5, 3, 29)), axis=-1)
    out = transformer.fit_transform(X)
    assert out.dtype == np.float32
    assert out.shape[:2] == (5, 3)
    ref_estimator = getattr(pyts_oracle, peer)(**params)
    for ch in range(3):
        ref = oracle(ref_estimator, X[:, ch])
        np.testing.assert_allclose(out[:, ch], ref, rtol=0, atol=1e-6 * np.abs(ref).max())
        univariate = type(transformer)(**transformer.get_params()).fit_transform(X[:, ch])
        np.testing.assert_array_equal(out[:, ch], univariate[:, 0])
