"""Seed 000's image CNNs: a series->image encoding inside the graph, then a small ConvNet.

Raw force series go in, so a saved model carries its encoding (RP, GASF, GADF or MTF)::

    (n, c, L) -> z-score -> encoding -> (n, c, S, S)
      -> [conv k x k (same padding) -> ReLU -> max-pool 2 -> dropout] x len(conv_channels)
      -> flatten -> [dense 128 -> ReLU -> dropout] x 2 -> dense K (scores)

``head="softmax"`` trains the scores with cross-entropy; ``head="l2svm"`` makes the output layer
a linear SVM (Tang 2013): squared hinge on one-vs-rest ``±1`` targets plus the L2 kernel
regulariser ``kernel_l2 * sum(W**2)`` of Keras' ``kernel_regularizer=l2(0.01)``.

What seed 000 (Abdullah et al., BtB connector mating) states, and what we chose where it is
silent:

============  =====================================================================
RP            Table 7: squared hinge + L2(0.01) on the output layer; Adam, batch 32,
              420 epochs with early stopping; SGD, batch 20, 600 epochs. Softmax head:
              cross-entropy (epochs and batch not stated: Adam's 32 / 420 used).
              Architecture not stated: GADF's two conv blocks with 3x3 kernels.
GASF          PAA to 25 points (``image_size=0.5``: half of the 50-step series, so
              other lengths scale alike), early-stopping tolerance 40 epochs, dropouts 0.2 and
              0.34, L2 regulariser on the second dense layer. Epochs/batch not stated:
              GADF's Table 4 values (250, 20).
GADF          PAA (to 25, as GASF), 2x2 conv kernels, two max-pool layers, dropouts
              0.2, 0.2, 0.3, two dense layers of 128 ReLU; Table 4: cross-entropy, Adam
              1e-3, L2(0.01), batch 20, 250 epochs (early stopping).
MTF           50x50 images (no PAA), three 3x3 conv + three 2x2 max-pool layers,
              dropouts 0.3, 0.4, 0.2; Table 5: cross-entropy, Adam 1e-3, L2(0.01),
              batch 20, 350 epochs (no early stopping mentioned: ``patience=None``).
              The text's "three layers of 128, 135, 135" dense units is garbled; the two
              dense layers of 128 of the other variants are used.
============  =====================================================================

The RP is the unthresholded distance matrix (the encoding's default; the paper's images are
grayscale). Conv widths (32, 64, 64 filters) are not given in the paper; they are the usual Keras
choices. Padding is "same" so that small images (25x25) survive two or three pools.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from assemblykit.errors import ConfigError
from assemblykit.models._torch_base import (
    SeriesClassifierGraph,
    SeriesNetClassifier,
    SquaredHinge,
    int_tuple,
    nonneg_real,
    one_of,
    optional,
    positive_int,
    prob_tuple,
    store_params,
)
from assemblykit.registry import ENCODINGS, MODELS

# ``quick=True`` encodes series longer than this after PAA to this length (images of at most
# 64 x 64); the paper configuration (quick=False) encodes the series as given.
QUICK_MAX_LENGTH = 64

HEADS = ("softmax", "l2svm")
L2_LAYERS = ("output", "dense", "none")


class SameConv2d(nn.Module):
    """Conv2d with TensorFlow's "same" padding (an even kernel pads one more at the end)."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int):
        super().__init__()
        total = kernel_size - 1
        before, after = total // 2, total - total // 2
        self.pad = nn.ZeroPad2d((before, after, before, after))
        self.conv = nn.Conv2d(in_channels, out_channels, kernel_size)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(self.pad(x))


