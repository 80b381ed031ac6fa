"""Piecewise aggregate approximation (PAA): the mean of consecutive segments of a series.

Used by the Gramian angular fields of seed 000 (section 3.7.2: a 50-point Fz series is
reduced to 25 points before encoding) and by the MTF's image aggregation.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from assemblykit.encode._base import (
    EncodingTransformer,
    PlanCache,
    as_series_tensor,
    check_bool,
    check_size_param,
    resolve_size,
    segment_indicator,
    segmentation,
)
from assemblykit.errors import ConfigError
from assemblykit.registry import ENCODINGS


def paa_plan(
    n_timestamps: int,
    window_size: int | float | None,
    output_size: int | float | None,
    overlapping: bool,
) -> dict[str, Any]:
    """Segment indicator and sizes for a series of ``n_timestamps`` points.

    Follows pyts: ``window_size`` wins when both are given; ``output_size`` implies a window of
    ``ceil(L / output_size)`` points. Returns ``{"identity": bool, "indicator": (S, L),
    "counts": (S,)}``.
    """
    if window_size is not None:
        window = resolve_size("window_size", window_size, n_timestamps)
        n_segments = None
    else:
        n_segments = resolve_size("output_size", output_size, n_timestamps)
        window, remainder = divmod(n_timestamps, n_segments)
        window += remainder != 0
    if window == 1:
        return {"identity": True, "size": n_timestamps}
    start, end = segmentation(n_timestamps, window, overlapping, n_segments)
    return {
        "identity": False,
        "size": len(start),
        "indicator": segment_indicator(start, end, n_timestamps),
        "counts": (end - start).astype(np.float64),
    }


def paa(x: torch.Tensor, plan: dict[str, Any]) -> torch.Tensor:
    """Segment means of ``x`` (..., L) -> (..., S) with a plan from :func:`paa_plan`."""
    if plan["identity"]:
        return x
    # Sums by a 0/1 matmul, then one division: a segment of equal values keeps its value
    # exactly (GAF with sample_range=None relies on values staying within [-1, 1]).
    return (x @ plan["indicator"].T) / plan["counts"]


class PAAModule(nn.Module):
    """Batched piecewise aggregate approximation.

    Parameters
    ----------
    window_size : int, float or None, default=1
        Points per segment; a float is a fraction of the series length (``ceil(f * L)``).
        Takes precedence over ``output_size``. 1 returns the input unchanged.
    output_size : int, float or None, default=None
        Number of segments (used when ``window_size`` is None).
    overlapping : bool, default=True
        When the length is not a multiple of the window: if True every segment has
        ``window_size`` points and neighbours overlap; if False segments of unequal size tile
        the series.

    Shapes: ``(n, c, L)`` or ``(n, L)`` -> ``(n, c, S)``.
    """

    def __init__(
        self,
        window_size: int | float | None = 1,
        output_size: int | float | None = None,
        overlapping: bool = True,
    ):
        super().__init__()
        if window_size is None and output_size is None:
            raise ConfigError("window_size and output_size cannot both be None; got None, None")
        check_size_param("window_size", window_size, allow_none=True)
        check_size_param("output_size", output_size, allow_none=True)
        check_bool("overlapping", overlapping)
        self.window_size = window_size
        self.output_size_param = output_size
        self.overlapping = bool(overlapping)
        self._plans = PlanCache(self._plan)

    def _plan(self, n_timestamps: int) -> dict:
        return paa_plan(n_timestamps, self.window_size, self.output_size_param, self.overlapping)

    def output_size(self, n_timestamps: int) -> int:
        """Number of segments for series of ``n_timestamps`` points."""
        return self._plan(n_timestamps)["size"]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        rows, (n, c) = as_series_tensor(x)
        plan = self._plans.get(rows.shape[-1], rows.device, rows.dtype)
        return paa(rows, plan).reshape(n, c, -1)

    def extra_repr(self) -> str:
        return (
            f"window_size={self.window_size}, output_size={self.output_size_param}, "
            f"overlapping={self.overlapping}"
        )


class PiecewiseAggregateApproximation(EncodingTransformer):
    """Piecewise aggregate approximation as a scikit-learn transformer.

    Parameters
    ----------
    window_size : int, float or None, default=1
        Points per segment (float: fraction of the length). Takes precedence over
        ``output_size``.
    output_size : int, float or None, default=None
        Number of segments, used when ``window_size`` is None.
    overlapping : bool, default=True
        Equal-size overlapping segments (True) or unequal tiling segments (False).

    Attributes
    ----------
    n_channels_in_, n_timestamps_in_ : int
        Input geometry seen in ``fit``.
    output_size_ : int
        Number of segments S; ``transform`` returns ``(n, c, S)`` float32.
    """

    def __init__(
        self,
        *,
        window_size: int | float | None = 1,
        output_size: int | float | None = None,
        overlapping: bool = True,
    ):
        self.window_size = window_size
        self.output_size = output_size
        self.overlapping = overlapping

    def to_module(self) -> PAAModule:
        """The equivalent :class:`PAAModule`."""
        return PAAModule(self.window_size, self.output_size, self.overlapping)

    def transform(self, X: Any) -> np.ndarray:
        """Segment means of ``X``: ``(n, c, L)`` or ``(n, L)`` -> ``(n, c, S)`` float32."""
        return super().transform(X)


@ENCODINGS.register("paa", kind="series")
def _make_paa(**params: Any) -> PiecewiseAggregateApproximation:
    """Piecewise aggregate approximation (segment means)."""
    return PiecewiseAggregateApproximation(**params)
