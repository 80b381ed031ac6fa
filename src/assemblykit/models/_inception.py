"""InceptionTime (Ismail Fawaz et al., "InceptionTime: finding AlexNet for time series
classification", Data Min. Knowl. Disc. 2020), in torch.

One Inception network::

    (n, c, L) -> [Inception module] x depth, a residual shortcut every 3 modules
      -> global average pooling -> dense K

    Inception module: bottleneck 1x1 conv (32; only when the input has > 1 channel, as in the
    authors' code) -> three convs of kernels 40, 20, 10 ("same" padding, 32 filters each), in
    parallel with max-pool 3 -> 1x1 conv (32); concatenate (128) -> BN -> ReLU.
    Shortcut: 1x1 conv + BN of the block input, added, ReLU.

InceptionTime is an ensemble of ``n_ensemble`` (5) such networks with different random
initialisations whose softmax outputs are averaged. Here the members are trained side by side
on the same mini-batches, each on its own cross-entropy (the loss is the mean of the member
losses, so no gradient couples them); predictions average the member probabilities.

Training as the paper: Adam 1e-3, batch 64, 1500 epochs, learning rate halved when the
training loss has not improved for 50 epochs (floor 1e-4); the best epoch on the validation
loss is kept (the paper kept the best training loss, having no validation split).
"""

from __future__ import annotations

from typing import Any

import torch
from skorch.callbacks import LRScheduler
from torch import nn

from assemblykit.models._torch_base import (
    SeriesNetClassifier,
    int_tuple,
    positive_int,
    same_conv1d,
    store_params,
)
from assemblykit.registry import MODELS


class InceptionModule(nn.Module):
    """``(n, C_in, L) -> (n, 4 * filters, L)``."""

    def __init__(
        self, in_channels: int, filters: int, kernel_sizes: tuple[int, ...], bottleneck: int
    ):
        super().__init__()
        use_bottleneck = bottleneck > 0 and in_channels > 1
        self.bottleneck = (
            nn.Conv1d(in_channels, bottleneck, 1, bias=False) if use_bottleneck else nn.Identity()
        )
        width = bottleneck if use_bottleneck else in_channels
        self.convs = nn.ModuleList(same_conv1d(width, filters, k, bias=False) for k in kernel_sizes)
        self.pool_branch = nn.Sequential(
            nn.MaxPool1d(3, stride=1, padding=1), nn.Conv1d(in_channels, filters, 1, bias=False)
        )
        self.bn = nn.BatchNorm1d(filters * (len(kernel_sizes) + 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = self.bottleneck(x)
        branches = [conv(z) for conv in self.convs] + [self.pool_branch(x)]
        return torch.relu(self.bn(torch.cat(branches, dim=1)))


class InceptionNetwork(nn.Module):
    """One Inception network: ``(n, c, L) -> (n, K)``."""

    def __init__(
        self,
        n_channels: int,
        n_classes: int,
        *,
        depth: int = 6,
        filters: int = 32,
        kernel_sizes: tuple[int, ...] = (40, 20, 10),
        bottleneck: int = 32,
        residual_every: int = 3,
    ):
        super().__init__()
        width = filters * (len(kernel_sizes) + 1)
        self.blocks = nn.ModuleList()
        self.shortcuts = nn.ModuleDict()
        channels, res_channels = n_channels, n_channels
        for d in range(depth):
            self.blocks.append(InceptionModule(channels, filters, kernel_sizes, bottleneck))
            channels = width
            if residual_every and d % residual_every == residual_every - 1:
                self.shortcuts[str(d)] = nn.Sequential(
                    nn.Conv1d(res_channels, width, 1, bias=False), nn.BatchNorm1d(width)
                )
                res_channels = width
        self.output = nn.Linear(width, n_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        residual = x
        for d, module in enumerate(self.blocks):
            x = module(x)
            if str(d) in self.shortcuts:
                x = torch.relu(x + self.shortcuts[str(d)](residual))
                residual = x
        return self.output(x.mean(dim=-1))  # GAP over time -> (n, K)


class InceptionEnsemble(nn.Module):
    """``n_members`` independent :class:`InceptionNetwork`: ``(n, c, L) -> (n, m, K)``."""

    def __init__(self, n_channels: int, n_classes: int, n_members: int, **network: Any):
        super().__init__()
        self.members = nn.ModuleList(
            InceptionNetwork(n_channels, n_classes, **network) for _ in range(n_members)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.stack([member(x) for member in self.members], dim=1)


class InceptionTimeClassifier(SeriesNetClassifier):
    """InceptionTime as a scikit-learn classifier.

    Parameters
    ----------
    n_ensemble : int, default=5
        Ensemble members.
    depth : int, default=6
    filters : int, default=32
        Filters per branch (a module outputs ``4 * filters`` channels).
    kernel_sizes : tuple of int, default=(40, 20, 10)
    bottleneck : int, default=32
        Bottleneck width (0: none).
    residual_every : int, default=3
    lr_patience : int, default=50
        Epochs without training-loss improvement before the learning rate is halved.
    max_epochs, batch_size, lr, optimizer, patience, monitor, valid_fraction, clip_norm,
    standardize, random_state, device, quick, verbose
        See :class:`~assemblykit.models._torch_base.SeriesNetClassifier`.
    """

    _registry_name = "inceptiontime"
    _rules = {
        "n_ensemble": positive_int,
        "depth": positive_int,
        "filters": positive_int,
        "kernel_sizes": int_tuple,
        "bottleneck": lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0,
        "residual_every": lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0,
        "lr_patience": positive_int,
    }
    _rules["bottleneck"].__doc__ = "an int >= 0"
    _rules["residual_every"].__doc__ = "an int >= 0"

    def __init__(
        self,
        *,
        n_ensemble: int = 5,
        depth: int = 6,
        filters: int = 32,
        kernel_sizes: tuple[int, ...] = (40, 20, 10),
        bottleneck: int = 32,
        residual_every: int = 3,
        lr_patience: int = 50,
        max_epochs: int = 1500,
        batch_size: int = 64,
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
        return InceptionEnsemble(
            n_channels,
            n_classes,
            self.n_ensemble,
            depth=self.depth,
            filters=self.filters,
            kernel_sizes=tuple(self.kernel_sizes),
            bottleneck=self.bottleneck,
            residual_every=self.residual_every,
        )

    def _extra_callbacks(self) -> list[Any]:
        return [
            (
                "reduce_lr",
                LRScheduler(
                    policy=torch.optim.lr_scheduler.ReduceLROnPlateau,
                    monitor="train_loss",
                    factor=0.5,
                    patience=self.lr_patience,
                    min_lr=1e-4,
                ),
            )
        ]


@MODELS.register("inceptiontime", kind="classifier", family="baseline", seed="strong")
def inceptiontime(**params: Any) -> InceptionTimeClassifier:
    """InceptionTime ensemble (Ismail Fawaz et al. 2020)."""
    return InceptionTimeClassifier(**params)
