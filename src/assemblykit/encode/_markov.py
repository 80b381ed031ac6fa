"""Markov transition field (seed 000, section 3.7.4).

Each series is quantised into ``n_bins`` states; ``W[p, q]`` is the per-series frequency of a
transition from state ``p`` to state ``q`` between consecutive points (rows normalised to
sum to one), and the field is ``M_ij = W[state(x_i), state(x_j)]``, averaged over PAA
segments down to ``image_size`` x ``image_size``.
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
    check_choice,
    check_size_param,
    is_int,
    percentile_last_axis,
    resolve_size,
)
from assemblykit.encode._paa import paa_plan
from assemblykit.errors import ConfigError
from assemblykit.registry import ENCODINGS

STRATEGIES = ("quantile", "uniform", "normal")

# pyts's KBinsDiscretizer drops a quantile edge that lies within this distance of the next
# one (so repeated values do not create empty bins).
_EQUAL_EDGE_ATOL = 1e-8


def bin_edges(x: torch.Tensor, n_bins: int, strategy: str) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-row bin edges ``(rows, n_bins - 1)`` and a mask of the edges in use.

    'quantile': the ``k / n_bins`` percentiles of each series (numpy's linear method);
    'uniform': ``n_bins`` equal-width bins between each series' min and max;
    'normal': the ``k / n_bins`` quantiles of N(0, 1), the same for every series.

    Pass float64 ``x`` for pyts's tie semantics: a quantile edge whose float64 virtual index
    misses an integer (``9 * (1/9) = 0.999...``) lies an ulp below a data point in float64
    but rounds onto it in float32, which would move that point to another state.
    """
    rows = x.shape[0]
    if strategy == "normal":
        from scipy.special import ndtri  # scipy's norm.ppf is ndtri

        edges_np = ndtri(np.linspace(0, 1, n_bins + 1)[1:-1])
        edges = torch.as_tensor(edges_np, dtype=x.dtype, device=x.device).expand(rows, -1)
        return edges, torch.ones_like(edges, dtype=torch.bool)
    if strategy == "uniform":
        low = x.amin(dim=-1, keepdim=True)
        step = (x.amax(dim=-1, keepdim=True) - low) / n_bins
        k = torch.arange(1, n_bins, dtype=x.dtype, device=x.device)
        # numba's linspace: start + i * ((stop - start) / (num - 1))
        edges = low + k * step
        return edges, torch.ones_like(edges, dtype=torch.bool)
    edges = percentile_last_axis(x, np.linspace(0, 100, n_bins + 1)[1:-1])
    keep = torch.ones_like(edges, dtype=torch.bool)
    if n_bins > 2:
        keep[:, :-1] = (edges[:, 1:] - edges[:, :-1]).abs() > _EQUAL_EDGE_ATOL
    return edges, keep


