"""KNeighborsDTWClassifier: published UCR accuracies, identical to aeon, clear errors."""

import warnings

import numpy as np
import pytest
from aeon.classification.distance_based import KNeighborsTimeSeriesClassifier
from aeon.datasets import load_basic_motions, load_gunpoint
from aeon.distances import dtw_distance as aeon_dtw
from scipy import sparse
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.neighbors import KNeighborsClassifier
from sklearn.utils.estimator_checks import parametrize_with_checks

from assemblykit.errors import DataError
from assemblykit.models import KNeighborsDTWClassifier
from assemblykit.registry import MODELS


@pytest.fixture(scope="module")
def gunpoint():
    X_tr, y_tr = load_gunpoint(split="train")
    X_te, y_te = load_gunpoint(split="test")
    return X_tr, y_tr, X_te, y_te


@pytest.fixture(scope="module")
def basic_motions():
    X_tr, y_tr = load_basic_motions(split="train")
    X_te, y_te = load_basic_motions(split="test")
    return X_tr, y_tr, X_te, y_te


# Published UCR archive errors on GunPoint (150 test series): 1NN-DTW full window 0.0933,
# 1NN-ED 0.0867.
@pytest.mark.parametrize(("window", "correct"), [(1.0, 136), (0.0, 137)])
def test_gunpoint_1nn_matches_published_ucr_accuracy(gunpoint, window, correct):
    X_tr, y_tr, X_te, y_te = gunpoint
    pred = KNeighborsDTWClassifier(k=1, window=window).fit(X_tr, y_tr).predict(X_te)
    assert int(np.sum(pred == y_te)) == correct
    assert round(float(np.mean(pred == y_te)), 4) == {136: 0.9067, 137: 0.9133}[correct]


def test_window_zero_is_euclidean_1nn(gunpoint):
    X_tr, y_tr, X_te, _ = gunpoint
    ours = KNeighborsDTWClassifier(k=1, window=0.0).fit(X_tr, y_tr).predict(X_te)
    ed = KNeighborsClassifier(n_neighbors=1, algorithm="brute").fit(X_tr[:, 0], y_tr)
    np.testing.assert_array_equal(ours, ed.predict(X_te[:, 0]))


@pytest.mark.parametrize("window", [0.0, 0.1, 1.0])
@pytest.mark.parametrize("k", [1, 3])
@pytest.mark.parametrize("weights", ["uniform", "distance"])
def test_identical_to_aeon_on_basic_motions(basic_motions, window, k, weights):
    X_tr, y_tr, X_te, _ = basic_motions
    ours = KNeighborsDTWClassifier(k=k, window=window, weights=weights).fit(X_tr, y_tr)
    aeon = KNeighborsTimeSeriesClassifier(
        distance="dtw", distance_params={"window": window}, n_neighbors=k, weights=weights
    ).fit(X_tr, y_tr)
    np.testing.assert_array_equal(ours.predict(X_te), aeon.predict(X_te))
    # the same DTW to the last bits: with aeon 1.6 / numba 0.63 (session 15's install) the
    # distances, and the distance-weighted probabilities, differ from ours by an ulp on some
    # pairs (a summation order), where earlier installs were identical
    np.testing.assert_allclose(ours.predict_proba(X_te), aeon.predict_proba(X_te), rtol=1e-12, atol=1e-15)  # noqa: E501
    np.testing.assert_array_equal(ours.classes_, aeon.classes_)
    d_ours, i_ours = ours.kneighbors(X_te[:8])
    d_aeon, i_aeon = aeon.kneighbors(X_te[:8])
    np.testing.assert_array_equal(i_ours, i_aeon)
    np.testing.assert_allclose(d_ours, d_aeon, rtol=1e-12, atol=0)


def test_ties_at_the_kth_distance_are_broken_as_aeon_does():
    # Covid3Month_disc (shipped, discretised counts) has exact DTW ties for the nearest
    # neighbour; aeon's np.argpartition keeps a later index for test series 17.
    from pathlib import Path

    import aeon.datasets
    from aeon.datasets import load_from_ts_file

    root = Path(aeon.datasets.__file__).parent / "data" / "Covid3Month_disc"
    X_tr, y_tr = load_from_ts_file(str(root / "Covid3Month_disc_TRAIN.ts"))
    X_te, _ = load_from_ts_file(str(root / "Covid3Month_disc_TEST.ts"))
    for k, weights in [(1, "uniform"), (3, "distance")]:
        ours = KNeighborsDTWClassifier(k=k, window=0.1, weights=weights).fit(X_tr, y_tr)
        aeon = KNeighborsTimeSeriesClassifier(
            distance="dtw", distance_params={"window": 0.1}, n_neighbors=k, weights=weights
        ).fit(X_tr, y_tr)
        np.testing.assert_array_equal(ours.predict(X_te), aeon.predict(X_te))
        np.testing.assert_array_equal(ours.kneighbors(X_te)[1], aeon.kneighbors(X_te)[1])


