"""1-D convolutional baselines of seed 004 (Table 5): a plain 1D-CNN and a TCN.

Seed 004 names these baselines without their configurations; the ones here are the usual
published forms, stated so that a table can be regenerated:

``cnn1d``
    ``(n, c, L) -> [conv k -> BN -> ReLU -> max-pool 2] x 3 (64, 64, 128 filters, k = 5)
    -> global average pool -> dropout 0.3 -> dense 64 -> ReLU -> dense K``. The pools are
    skipped once the sequence is down to one step, so short series work too.
``tcn`` (Bai, Kolter & Koltun 2018, "An empirical evaluation of generic convolutional and
    recurrent networks for sequence modeling")
    Residual blocks of two dilated *causal* convolutions (kernel 3, 64 channels, dilations
    1, 2, 4, 8; each conv -> ReLU -> dropout 0.2; a 1x1 conv on the skip path when the width
    changes), then global average pooling over time (rather than the last step, whose
    receptive field of 61 steps would see only the end of a 500-step trajectory) -> dense K.
    The original's weight normalisation is left out; gradient clipping keeps training
    stable.

Both train with Adam 1e-3, cross-entropy, batch 16, 50 epochs and gradient clipping 1.0, the
seed-004 protocol that all its baselines shared.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from assemblykit.models._torch_base import (
    SeriesNetClassifier,
    int_tuple,
    positive_int,
    probability,
    same_conv1d,
    store_params,
)
from assemblykit.registry import MODELS


class CNN1d(nn.Module):
    """``(n, c, L) -> (n, K)`` plain 1-D CNN with global average pooling."""

    def __init__(
        self,
        n_channels: int,
        n_classes: int,
        *,
        filters: tuple[int, ...] = (64, 64, 128),
        kernel_size: int = 5,
        dense_units: int = 64,
        dropout: float = 0.3,
    ):
        super().__init__()
        blocks = []
        width = n_channels
        for out in filters:
            blocks.append(
                nn.Sequential(
                    same_conv1d(width, out, kernel_size),
                    nn.BatchNorm1d(out),
                    nn.ReLU(),
                )
            )
            width = out
        self.blocks = nn.ModuleList(blocks)
        self.pool = nn.MaxPool1d(2)
        self.head = nn.Sequential(
            nn.Dropout(dropout), nn.Linear(width, dense_units), nn.ReLU(),
            nn.Linear(dense_units, n_classes),
        )  # fmt: skip

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for block in self.blocks:
            x = block(x)
            if x.shape[-1] >= 2:
                x = self.pool(x)  # (n, F, L) -> (n, F, L // 2)
        return self.head(x.mean(dim=-1))  # GAP (n, F) -> (n, K)


class CausalConv1d(nn.Conv1d):
    """Conv1d that pads only on the left, so output ``t`` sees inputs ``<= t``."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, dilation: int):
        super().__init__(in_channels, out_channels, kernel_size, dilation=dilation)
        self.left = (kernel_size - 1) * dilation

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(nn.functional.pad(x, (self.left, 0)))


class TemporalBlock(nn.Module):
    """Bai et al.'s residual block: two dilated causal convs with ReLU and dropout."""

    def __init__(self, in_ch: int, out_ch: int, kernel_size: int, dilation: int, dropout: float):
        super().__init__()
        self.net = nn.Sequential(
            CausalConv1d(in_ch, out_ch, kernel_size, dilation), nn.ReLU(), nn.Dropout(dropout),
            CausalConv1d(out_ch, out_ch, kernel_size, dilation), nn.ReLU(), nn.Dropout(dropout),
        )  # fmt: skip
        self.skip = nn.Conv1d(in_ch, out_ch, 1) if in_ch != out_ch else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.net(x) + self.skip(x))


