"""Gramian angular summation and difference fields (seed 000, sections 3.7.2-3.7.3, eq. 3-4).

The series is reduced by PAA to ``image_size`` points, min-max scaled per series into
``sample_range`` (the values are read as ``cos(phi)``), and the field is
``cos(phi_i + phi_j) = x_i x_j - sqrt(1 - x_i^2) sqrt(1 - x_j^2)`` (GASF) or
``sin(phi_i - phi_j) = sqrt(1 - x_i^2) x_j - x_i sqrt(1 - x_j^2)`` (GADF).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from assemblykit.encode._base import (
    EncodingTransformer,
    PlanCache,
    as_series_tensor,
    check_bool,
    check_choice,
    check_size_param,
    is_real,
    resolve_size,
)
from assemblykit.encode._paa import paa, paa_plan
from assemblykit.errors import ConfigError, DataError
from assemblykit.registry import ENCODINGS

METHODS = ("summation", "difference")
_METHOD_ALIASES = {"s": "summation", "d": "difference"}


def check_sample_range(sample_range: Any) -> None:
    """``None`` or a pair ``(a, b)`` with ``-1 <= a < b <= 1``."""
    if sample_range is None:
        return
    ok = (
        isinstance(sample_range, (tuple, list))
        and len(sample_range) == 2
        and all(is_real(v) for v in sample_range)
        and -1 <= sample_range[0] < sample_range[1] <= 1
    )
    if not ok:
        raise ConfigError(
            f"sample_range must be None or a pair (a, b) with -1 <= a < b <= 1; got {sample_range!r}"
        )


def min_max_scale(x: torch.Tensor, sample_range: tuple[float, float]) -> torch.Tensor:
    """Per-row min-max scaling into ``sample_range``, as scikit-learn's ``MinMaxScaler``.

    A row whose range is below ``10 eps`` counts as constant (range 1), as scikit-learn's
    ``_handle_zeros_in_scale`` does, and maps to ``sample_range[0]`` exactly.

    Points in the upper half are measured from the maximum (``high - (max - x) scale``) and
    the others from the minimum, so the extremes land exactly on ``low`` and ``high``. That
    costs nothing in float64 (pyts agrees to 1e-16) but matters in float32: ``sin(phi) =
    sqrt(1 - x^2)`` turns a one-ulp miss of 1.0 (6e-8) into an error of 3.5e-4.
    """
    low, high = (torch.as_tensor(v, dtype=x.dtype, device=x.device) for v in sample_range)
    data_min = x.amin(dim=-1, keepdim=True)
    data_max = x.amax(dim=-1, keepdim=True)
    data_range = data_max - data_min
    constant = data_range < 10 * torch.finfo(x.dtype).eps
    data_range = torch.where(constant, torch.ones_like(data_range), data_range)
    scale = (high - low) / data_range
    from_min = x - data_min
    from_max = data_max - x
    upper = (from_max < from_min) & ~constant
    scaled = torch.where(upper, high - from_max * scale, low + from_min * scale)
    # A constant row is exactly ``low`` (its "range" is PAA rounding noise).
    return torch.where(constant, low, scaled)


def gramian_angular_field(cos: torch.Tensor, method: str) -> torch.Tensor:
    """GASF or GADF of rows of cosines in [-1, 1]: (rows, S) -> (rows, S, S)."""
    sin = torch.sqrt(torch.clamp(1 - cos**2, 0, 1))
    # Both fields are rank-2 products: [cos, sin] [cos, -sin]^T (summation) and
    # [sin, cos] [cos, -sin]^T (difference); one batched matmul beats broadcast outer
    # products and runs as a GEMM on GPU.
    right = torch.stack([cos, -sin], dim=1)  # (rows, 2, S)
    left = torch.stack([cos, sin] if method == "summation" else [sin, cos], dim=2)
    return torch.bmm(left, right)


class GramianAngularFieldModule(nn.Module):
    """Batched Gramian angular field.

    Parameters
    ----------
    image_size : int or float, default=1.0
        Image side S (float: fraction of the length, ``ceil(f * L)``); the series is reduced
        to S points by PAA first.
    sample_range : (float, float) or None, default=(-1, 1)
        Per-series min-max target range; None uses the values as they are (they must then lie
        in [-1, 1]).
    method : {'summation', 'difference'}, default='summation'
        GASF or GADF ('s' and 'd' are accepted, as in pyts).
    overlapping : bool, default=False
        PAA segmentation when S does not divide L.

    Shapes: ``(n, c, L)`` or ``(n, L)`` -> ``(n, c, S, S)``.
    """

    def __init__(
        self,
        image_size: int | float = 1.0,
        sample_range: tuple[float, float] | None = (-1, 1),
        method: str = "summation",
        overlapping: bool = False,
    ):
        super().__init__()
        check_size_param("image_size", image_size)
        check_sample_range(sample_range)
        check_choice("method", _METHOD_ALIASES.get(method, method), METHODS)
        check_bool("overlapping", overlapping)
        self.image_size = image_size
        self.sample_range = None if sample_range is None else tuple(sample_range)
        self.method = _METHOD_ALIASES.get(method, method)
        self.overlapping = bool(overlapping)
        self._plans = PlanCache(self._plan)

    def _plan(self, n_timestamps: int) -> dict:
        size = resolve_size("image_size", self.image_size, n_timestamps)
        return paa_plan(n_timestamps, None, size, self.overlapping)

    def output_size(self, n_timestamps: int) -> int:
        """Image side for series of ``n_timestamps`` points."""
        return self._plan(n_timestamps)["size"]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        rows, (n, c) = as_series_tensor(x)
        reduced = paa(rows, self._plans.get(rows.shape[-1], rows.device, rows.dtype))
        if self.sample_range is None:
            if bool((reduced.amin() < -1) | (reduced.amax() > 1)):
                raise DataError(
                    "with sample_range=None the (PAA-reduced) series must lie in [-1, 1]; got "
                    f"values in [{float(reduced.amin()):.4g}, {float(reduced.amax()):.4g}]"
                )
            cos = reduced
        else:
            cos = min_max_scale(reduced, self.sample_range)
        image = gramian_angular_field(cos, self.method)
        return image.reshape(n, c, *image.shape[1:])

    def extra_repr(self) -> str:
        return (
            f"image_size={self.image_size}, sample_range={self.sample_range}, "
            f"method={self.method!r}, overlapping={self.overlapping}"
        )


class GramianAngularField(EncodingTransformer):
    """Gramian angular summation / difference field as a scikit-learn transformer.

    Parameters
    ----------
    image_size : int or float, default=1.0
        Image side (float: fraction of the length), reached by PAA.
    sample_range : (float, float) or None, default=(-1, 1)
        Per-series min-max target range; None requires values in [-1, 1].
    method : {'summation', 'difference'}, default='summation'
        GASF or GADF.
    overlapping : bool, default=False
        PAA segmentation when the image side does not divide the length.

    Attributes
    ----------
    n_channels_in_, n_timestamps_in_ : int
        Input geometry seen in ``fit``.
    output_size_ : int
        Image side S; ``transform`` returns ``(n, c, S, S)`` float32.
    """

    def __init__(
        self,
        *,
        image_size: int | float = 1.0,
        sample_range: tuple[float, float] | None = (-1, 1),
        method: str = "summation",
        overlapping: bool = False,
    ):
        self.image_size = image_size
        self.sample_range = sample_range
        self.method = method
        self.overlapping = overlapping

    def to_module(self) -> GramianAngularFieldModule:
        """The equivalent :class:`GramianAngularFieldModule`."""
        return GramianAngularFieldModule(
            self.image_size, self.sample_range, self.method, self.overlapping
        )


@ENCODINGS.register("gasf", kind="image")
def _make_gasf(**params: Any) -> GramianAngularField:
    """Gramian angular summation field (PAA, min-max scaling, cos(phi_i + phi_j))."""
    return GramianAngularField(method="summation", **params)


@ENCODINGS.register("gadf", kind="image")
def _make_gadf(**params: Any) -> GramianAngularField:
    """Gramian angular difference field (PAA, min-max scaling, sin(phi_i - phi_j))."""
    return GramianAngularField(method="difference", **params)
