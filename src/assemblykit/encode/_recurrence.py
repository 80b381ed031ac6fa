"""Recurrence plot (seed 000, section 3.7.1, eq. 2).

``R_ij = theta(eps - ||s_i - s_j||)`` where ``s_i = (x_i, x_{i+tau}, ..., x_{i+(m-1)tau})`` is
the delay embedding of the series (dimension ``m``, time delay ``tau``). Without a threshold
the image is the distance matrix itself, as in pyts.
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
    check_size_param,
    is_real,
    percentile_last_axis,
    resolve_size,
)
from assemblykit.errors import ConfigError, DataError
from assemblykit.registry import ENCODINGS

THRESHOLDS = ("point", "distance")


def recurrence_plot_plan(n_timestamps: int, dimension: int | float, time_delay: int | float):
    """Resolved embedding ``(dimension, time_delay, n_trajectories)`` for a length."""
    dim = resolve_size("dimension", dimension, n_timestamps)
    delay = resolve_size("time_delay", time_delay, n_timestamps)
    n_trajectories = n_timestamps - (dim - 1) * delay
    if n_trajectories < 1:
        raise DataError(
            f"series of length {n_timestamps} are too short for dimension={dim} and "
            f"time_delay={delay}: the delay embedding needs L - (dimension - 1) * time_delay "
            f">= 1 points"
        )
    return {"dimension": dim, "time_delay": delay, "size": n_trajectories}


def trajectory_distances(x: torch.Tensor, dimension: int, time_delay: int) -> torch.Tensor:
    """Euclidean distances between delay-embedded states: (rows, L) -> (rows, m, m).

    The squared differences are summed coordinate by coordinate in order, as pyts's kernel
    does (and ``|x_i - x_j|`` for dimension 1), so thresholded plots flip no pixel against
    pyts in float64. One output buffer and one scratch buffer (fresh pages cost more than the
    arithmetic here): no (rows, m, m, dimension) intermediate.
    """
    m = x.shape[-1] - (dimension - 1) * time_delay
    if x.requires_grad and torch.is_grad_enabled():  # out= buffers record no autograd graph
        coords = [x[:, d * time_delay : d * time_delay + m] for d in range(dimension)]
        diffs = [c[:, :, None] - c[:, None, :] for c in coords]
        if dimension == 1:
            return diffs[0].abs()
        total = diffs[0] * diffs[0]
        for diff in diffs[1:]:
            total = total + diff * diff
        return total.sqrt()
    out = torch.empty(x.shape[0], m, m, dtype=x.dtype, device=x.device)
    first = x[:, :m]
    torch.sub(first[:, :, None], first[:, None, :], out=out)
    if dimension == 1:
        return out.abs_()
    out.mul_(out)
    scratch = torch.empty_like(out)
    for d in range(1, dimension):
        coord = x[:, d * time_delay : d * time_delay + m]
        torch.sub(coord[:, :, None], coord[:, None, :], out=scratch)
        out.add_(scratch.mul_(scratch))
    return out.sqrt_()


class RecurrencePlotModule(nn.Module):
    """Batched recurrence plot.

    Parameters
    ----------
    dimension : int or float, default=1
        Embedding dimension ``m`` (float: fraction of the length).
    time_delay : int or float, default=1
        Delay ``tau`` between embedding coordinates (float: fraction of the length).
    threshold : None, 'point', 'distance' or float, default=None
        None: the distance matrix. 'point': per series, the ``percentage``-th percentile of its
        distances. 'distance': per series, ``percentage`` % of its largest distance. A float
        > 0: that distance. Pixels are 1 where the distance is strictly below it.
    percentage : float, default=10
        Percent in [0, 100] used by 'point' and 'distance'.

    Shapes: ``(n, c, L)`` or ``(n, L)`` -> ``(n, c, m', m')`` with
    ``m' = L - (m - 1) tau``.
    """

    def __init__(
        self,
        dimension: int | float = 1,
        time_delay: int | float = 1,
        threshold: str | float | None = None,
        percentage: float = 10,
    ):
        super().__init__()
        check_size_param("dimension", dimension)
        check_size_param("time_delay", time_delay)
        if threshold is not None and not (isinstance(threshold, str) and threshold in THRESHOLDS):
            if not is_real(threshold) or not np.isfinite(threshold) or threshold <= 0:
                raise ConfigError(
                    "threshold must be None, 'point', 'distance' or a finite number > 0; "
                    f"got {threshold!r}"
                )
        if not is_real(percentage) or not 0 <= percentage <= 100:
            raise ConfigError(f"percentage must be a number in [0, 100]; got {percentage!r}")
        self.dimension = dimension
        self.time_delay = time_delay
        self.threshold = threshold
        self.percentage = percentage
        self._plans = PlanCache(self._plan)

    def _plan(self, n_timestamps: int) -> dict:
        return recurrence_plot_plan(n_timestamps, self.dimension, self.time_delay)

    def output_size(self, n_timestamps: int) -> int:
        """Image side for series of ``n_timestamps`` points."""
        return self._plan(n_timestamps)["size"]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        rows, (n, c) = as_series_tensor(x)
        plan = self._plans.get(rows.shape[-1], rows.device, rows.dtype)
        dim, delay = plan["dimension"], plan["time_delay"]
        dist = trajectory_distances(rows, dim, delay)
        if self.threshold is not None:
            if self.threshold == "point":
                flat = dist.reshape(dist.shape[0], -1)
                eps = percentile_last_axis(flat, np.array([self.percentage]))[:, :, None]
            elif self.threshold == "distance":
                eps = (self.percentage / 100) * dist.amax(dim=(1, 2), keepdim=True)
            else:
                eps = float(self.threshold)
            # theta(eps - d) with theta(0) = 0: strictly closer than the threshold
            recurrent = torch.lt(dist, eps)
            dist = recurrent.to(dist.dtype) if dist.requires_grad else dist.copy_(recurrent)
        return dist.reshape(n, c, *dist.shape[1:])

    def extra_repr(self) -> str:
        return (
            f"dimension={self.dimension}, time_delay={self.time_delay}, "
            f"threshold={self.threshold!r}, percentage={self.percentage}"
        )


class RecurrencePlot(EncodingTransformer):
    """Recurrence plot as a scikit-learn transformer.

    Parameters
    ----------
    dimension : int or float, default=1
        Embedding dimension (float: fraction of the length).
    time_delay : int or float, default=1
        Embedding delay (float: fraction of the length).
    threshold : None, 'point', 'distance' or float, default=None
        How distances become recurrences; None keeps the distances (see
        :class:`RecurrencePlotModule`).
    percentage : float, default=10
        Percent in [0, 100] for 'point' and 'distance'.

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
        dimension: int | float = 1,
        time_delay: int | float = 1,
        threshold: str | float | None = None,
        percentage: float = 10,
    ):
        self.dimension = dimension
        self.time_delay = time_delay
        self.threshold = threshold
        self.percentage = percentage

    def to_module(self) -> RecurrencePlotModule:
        """The equivalent :class:`RecurrencePlotModule`."""
        return RecurrencePlotModule(
            self.dimension, self.time_delay, self.threshold, self.percentage
        )


@ENCODINGS.register("rp", kind="image")
def _make_rp(**params: Any) -> RecurrencePlot:
    """Recurrence plot (distances or thresholded recurrences of the delay embedding)."""
    return RecurrencePlot(**params)
