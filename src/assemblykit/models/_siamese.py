"""Seed 003's Deep Siamese Neural Network (DSNN): reference vs deviation images -> (Δx, Δy).

One shared encoder turns every camera image into ``K`` features; per camera the deviation and
the reference features are concatenated (deviation first, seed 003 §3.2.3); a head regresses
the offset the robot still has to move::

    images (n, 12, H, W) = [ref cam_x RGB, ref cam_y RGB, dev cam_x RGB, dev cam_y RGB]
      -> 4n images (3, H, W) -> /255, resize to S x S, z-score per RGB channel
      -> encoder (shared): timm trunk -> global max pool -> FC C-2K-K        -> (4n, K)
      -> per camera [dev, ref] -> (n, 2 * 2K)      (2K per camera pair; two cameras: 4K)
      -> head "fc":   FC in-K/2-K/4-16-2                                      -> (n, 2)
         head "lstm": LSTM in->K -> LSTM K->K/2 over the alignment steps, FC K/2-K/4-16-2

More cameras work alike: ``6 * m`` channels, the ``m`` reference images first (RGB each), then
the ``m`` deviation images in the same camera order (:data:`IMAGE_LAYOUT` for ``m = 2``).

Encoders (:data:`ENCODERS`): ``"resnetsed50"`` is timm's ResNet with the SE-D attention layer
(:class:`SEDModule`) passed as its bottleneck's ``attn_layer``; ``"resnet50"`` the same ResNet
without attention; ``"vgg16"`` timm's VGG. A named configuration (:data:`CONFIGS`) sets their
size: ``"paper"`` is ResNet-50 / VGG-16 at 224 px with ``K = 1024`` (seed 003 §3.2); ``"cpu"``
a ResNet-26-deep, 4x narrower network at 96 px with ``K = 128``; ``"tiny"`` one bottleneck
per stage at 32 px with ``K = 32`` (tests). The resolved configuration is stored with a saved
model.

Sequences. Offline every sample is a sequence of one alignment step unless ``fit`` /
``predict`` get ``sequence_ids``: samples sharing an id, in their order in the arrays, are the
successive steps of one iterative alignment (a task passes e.g. ``Dataset.groups`` when its
recorder logged trials step by step). The LSTM is unidirectional, so the prediction at step
``t`` depends only on steps ``<= t``; at run time :meth:`DSNNRegressor.predict_step` carries
the hidden state from one control cycle to the next and equals the offline prediction.

Autoencoder pre-training (seed 003 §3.2.2, Fig. 6a): :func:`pretrain_autoencoder` trains the
encoder with a transposed-convolution decoder (no attention in the decoder) to reconstruct
single camera images (MSE); ``pretrain_epochs > 0`` runs it before the Siamese training.

Choices where seed 003 is silent or inconsistent:

- The text pools the 7x7x2048 block "into 1x1x4K" and compresses it with FC 4K-2K-K; with
  ``K = 1024`` ResNet-50 gives 2048 = 2K channels. The projection here is FC ``C-2K-K`` for the
  trunk's ``C`` output channels (ReLU between, linear output).
- SE-D: each SE fully connected layer becomes a depthwise 1x1 conv followed by a pointwise 1x1
  conv and BN; ReLU after the first, sigmoid gate after the second; reduction 16 as SE.
- VGG-16 (paper config) keeps timm's 4096-unit conv-MLP ``pre_logits`` so that its size is
  that of the VGG-16 of Table 2 (145 M); the small configs drop it.
- The paper trains with SGD (and LSTM learning rate 1e-4); Adam with 1e-4 is the default here
  because plain SGD at that rate barely moves a network trained from scratch.
- Targets are z-scored inside the graph (buffers); predictions come out in the targets' scale
  (the paper scales ±2.6 mm to [0, 1]; whatever scale the targets have is kept).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable
from math import ceil
from pathlib import Path
from typing import Any

import numpy as np
import skorch
import torch
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted
from skorch.callbacks import EarlyStopping, GradientNormClipping
from skorch.helper import predefined_split
from torch import nn
from torch.nn import functional as F

from assemblykit.errors import ConfigError, DataError, FormatError
from assemblykit.models import _persist
from assemblykit.models._torch_base import (
    _COMMON_RULES,
    _OPTIMIZERS,
    QUICK_MAX_EPOCHS,
    QUICK_PATIENCE,
    _plain,
    _RecordLR,
    check_params,
    count_parameters,
    nonneg_real,
    one_of,
    optional,
    positive_int,
    positive_real,
    resolve_device,
    store_params,
)
from assemblykit.registry import MODELS

#: Channel layout of the image input for two cameras (the mpcc scene writes it).
IMAGE_LAYOUT = (
    "ref_cam_x_r", "ref_cam_x_g", "ref_cam_x_b", "ref_cam_y_r", "ref_cam_y_g", "ref_cam_y_b",
    "dev_cam_x_r", "dev_cam_x_g", "dev_cam_x_b", "dev_cam_y_r", "dev_cam_y_g", "dev_cam_y_b",
)  # fmt: skip
#: ``quick=True`` caps the autoencoder pre-training at this many epochs.
QUICK_PRETRAIN_EPOCHS = 5
#: Smallest image side the encoders accept (five stride-2 stages).
MIN_IMAGE_SIZE = 32
SAVED_KIND = "torch-siamese"

_VGG16 = (64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512, "M")


def _scale_vgg(cfg: tuple, divisor: int) -> tuple:
    return tuple(v if v == "M" else max(4, v // divisor) for v in cfg)


@dataclasses.dataclass(frozen=True)
class SiameseConfig:
    """Size of a DSNN: encoder widths, feature length, image side, decoder widths.

    Parameters
    ----------
    name : str
    n_features : int
        ``K``, the feature length of one image.
    image_size : int
        Images are resized to ``image_size x image_size`` inside the graph.
    resnet_layers, resnet_channels : tuple of int
        Bottlenecks per stage and stage widths (timm ``ResNet(layers=, channels=)``; the output
        has ``4 * channels[-1]`` channels).
    vgg_cfg : tuple
        timm ``VGG(cfg=)``: conv widths and ``"M"`` (max pool).
    vgg_pre_logits : bool
        Keep VGG's 4096-unit conv-MLP after the conv trunk.
    se_rd_ratio : float
        SE-D reduction ratio (channels of the squeezed vector / channels).
    decoder_channels : tuple of int
        Five transposed-conv stage widths of the pre-training decoder (coarse to fine).
    """

    name: str
    n_features: int
    image_size: int
    resnet_layers: tuple[int, ...]
    resnet_channels: tuple[int, ...]
    vgg_cfg: tuple
    vgg_pre_logits: bool
    se_rd_ratio: float
    decoder_channels: tuple[int, ...]


CONFIGS: dict[str, SiameseConfig] = {
    # seed 003 §3.2: ResNet-50 (timm's resnet50 layers), 224 x 224 x 3, K = 1024
    "paper": SiameseConfig(
        "paper", 1024, 224, (3, 4, 6, 3), (64, 128, 256, 512), _VGG16, True, 1 / 16,
        (256, 128, 64, 32, 16),
    ),
    # a CPU run in minutes: ResNet-26 depth, 4x narrower stages, 96 px, K = 128
    "cpu": SiameseConfig(
        "cpu", 128, 96, (2, 2, 2, 2), (16, 32, 64, 128), _scale_vgg(_VGG16, 8), False, 1 / 16,
        (64, 32, 16, 8, 8),
    ),
    # unit tests: one bottleneck per stage, 32 px, K = 32
    "tiny": SiameseConfig(
        "tiny", 32, 32, (1, 1, 1, 1), (4, 8, 8, 8), (8, "M", 8, "M", 16, "M", 16, "M", 16, "M"),
        False, 1 / 4, (16, 8, 8, 4, 4),
    ),
}  # fmt: skip


def resolve_config(config: str, quick: bool = False) -> SiameseConfig:
    """The :class:`SiameseConfig` named ``config``; ``"auto"`` is ``"cpu"`` when ``quick`` else
    ``"paper"``."""
    name = ("cpu" if quick else "paper") if config == "auto" else config
    try:
        return CONFIGS[name]
    except KeyError:
        raise ConfigError(
            f"config must be 'auto' or one of {sorted(CONFIGS)}; got {config!r}"
        ) from None


# ------------------------------------------------------------------------------ SE-D


class DepthwiseSeparable1x1(nn.Module):
    """Depthwise 1x1 conv (one weight per channel), pointwise 1x1 conv, BN, optional act."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        *,
        norm_layer: type[nn.Module] = nn.BatchNorm2d,
        act_layer: type[nn.Module] | None = nn.ReLU,
        device=None,
        dtype=None,
    ):
        super().__init__()
        dd = {"device": device, "dtype": dtype}
        self.depthwise = nn.Conv2d(
            in_channels, in_channels, 1, groups=in_channels, bias=False, **dd
        )
        self.pointwise = nn.Conv2d(in_channels, out_channels, 1, bias=False, **dd)
        self.bn = norm_layer(out_channels, **dd)
        self.act = act_layer(inplace=True) if act_layer is not None else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(self.pointwise(self.depthwise(x))))