class ImageCNN(nn.Module):
    """ConvNet on encoded images: ``(n, C, H, W) -> (n, K)`` scores.

    Parameters
    ----------
    in_channels : int
        Image channels (one per series channel).
    image_shape : (int, int)
        ``(H, W)``, used to size the first dense layer.
    n_classes : int
    conv_channels : tuple of int
        Filters of each conv block (conv -> ReLU -> max-pool -> dropout).
    kernel_size : int
    pool_size : int
    conv_dropouts : tuple of float
        Dropout after each conv block (0 = none); shorter tuples are padded with 0.
    dense_units : tuple of int
    dense_dropouts : tuple of float
        Dropout after each dense layer.
    kernel_l2 : float
        Weight of the ``sum(W**2)`` penalty on ``l2_layer``.
    l2_layer : {"output", "dense", "none"}
        ``"output"``: the output layer (the L2-SVM); ``"dense"``: the last hidden dense layer.
    """

    def __init__(
        self,
        in_channels: int,
        image_shape: tuple[int, int],
        n_classes: int,
        *,
        conv_channels: tuple[int, ...] = (32, 64),
        kernel_size: int = 3,
        pool_size: int = 2,
        conv_dropouts: tuple[float, ...] = (),
        dense_units: tuple[int, ...] = (128, 128),
        dense_dropouts: tuple[float, ...] = (),
        kernel_l2: float = 0.0,
        l2_layer: str = "output",
    ):
        super().__init__()
        blocks: list[nn.Module] = []
        channels = in_channels
        for i, width in enumerate(conv_channels):
            p = conv_dropouts[i] if i < len(conv_dropouts) else 0.0
            blocks += [
                SameConv2d(channels, width, kernel_size),
                nn.ReLU(),
                # ceil_mode keeps a 1-pixel border instead of dropping it (and a 1x1 map alive)
                nn.MaxPool2d(pool_size, ceil_mode=True),
                nn.Dropout(p),
            ]
            channels = width
        self.features = nn.Sequential(*blocks)
        with torch.no_grad():
            flat = self.features(torch.zeros(1, in_channels, *image_shape)).numel()
        dense: list[nn.Module] = []
        width_in = flat
        for i, width in enumerate(dense_units):
            p = dense_dropouts[i] if i < len(dense_dropouts) else 0.0
            dense += [nn.Linear(width_in, width), nn.ReLU(), nn.Dropout(p)]
            width_in = width
        self.dense = nn.Sequential(nn.Flatten(), *dense)
        self.output = nn.Linear(width_in, n_classes)
        self.kernel_l2 = float(kernel_l2)
        self.l2_layer = l2_layer

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # x: (n, C, H, W) -> features (n, F, h, w) -> dense (n, 128) -> scores (n, K)
        return self.output(self.dense(self.features(x)))

    def penalty(self) -> torch.Tensor:
        if self.kernel_l2 == 0.0 or self.l2_layer == "none":
            return torch.zeros((), device=self.output.weight.device)
        layer = self.output
        if self.l2_layer == "dense":
            hidden = [m for m in self.dense if isinstance(m, nn.Linear)]
            layer = hidden[-1] if hidden else self.output
        # Keras' l2(a) kernel regulariser: a * sum(W**2) (weights only, not the bias)
        return self.kernel_l2 * layer.weight.square().sum()


