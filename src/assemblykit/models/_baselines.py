"""Non-network baselines: MiniRocket (through aeon) and a random forest on flattened series.

Both take series ``(n, c, L)`` (or ``(n, L)``) like the networks, so a task compares them by
name. MiniRocket (Dempster, Schmidt & Webb, KDD 2021) is the strong, fast reference of time
series classification; the random forest is the baseline that won seed 004's Table 5 on its
small trajectory set.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.ensemble import RandomForestClassifier
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, column_or_1d

from assemblykit.errors import DataError
from assemblykit.models._torch_base import (
    check_params,
    check_series,
    one_of,
    optional,
    positive_int,
    store_params,
)
from assemblykit.registry import MODELS

# MiniRocket's kernels have length 9; aeon asks for shorter series to be zero padded to 9.
MINIROCKET_MIN_LENGTH = 9


class _SeriesClassifierMixin:
    """Input checks shared by the baselines (same contract as the networks)."""

    def _fit_inputs(self, X: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
        if y is None:
            raise ValueError(
                f"{type(self).__name__} requires y to be passed, but the target y is None"
            )
        X = check_series(X)
        y = column_or_1d(y, warn=True)
        if len(y) != len(X):
            raise DataError(f"X has {len(X)} samples but y has {len(y)}")
        check_classification_targets(y)
        self.classes_ = np.unique(y)
        if len(self.classes_) < 2:
            raise DataError(
                f"y has only one class ({self.classes_[0]!r}); a classifier needs at least 2 "
                "classes"
            )
        _, self.n_channels_, self.n_timepoints_ = X.shape
        self.n_features_in_ = self.n_channels_ * self.n_timepoints_
        return X, y

    def _check_X(self, X: Any) -> np.ndarray:
        X = check_series(X)
        if X.shape[1] != self.n_channels_ or X.shape[2] != self.n_timepoints_:
            raise DataError(
                f"X has {X.shape[1] * X.shape[2]} features, but {type(self).__name__} is "
                f"expecting {self.n_features_in_} features as input ({X.shape[1]} channels x "
                f"{X.shape[2]} time points given; fitted on {self.n_channels_} x "
                f"{self.n_timepoints_})"
            )
        return X

    def predict(self, X: Any) -> np.ndarray:
        """Predicted class labels ``(n,)``."""
        proba = self.predict_proba(X)
        return self.classes_[np.argmax(proba, axis=1)]

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.three_d_array = True
        return tags


class MiniRocketSeriesClassifier(_SeriesClassifierMixin, ClassifierMixin, BaseEstimator):
    """MiniRocket features + ridge classifier (aeon's ``MiniRocketClassifier``).

    Parameters
    ----------
    n_kernels : int, default=10000
        Number of convolution features (aeon rounds to a multiple of 84).
    max_dilations_per_kernel : int, default=32
    random_state : int, RandomState or None, default=None
    n_jobs : int, default=1
        Threads for the transform (``-1``: all).

    Attributes
    ----------
    classes_, n_channels_, n_timepoints_, n_features_in_
    classifier_ : aeon.classification.convolution_based.MiniRocketClassifier

    Notes
    -----
    Series shorter than 9 points are zero padded to 9, as aeon advises. ``predict_proba`` is
    aeon's: the one-hot vote of the ridge classifier.
    """

    def __init__(
        self,
        *,
        n_kernels: int = 10000,
        max_dilations_per_kernel: int = 32,
        random_state: Any = None,
        n_jobs: int = 1,
    ):
        store_params(self, locals())

    def registry_name(self) -> str:
        return "minirocket"

    def _pad(self, X: np.ndarray) -> np.ndarray:
        if X.shape[2] >= MINIROCKET_MIN_LENGTH:
            return X
        return np.pad(X, ((0, 0), (0, 0), (0, MINIROCKET_MIN_LENGTH - X.shape[2])))

    def fit(self, X: Any, y: Any) -> MiniRocketSeriesClassifier:
        """Fit the MiniRocket transform and the ridge classifier.

        Parameters
        ----------
        X : array-like of shape (n, c, L) or (n, L)
        y : array-like of shape (n,)

        Returns
        -------
        self
        """
        from aeon.classification.convolution_based import MiniRocketClassifier

        check_params(
            self,
            {
                "n_kernels": positive_int,
                "max_dilations_per_kernel": positive_int,
                "n_jobs": lambda v: isinstance(v, int) and v != 0,
            },
        )
        X, y = self._fit_inputs(X, y)
        y_idx = np.searchsorted(self.classes_, y)
        self.classifier_ = MiniRocketClassifier(
            n_kernels=self.n_kernels,
            max_dilations_per_kernel=self.max_dilations_per_kernel,
            random_state=self.random_state,
            n_jobs=self.n_jobs,
        )
        self.classifier_.fit(self._pad(X), y_idx)
        return self

    def predict_proba(self, X: Any) -> np.ndarray:
        """Class probabilities ``(n, K)`` in the order of ``classes_``."""
        check_is_fitted(self, "classifier_")
        X = self._pad(self._check_X(X))
        proba = np.zeros((len(X), len(self.classes_)))
        # aeon's classes_ are the subset of 0..K-1 seen in fit, here all of them
        proba[:, self.classifier_.classes_.astype(int)] = self.classifier_.predict_proba(X)
        return proba


def _class_weight(value: Any) -> bool:
    """None, 'balanced', 'balanced_subsample' or a dict {class: weight}"""
    return value is None or value in ("balanced", "balanced_subsample") or isinstance(value, dict)


class RandomForestSeriesClassifier(_SeriesClassifierMixin, ClassifierMixin, BaseEstimator):
    """scikit-learn random forest on the flattened series ``(n, c * L)``.

    Parameters
    ----------
    n_estimators : int, default=500
    max_depth : int or None, default=None
    max_features : {"sqrt", "log2"} or None, default="sqrt"
    class_weight : {"balanced", "balanced_subsample"}, dict or None, default=None
        As scikit-learn's; a dict is keyed by the labels of ``y``.
    random_state : int, RandomState or None, default=None
    n_jobs : int or None, default=None

    Attributes
    ----------
    classes_, n_channels_, n_timepoints_, n_features_in_
    forest_ : sklearn.ensemble.RandomForestClassifier
    """

    def __init__(
        self,
        *,
        n_estimators: int = 500,
        max_depth: int | None = None,
        max_features: str | None = "sqrt",
        class_weight: str | None = None,
        random_state: Any = None,
        n_jobs: int | None = None,
    ):
        store_params(self, locals())

    def registry_name(self) -> str:
        return "random-forest"

    def fit(self, X: Any, y: Any) -> RandomForestSeriesClassifier:
        """Fit the forest on ``X.reshape(n, -1)``.

        Parameters
        ----------
        X : array-like of shape (n, c, L) or (n, L)
        y : array-like of shape (n,)

        Returns
        -------
        self
        """
        check_params(
            self,
            {
                "n_estimators": positive_int,
                "max_depth": optional(positive_int),
                "max_features": optional(one_of("sqrt", "log2")),
                "class_weight": _class_weight,
            },
        )
        X, y = self._fit_inputs(X, y)
        class_weight = self.class_weight
        if isinstance(class_weight, dict):  # the forest sees class indices, not labels
            class_weight = {
                int(np.searchsorted(self.classes_, label)): w for label, w in class_weight.items()
            }
        self.forest_ = RandomForestClassifier(
            n_estimators=self.n_estimators,
            max_depth=self.max_depth,
            max_features=self.max_features,
            class_weight=class_weight,
            random_state=self.random_state,
            n_jobs=self.n_jobs,
        )
        self.forest_.fit(X.reshape(len(X), -1), np.searchsorted(self.classes_, y))
        return self

    def predict_proba(self, X: Any) -> np.ndarray:
        """Class probabilities ``(n, K)`` in the order of ``classes_``."""
        check_is_fitted(self, "forest_")
        X = self._check_X(X)
        return self.forest_.predict_proba(X.reshape(len(X), -1))


@MODELS.register("minirocket", kind="classifier", family="baseline", seed="strong")
def minirocket(**params: Any) -> MiniRocketSeriesClassifier:
    """MiniRocket + ridge (Dempster et al. 2021, via aeon)."""
    return MiniRocketSeriesClassifier(**params)


@MODELS.register("random-forest", kind="classifier", family="baseline", seed="004")
def random_forest(**params: Any) -> RandomForestSeriesClassifier:
    """Random forest on flattened series (seed 004 Table 5 baseline)."""
    return RandomForestSeriesClassifier(**params)