class SEDModule(nn.Module):
    """SE-D channel attention (seed 003 §3.2.2, Fig. 6c): ``(n, C, H, W) -> (n, C, H, W)``.

    Squeeze-and-excitation whose two fully connected layers are 1x1 depthwise-separable
    convolutions with batch norm: global average pool, ``fc1`` (C -> C_r, BN, ReLU), ``fc2``
    (C_r -> C, BN), sigmoid, scale the input channels. The signature is timm's attention-layer
    one (channels first, ``device``/``dtype`` keywords), so it plugs into timm's ResNet as
    ``block_args=dict(attn_layer=SEDModule)``.

    Parameters
    ----------
    channels : int
    rd_ratio : float, default=1/16
        Reduction ratio; ``C_r`` is rounded to a multiple of ``rd_divisor`` as in timm's SE.
    rd_channels : int or None
        ``C_r`` explicitly.
    rd_divisor : int, default=8
    """

    def __init__(
        self,
        channels: int,
        rd_ratio: float = 1 / 16,
        rd_channels: int | None = None,
        rd_divisor: int = 8,
        device=None,
        dtype=None,
    ):
        super().__init__()
        from timm.layers import make_divisible

        if rd_channels is None:
            rd_channels = make_divisible(channels * rd_ratio, rd_divisor, round_limit=0.0)
        dd = {"device": device, "dtype": dtype}
        self.fc1 = DepthwiseSeparable1x1(channels, rd_channels, act_layer=nn.ReLU, **dd)
        self.fc2 = DepthwiseSeparable1x1(rd_channels, channels, act_layer=None, **dd)
        self.gate = nn.Sigmoid()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = x.mean(dim=(2, 3), keepdim=True)  # (n, C, 1, 1)
        return x * self.gate(self.fc2(self.fc1(s)))


# --------------------------------------------------------------------------- encoders


def _resnet(cfg: SiameseConfig, attention: bool) -> nn.Module:
    from functools import partial

    from timm.models.resnet import Bottleneck, ResNet

    block_args = {"attn_layer": partial(SEDModule, rd_ratio=cfg.se_rd_ratio)} if attention else {}
    # timm's resnet50 is exactly ResNet(Bottleneck, (3, 4, 6, 3)); the config changes sizes only
    model_args = dict(
        block=Bottleneck, layers=cfg.resnet_layers, channels=cfg.resnet_channels,
        block_args=block_args,
    )  # fmt: skip
    return ResNet(**model_args, num_classes=0, global_pool="max")


def _vgg(cfg: SiameseConfig) -> nn.Module:
    from timm.models.vgg import VGG

    model = VGG(cfg=list(cfg.vgg_cfg), num_classes=0, global_pool="max")
    if not cfg.vgg_pre_logits:
        model.pre_logits = nn.Identity()
    return model


#: Encoder name -> trunk builder ``(config) -> timm model`` returning ``(m, C)`` features.
ENCODERS: dict[str, Callable[[SiameseConfig], nn.Module]] = {
    "resnetsed50": lambda cfg: _resnet(cfg, attention=True),
    "resnet50": lambda cfg: _resnet(cfg, attention=False),
    "vgg16": _vgg,
}


def _trunk_features(trunk: nn.Module) -> int:
    pre_logits = getattr(trunk, "pre_logits", None)
    if pre_logits is not None and not isinstance(pre_logits, nn.Identity):
        return int(trunk.head_hidden_size)
    return int(trunk.num_features)


class ImageEncoder(nn.Module):
    """``(m, 3, S, S) -> (m, K)``: a timm trunk with global max pooling, then FC C-2K-K."""

    def __init__(self, name: str, config: SiameseConfig, n_features: int):
        super().__init__()
        self.trunk = ENCODERS[name](config)
        width = _trunk_features(self.trunk)
        self.n_features = n_features
        self.project = nn.Sequential(
            nn.Linear(width, 2 * n_features), nn.ReLU(inplace=True),
            nn.Linear(2 * n_features, n_features),
        )  # fmt: skip

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.project(self.trunk(x))