class ImageCNNClassifier(SeriesNetClassifier):
    """Series classifier: encoding (``encoding``) + :class:`ImageCNN`, trained with skorch.

    Parameters
    ----------
    encoding : {"rp", "gasf", "gadf", "mtf"}
        Name in :data:`assemblykit.registry.ENCODINGS`; its ``to_module()`` runs in the graph.
    encoding_params : dict or None
        Parameters of the encoding (e.g. ``{"image_size": 25}`` for PAA to 25 points).
    head : {"softmax", "l2svm"}
        Cross-entropy on softmax, or squared hinge (L2-SVM).
    conv_channels, kernel_size, pool_size, conv_dropouts, dense_units, dense_dropouts
        See :class:`ImageCNN`.
    kernel_l2 : float, default=0.01
        Keras ``l2`` kernel-regulariser weight.
    l2_layer : {"output", "dense", "none"} or None
        Where the regulariser sits; None: the output layer for ``l2svm`` (seed 000 §4.1), the
        second dense layer for ``softmax`` (seed 000 §4.2).
    max_epochs, batch_size, lr, optimizer, patience, monitor, valid_fraction, clip_norm,
    standardize, random_state, device, quick, verbose
        See :class:`~assemblykit.models._torch_base.SeriesNetClassifier`.
    """

    _rules = {
        "encoding": lambda v: isinstance(v, str) and bool(v),
        "encoding_params": lambda v: v is None or isinstance(v, dict),
        "head": one_of(*HEADS),
        "conv_channels": int_tuple,
        "kernel_size": positive_int,
        "pool_size": positive_int,
        "conv_dropouts": prob_tuple,
        "dense_units": int_tuple,
        "dense_dropouts": prob_tuple,
        "kernel_l2": nonneg_real,
        "l2_layer": optional(one_of(*L2_LAYERS)),
    }
    _rules["encoding"].__doc__ = "an encoding name"
    _rules["encoding_params"].__doc__ = "a dict or None"
    _min_length = 2

    def __init__(
        self,
        *,
        encoding: str = "rp",
        encoding_params: dict[str, Any] | None = None,
        head: str = "softmax",
        conv_channels: tuple[int, ...] = (32, 64),
        kernel_size: int = 3,
        pool_size: int = 2,
        conv_dropouts: tuple[float, ...] = (0.2, 0.2),
        dense_units: tuple[int, ...] = (128, 128),
        dense_dropouts: tuple[float, ...] = (0.3, 0.0),
        kernel_l2: float = 0.01,
        l2_layer: str | None = None,
        max_epochs: int = 420,
        batch_size: int = 32,
        lr: float | None = None,
        optimizer: str = "adam",
        patience: int | None = 40,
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

    def registry_name(self) -> str:
        return f"{self.encoding}-cnn"

    def _build_encoder(self) -> nn.Module:
        encoding = ENCODINGS.create(self.encoding, **(self.encoding_params or {}))
        return encoding.to_module() if hasattr(encoding, "to_module") else encoding

    def build_graph(self, n_channels: int, length: int, n_classes: int):
        for drops, layers in (
            ("conv_dropouts", "conv_channels"),
            ("dense_dropouts", "dense_units"),
        ):
            if len(getattr(self, drops)) > len(getattr(self, layers)):
                raise ConfigError(
                    f"{drops} has {len(getattr(self, drops))} entries but {layers} only "
                    f"{len(getattr(self, layers))}; give at most one dropout per layer"
                )
        encoder = self._build_encoder()
        if self.quick and length > QUICK_MAX_LENGTH:
            # Quick (CPU demo) runs shorten long series by PAA before encoding: image side,
            # and with it the first dense layer, grow with the square of the length.
            from assemblykit.encode import PAAModule

            encoder = nn.Sequential(
                PAAModule(window_size=None, output_size=QUICK_MAX_LENGTH), encoder
            )
        with torch.no_grad():
            image = encoder(torch.randn(1, n_channels, length))  # (1, c, S, S)
        backbone = ImageCNN(
            image.shape[1],
            tuple(image.shape[2:]),
            n_classes,
            conv_channels=tuple(self.conv_channels),
            kernel_size=self.kernel_size,
            pool_size=self.pool_size,
            conv_dropouts=tuple(self.conv_dropouts),
            dense_units=tuple(self.dense_units),
            dense_dropouts=tuple(self.dense_dropouts),
            kernel_l2=self.kernel_l2,
            l2_layer=self.l2_layer or ("output" if self.head == "l2svm" else "dense"),
        )
        return SeriesClassifierGraph(n_channels, backbone, encoder)

    def _criterion(self) -> nn.Module:
        return SquaredHinge() if self.head == "l2svm" else nn.CrossEntropyLoss()


# Variants as data (timm-style): seed 000's per-encoding settings, see the module docstring.
IMAGE_CNN_VARIANTS: dict[str, dict[str, Any]] = {
    "rp": dict(
        encoding="rp",
        conv_channels=(32, 64),
        kernel_size=3,
        conv_dropouts=(0.2, 0.2),
        dense_dropouts=(0.3, 0.0),
        max_epochs=420,
        batch_size=32,
        patience=40,
    ),
    "gasf": dict(
        encoding="gasf",
        encoding_params={"image_size": 0.5},
        conv_channels=(32, 64),
        kernel_size=3,
        conv_dropouts=(0.2, 0.34),
        dense_dropouts=(0.0, 0.0),
        max_epochs=250,
        batch_size=20,
        patience=40,
    ),
    "gadf": dict(
        encoding="gadf",
        encoding_params={"image_size": 0.5},
        conv_channels=(32, 64),
        kernel_size=2,
        conv_dropouts=(0.2, 0.2),
        dense_dropouts=(0.3, 0.0),
        max_epochs=250,
        batch_size=20,
        patience=40,
    ),
    "mtf": dict(
        encoding="mtf",
        conv_channels=(32, 64, 64),
        kernel_size=3,
        conv_dropouts=(0.3, 0.4, 0.2),
        dense_dropouts=(0.0, 0.0),
        max_epochs=350,
        batch_size=20,
        patience=None,
    ),
}

# seed 000 Table 7: the RP L2-SVM was tuned twice, with Adam and with SGD.
RP_L2SVM_TABLE7: dict[str, dict[str, Any]] = {
    "adam": dict(batch_size=32, max_epochs=420, patience=40),
    "sgd": dict(batch_size=20, max_epochs=600, patience=None),
}


def _variant(name: str, params: dict[str, Any]) -> ImageCNNClassifier:
    config = dict(IMAGE_CNN_VARIANTS[name])
    if name == "rp" and params.get("head") == "l2svm":
        config.update(RP_L2SVM_TABLE7.get(params.get("optimizer", "adam"), {}))
    config.update(params)
    return ImageCNNClassifier(**config)


@MODELS.register("rp-cnn", kind="classifier", family="image-cnn", seed="000")
def rp_cnn(**params: Any) -> ImageCNNClassifier:
    """Recurrence plot + CNN (seed 000 §4.1), softmax or L2-SVM head."""
    return _variant("rp", params)


@MODELS.register("gasf-cnn", kind="classifier", family="image-cnn", seed="000")
def gasf_cnn(**params: Any) -> ImageCNNClassifier:
    """Gramian angular summation field (PAA to 25) + CNN (seed 000 §4.2)."""
    return _variant("gasf", params)


@MODELS.register("gadf-cnn", kind="classifier", family="image-cnn", seed="000")
def gadf_cnn(**params: Any) -> ImageCNNClassifier:
    """Gramian angular difference field (PAA to 25) + CNN (seed 000 §3.7.3, Table 4)."""
    return _variant("gadf", params)


@MODELS.register("mtf-cnn", kind="classifier", family="image-cnn", seed="000")
def mtf_cnn(**params: Any) -> ImageCNNClassifier:
    """Markov transition field + CNN (seed 000 §3.7.4, Table 5)."""
    return _variant("mtf", params)
