"""k-nearest-neighbour classifier under dynamic time warping (seed 000, §3.7.5).

The seed paper classifies 50-step Fz series with kNN-DTW at warping distances of 10 and 15
samples (window 0.2 / 0.3 of the length) and k in 5..15. This estimator gives the same
predictions as aeon's ``KNeighborsTimeSeriesClassifier(distance="dtw")`` and is much faster,
because it searches with lower bounds, pruning and early abandoning instead of filling the full
distance matrix (see :mod:`assemblykit.models._dtw`).
"""

from __future__ import annotations

import numbers

import numba
import numpy as np
from scipy import sparse
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils import assert_all_finite, check_array, column_or_1d
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted

from assemblykit.errors import DataError
from assemblykit.models import _dtw
from assemblykit.registry import MODELS

_WEIGHTS = ("uniform", "distance")


def _collection(X, name: str) -> np.ndarray:
    """``X`` as float64 ``(n, channels, length)``; ``(n, length)`` is read as univariate."""
    if sparse.issparse(X):
        raise TypeError(f"{name}: sparse input is not supported; pass a dense array")
    # scikit-learn's own checks (and messages) for dtype, complex values, 1D and empty input.
    X = check_array(X, allow_nd=True, dtype=np.float64, ensure_all_finite=False, input_name=name)
    if X.ndim == 2:
        X = X[:, None, :]
    if X.ndim != 3:
        raise DataError(
            f"{name} must have shape (n_series, channels, length) or (n_series, length), "
            f"got {X.shape}"
        )
    if X.shape[2] == 0:
        raise DataError(f"{name} must hold series of length >= 1, got shape {X.shape}")
    if not np.isfinite(X).all():
        bad = np.argwhere(~np.isfinite(X))[0]
        raise DataError(
            f"{name} contains NaN or inf (first at series {bad[0]}, channel {bad[1]}, "
            f"time {bad[2]}); kNN-DTW needs equal-length finite series: resample or impute first"
        )
    return X


def _labels(y, n: int) -> np.ndarray:
    if y is None:
        raise ValueError(
            "KNeighborsDTWClassifier requires y to be passed, but the target y is None"
        )
    y = column_or_1d(y, warn=True)
    if y.shape[0] != n:
        raise DataError(f"y must have shape ({n},) to match X, got {y.shape}")
    if y.dtype.kind in "fc":
        assert_all_finite(y, input_name="y")
    check_classification_targets(y)
    return y


def _time_major(X: np.ndarray) -> np.ndarray:
    # (n, c, L) -> (n, L, c): one DTW cell then reads its channels from contiguous memory.
    return np.ascontiguousarray(X.transpose(0, 2, 1))


def _n_threads(n_jobs) -> int:
    available = numba.config.NUMBA_NUM_THREADS
    if n_jobs is None:
        return 1
    if n_jobs < 0:
        return max(1, available + 1 + n_jobs)
    return min(n_jobs, available)