class ImagePreprocess(nn.Module):
    """uint8 (or [0, 1] float) ``(m, 3, H, W)`` -> resized, per-RGB-channel z-scored float."""

    def __init__(self, image_size: int | None):
        super().__init__()
        self.image_size = image_size
        self.register_buffer("mean", torch.zeros(1, 3, 1, 1))
        self.register_buffer("scale", torch.ones(1, 3, 1, 1))

    def to_unit(self, x: torch.Tensor) -> torch.Tensor:
        x = x.float() / 255.0 if x.dtype == torch.uint8 else x.float()
        size = self.image_size
        if size and tuple(x.shape[-2:]) != (size, size):
            x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False,
                              antialias=True)  # fmt: skip
        return x

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (self.to_unit(x) - self.mean) / self.scale


# ------------------------------------------------------------------------------ heads


def _fc_tail(n_in: int, n_features: int, n_outputs: int) -> nn.Sequential:
    """FC K/2-K/4-16-d (seed 003 §3.2.3), from ``n_in`` (= K/2) inputs."""
    return nn.Sequential(
        nn.Linear(n_in, n_features // 4), nn.ReLU(inplace=True),
        nn.Linear(n_features // 4, 16), nn.ReLU(inplace=True),
        nn.Linear(16, n_outputs),
    )  # fmt: skip


class FCHead(nn.Module):
    """``(B, T, F) -> (B, T, d)``, each step on its own: FC F-K/2-K/4-16-d."""

    def __init__(self, in_features: int, n_features: int, n_outputs: int):
        super().__init__()
        self.first = nn.Sequential(nn.Linear(in_features, n_features // 2), nn.ReLU(inplace=True))
        self.fc = _fc_tail(n_features // 2, n_features, n_outputs)

    def forward(self, seq: torch.Tensor, state: Any = None) -> tuple[torch.Tensor, None]:
        return self.fc(self.first(seq)), None


class LSTMHead(nn.Module):
    """``(B, T, F) -> (B, T, d)``: LSTM F->K, LSTM K->K/2 (causal), FC K/2-K/4-16-d.

    ``state`` is ``((h1, c1), (h2, c2))`` of the two layers (None: zeros).
    """

    def __init__(self, in_features: int, n_features: int, n_outputs: int):
        super().__init__()
        self.lstm1 = nn.LSTM(in_features, n_features, batch_first=True)
        self.lstm2 = nn.LSTM(n_features, n_features // 2, batch_first=True)
        self.fc = _fc_tail(n_features // 2, n_features, n_outputs)

    def forward(self, seq: torch.Tensor, state: Any = None) -> tuple[torch.Tensor, Any]:
        s1, s2 = state if state is not None else (None, None)
        h, s1 = self.lstm1(seq, s1)
        h, s2 = self.lstm2(h, s2)
        return self.fc(h), (s1, s2)


HEADS: dict[str, type[nn.Module]] = {"fc": FCHead, "lstm": LSTMHead}


# ------------------------------------------------------------------------------ graph


class SiameseAligner(nn.Module):
    """Images of one or more alignment steps in, offsets (targets' scale) out.

    ``forward(images, lengths)``: ``images`` ``(B, T, 6m, H, W)`` (sequences padded to ``T``
    steps; ``lengths`` ``(B,)`` valid steps) or ``(B, 6m, H, W)`` (one step) ->
    ``(B, T, d)`` or ``(B, d)``. :meth:`step` runs one control cycle with a carried state.
    """

    def __init__(
        self,
        encoder: str,
        head: str,
        config: SiameseConfig,
        *,
        n_features: int,
        image_size: int | None,
        n_cameras: int = 2,
        n_outputs: int = 2,
    ):
        super().__init__()
        self.n_cameras = n_cameras
        self.preprocess = ImagePreprocess(image_size)
        self.encoder = ImageEncoder(encoder, config, n_features)
        self.head = HEADS[head](2 * n_cameras * n_features, n_features, n_outputs)
        self.register_buffer("target_mean", torch.zeros(n_outputs))
        self.register_buffer("target_scale", torch.ones(n_outputs))

    def features(self, images: torch.Tensor) -> torch.Tensor:
        """``(B, 6m, H, W) -> (B, m * 2K)``: per camera [deviation, reference] features."""
        b, c, h, w = images.shape
        m = self.n_cameras
        # one batch through the one encoder: reference and deviation share every weight
        z = self.encoder(self.preprocess(images.reshape(b * 2 * m, 3, h, w)))
        z = z.reshape(b, 2, m, -1)  # (B, ref/dev, camera, K)
        return torch.stack((z[:, 1], z[:, 0]), dim=2).reshape(b, -1)

    def _sequence_features(self, images: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        b, t = images.shape[:2]
        valid = (torch.arange(t, device=images.device)[None, :] < lengths[:, None]).reshape(-1)
        flat = images.reshape(b * t, *images.shape[2:])
        z = self.features(flat[valid])
        out = z.new_zeros(b * t, z.shape[1])
        out[valid] = z
        return out.reshape(b, t, -1)

    def forward(self, images: torch.Tensor, lengths: torch.Tensor | None = None) -> torch.Tensor:
        single = images.ndim == 4
        if single:
            images = images[:, None]
        if lengths is None:
            lengths = torch.full((images.shape[0],), images.shape[1], device=images.device)
        pred, _ = self.head(self._sequence_features(images, lengths.to(images.device)))
        pred = pred * self.target_scale + self.target_mean
        return pred[:, 0] if single else pred

    def step(self, images: torch.Tensor, state: Any = None) -> tuple[torch.Tensor, Any]:
        """One alignment step: ``(B, 6m, H, W)`` and the previous state -> ``(B, d)``, state."""
        pred, state = self.head(self.features(images)[:, None], state)
        return pred[:, 0] * self.target_scale + self.target_mean, state


def parameter_counts(graph: SiameseAligner) -> dict[str, int]:
    """Trainable parameters of a graph: ``encoder`` (shared, counted once), ``head``, ``total``."""
    return {
        "encoder": count_parameters(graph.encoder),
        "head": count_parameters(graph.head),
        "total": count_parameters(graph),
    }


# -------------------------------------------------------------------- autoencoder


class TransposedConvDecoder(nn.Module):
    """``(m, K) -> (m, 3, H, W)``: FC to a ``H/32 x W/32`` map, five stride-2 transposed
    convolutions (BN + ReLU between; no attention, seed 003 Fig. 6a), resized to ``H x W``."""

    def __init__(self, n_features: int, out_size: tuple[int, int], channels: tuple[int, ...]):
        super().__init__()
        if len(channels) != 5:
            raise ConfigError(f"decoder_channels must have 5 widths; got {channels!r}")
        self.out_size = tuple(out_size)
        self.grid = (ceil(out_size[0] / 32), ceil(out_size[1] / 32))
        self.channels0 = channels[0]
        self.fc = nn.Linear(n_features, channels[0] * self.grid[0] * self.grid[1])
        layers: list[nn.Module] = []
        widths = (*channels, 3)
        for i in range(5):
            layers.append(nn.ConvTranspose2d(widths[i], widths[i + 1], 4, stride=2, padding=1))
            if i < 4:
                layers += [nn.BatchNorm2d(widths[i + 1]), nn.ReLU(inplace=True)]
        self.deconv = nn.Sequential(*layers)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        x = F.relu(self.fc(z)).reshape(-1, self.channels0, *self.grid)
        x = self.deconv(x)
        if tuple(x.shape[-2:]) != self.out_size:
            x = F.interpolate(x, size=self.out_size, mode="bilinear", align_corners=False)
        return x


def pretrain_autoencoder(
    images: Any,
    encoder: ImageEncoder,
    *,
    preprocess: ImagePreprocess | None = None,
    decoder_channels: tuple[int, ...] = (64, 32, 16, 8, 8),
    epochs: int = 10,
    batch_size: int = 32,
    lr: float = 1e-3,
    device: str = "cpu",
    random_state: int | None = None,
    verbose: int = 0,
) -> list[float]:
    """Pre-train ``encoder`` as the encoding half of an autoencoder (reconstruction MSE).

    Parameters
    ----------
    images : array-like of shape (m, 3, H, W)
        Single camera images, uint8 or float in [0, 1].
    encoder : ImageEncoder
        Trained in place (its weights are what pre-training is for; the decoder is dropped).
    preprocess : ImagePreprocess or None
        The graph's preprocessing (resize, z-score); the decoder reconstructs its output.
        None: ``/255`` for uint8, nothing else.
    decoder_channels : tuple of 5 int
    epochs, batch_size : int
    lr : float
        Adam learning rate.
    device : str
    random_state : int or None
        Seeds the decoder's initial weights and the batch order.
    verbose : int
        Print each epoch's loss when > 0.

    Returns
    -------
    list of float
        Mean reconstruction MSE per epoch.
    """
    images = np.asarray(images)
    if images.ndim != 4 or images.shape[1] != 3 or len(images) < 2:
        raise DataError(
            f"images must have shape (m >= 2, 3, H, W) (single RGB camera images); "
            f"got {images.shape}"
        )
    if not (positive_int(epochs) and positive_int(batch_size) and positive_real(lr)):
        raise ConfigError(
            f"epochs and batch_size must be ints >= 1 and lr > 0; got {epochs!r}, "
            f"{batch_size!r}, {lr!r}"
        )
    device = resolve_device(device)
    preprocess = preprocess if preprocess is not None else ImagePreprocess(None)
    preprocess = preprocess.to(device)
    encoder = encoder.to(device)
    rng = np.random.default_rng(random_state)
    with torch.no_grad():
        probe = preprocess(torch.as_tensor(images[:1]).to(device))
    with torch.random.fork_rng(devices=[] if device == "cpu" else None):
        torch.manual_seed(int(rng.integers(np.iinfo(np.int32).max)))
        decoder = TransposedConvDecoder(
            encoder.n_features, tuple(probe.shape[-2:]), tuple(decoder_channels)
        ).to(device)
    params = list(encoder.parameters()) + list(decoder.parameters())
    optimizer = torch.optim.Adam(params, lr=float(lr))
    encoder.train()
    decoder.train()
    n = len(images)
    history: list[float] = []
    for epoch in range(int(epochs)):
        order = rng.permutation(n)
        starts = list(range(0, n, int(batch_size)))
        if n - starts[-1] == 1 and len(starts) > 1:  # a batch of one breaks batch norm
            starts = starts[:-1]
        total, count = 0.0, 0
        for start in starts:
            idx = np.sort(order[start : start + int(batch_size)])
            with torch.no_grad():
                x = preprocess(torch.as_tensor(images[idx]).to(device))
            loss = F.mse_loss(decoder(encoder(x)), x)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += loss.item() * len(idx)
            count += len(idx)
        history.append(total / count)
        if verbose:
            print(f"autoencoder epoch {epoch + 1}/{epochs}: mse {history[-1]:.4f}")
    return history


# ------------------------------------------------------------------------ skorch net


class _SequenceNet(skorch.NeuralNetRegressor):
    """MSE over valid steps only, on the z-scored targets (the graph outputs target units)."""

    def get_loss(self, y_pred, y_true, X=None, training=False):
        y_true = skorch.utils.to_tensor(y_true, device=self.device)
        lengths = skorch.utils.to_tensor(X["lengths"], device=self.device)
        steps = torch.arange(y_pred.shape[1], device=y_pred.device)
        mask = (steps[None, :] < lengths[:, None]).to(y_pred.dtype)
        residual = (y_pred - y_true) / self.module_.target_scale
        return (residual.square().mean(dim=-1) * mask).sum() / mask.sum()


def _silent(*args: Any, **kwargs: Any) -> None:
    """Early stopping's message sink (a module function, so the estimator pickles)."""


# -------------------------------------------------------------------------- inputs


def check_images(images: Any, *, name: str = "images") -> np.ndarray:
    """Validate Siamese image input ``(n, 6m, H, W)`` uint8 or float; return it contiguous."""
    if isinstance(images, torch.Tensor):
        images = images.detach().cpu().numpy()
    images = np.asarray(images)
    if images.ndim != 4 or images.shape[1] == 0 or images.shape[1] % 6:
        raise DataError(
            f"{name} must have shape (n, 6*m, H, W): per sample the m reference camera images "
            f"then the m deviation images, RGB each (two cameras: (n, 12, H, W) = "
            f"[ref cam_x, ref cam_y, dev cam_x, dev cam_y]); got shape {images.shape}"
        )
    if images.shape[0] == 0 or images.shape[2] == 0 or images.shape[3] == 0:
        raise DataError(f"{name} is empty: shape {images.shape}; expected n >= 1 images of H, W >= 1")  # fmt: skip
    if images.dtype != np.uint8:
        if images.dtype == np.bool_ or not (
            np.issubdtype(images.dtype, np.floating) or np.issubdtype(images.dtype, np.integer)
        ):
            raise DataError(f"{name} must be uint8 or float in [0, 1]; got dtype {images.dtype}")
        images = images.astype(np.float32, copy=False)
        if not np.isfinite(images).all():
            raise DataError(f"{name} has NaN or inf")
        lo, hi = float(images.min()), float(images.max())
        if lo < -1e-6 or hi > 1.0 + 1e-6:
            raise DataError(
                f"{name}: float images must be in [0, 1], got values in [{lo:.4g}, {hi:.4g}] "
                "(0-255 images: pass them as uint8)"
            )
    return np.ascontiguousarray(images)


def sequences_per_batch(batch_size: int, lengths: np.ndarray) -> int:
    """Whole sequences per optimiser step so that a batch holds about ``batch_size``
    samples (at least one sequence).

    ``batch_size`` counts samples: counted in sequences, an mpcc episode of 20 deviations
    made a default batch of 16 episodes, i.e. 4 Adam steps per epoch on 1,440 samples, and
    the networks stayed at the training mean (found measuring issue 6).
    """
    mean_len = float(np.mean(lengths)) if len(lengths) else 1.0
    return max(1, int(round(int(batch_size) / max(mean_len, 1.0))))


def sequence_callbacks(
    has_valid: bool, epochs: int, patience: int | None, clip_norm: float | None
) -> list[Any]:
    """The sequence estimators' skorch callbacks: early stopping on ``valid_loss`` (on
    ``train_loss`` without a validation part; no patience: never stops) that restores the
    best epoch's weights, the learning-rate record and optional gradient-norm clipping."""
    callbacks: list[Any] = [
        (
            "best",
            EarlyStopping(
                monitor="valid_loss" if has_valid else "train_loss",
                patience=epochs + 1 if patience is None else int(patience),
                lower_is_better=True,
                load_best=True,
                sink=_silent,
            ),
        ),
        ("record_lr", _RecordLR()),
    ]
    if clip_norm is not None:
        callbacks.append(("clip", GradientNormClipping(float(clip_norm))))
    return callbacks


def make_sequence_net(
    est: Any, net_class: type, module: nn.Module, callbacks: list[Any], **kw: Any
) -> Any:
    """The skorch net of a sequence estimator (``est``'s optimizer, lr, weight decay,
    device, verbosity; ``batch_size`` from ``kw`` or ``est``). The criterion is unused: the
    net's ``get_loss`` is the family's masked loss."""
    optimizer, default_lr = _OPTIMIZERS[est.optimizer]
    return net_class(
        module,
        criterion=nn.MSELoss,
        optimizer=optimizer,
        optimizer__weight_decay=float(est.weight_decay),
        lr=default_lr if est.lr is None else float(est.lr),
        batch_size=int(kw.pop("batch_size", est.batch_size)),
        callbacks=callbacks,
        device=resolve_device(est.device),
        verbose=int(est.verbose),
        **kw,
    )


def hold_out_sequences(
    n_seq: int, valid_fraction: float, rng: np.random.Generator
) -> tuple[np.ndarray | None, np.ndarray]:
    """``(valid, train)`` sequence indices: a random ``valid_fraction`` of whole sequences
    held out (None when that leaves nothing to train on or the fraction is 0)."""
    n_valid = ceil(valid_fraction * n_seq) if valid_fraction > 0 else 0
    order = rng.permutation(n_seq)
    if 1 <= n_valid < n_seq:
        return np.sort(order[:n_valid]), np.sort(order[n_valid:])
    return None, np.arange(n_seq)


def _sequences(n: int, sequence_ids: Any) -> tuple[np.ndarray, np.ndarray]:
    """Sample indices ``(S, T)`` (-1 = padding) and lengths ``(S,)`` of the sequences."""
    if sequence_ids is None:
        return np.arange(n)[:, None], np.ones(n, dtype=np.int64)
    ids = np.asarray(sequence_ids)
    if ids.shape != (n,):
        raise DataError(f"sequence_ids must have shape ({n},); got {ids.shape}")
    _, first, inverse = np.unique(ids, return_index=True, return_inverse=True)
    order = np.argsort(first)  # sequences in order of first appearance
    members = [np.flatnonzero(inverse == k) for k in order]
    lengths = np.array([len(m) for m in members], dtype=np.int64)
    index = np.full((len(members), int(lengths.max())), -1, dtype=np.int64)
    for i, m in enumerate(members):
        index[i, : len(m)] = m
    return index, lengths


_SIAMESE_RULES: dict[str, Callable[[Any], bool]] = {
    **{k: v for k, v in _COMMON_RULES.items() if k not in ("monitor", "standardize")},
    "encoder": one_of(*ENCODERS),
    "head": one_of(*HEADS),
    "config": one_of("auto", *CONFIGS),
    "n_features": optional(lambda v: positive_int(v) and v >= 4 and v % 4 == 0),
    "image_size": optional(lambda v: positive_int(v) and v >= MIN_IMAGE_SIZE),
    "pretrain_epochs": lambda v: positive_int(v) or (v == 0 and not isinstance(v, bool)),
    "pretrain_lr": positive_real,
    "weight_decay": nonneg_real,
}
_SIAMESE_RULES["n_features"].__doc__ = "a multiple of 4 >= 4 or None"
_SIAMESE_RULES["image_size"].__doc__ = f"an int >= {MIN_IMAGE_SIZE} or None"
_SIAMESE_RULES["pretrain_epochs"].__doc__ = "an int >= 0"
_HISTORY = ("epoch", "train_loss", "valid_loss", "lr", "dur")
_NAMES = {
    ("vgg16", "fc"): "vgg16-fc",
    ("resnet50", "fc"): "dsnn-resnet50-fc",
    ("resnet50", "lstm"): "dsnn-resnet50-lstm",
    ("resnetsed50", "lstm"): "dsnn-resnetsed50-lstm",
}


class DSNNRegressor(RegressorMixin, BaseEstimator):
    """Siamese aligner: reference/deviation camera images -> offsets (seed 003 DSNN).

    Parameters
    ----------
    encoder : {"resnetsed50", "resnet50", "vgg16"}, default="resnetsed50"
        Shared image encoder (:data:`ENCODERS`).
    head : {"lstm", "fc"}, default="lstm"
        LSTM 2K->K->K/2 over the alignment steps then FC K/2-K/4-16-2, or the FC head alone.
    config : {"auto", "paper", "cpu", "tiny"}, default="auto"
        Network size (:data:`CONFIGS`); ``"auto"`` is ``"cpu"`` with ``quick=True``, else
        ``"paper"``.
    n_features : int or None
        ``K``; None takes the config's.
    image_size : int or None
        Side the graph resizes images to; None takes the config's.
    pretrain_epochs : int, default=0
        Autoencoder pre-training epochs of the encoder before the Siamese training.
    pretrain_lr : float, default=1e-3
    max_epochs : int, default=100
    batch_size : int, default=16
        Samples per optimiser step. With ``sequence_ids`` a batch holds whole sequences,
        about ``batch_size`` samples in all (:func:`sequences_per_batch`; at least one).
    lr : float or None, default=1e-4
        Seed 003's LSTM learning rate.
    optimizer : {"adam", "sgd"}, default="adam"
    weight_decay : float, default=0.0
    patience : int or None, default=None
        Early stopping on ``valid_loss``; the best epoch's weights are restored in any case.
    valid_fraction : float, default=0.2
        Random hold-out of whole sequences for validation.
    clip_norm : float or None, default=None
    random_state : int or None
    device : str, default="auto"
    quick : bool, default=False
        Cap epochs (20), patience (5) and pre-training epochs (5); picks ``config="cpu"``
        under ``"auto"``.
    verbose : int, default=0

    Attributes
    ----------
    config_ : SiameseConfig
        The resolved configuration.
    n_cameras_, n_outputs_ : int
    image_shape_ : tuple of int
        ``(6m, H, W)`` of the training images; prediction needs the same.
    net_ : skorch.NeuralNetRegressor
        ``net_.module_`` is the :class:`SiameseAligner`.
    history_, pretrain_history_ : list
    """

    def __init__(
        self,
        *,
        encoder: str = "resnetsed50",
        head: str = "lstm",
        config: str = "auto",
        n_features: int | None = None,
        image_size: int | None = None,
        pretrain_epochs: int = 0,
        pretrain_lr: float = 1e-3,
        max_epochs: int = 100,
        batch_size: int = 16,
        lr: float | None = 1e-4,
        optimizer: str = "adam",
        weight_decay: float = 0.0,
        patience: int | None = None,
        valid_fraction: float = 0.2,
        clip_norm: float | None = None,
        random_state: Any = None,
        device: str = "auto",
        quick: bool = False,
        verbose: int = 0,
    ):
        store_params(self, locals())

    # ----------------------------------------------------------------- building

    def registry_name(self) -> str:
        """The :data:`~assemblykit.registry.MODELS` name of this encoder/head pair."""
        return _NAMES.get((self.encoder, self.head), "dsnn")

    def _resolved(self) -> tuple[SiameseConfig, int, int]:
        cfg = resolve_config(self.config, bool(self.quick))
        k = cfg.n_features if self.n_features is None else int(self.n_features)
        size = cfg.image_size if self.image_size is None else int(self.image_size)
        return cfg, k, size

    def build_graph(self, n_cameras: int = 2, n_outputs: int = 2) -> SiameseAligner:
        """The untrained graph for ``n_cameras`` and ``n_outputs`` (parameter counts, tests)."""
        check_params(self, _SIAMESE_RULES)
        cfg, k, size = self._resolved()
        return SiameseAligner(
            self.encoder, self.head, cfg, n_features=k, image_size=size,
            n_cameras=n_cameras, n_outputs=n_outputs,
        )  # fmt: skip

    def _make_net(self, module: nn.Module, callbacks: list[Any], **kw: Any) -> _SequenceNet:
        return make_sequence_net(self, _SequenceNet, module, callbacks, **kw)

    def _schedule(self) -> tuple[int, int | None, int]:
        epochs, patience, pre = int(self.max_epochs), self.patience, int(self.pretrain_epochs)
        if self.quick:
            epochs = min(epochs, QUICK_MAX_EPOCHS)
            patience = QUICK_PATIENCE if patience is None else min(patience, QUICK_PATIENCE)
            pre = min(pre, QUICK_PRETRAIN_EPOCHS)
        return epochs, patience, pre

    def _check_y(self, y: Any, n: int) -> np.ndarray:
        if y is None:
            raise ValueError(f"{type(self).__name__} requires y to be passed, but y is None")
        y = np.asarray(y, dtype=np.float32)
        if y.ndim == 1:
            y = y[:, None]
        if y.ndim != 2 or len(y) != n:
            raise DataError(f"y must have shape ({n}, d) (e.g. (Δx, Δy)); got {np.shape(y)}")
        if not np.isfinite(y).all():
            raise DataError("y has NaN or inf")
        return np.ascontiguousarray(y)

    # ----------------------------------------------------------------- fit

    def fit(self, X: Any, y: Any, *, sequence_ids: Any = None) -> DSNNRegressor:
        """Train on image stacks ``X`` and offsets ``y``.

        Parameters
        ----------
        X : array-like of shape (n, 6m, H, W)
            uint8 (or float in [0, 1]); two cameras: [ref cam_x, ref cam_y, dev cam_x,
            dev cam_y] RGB (:data:`IMAGE_LAYOUT`).
        y : array-like of shape (n, d)
            Offsets, e.g. (Δx, Δy) in mm or scaled to [0, 1].
        sequence_ids : array-like of shape (n,), optional
            Samples sharing an id are the successive steps (in array order) of one alignment;
            None: every sample is a sequence of one step.

        Returns
        -------
        self
        """
        check_params(self, _SIAMESE_RULES)
        X = check_images(X, name="X")
        n, c, h, w = X.shape
        if n < 2:
            raise DataError(f"got {n} sample(s); {type(self).__name__} needs at least 2")
        Y = self._check_y(y, n)
        cfg, _, _ = self._resolved()
        index, lengths = _sequences(n, sequence_ids)
        self.config_ = cfg
        self.n_cameras_, self.n_outputs_ = c // 6, Y.shape[1]
        self.image_shape_ = (c, h, w)
        self.n_features_in_ = c * h * w

        seed = int(check_random_state(self.random_state).randint(np.iinfo(np.int32).max))
        rng = np.random.default_rng(seed)
        valid_seq, train_seq = hold_out_sequences(len(index), self.valid_fraction, rng)
        train_samples = index[train_seq][index[train_seq] >= 0]
        epochs, patience, pre_epochs = self._schedule()

        def batch(seqs: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
            idx = index[seqs]
            safe = np.where(idx >= 0, idx, idx.max())
            return {"images": X[safe], "lengths": lengths[seqs]}, Y[safe]

        device = resolve_device(self.device)
        with torch.random.fork_rng(devices=[] if device == "cpu" else None):
            torch.manual_seed(seed)
            module = self.build_graph(self.n_cameras_, self.n_outputs_)
            camera_images = X[train_samples].reshape(-1, 3, h, w)
            self._set_image_stats(module, camera_images)
            mean = Y[train_samples].mean(axis=0)
            scale = Y[train_samples].std(axis=0)
            scale[~(scale > 1e-8)] = 1.0
            module.target_mean.copy_(torch.as_tensor(mean))
            module.target_scale.copy_(torch.as_tensor(scale))
            self.pretrain_history_ = []
            if pre_epochs > 0:
                self.pretrain_history_ = pretrain_autoencoder(
                    camera_images, module.encoder, preprocess=module.preprocess,
                    decoder_channels=cfg.decoder_channels, epochs=pre_epochs,
                    batch_size=max(2, 2 * self.n_cameras_ * int(self.batch_size)),
                    lr=float(self.pretrain_lr), device=device, random_state=seed,
                    verbose=int(self.verbose),
                )  # fmt: skip
            callbacks = sequence_callbacks(valid_seq is not None, epochs, patience, self.clip_norm)
            train_X, train_Y = batch(train_seq)
            net = self._make_net(
                module,
                callbacks,
                batch_size=sequences_per_batch(self.batch_size, lengths[train_seq]),
                max_epochs=epochs,
                train_split=(
                    predefined_split(skorch.dataset.Dataset(*batch(valid_seq)))
                    if valid_seq is not None
                    else None
                ),
                iterator_train__shuffle=True,
            )
            net.fit(train_X, train_Y)
        net.train_split = None
        net.batch_size = int(self.batch_size)  # inference batches as a restored net's
        self.net_ = net
        self.history_ = [{k_: _plain(row.get(k_)) for k_ in _HISTORY} for row in net.history]
        return self

    @staticmethod
    def _set_image_stats(module: SiameseAligner, camera_images: np.ndarray) -> None:
        """Per-RGB-channel mean and std of the training images after resizing to [0, 1]."""
        total = torch.zeros(3, dtype=torch.float64)
        total_sq = torch.zeros(3, dtype=torch.float64)
        count = 0
        with torch.no_grad():
            for start in range(0, len(camera_images), 256):
                x = module.preprocess.to_unit(torch.as_tensor(camera_images[start : start + 256]))
                total += x.double().sum(dim=(0, 2, 3))
                total_sq += x.double().square().sum(dim=(0, 2, 3))
                count += x.shape[0] * x.shape[2] * x.shape[3]
        mean = total / count
        std = (total_sq / count - mean.square()).clamp(min=0).sqrt()
        std[~(std > 1e-6)] = 1.0
        module.preprocess.mean.copy_(mean.float().view(1, 3, 1, 1))
        module.preprocess.scale.copy_(std.float().view(1, 3, 1, 1))

    # ----------------------------------------------------------------- predict

    def _check_X(self, X: Any, name: str = "X") -> np.ndarray:
        X = check_images(X, name=name)
        if tuple(X.shape[1:]) != tuple(self.image_shape_):
            raise DataError(
                f"{name} has images of shape {tuple(X.shape[1:])} (channels, H, W); "
                f"{type(self).__name__} was fitted on {tuple(self.image_shape_)}"
            )
        return X

    def predict(self, X: Any, *, sequence_ids: Any = None) -> np.ndarray:
        """Offsets ``(n, d)`` in the targets' scale.

        With ``sequence_ids`` each sequence runs through the (causal) LSTM in array order, so
        a step's prediction uses that step and the earlier ones of its sequence.
        """
        check_is_fitted(self, "net_")
        X = self._check_X(X)
        index, lengths = _sequences(len(X), sequence_ids)
        safe = np.where(index >= 0, index, 0)
        pred = self.net_.forward({"images": X[safe], "lengths": lengths}, training=False)
        pred = pred.detach().cpu().numpy().astype(np.float64)
        out = np.empty((len(X), self.n_outputs_))
        out[index[index >= 0]] = pred[index >= 0]
        return out

    def predict_step(self, ref: Any, dev: Any, state: Any = None) -> tuple[np.ndarray, Any]:
        """One cycle of the iterative alignment (seed 003 Algorithm 1, line 4).

        Parameters
        ----------
        ref, dev : array-like of shape (3m, H, W) or (b, 3m, H, W)
            Reference and current (deviation) images of the ``m`` cameras, RGB each.
        state : object or None
            What the previous call returned (None at the first step). The FC head keeps no
            state (always None).

        Returns
        -------
        pred : ndarray of shape (d,) or (b, d)
        state : object
            Pass it to the next call.
        """
        check_is_fitted(self, "net_")
        ref, dev = np.asarray(ref), np.asarray(dev)
        single = ref.ndim == 3
        if single:
            ref, dev = ref[None], dev[None]
        if ref.shape != dev.shape or ref.ndim != 4:
            raise DataError(
                f"ref and dev must both have shape (3m, H, W) or (b, 3m, H, W); got {ref.shape} "
                f"and {dev.shape}"
            )
        X = self._check_X(np.concatenate([ref, dev], axis=1), name="[ref, dev]")
        module = self.net_.module_
        module.eval()
        device = next(module.parameters()).device
        with torch.no_grad():
            pred, state = module.step(torch.as_tensor(X).to(device), state)
        pred = pred.cpu().numpy().astype(np.float64)
        return (pred[0] if single else pred), state

    def n_parameters(self) -> int:
        """Trainable parameters of the fitted network."""
        check_is_fitted(self, "net_")
        return count_parameters(self.net_.module_)

    def restore(
        self,
        n_cameras: int,
        n_outputs: int,
        image_shape: tuple[int, int, int],
        state_dict: dict[str, torch.Tensor],
        history: list[dict[str, Any]] | None = None,
        pretrain_history: list[float] | None = None,
    ) -> DSNNRegressor:
        """Rebuild a fitted estimator from saved weights (used by :func:`load_siamese`)."""
        check_params(self, _SIAMESE_RULES)
        self.config_ = resolve_config(self.config, bool(self.quick))
        self.n_cameras_, self.n_outputs_ = int(n_cameras), int(n_outputs)
        self.image_shape_ = tuple(int(v) for v in image_shape)
        self.n_features_in_ = int(np.prod(self.image_shape_))
        module = self.build_graph(self.n_cameras_, self.n_outputs_)
        module.load_state_dict(state_dict, strict=True)
        net = self._make_net(module, [], max_epochs=1, train_split=None)
        net.initialize()
        net.module_.eval()
        self.net_ = net
        self.history_ = list(history or [])
        self.pretrain_history_ = list(pretrain_history or [])
        return self

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.three_d_array = True
        tags.target_tags.multi_output = True
        tags.non_deterministic = self.random_state is None
        return tags


# --------------------------------------------------------------------- measurement


def measure_response_time(
    estimator: DSNNRegressor, images: Any, *, repeats: int = 20, warmup: int = 3
) -> dict[str, Any]:
    """Time of one control cycle (seed 003 Table 2 "Response"): ``predict_step`` on one
    sample, preprocessing included.

    Parameters
    ----------
    estimator : fitted DSNNRegressor
    images : array-like of shape (n, 6m, H, W)
        The first sample is used.
    repeats, warmup : int

    Returns
    -------
    dict
        ``mean_ms``, ``median_ms``, ``p95_ms``, ``repeats``, ``device``, ``n_parameters``.
    """
    check_is_fitted(estimator, "net_")
    if not (positive_int(repeats) and isinstance(warmup, int) and warmup >= 0):
        raise ConfigError(f"repeats must be >= 1 and warmup >= 0; got {repeats!r}, {warmup!r}")
    X = estimator._check_X(images)[:1]
    half = X.shape[1] // 2
    ref, dev = X[0, :half], X[0, half:]
    device = next(estimator.net_.module_.parameters()).device
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    times = []
    for i in range(warmup + repeats):
        sync()
        start = time.perf_counter()
        estimator.predict_step(ref, dev)
        sync()
        if i >= warmup:
            times.append(1e3 * (time.perf_counter() - start))
    t = np.asarray(times)
    return {
        "mean_ms": float(t.mean()),
        "median_ms": float(np.median(t)),
        "p95_ms": float(np.percentile(t, 95)),
        "repeats": int(repeats),
        "device": str(device),
        "n_parameters": estimator.n_parameters(),
    }


# ----------------------------------------------------------------------- persistence


def save_siamese(estimator: DSNNRegressor, directory: str | os.PathLike) -> Path:
    """Save a fitted :class:`DSNNRegressor` as ``model.json`` + ``weights.safetensors``.

    The layout and checks are those of :func:`assemblykit.models.save_model` (SHA-256 of the
    weights in the JSON, atomic writes, JSON last); ``kind`` is ``"torch-siamese"`` and the
    JSON also records the resolved configuration, the image layout and parameter counts.
    """
    from safetensors.torch import save_file

    check_is_fitted(estimator, "net_")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    params = estimator.get_params(deep=False)
    if not isinstance(params.get("random_state"), (int, type(None))):
        params["random_state"] = None
    module = estimator.net_.module_
    state = {k: v.detach().cpu().contiguous() for k, v in module.state_dict().items()}
    weights = directory / _persist.WEIGHTS_FILE
    _persist._write_atomic(weights, lambda p: save_file(state, str(p)))
    _, k, size = estimator._resolved()
    config = {
        "format": _persist.FORMAT,
        "version": _persist.FORMAT_VERSION,
        "name": estimator.registry_name(),
        "kind": SAVED_KIND,
        "file": _persist.WEIGHTS_FILE,
        "params": {key: _persist._jsonable(v, key) for key, v in params.items()},
        "config": _persist._jsonable(dataclasses.asdict(estimator.config_), "config"),
        "n_features": k,
        "image_size": size,
        "image_layout": list(IMAGE_LAYOUT) if estimator.n_cameras_ == 2 else None,
        "n_cameras": int(estimator.n_cameras_),
        "n_outputs": int(estimator.n_outputs_),
        "image_shape": list(estimator.image_shape_),
        "parameter_counts": parameter_counts(module),
        "history": estimator.history_,
        "pretrain_history": estimator.pretrain_history_,
        "sha256": _persist._sha256(weights),
    }
    _persist._write_atomic(
        directory / _persist.CONFIG_FILE,
        lambda p: p.write_text(json.dumps(config, indent=2, allow_nan=True)),
    )
    return directory


def load_siamese(directory: str | os.PathLike) -> DSNNRegressor:
    """Load a model saved by :func:`save_siamese` (no code is run from the files)."""
    fields = {"n_cameras": int, "n_outputs": int, "image_shape": list}
    config, est, state, weights = _persist.read_torch_dir(
        Path(directory), SAVED_KIND, fields, DSNNRegressor, "a Siamese aligner"
    )
    try:
        return est.restore(
            config["n_cameras"], config["n_outputs"], tuple(config["image_shape"]), state,
            history=config.get("history"), pretrain_history=config.get("pretrain_history"),
        )  # fmt: skip
    except RuntimeError as exc:
        raise FormatError(
            f"{weights}: weights do not fit model {config['name']!r}: {exc}"
        ) from None


# ------------------------------------------------------------------------- registry

_TAGS = dict(kind="regressor", family="siamese", seed="003", input="images")


@MODELS.register("vgg16-fc", **_TAGS)
def vgg16_fc(**params: Any) -> DSNNRegressor:
    """Siamese VGG-16 + FC head (seed 003 Table 1 row 1, after its ref. [25])."""
    return DSNNRegressor(**{"encoder": "vgg16", "head": "fc", **params})


@MODELS.register("dsnn-resnet50-fc", **_TAGS)
def dsnn_resnet50_fc(**params: Any) -> DSNNRegressor:
    """DSNN + ResNet-50 + FC (seed 003 Table 1 row 3)."""
    return DSNNRegressor(**{"encoder": "resnet50", "head": "fc", **params})


@MODELS.register("dsnn-resnet50-lstm", **_TAGS)
def dsnn_resnet50_lstm(**params: Any) -> DSNNRegressor:
    """DSNN + ResNet-50 + LSTM (seed 003 Table 1 row 4)."""
    return DSNNRegressor(**{"encoder": "resnet50", "head": "lstm", **params})


@MODELS.register("dsnn-resnetsed50-lstm", **_TAGS)
def dsnn_resnetsed50_lstm(**params: Any) -> DSNNRegressor:
    """DSNN + AE(ResNetSED-50) + LSTM, the paper's model (seed 003 Table 1 row 5, Table 2)."""
    return DSNNRegressor(**{"encoder": "resnetsed50", "head": "lstm", "pretrain_epochs": 10,
                            **params})  # fmt: skip


@MODELS.register("dsnn", **_TAGS)
def dsnn(**params: Any) -> DSNNRegressor:
    """Any encoder/head pair of the DSNN (``encoder=``, ``head=``)."""
    return DSNNRegressor(**params)
