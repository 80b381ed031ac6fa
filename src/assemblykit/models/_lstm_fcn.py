"""LSTM-FCN (Karim, Majumdar, Darabi & Chen, "LSTM fully convolutional networks for time
series classification", IEEE Access 2018), in torch.

The network seed 000 names as its next step (§4.6.3)::

    (n, c, L) --dimension shuffle--> LSTM over c steps of L features (8 cells) -> dropout 0.8
              \\-> conv 128 k8 -> BN -> ReLU -> conv 256 k5 -> BN -> ReLU
                   -> conv 128 k3 -> BN -> ReLU -> global average pooling (128)
    concatenate (8 + 128) -> dense K

The dimension shuffle is the authors' key choice: the LSTM reads a univariate series as *one*
time step of ``L`` features (a multivariate one as ``c`` steps), which made it cheap and,
in their experiments, better than a time-major LSTM. Training as the paper: Adam 1e-3,
batch 128, 2000 epochs, learning rate multiplied by ``1 / 2**(1/3)`` after 100 epochs without
training-loss improvement (floor 1e-4); the best validation epoch is kept.

The attention variant (ALSTM-FCN) is not implemented: with the dimension shuffle a univariate
series gives the attention a single step to weigh.
"""

from __future__ import annotations

from typing import Any

import torch
from skorch.callbacks import LRScheduler
from torch import nn

from assemblykit.errors import ConfigError
from assemblykit.models._torch_base import (
    SeriesNetClassifier,
    int_tuple,
    positive_int,
    probability,
    same_conv1d,
    store_params,
)
from assemblykit.registry import MODELS


class LSTMFCN(nn.Module):
    """``(n, c, L) -> (n, K)``."""

    def __init__(
        self,
        n_channels: int,
        length: int,
        n_classes: int,
        *,
        lstm_units: int = 8,
        lstm_dropout: float = 0.8,
        filters: tuple[int, ...] = (128, 256, 128),
        kernel_sizes: tuple[int, ...] = (8, 5, 3),
    ):
        super().__init__()
        self.lstm = nn.LSTM(length, lstm_units, batch_first=True)
        self.lstm_dropout = nn.Dropout(lstm_dropout)
        layers: list[nn.Module] = []
        width = n_channels
        for out, k in zip(filters, kernel_sizes, strict=True):
            layers += [same_conv1d(width, out, k), nn.BatchNorm1d(out), nn.ReLU()]
            width = out
        self.fcn = nn.Sequential(*layers)
        self.output = nn.Linear(lstm_units + width, n_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # dimension shuffle: x (n, c, L) is read as c time steps of L features
        _, (h, _) = self.lstm(x)  # h: (1, n, units), the last step's hidden state
        a = self.lstm_dropout(h[-1])
        b = self.fcn(x).mean(dim=-1)  # (n, F, L) -> GAP -> (n, F)
        return self.output(torch.cat([a, b], dim=1))


class LSTMFCNClassifier(SeriesNetClassifier):
    """LSTM-FCN as a scikit-learn classifier.

    Parameters
    ----------
    lstm_units : int, default=8
    lstm_dropout : float, default=0.8
    filters : tuple of int, default=(128, 256, 128)
    kernel_sizes : tuple of int, default=(8, 5, 3)
    lr_patience : int, default=100
        Epochs without training-loss improvement before the learning rate is reduced.
    max_epochs, batch_size, lr, optimizer, patience, monitor, valid_fraction, clip_norm,
    standardize, random_state, device, quick, verbose
        See :class:`~assemblykit.models._torch_base.SeriesNetClassifier`.
    """

    _registry_name = "lstm-fcn"
    _rules = {
        "lstm_units": positive_int,
        "lstm_dropout": probability,
        "filters": int_tuple,
        "kernel_sizes": int_tuple,
        "lr_patience": positive_int,
    }

    def __init__(
        self,
        *,
        lstm_units: int = 8,
        lstm_dropout: float = 0.8,
        filters: tuple[int, ...] = (128, 256, 128),
        kernel_sizes: tuple[int, ...] = (8, 5, 3),
        lr_patience: int = 100,
        max_epochs: int = 2000,
        batch_size: int = 128,
        lr: float | None = 1e-3,
        optimizer: str = "adam",
        patience: int | None = None,
        monitor: str = "valid_loss",
        valid_fraction: float = 0.2,
        clip_norm: float | None = None,
        standardize: bool = True,
        random_state: Any = None,
        device: str = "auto",
        quick: bool = False,
        verbose: int = 0,
    ):
        store_params(self, locals())

    def _build_backbone(self, n_channels: int, length: int, n_classes: int) -> nn.Module:
        if len(self.filters) != len(self.kernel_sizes):
            raise ConfigError(
                f"filters {self.filters!r} and kernel_sizes {self.kernel_sizes!r} must have "
                "the same length"
            )
        return LSTMFCN(
            n_channels,
            length,
            n_classes,
            lstm_units=self.lstm_units,
            lstm_dropout=self.lstm_dropout,
            filters=tuple(self.filters),
            kernel_sizes=tuple(self.kernel_sizes),
        )

    def _extra_callbacks(self) -> list[Any]:
        return [
            (
                "reduce_lr",
                LRScheduler(
                    policy=torch.optim.lr_scheduler.ReduceLROnPlateau,
                    monitor="train_loss",
                    factor=1 / 2 ** (1 / 3),
                    patience=self.lr_patience,
                    min_lr=1e-4,
                ),
            )
        ]


@MODELS.register("lstm-fcn", kind="classifier", family="baseline", seed="strong")
def lstm_fcn(**params: Any) -> LSTMFCNClassifier:
    """LSTM-FCN (Karim et al. 2018), the hybrid seed 000 proposes as future work."""
    return LSTMFCNClassifier(**params)