def _select_like_aeon(distances: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The k smallest of each row, chosen and ordered exactly as aeon's ``_kneighbors``.

    ``np.argpartition`` picks which of the values tied at the k-th place are kept (its choice
    depends on numpy's selection algorithm, SIMD-accelerated on x86, not on the index); the
    kept ones are then sorted by (distance, index).
    """
    part = np.argpartition(distances, kth=k - 1, axis=1)[:, :k]
    rows = np.arange(distances.shape[0])[:, None]
    order = np.lexsort((part, distances[rows, part]), axis=1)
    index = part[rows, order]
    return distances[rows, index], index


class KNeighborsDTWClassifier(ClassifierMixin, BaseEstimator):
    """Exact k-nearest-neighbour classifier under (squared) dynamic time warping.

    Parameters
    ----------
    k : int, default=1
        Number of neighbours that vote.
    window : float, default=1.0
        Sakoe–Chiba band half-width as a fraction of the series length, in ``[0, 1]``.
        The band is ``radius = int(window * length)`` cells (float64 product, truncated —
        aeon's rule; ``window=1`` is unconstrained DTW). ``window=0`` is the squared Euclidean
        distance (the same neighbours as Euclidean); the seed's "warping distance 10" on 50
        samples is ``window=0.2``.
    weights : {"uniform", "distance"}, default="uniform"
        ``"distance"`` weighs a neighbour by ``1 / (d + eps)`` with ``d`` the squared DTW
        distance and ``eps`` float64's machine epsilon (aeon's rule).
    n_jobs : int, default=-1
        Threads for the search (numba, parallel over test series); ``-1`` uses all,
        ``-2`` all but one, ``None`` one.

    Attributes
    ----------
    classes_ : ndarray of shape (n_classes,)
        Sorted class labels.
    X_ : ndarray of shape (n_train, length, channels)
        Training series, float64, time-major.
    y_ : ndarray of shape (n_train,)
        Training labels as indices into ``classes_``.
    upper_, lower_ : ndarray like ``X_``
        LB_Keogh envelopes of the training series for the fitted band.
    radius_ : int
        Band half-width in cells.

    Notes
    -----
    The distance is dependent multivariate DTW: one warping path, the cost of a cell the
    squared Euclidean distance over all channels, and no square root, as aeon's
    ``dtw_distance``. Cell values are computed with the same floating-point operations as
    aeon's kernels, so distances agree bit for bit on float64 input (float32 input is widened
    to float64 here, while aeon computes differences in the input dtype).

    Ties follow aeon exactly. Neighbours are ordered by (distance, training index), and the
    class is the largest normalised vote, the first class (sorted order) on equal votes. When
    several training series lie at exactly the k-th distance, aeon keeps the ones that
    ``np.argpartition`` on the full distance row happens to select (not the lowest index: with
    numpy's SIMD selection even k = 1 can pick a later one); the search detects such a tie —
    every series at the k-th distance is computed in full — and then computes that query's
    full row and selects with the same numpy call, so the result is aeon's on the same machine.

    Search (UCR Suite, Rakthanmanon et al. 2012; EAPrunedDTW, Herrmann & Webb 2021):
    candidates are visited in order of LB_Kim + LB_Keogh, screened by the reversed LB_Keogh
    against the k-th best so far, and DTW prunes cells that cannot finish below it. All
    bounds are admissible, so the result equals a brute-force search.

    Examples
    --------
    >>> from aeon.datasets import load_gunpoint
    >>> X, y = load_gunpoint(split="train")
    >>> X_test, y_test = load_gunpoint(split="test")
    >>> clf = KNeighborsDTWClassifier(k=1, window=0.1).fit(X, y)
    >>> clf.predict(X_test[:4])
    array(['1', '2', '2', '1'], dtype='<U1')
    >>> round(clf.score(X_test, y_test), 4)
    0.94
    """

    def __init__(self, *, k=1, window=1.0, weights="uniform", n_jobs=-1):
        self.k = k
        self.window = window
        self.weights = weights
        self.n_jobs = n_jobs

    def _check_params(self) -> None:
        k, window, weights, n_jobs = self.k, self.window, self.weights, self.n_jobs
        if isinstance(k, bool) or not isinstance(k, numbers.Integral) or k < 1:
            raise ValueError(f"k must be an integer >= 1, got {k!r}")
        if (
            isinstance(window, bool)
            or not isinstance(window, numbers.Real)
            or not 0.0 <= float(window) <= 1.0
        ):
            raise ValueError(f"window must be a fraction of the length in [0, 1], got {window!r}")
        if weights not in _WEIGHTS:
            raise ValueError(f"weights must be one of {_WEIGHTS}, got {weights!r}")
        if n_jobs is not None and (
            isinstance(n_jobs, bool) or not isinstance(n_jobs, numbers.Integral) or n_jobs == 0
        ):
            raise ValueError(f"n_jobs must be a non-zero integer or None, got {n_jobs!r}")

    def registry_name(self) -> str:
        """Name in :data:`assemblykit.registry.MODELS` (used when the model is saved)."""
        return "knn-dtw"

    def fit(self, X, y):
        """Store the training series and their envelopes.

        Parameters
        ----------
        X : array-like of shape (n_series, channels, length) or (n_series, length)
        y : array-like of shape (n_series,)

        Returns
        -------
        self
        """
        self._check_params()
        X = _collection(X, "X")
        y = _labels(y, X.shape[0])
        if self.k > X.shape[0]:
            raise ValueError(f"k={self.k} exceeds the number of training series {X.shape[0]}")
        self.classes_, self.y_ = np.unique(y, return_inverse=True)
        self.X_ = _time_major(X)
        self.radius_ = _dtw.sakoe_chiba_radius(X.shape[2], float(self.window))
        self.upper_, self.lower_ = _dtw.envelopes(self.X_, self.radius_)
        self.n_features_in_ = X.shape[1] * X.shape[2]
        self.n_channels_, self.n_timepoints_ = X.shape[1], X.shape[2]
        return self

    def kneighbors(self, X, k=None):
        """The ``k`` nearest training series of each series in ``X``.

        Parameters
        ----------
        X : array-like of shape (n_series, channels, length) or (n_series, length)
        k : int, optional
            Defaults to the fitted ``k``.

        Returns
        -------
        distance : ndarray of shape (n_series, k)
            Squared DTW distances, ascending.
        index : ndarray of shape (n_series, k)
            Indices into the training series; ties go to the lower index.
        """
        check_is_fitted(self, "X_")
        k = self.k if k is None else k
        if (
            isinstance(k, bool)
            or not isinstance(k, numbers.Integral)
            or not (1 <= k <= self.X_.shape[0])
        ):
            raise ValueError(f"k must be an integer in [1, {self.X_.shape[0]}], got {k!r}")
        X = _collection(X, "X")
        length, channels = self.X_.shape[1], self.X_.shape[2]
        if X.shape[1:] != (channels, length):
            raise DataError(
                f"X has {X.shape[1] * X.shape[2]} features, but {type(self).__name__} is "
                f"expecting {channels * length} features as input: {channels} channel(s) of "
                f"length {length} like the training series, got shape {X.shape}"
            )
        Q = _time_major(X)
        threads = numba.get_num_threads()
        numba.set_num_threads(_n_threads(self.n_jobs))
        try:
            index, distance, tied = _dtw.knn_dtw(
                Q, self.X_, self.upper_, self.lower_, self.radius_, int(k)
            )
            if tied.any():
                # Another series sits exactly at the k-th distance: choose among them as aeon
                # does, from the full distance rows (rare: duplicates, discretised series).
                rows = _dtw.dtw_matrix(Q[tied], self.X_, self.radius_)
                distance[tied], index[tied] = _select_like_aeon(rows, int(k))
        finally:
            numba.set_num_threads(threads)
        return distance, index

    def predict_proba(self, X):
        """Normalised neighbour votes per class, columns in the order of ``classes_``.

        Parameters
        ----------
        X : array-like of shape (n_series, channels, length) or (n_series, length)

        Returns
        -------
        ndarray of shape (n_series, n_classes)
        """
        distance, index = self.kneighbors(X)
        if self.weights == "distance":
            w = 1.0 / (distance + np.finfo(float).eps)
        else:
            w = np.ones_like(distance)
        votes = np.zeros((index.shape[0], len(self.classes_)))
        rows = np.arange(index.shape[0])
        labels = self.y_[index]
        # Neighbour by neighbour, nearest first, as aeon sums them (same rounding).
        for m in range(index.shape[1]):
            votes[rows, labels[:, m]] += w[:, m]
        # A row sum over the contiguous last axis is numpy's 1-D sum: the same as aeon's per row.
        return votes / np.sum(votes, axis=1, keepdims=True)

    def predict(self, X):
        """Class of each series: the largest vote, the first class on equal votes.

        Parameters
        ----------
        X : array-like of shape (n_series, channels, length) or (n_series, length)

        Returns
        -------
        ndarray of shape (n_series,)
        """
        check_is_fitted(self, "X_")
        return self.classes_[np.argmax(self.predict_proba(X), axis=1)]


@MODELS.register("knn-dtw", kind="classifier", family="distance")
def knn_dtw(*, k: int = 1, window: float = 1.0, weights: str = "uniform", n_jobs: int = -1):
    """k-nearest-neighbour classifier under DTW with a Sakoe–Chiba window (seed 000)."""
    return KNeighborsDTWClassifier(k=k, window=window, weights=weights, n_jobs=n_jobs)
