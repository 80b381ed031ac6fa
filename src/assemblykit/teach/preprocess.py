"""Preprocessing of taught trajectories (seed 004 §2.4.1).

1. **Trim** the descent before the tool enters the workspace: find the first frame whose
   ``z`` is below 0.20 m, keep 10 frames (0.1 s at 100 Hz) before it, reset timestamps to
   start at zero. A trajectory that never goes below the threshold is an error.
2. **Features**: the tcp pose ``(x, y, z, roll, pitch, yaw)`` in m and rad. Angles are
   unwrapped along time (a 2 pi jump between two 10 ms frames is a wrap of ``atan2``, not
   a motion).
3. **Fixed length** 500 by truncation, or padding with the last value.
4. **z-score** per channel with statistics of the training part only:
   :class:`TrajectoryScaler`, a scikit-learn transformer fitted on the training series.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils.validation import check_is_fitted

from assemblykit.errors import DataError

POSE_CHANNELS = ("x", "y", "z", "roll", "pitch", "yaw")
POSE_UNITS = ("m", "m", "m", "rad", "rad", "rad")
Z_THRESHOLD = 0.20  # m
TRIM_BUFFER = 10  # frames
SERIES_LENGTH = 500


def trim_index(z: np.ndarray, threshold: float = Z_THRESHOLD, buffer: int = TRIM_BUFFER) -> int:
    """First kept frame: ``buffer`` frames before the first ``z < threshold`` (not below 0).

    Raises
    ------
    DataError
        ``z`` never goes below ``threshold``.
    """
    z = np.asarray(z, dtype=float)
    below = np.flatnonzero(z < threshold)
    if below.size == 0:
        raise DataError(
            f"the trajectory never goes below z = {threshold} m (min z = {z.min():.4f} m); "
            "it never entered the workspace"
        )
    return max(int(below[0]) - int(buffer), 0)


def trim_table(table: dict[str, np.ndarray], threshold: float = Z_THRESHOLD,
               buffer: int = TRIM_BUFFER) -> dict[str, np.ndarray]:  # fmt: skip
    """Trim a demonstration given as column arrays (``timestamp``, ``z``, ...): rows from
    :func:`trim_index` on, timestamps reset to zero."""
    start = trim_index(table["z"], threshold, buffer)
    out = {k: np.asarray(v)[start:] for k, v in table.items()}
    if "timestamp" in out:
        out["timestamp"] = out["timestamp"] - out["timestamp"][0]
    return out


def pose_series(table: dict[str, np.ndarray]) -> np.ndarray:
    """The ``(6, L)`` feature series of seed 004 from a demonstration's columns."""
    X = np.stack([np.asarray(table[c], dtype=float) for c in POSE_CHANNELS])
    X[3:] = np.unwrap(X[3:], axis=1)
    return X


def fix_length(series: np.ndarray, length: int = SERIES_LENGTH) -> np.ndarray:
    """Truncate ``(c, L)`` to ``length`` steps or pad it by repeating its last value."""
    series = np.asarray(series)
    if series.ndim != 2 or series.shape[1] < 1:
        raise DataError(f"series must have shape (channels, length >= 1), got {series.shape}")
    L = series.shape[1]
    if L >= length:
        return series[:, :length].copy()
    return np.concatenate([series, np.repeat(series[:, -1:], length - L, axis=1)], axis=1)


class TrajectoryScaler(TransformerMixin, BaseEstimator):
    """Per-channel z-score of ``(n, c, L)`` series with the training set's mean and std.

    Parameters
    ----------
    eps : float, default=1e-12
        A channel whose std is below ``eps`` (constant) is only centred.

    Attributes
    ----------
    mean_, scale_ : ndarray of shape (c,)
    """

    def __init__(self, *, eps: float = 1e-12):
        self.eps = eps

    def fit(self, X: Any, y: Any = None) -> TrajectoryScaler:
        X = _check_series(X)
        if not (isinstance(self.eps, int | float) and self.eps >= 0):
            raise DataError(f"eps must be a non-negative number, got {self.eps!r}")
        self.mean_ = X.mean(axis=(0, 2))
        std = X.std(axis=(0, 2))
        self.scale_ = np.where(std > self.eps, std, 1.0)
        self.n_features_in_ = X.shape[1]
        return self

    def transform(self, X: Any) -> np.ndarray:
        check_is_fitted(self, "mean_")
        X = _check_series(X)
        if X.shape[1] != self.n_features_in_:
            raise DataError(
                f"X has {X.shape[1]} channels, the scaler was fitted on {self.n_features_in_}"
            )
        return ((X - self.mean_[:, None]) / self.scale_[:, None]).astype(np.float32)

    def inverse_transform(self, X: Any) -> np.ndarray:
        check_is_fitted(self, "mean_")
        X = _check_series(X)
        return (X * self.scale_[:, None] + self.mean_[:, None]).astype(np.float32)


def _check_series(X: Any) -> np.ndarray:
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 3:
        raise DataError(f"X must have shape (n, channels, length), got {X.shape}")
    return X


__all__ = [
    "POSE_CHANNELS",
    "POSE_UNITS",
    "SERIES_LENGTH",
    "TRIM_BUFFER",
    "TrajectoryScaler",
    "Z_THRESHOLD",
    "fix_length",
    "pose_series",
    "trim_index",
    "trim_table",
]