class TCN(nn.Module):
    """``(n, c, L) -> (n, K)`` temporal convolutional network (dilations ``2**i``)."""

    def __init__(
        self,
        n_channels: int,
        n_classes: int,
        *,
        channels: tuple[int, ...] = (64, 64, 64, 64),
        kernel_size: int = 3,
        dropout: float = 0.2,
    ):
        super().__init__()
        blocks = []
        width = n_channels
        for i, out in enumerate(channels):
            blocks.append(TemporalBlock(width, out, kernel_size, 2**i, dropout))
            width = out
        self.blocks = nn.Sequential(*blocks)
        self.output = nn.Linear(width, n_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.output(self.blocks(x).mean(dim=-1))  # (n, F, L) -> GAP -> (n, K)


class CNN1dClassifier(SeriesNetClassifier):
    """:class:`CNN1d` as a scikit-learn classifier (seed 004 baseline).

    Parameters
    ----------
    filters : tuple of int, default=(64, 64, 128)
    kernel_size : int, default=5
    dense_units : int, default=64
    dropout : float, default=0.3
    max_epochs, batch_size, lr, optimizer, patience, monitor, valid_fraction, clip_norm,
    standardize, random_state, device, quick, verbose
        See :class:`~assemblykit.models._torch_base.SeriesNetClassifier`.
    """

    _registry_name = "cnn1d"
    _rules = {
        "filters": int_tuple,
        "kernel_size": positive_int,
        "dense_units": positive_int,
        "dropout": probability,
    }

    def __init__(
        self,
        *,
        filters: tuple[int, ...] = (64, 64, 128),
        kernel_size: int = 5,
        dense_units: int = 64,
        dropout: float = 0.3,
        max_epochs: int = 50,
        batch_size: int = 16,
        lr: float | None = 1e-3,
        optimizer: str = "adam",
        patience: int | None = None,
        monitor: str = "valid_acc",
        valid_fraction: float = 0.2,
        clip_norm: float | None = 1.0,
        standardize: bool = True,
        random_state: Any = None,
        device: str = "auto",
        quick: bool = False,
        verbose: int = 0,
    ):
        store_params(self, locals())

    def _build_backbone(self, n_channels: int, length: int, n_classes: int) -> nn.Module:
        return CNN1d(
            n_channels, n_classes, filters=tuple(self.filters), kernel_size=self.kernel_size,
            dense_units=self.dense_units, dropout=self.dropout,
        )  # fmt: skip


class TCNClassifier(SeriesNetClassifier):
    """:class:`TCN` as a scikit-learn classifier (seed 004 baseline).

    Parameters
    ----------
    channels : tuple of int, default=(64, 64, 64, 64)
        Width of each residual block; block ``i`` has dilation ``2**i``.
    kernel_size : int, default=3
    dropout : float, default=0.2
    max_epochs, batch_size, lr, optimizer, patience, monitor, valid_fraction, clip_norm,
    standardize, random_state, device, quick, verbose
        See :class:`~assemblykit.models._torch_base.SeriesNetClassifier`.
    """

    _registry_name = "tcn"
    _rules = {"channels": int_tuple, "kernel_size": positive_int, "dropout": probability}

    def __init__(
        self,
        *,
        channels: tuple[int, ...] = (64, 64, 64, 64),
        kernel_size: int = 3,
        dropout: float = 0.2,
        max_epochs: int = 50,
        batch_size: int = 16,
        lr: float | None = 1e-3,
        optimizer: str = "adam",
        patience: int | None = None,
        monitor: str = "valid_acc",
        valid_fraction: float = 0.2,
        clip_norm: float | None = 1.0,
        standardize: bool = True,
        random_state: Any = None,
        device: str = "auto",
        quick: bool = False,
        verbose: int = 0,
    ):
        store_params(self, locals())

    def _build_backbone(self, n_channels: int, length: int, n_classes: int) -> nn.Module:
        return TCN(
            n_channels, n_classes, channels=tuple(self.channels), kernel_size=self.kernel_size,
            dropout=self.dropout,
        )  # fmt: skip


@MODELS.register("cnn1d", kind="classifier", family="conv1d", seed="004")
def cnn1d(**params: Any) -> CNN1dClassifier:
    """Plain 1-D CNN baseline (seed 004 Table 5)."""
    return CNN1dClassifier(**params)


@MODELS.register("tcn", kind="classifier", family="conv1d", seed="004")
def tcn(**params: Any) -> TCNClassifier:
    """Temporal convolutional network baseline (Bai et al. 2018; seed 004 Table 5)."""
    return TCNClassifier(**params)