def test_kneighbors_distances_are_dtw(basic_motions):
    X_tr, y_tr, X_te, _ = basic_motions
    dist, idx = KNeighborsDTWClassifier(k=5, window=0.1).fit(X_tr, y_tr).kneighbors(X_te[:3])
    for q in range(3):
        full = [aeon_dtw(X_te[q], X_tr[t], window=0.1) for t in range(len(X_tr))]
        np.testing.assert_array_equal(idx[q], np.argsort(full, kind="stable")[:5])
        np.testing.assert_allclose(dist[q], np.sort(full)[:5], rtol=1e-12, atol=0)  # ulps


def test_2d_float32_and_threads_give_the_same_predictions(gunpoint):
    X_tr, y_tr, X_te, _ = gunpoint
    X_tr, X_te = X_tr[:, :, ::3], X_te[:40, :, ::3]
    ref = KNeighborsDTWClassifier(k=3, window=0.2).fit(X_tr, y_tr).predict_proba(X_te)
    flat = KNeighborsDTWClassifier(k=3, window=0.2, n_jobs=1).fit(X_tr[:, 0], y_tr)
    np.testing.assert_array_equal(flat.predict_proba(X_te[:, 0]), ref)
    single = KNeighborsDTWClassifier(k=3, window=0.2).fit(X_tr.astype(np.float32), y_tr)
    assert single.X_.dtype == np.float64
    assert np.mean(single.predict(X_te.astype(np.float32)) == flat.predict(X_te[:, 0])) == 1.0


def test_registered_as_distance_classifier():
    assert "knn-dtw" in MODELS.list(kind="classifier", family="distance")
    clf = MODELS.create("knn-dtw", k=3, window=0.2, weights="distance", n_jobs=1)
    assert isinstance(clf, KNeighborsDTWClassifier)
    assert clf.get_params() == {"k": 3, "window": 0.2, "weights": "distance", "n_jobs": 1}
    assert clone(clf).get_params() == clf.get_params()


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"k": 0}, "k must be an integer >= 1, got 0"),
        ({"k": 1.5}, "k must be an integer >= 1, got 1.5"),
        ({"k": True}, "k must be"),
        ({"window": -0.1}, r"window must be a fraction of the length in \[0, 1\], got -0.1"),
        ({"window": 1.5}, "window must be .* got 1.5"),
        ({"window": "full"}, "window must be .* got 'full'"),
        ({"weights": "inverse"}, "weights must be one of .* got 'inverse'"),
        ({"n_jobs": 0}, "n_jobs must be a non-zero integer or None, got 0"),
        ({"k": 7}, "k=7 exceeds the number of training series 6"),
    ],
)
def test_bad_parameters_are_rejected_in_fit(params, match):
    X = np.random.default_rng(0).normal(size=(6, 1, 10))
    clf = KNeighborsDTWClassifier(**params)  # __init__ only stores
    with pytest.raises(ValueError, match=match):
        clf.fit(X, [0, 1] * 3)


def test_bad_data_is_rejected():
    rng = np.random.default_rng(0)
    X, y = rng.normal(size=(6, 2, 10)), np.array([0, 1] * 3)
    X_nan = X.copy()
    X_nan[4, 1, 7] = np.nan
    with pytest.raises(DataError, match=r"NaN or inf \(first at series 4, channel 1, time 7\)"):
        KNeighborsDTWClassifier().fit(X_nan, y)
    with pytest.raises(DataError, match="shape \\(n_series, channels, length\\)"):
        KNeighborsDTWClassifier().fit(X[..., None], y)
    with pytest.raises(DataError, match="y must have shape \\(6,\\)"):
        KNeighborsDTWClassifier().fit(X, y[:5])
    with pytest.raises(ValueError, match="could not convert string to float"):
        KNeighborsDTWClassifier().fit(np.full((6, 2, 10), "a"), y)
    with pytest.raises(TypeError, match="sparse input is not supported"):
        KNeighborsDTWClassifier().fit(sparse.csr_matrix(X[:, 0]), y)
    with pytest.raises(ValueError, match="Unknown label type: continuous"):
        KNeighborsDTWClassifier().fit(X, np.linspace(0, 1, 6))
    clf = KNeighborsDTWClassifier()
    with pytest.raises(NotFittedError):
        clf.predict(X)
    clf.fit(X, y)
    with pytest.raises(DataError, match="NaN"):
        clf.predict(X_nan)
    with pytest.raises(
        DataError, match="expecting 20 features as input: 2 channel\\(s\\) of length 10"
    ):
        clf.predict(X[:, :, :9])
    with pytest.raises(ValueError, match="k must be an integer in \\[1, 6\\]"):
        clf.kneighbors(X, k=7)


def test_seed_setting_runs_on_short_force_like_series():
    # Seed 000 §4.5: 50-step series, warping distance 10 -> window 0.2, k = 5.
    rng = np.random.default_rng(5)
    t = np.linspace(0, 1, 50)
    X = np.stack([np.sin(2 * np.pi * (f * t + rng.uniform())) for f in [1, 3] * 20])[:, None]
    y = np.array([0, 1] * 20)
    X += 0.1 * rng.normal(size=X.shape)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        acc = KNeighborsDTWClassifier(k=5, window=0.2).fit(X[:20], y[:20]).score(X[20:], y[20:])
    assert acc == 1.0


@parametrize_with_checks([KNeighborsDTWClassifier(n_jobs=1)])
def test_sklearn_estimator_checks(estimator, check):
    # 2D input (n, length) is read as univariate series, so the generic checks apply.
    check(estimator)
