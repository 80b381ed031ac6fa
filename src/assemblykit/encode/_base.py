"""Shared pieces of the series->image encodings.

Every encoding is a batched ``torch.nn.Module`` that maps ``(n, c, L)`` series to
``(n, c, S, S)`` images (``(n, c, S)`` for PAA), one image per channel, with no Python loop
over samples. Beside each module sits a scikit-learn transformer that validates numpy input
and calls the module. The numerics follow pyts (the oracle in the tests), so the index
arithmetic that decides *which* points fall in a segment or a quantile is done the same way
as pyts and numpy do it (in float64 numpy, once per series length), and only the arithmetic on
the data runs in torch.
"""

from __future__ import annotations

import numbers
from math import ceil
from typing import Any

import numpy as np
import torch
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils.validation import check_is_fitted

from assemblykit.errors import ConfigError, DataError

# Number of series (samples x channels) encoded per call in ``transform``: bounds the memory
# of the (rows, S, S) temporaries without changing any result.
TRANSFORM_CHUNK = 512

_FLOAT_DTYPES = (torch.float32, torch.float64)


# --------------------------------------------------------------------------- parameters


def is_int(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def check_size_param(name: str, value: Any, *, allow_none: bool = False) -> None:
    """Check a size given as an int >= 1 or a float fraction in (0, 1] (pyts's convention)."""
    if value is None and allow_none:
        return
    if is_int(value):
        if value < 1:
            raise ConfigError(f"{name} must be an int >= 1 or a float in (0, 1]; got {value!r}")
        return
    if is_real(value):
        if not 0.0 < float(value) <= 1.0 or not np.isfinite(value):
            raise ConfigError(
                f"{name} as a float is a fraction of the series length and must lie in (0, 1]; "
                f"got {value!r}"
            )
        return
    expected = "an int >= 1, a float in (0, 1]" + (" or None" if allow_none else "")
    raise ConfigError(f"{name} must be {expected}; got {value!r}")


def resolve_size(name: str, value: int | float, n_timestamps: int) -> int:
    """An int size as is (checked against the length), a float as ``ceil(value * L)``."""
    if is_int(value):
        if value > n_timestamps:
            raise DataError(
                f"{name}={value!r} exceeds the series length {n_timestamps}; "
                f"use a value <= {n_timestamps} or a float fraction"
            )
        return int(value)
    return ceil(float(value) * n_timestamps)


def check_choice(name: str, value: Any, choices: tuple[Any, ...]) -> None:
    """``value`` must be one of ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise ConfigError(f"{name} must be one of {', '.join(map(repr, choices))}; got {value!r}")


def check_bool(name: str, value: Any) -> None:
    """``value`` must be a bool."""
    if not isinstance(value, (bool, np.bool_)):
        raise ConfigError(f"{name} must be True or False; got {value!r}")


# ------------------------------------------------------------------------- index plans


def segmentation(
    ts_size: int, window_size: int, overlapping: bool = False, n_segments: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Start and end indices of the PAA segments, computed as ``pyts.utils.segmentation``.

    Without overlap the ``n_segments`` segments are cut at ``linspace(0, L, n_segments + 1)``
    (truncated to int), so their sizes differ by at most one. With overlap every segment has
    ``window_size`` points and the ``n_segments * window_size - L`` surplus points are spread
    as overlaps between consecutive segments.
    """
    if n_segments is None:
        quotient, remainder = divmod(ts_size, window_size)
        n_segments = quotient if remainder == 0 else quotient + 1
    if not overlapping:
        bounds = np.linspace(0, ts_size, n_segments + 1).astype("int64")
        return bounds[:-1], bounds[1:]
    n_overlapping = n_segments * window_size - ts_size
    overlaps = np.linspace(0, n_overlapping, n_segments).astype("int64")
    bounds = np.arange(0, (n_segments + 1) * window_size, window_size)
    return bounds[:-1] - overlaps, bounds[1:] - overlaps


def segment_indicator(start: np.ndarray, end: np.ndarray, n_timestamps: int) -> np.ndarray:
    """``(S, L)`` 0/1 matrix whose row ``j`` marks the points of segment ``j``."""
    t = np.arange(n_timestamps)
    return ((t >= start[:, None]) & (t < end[:, None])).astype(np.float64)


def percentile_plan(n: int, percents: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Order statistics and weights of numpy's ``percentile(..., method='linear')``.

    Returns the lower and upper 0-based ranks and the interpolation weight ``gamma`` for each
    percent, computed exactly as numpy does (``q / 100``, ``(n - 1) * q``, floor), so that a
    percentile that falls on a data point is that data point, bit for bit.
    """
    q = np.true_divide(np.asarray(percents, dtype=np.float64), np.float64(100))
    virtual = (n - 1) * q
    lower = np.floor(virtual)
    upper = lower + 1
    gamma = virtual - lower
    above = virtual >= n - 1
    lower[above] = n - 1
    upper[above] = n - 1
    upper = np.minimum(upper, n - 1)
    return lower.astype(np.int64), upper.astype(np.int64), gamma


def lerp_like_numpy(a: torch.Tensor, b: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """numpy's ``_lerp``: ``a + (b - a) t``, or ``b - (b - a)(1 - t)`` where ``t >= 0.5``."""
    diff = b - a
    return torch.where(t >= 0.5, b - diff * (1 - t), a + diff * t)


def order_statistics(x: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The ``k``-th and ``min(k + 1, n - 1)``-th smallest values (0-based) of the last axis.

    One partial selection (``topk``) from the nearer end of the order: cheaper than two
    ``kthvalue`` calls or a full sort of long rows (an RP threshold selects among m^2 values).
    """
    n = x.shape[-1]
    has_next = k + 1 < n
    if k + 2 <= n - k:
        smallest = torch.topk(x, k + 1 + has_next, dim=-1, largest=False, sorted=False).values
        top = torch.topk(smallest, min(2, smallest.shape[-1]), dim=-1, sorted=True).values
        return (top[..., 1], top[..., 0]) if has_next else (top[..., 0], top[..., 0])
    largest = torch.topk(x, n - k, dim=-1, sorted=False).values
    bottom = torch.topk(largest, min(2, n - k), dim=-1, largest=False, sorted=True).values
    return (bottom[..., 0], bottom[..., 1]) if has_next else (bottom[..., 0], bottom[..., 0])


def percentile_last_axis(x: torch.Tensor, percents: np.ndarray) -> torch.Tensor:
    """``np.percentile(x, percents, axis=-1)`` moved to the last axis: ``(..., len(percents))``."""
    lower, upper, gamma = percentile_plan(x.shape[-1], percents)
    if len(lower) == 1:
        a, b = order_statistics(x, int(lower[0]))
        if upper[0] == lower[0]:
            b = a
        a, b = a[..., None], b[..., None]
    else:
        ordered = torch.sort(x, dim=-1).values
        a = ordered[..., torch.as_tensor(lower, device=x.device)]
        b = ordered[..., torch.as_tensor(upper, device=x.device)]
    t = torch.as_tensor(gamma, dtype=x.dtype, device=x.device)
    return lerp_like_numpy(a, b, t)


# ------------------------------------------------------------------------------ inputs


def as_series_tensor(x: Any, name: str = "X") -> tuple[torch.Tensor, tuple[int, ...]]:
    """Check a module input and flatten it to ``(rows, L)``.

    Returns the flattened tensor and the leading shape ``(n, c)`` to restore. A 2-D input
    ``(n, L)`` is one channel.
    """
    if not isinstance(x, torch.Tensor):
        raise DataError(
            f"{name} must be a torch.Tensor of shape (n, c, L) or (n, L); got {type(x)}"
        )
    if x.ndim not in (2, 3):
        raise DataError(
            f"{name} must have shape (n, c, L) or (n, L); got {x.ndim} dims {tuple(x.shape)}"
        )
    if x.dtype not in _FLOAT_DTYPES:
        raise DataError(f"{name} must be float32 or float64; got {x.dtype}")
    if x.ndim == 2:
        x = x.unsqueeze(1)
    n, c, length = x.shape
    if n == 0 or c == 0:
        raise DataError(f"{name} is empty: shape {tuple(x.shape)}")
    if length < 2:
        raise DataError(f"{name} series must have at least 2 time points; got length {length}")
    if not bool(torch.isfinite(x).all()):
        raise DataError(f"{name} contains NaN or infinite values; encodings need finite series")
    return x.reshape(n * c, length), (n, c)


def as_series_array(X: Any, name: str = "X") -> np.ndarray:
    """Check a transformer input: numeric numpy-like, ``(n, c, L)`` or ``(n, L)``, finite.

    float32 stays float32; anything else numeric becomes float64. Returns ``(n, c, L)``.
    """
    X = np.asarray(X)
    if X.dtype.kind not in "biuf" or X.dtype.kind == "b":
        raise DataError(f"{name} must hold real numbers; got dtype {X.dtype}")
    if X.ndim == 2:
        X = X[:, None, :]
    if X.ndim != 3:
        raise DataError(f"{name} must have shape (n, c, L) or (n, L); got shape {X.shape}")
    if X.shape[0] == 0 or X.shape[1] == 0:
        raise DataError(f"{name} is empty: shape {X.shape}")
    if X.shape[2] < 2:
        raise DataError(f"{name} series must have at least 2 time points; got length {X.shape[2]}")
    X = X.astype(np.float32 if X.dtype == np.float32 else np.float64, copy=False)
    if not np.isfinite(X).all():
        raise DataError(f"{name} contains NaN or infinite values; encodings need finite series")
    return X


class PlanCache:
    """Per-(length, device, dtype) constants of a module, built once by ``build(length)``.

    The constants depend only on the series length (segment bounds, percentile ranks), so a
    module accepts any length and moves with its input to any device.
    """

    def __init__(self, build):
        self._build = build
        self._plans: dict[tuple[int, str, torch.dtype], Any] = {}

    def get(self, length: int, device: torch.device, dtype: torch.dtype) -> dict[str, Any]:
        key = (length, str(device), dtype)
        if key not in self._plans:
            self._plans[key] = {
                k: _to_tensor(v, device, dtype) for k, v in self._build(length).items()
            }
        return self._plans[key]


def _to_tensor(value: Any, device: torch.device, dtype: torch.dtype) -> Any:
    """Float arrays take the data's dtype, int arrays stay int, other values stay as they are."""
    if not isinstance(value, np.ndarray):
        return value
    return torch.as_tensor(value, device=device, dtype=dtype if value.dtype.kind == "f" else None)


# ------------------------------------------------------------------------ transformers


class EncodingTransformer(TransformerMixin, BaseEstimator):
    """scikit-learn face of an encoding module.

    Subclasses set ``_param_names`` and implement ``to_module``. ``fit`` is stateless apart
    from validation and the input geometry (``n_channels_in_``, ``n_timestamps_in_``,
    ``output_size_``); ``transform`` returns float32 ``(n, c, S, S)`` (``(n, c, S)`` for PAA)
    computed in the input's precision.
    """

    def to_module(self) -> torch.nn.Module:  # pragma: no cover - overridden
        raise TypeError(f"{type(self).__name__} does not define to_module")

    def fit(self, X: Any, y: Any = None) -> EncodingTransformer:
        """Validate the parameters and ``X`` and record the input geometry.

        Parameters
        ----------
        X : array-like of shape (n, c, L) or (n, L)
            Training series.
        y : ignored

        Returns
        -------
        self
        """
        module = self.to_module()
        X = as_series_array(X)
        self.n_channels_in_ = X.shape[1]
        self.n_timestamps_in_ = X.shape[2]
        self.output_size_ = module.output_size(X.shape[2])
        return self

    def transform(self, X: Any) -> np.ndarray:
        """Encode ``X``.

        Parameters
        ----------
        X : array-like of shape (n, c, L) or (n, L)
            Series with the channel count and length seen in ``fit``.

        Returns
        -------
        ndarray of float32
            ``(n, c, S, S)`` images (``(n, c, S)`` for PAA).
        """
        check_is_fitted(self, "n_channels_in_")
        X = as_series_array(X)
        if X.shape[1] != self.n_channels_in_ or X.shape[2] != self.n_timestamps_in_:
            raise DataError(
                f"X has {X.shape[1]} channels of length {X.shape[2]}; {type(self).__name__} "
                f"was fitted on {self.n_channels_in_} channels of length {self.n_timestamps_in_}"
            )
        module = self.to_module()
        n, c, length = X.shape
        rows = X.reshape(n * c, length)
        out = []
        with torch.no_grad():
            for i in range(0, n * c, TRANSFORM_CHUNK):
                chunk = torch.from_numpy(np.ascontiguousarray(rows[i : i + TRANSFORM_CHUNK]))
                out.append(module(chunk)[:, 0].numpy().astype(np.float32, copy=False))
        result = np.concatenate(out, axis=0)
        return result.reshape(n, c, *result.shape[1:])

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.three_d_array = True
        tags.input_tags.two_d_array = True
        tags.requires_fit = True
        return tags
