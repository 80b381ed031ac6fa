"""DTW kernels: distances equal aeon's bit for bit, bounds are admissible, pruning is exact."""

import numpy as np
import pytest
from aeon.distances import dtw_distance as aeon_dtw
from aeon.distances.elastic._bounding_matrix import create_bounding_matrix

from assemblykit.models import _dtw

WINDOWS = [0.0, 0.05, 0.1, 0.25, 0.5, 1.0]


def _series(rng, channels, length, n=2):
    return [rng.normal(size=(channels, length)) for _ in range(n)]


@pytest.mark.parametrize("channels", [1, 3])
def test_dtw_distance_equals_aeon_bit_for_bit(channels):
    rng = np.random.default_rng(channels)
    for length in [1, 2, 3, 7, 24, 61]:
        for _ in range(4):
            x, y = _series(rng, channels, length)
            for window in WINDOWS:
                assert _dtw.dtw_distance(x, y, window) == aeon_dtw(x, y, window=window)


def test_univariate_1d_input_equals_aeon():
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=50), rng.normal(size=50)
    assert _dtw.dtw_distance(x, y, 0.2) == aeon_dtw(x, y, window=0.2)


def test_window_zero_is_squared_euclidean():
    rng = np.random.default_rng(2)
    x, y = _series(rng, 2, 40)
    assert _dtw.dtw_distance(x, y, 0.0) == pytest.approx(np.sum((x - y) ** 2), rel=1e-12)


@pytest.mark.parametrize("length", [10, 24, 100, 150])
@pytest.mark.parametrize("window", [0.0, 0.07, 0.1, 0.29, 0.5, 1.0])
def test_radius_is_aeons_band(length, window):
    radius = _dtw.sakoe_chiba_radius(length, window)
    i, j = np.indices((length, length))
    band = create_bounding_matrix(length, length, window)
    np.testing.assert_array_equal(np.abs(i - j) <= radius, band)


def test_radius_truncates_the_float_product():
    assert _dtw.sakoe_chiba_radius(100, 0.29) == 28  # 0.29 * 100 = 28.999999999999996
    assert _dtw.sakoe_chiba_radius(150, 0.1) == 15
    assert _dtw.sakoe_chiba_radius(50, 0.2) == 10  # the seed's "warping distance 10"


@pytest.mark.parametrize("radius", [0, 1, 3, 10, 29, 30, 100])
def test_envelopes_are_running_max_and_min(radius):
    rng = np.random.default_rng(radius)
    X = rng.normal(size=(3, 30, 2))
    upper, lower = _dtw.envelopes(X, radius)
    for i in range(30):
        window = X[:, max(0, i - radius) : i + radius + 1, :]
        np.testing.assert_array_equal(upper[:, i], window.max(axis=1))
        np.testing.assert_array_equal(lower[:, i], window.min(axis=1))


@pytest.mark.parametrize("channels", [1, 4])
def test_lower_bounds_never_exceed_dtw(channels):
    rng = np.random.default_rng(10 + channels)
    for length in [2, 5, 40]:
        for window in WINDOWS:
            radius = _dtw.sakoe_chiba_radius(length, window)
            for _ in range(10):
                x, y = (np.ascontiguousarray(s.T) for s in _series(rng, channels, length))
                d = _dtw.dtw_distance_tm(x, y, radius)
                (ux, uy), (lx, ly) = _dtw.envelopes(np.stack([x, y]), radius)
                kim = _dtw.lb_kim(x, y)
                keogh = _dtw.lb_keogh(x, y, uy, ly)
                keogh_reversed = _dtw.lb_keogh(y, x, ux, lx)
                assert kim <= keogh <= d * (1 + 1e-12)
                assert keogh_reversed <= d * (1 + 1e-12)
                cb = np.empty(length + 1)
                _dtw._row_bounds(x, y, uy, ly, cb)
                assert cb[0] == pytest.approx(keogh, rel=1e-12)
                assert np.all(np.diff(cb) <= 0)


def test_early_abandon_returns_inf_above_cutoff_and_the_exact_value_below():
    rng = np.random.default_rng(3)
    for window in WINDOWS:
        x, y = (np.ascontiguousarray(s.T) for s in _series(rng, 2, 50))
        radius = _dtw.sakoe_chiba_radius(50, window)
        d = _dtw.dtw_distance_tm(x, y, radius)
        assert _dtw.dtw_distance_tm(x, y, radius, d) == d
        assert _dtw.dtw_distance_tm(x, y, radius, d * 1.5) == d
        assert _dtw.dtw_distance_tm(x, y, radius, d * (1 - 1e-9)) == np.inf
        # With LB_Keogh tails the pruned value is still exact at a cutoff equal to it.
        (upper, lower) = (a[0] for a in _dtw.envelopes(y[None], radius))
        cb = np.empty(51)
        _dtw._row_bounds(x, y, upper, lower, cb)
        prev, curr = np.empty(51), np.empty(51)
        assert _dtw._dtw_pruned(x, y, radius, d * (1 + 1e-9), cb, prev, curr) == d
        assert _dtw._dtw_pruned(x, y, radius, d * 0.99, cb, prev, curr) == np.inf


@pytest.mark.parametrize("channels", [1, 3])
@pytest.mark.parametrize("window", [0.0, 0.1, 0.3, 1.0])
def test_pruned_search_equals_brute_force(channels, window):
    rng = np.random.default_rng(20 + channels)
    length = 40
    # Random walks (like real signals) plus exact duplicates to exercise ties.
    X = np.cumsum(rng.normal(size=(30, length, channels)), axis=1)
    X[7] = X[3]
    X[20] = X[3]
    Q = np.concatenate([np.cumsum(rng.normal(size=(12, length, channels)), axis=1), X[[3, 5]]])
    radius = _dtw.sakoe_chiba_radius(length, window)
    upper, lower = _dtw.envelopes(X, radius)
    for k in [1, 3, 30]:
        fast = _dtw.knn_dtw(Q, X, upper, lower, radius, k)
        brute = _dtw.knn_dtw(Q, X, upper, lower, radius, k, False)
        np.testing.assert_array_equal(fast[0], brute[0])
        np.testing.assert_array_equal(fast[1], brute[1])
        np.testing.assert_array_equal(fast[2], brute[2])
    # The duplicated query finds all three copies first, lowest index first.
    assert list(fast[0][-2, :3]) == [3, 7, 20]
    assert np.all(fast[1][-2, :3] == 0.0)
    assert list(fast[2]) == [False] * 13 + [False]  # k = 30 = n_train: nothing left out
    one = _dtw.knn_dtw(Q, X, upper, lower, radius, 1)
    assert one[2][-2] and not one[2][-1]  # three copies tie for the nearest
    full = _dtw.dtw_matrix(Q, X, radius)
    np.testing.assert_array_equal(np.min(full, axis=1), one[1][:, 0])
    d_aeon = [aeon_dtw(Q[0].T, X[t].T, window=window) for t in range(30)]
    assert fast[0][0, 0] == int(np.argmin(d_aeon))
    assert fast[1][0, 0] == min(d_aeon)