def digitize(x: torch.Tensor, edges: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
    """State of each point: the number of kept edges strictly below it, (rows, L) int64.

    This is ``searchsorted(edges, x, side='left')`` on the kept (sorted) edges, as pyts does.
    """
    below = (edges[:, None, :] < x[:, :, None]) & keep[:, None, :]
    return below.sum(dim=-1)


def transition_matrix(states: torch.Tensor, n_bins: int, dtype: torch.dtype) -> torch.Tensor:
    """Row-normalised transition frequencies ``(rows, n_bins, n_bins)``; empty rows stay 0."""
    rows = states.shape[0]
    pair = states[:, :-1] * n_bins + states[:, 1:]
    counts = torch.zeros(rows, n_bins * n_bins, dtype=dtype, device=states.device)
    counts.scatter_add_(1, pair, torch.ones_like(pair, dtype=dtype))
    counts = counts.reshape(rows, n_bins, n_bins)
    totals = counts.sum(dim=2, keepdim=True)
    return counts / torch.where(totals == 0, torch.ones_like(totals), totals)


def markov_transition_field_plan(n_timestamps: int, image_size: int | float, overlapping: bool):
    """Segments that average the L x L field down to S x S (pyts's aggregation)."""
    size = resolve_size("image_size", image_size, n_timestamps)
    return paa_plan(n_timestamps, None, size, overlapping)


class MarkovTransitionFieldModule(nn.Module):
    """Batched Markov transition field.

    Parameters
    ----------
    image_size : int or float, default=1.0
        Image side S (float: fraction of the length); the L x L field is averaged over
        PAA segments when S < L.
    n_bins : int, default=8
        Number of states (>= 2).
    strategy : {'quantile', 'uniform', 'normal'}, default='quantile'
        Bin edges: per-series quantiles, per-series equal widths, or standard-normal quantiles.
    overlapping : bool, default=False
        Segmentation when S does not divide L.

    Shapes: ``(n, c, L)`` or ``(n, L)`` -> ``(n, c, S, S)``.
    """

    def __init__(
        self,
        image_size: int | float = 1.0,
        n_bins: int = 8,
        strategy: str = "quantile",
        overlapping: bool = False,
    ):
        super().__init__()
        check_size_param("image_size", image_size)
        if not is_int(n_bins) or n_bins < 2:
            raise ConfigError(f"n_bins must be an int >= 2; got {n_bins!r}")
        check_choice("strategy", strategy, STRATEGIES)
        check_bool("overlapping", overlapping)
        self.image_size = image_size
        self.n_bins = int(n_bins)
        self.strategy = strategy
        self.overlapping = bool(overlapping)
        self._plans = PlanCache(self._plan)

    def _plan(self, n_timestamps: int) -> dict:
        return markov_transition_field_plan(n_timestamps, self.image_size, self.overlapping)

    def output_size(self, n_timestamps: int) -> int:
        """Image side for series of ``n_timestamps`` points."""
        return self._plan(n_timestamps)["size"]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        rows, (n, c) = as_series_tensor(x)
        plan = self._plans.get(rows.shape[-1], rows.device, rows.dtype)
        # The states are integer decisions: they are taken in float64 whatever the input
        # precision (see bin_edges); the field itself is computed in the input dtype.
        exact = rows.to(torch.float64)
        edges, keep = bin_edges(exact, self.n_bins, self.strategy)
        states = digitize(exact, edges, keep)
        transitions = transition_matrix(states, self.n_bins, rows.dtype)
        onehot = nn.functional.one_hot(states, self.n_bins).to(rows.dtype)  # (rows, L, Q)
        if plan["identity"]:
            occupancy = onehot
            image = occupancy @ transitions @ occupancy.transpose(1, 2)
        else:
            # The mean of W[state_a, state_b] over segment j x segment k is
            # (P W P^T)_jk / (|j| |k|) with P_jq = #points of segment j in state q:
            # no L x L field is formed.
            occupancy = plan["indicator"] @ onehot  # (rows, S, Q)
            image = occupancy @ transitions @ occupancy.transpose(1, 2)
            image = image / (plan["counts"][:, None] * plan["counts"][None, :])
        return image.reshape(n, c, *image.shape[1:])

    def extra_repr(self) -> str:
        return (
            f"image_size={self.image_size}, n_bins={self.n_bins}, strategy={self.strategy!r}, "
            f"overlapping={self.overlapping}"
        )


class MarkovTransitionField(EncodingTransformer):
    """Markov transition field as a scikit-learn transformer.

    Parameters
    ----------
    image_size : int or float, default=1.0
        Image side (float: fraction of the length).
    n_bins : int, default=8
        Number of quantisation states (pyts >= 0.14 default).
    strategy : {'quantile', 'uniform', 'normal'}, default='quantile'
        How bin edges are chosen.
    overlapping : bool, default=False
        Segmentation when the image side does not divide the length.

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
        n_bins: int = 8,
        strategy: str = "quantile",
        overlapping: bool = False,
    ):
        self.image_size = image_size
        self.n_bins = n_bins
        self.strategy = strategy
        self.overlapping = overlapping

    def to_module(self) -> MarkovTransitionFieldModule:
        """The equivalent :class:`MarkovTransitionFieldModule`."""
        return MarkovTransitionFieldModule(
            self.image_size, self.n_bins, self.strategy, self.overlapping
        )


@ENCODINGS.register("mtf", kind="image")
def _make_mtf(**params: Any) -> MarkovTransitionField:
    """Markov transition field (quantised transition frequencies between time points)."""
    return MarkovTransitionField(**params)
