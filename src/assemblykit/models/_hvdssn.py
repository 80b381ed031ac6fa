"""Seed 002's Haptic-Vision Dual-Stream Siamese Network (HV-DSSN): images -> 6-DoF deviation.

Input: one observation pair per sample, 18 uint8 channels (:data:`IMAGE_LAYOUT`)::

    [ref cam_x RGB, ref cam_y RGB, cur cam_x RGB, cur cam_y RGB, ref tactile RGB, cur tactile RGB]

The graph (seed 002 §3.2-3.3, Fig. 2, 5, 6)::

    ref and cur observation, each (Siamese: every weight shared between the two):
      cam_x, cam_y -> /255, resize S, z-score -> visual trunk (ConvNeXt) -> GAP -> LayerNorm
                   -> concat (2 C) -> linear -> v (K)
      tactile      -> /255, resize S, z-score -> tactile trunk (SE-ResNet-50) -> GAP
                   -> linear -> h (K)
      context c = [v, h, d] (d: 6-DoF TCP deviation, z-scored like the targets)
      g_v = sigmoid(FC_v(c)), g_h = sigmoid(FC_h(c))   (two independent branches, K each)
      fused = g_v * v + g_h * h                                                    (K)
    step input x_t = [fused_cur, fused_ref]                                       (2K)
    2-layer BiLSTM over the steps of a sequence: 2K -> K (per direction) -> K/2 (per
      direction), forward and backward concatenated                                 (K)
    FC K - K/2 - 32 - 6 -> softmax -> linear 6 -> 6 -> de-standardise -> deviation  (6)

Reading of the text where its formulas were lost: §3.3 gives the BiLSTM hidden sizes as
"[?], K, and [?] from bottom to top" and the head as "K-[?]-32-6"; the lost symbols are the
ones that needed math markup, read here as 2K (the input), K, K/2 and K-K/2-32-6 (two
directions of K/2 give the K the head starts from). The unidirectional ``"lstm"`` head has
the same per-layer sizes (its output, hence the head's first layer, is K/2); the ``"fc"``
head replaces the recurrent layers by one FC 2K -> K layer (the FC mapping of the "2K
features" after [31], §4.4.1).

Softmax, as written. The softmax maps the head's 6 values onto the probability simplex, and
the linear projection maps that onto the convex hull of 6 points in R^6: every prediction
lies in one bounded 5-dimensional simplex. The six outputs are therefore not independent:
of six independent target axes at most five directions can be fitted (for isotropic
standardised targets the mean squared error cannot fall below 1/6 of the variance), and no
prediction leaves the learnt vertices' hull. In practice the head's logits also grow until
the softmax is nearly one-hot, which slows learning markedly (tiny config, synthetic task of
the tests: 0.78 of the mean predictor's RMSE after 30 epochs with the softmax, 0.31 without,
0.13 for the FC head without it). ``softmax_output=False`` drops the softmax (FC then the
linear projection), an ablation this package adds; the default keeps the text.

Context and time. The gating context's deviation ``d`` is the model's own prediction for
the previous step of the sequence (zeros at a sequence start), detached from the gradient:
at training (``train_context="prediction"``, the default) as in offline prediction with
``sequence_ids`` and at run time, so that the network is trained on the contexts it will
see. ``train_context="target"`` feeds the previous step's *true* target instead (teacher
forcing), which leaks the answer on servo-like sequences: consecutive deviations differ by
one servo step, so a linear fit on the previous target predicts the current one to MAE
0.05-0.07 mm / deg on ``simulate caec`` data (the median predictor: 0.26-0.68), a shortcut
through the gates that the test-time context (the model's own prediction, zero at the
start) does not offer. Without ``sequence_ids`` the context is zero. The reference
observation is gated with ``d = 0`` (it is taken at the target pose, where the deviation is
zero by definition), so its fused features do not depend on the context. Offline the
(Bi)LSTM runs over the whole sequence; at run time :meth:`HVDSSNRegressor.predict_step` is
causal: a length-1 pass of the network (zero LSTM state) over the current observation with
the most recent prediction as the context, which is all it keeps (:class:`HVDSSNState`). So that this run-time path is trained too, the loss of
a recurrent head adds ``step_loss_weight`` times the loss of the same steps passed as length-1
sequences (our addition; the text only says the temporal model is offline). ``predict(...,
sequence_ids=..., causal=True)`` returns exactly the chained ``predict_step`` outputs;
the default offline prediction runs the (Bi)LSTM over each sequence with those autoregressive
contexts (the BiLSTM then also uses later steps, as the paper's offline evaluation does).

Loss: the Euclidean (L2-norm) distance between prediction and target in per-axis z-scored
units, averaged over valid steps (§3.3 "Euclidean distance-based loss").

Initialisation of the output projection (our choice; the text gives no initialisation).
With the softmax the final linear layer's bias starts at ``-W 1/d``: the untrained logits are
near zero, the softmax near uniform, so the untrained network predicts the target mean. With
PyTorch's default bias it predicted a constant about 0.3 standardised units (up to 0.5) off
the mean, and that offset, identical for every sample, dominated the first gradients. On
``simulate caec`` data (``"cpu"`` config, Adam lr 1e-3, batch 16, 400 episodes x 6 samples,
128 px) the ConvNeXt model then fell within its first ~80 updates into a state where the
BiLSTM head's output no longer depends on its input: the gradient reaching the fusion layers
fell 20-fold (1e-3 to 5e-5), |v| grew from 7 to 24 while its pose-dependent part
|v_cur - v_ref| stayed at 1-2, and after 10 epochs every prediction was the same number (prediction
std 0.000, MAE = the median predictor's on all six axes). The ResNet-50 variant collapsed the
same way in its first epoch but recovered after 3-4: its BatchNorm, fed the ref and cur
images in one batch, keeps the between-sample differences of its features at the scale of the
features (|v_cur - v_ref| / |v| about 0.4-1 in training mode, 0.1-0.2 for ConvNeXt, whose
LayerNorms normalise each sample on its own and whose timm init is nearly linear, so that
after global pooling its features barely move with a shift of a few pixels). The ConvNeXt
trunk was never short of information: a ridge probe of its untrained pooled features
predicts the caec deviations better than one of the untrained ResNet-50's (0.90 vs 0.99 of
the median predictor's MAE). Not the cause, measured: the trunk's learning rate (1e-4 for the
trunk alone: nearly the same curves), layer scale 1.0 (also with fan-in init: collapses faster), a
data-dependent init of the pooled-feature LayerNorm, a LayerNorm on the BiLSTM input, lr
warm-up over 300 steps (collapses when the rate reaches ~5e-4). A zero-initialised projection
also avoids the collapse but learns more slowly (its weights start at zero). With the centred
bias the loss falls every epoch and the outputs follow the inputs, but ResNet-50 (which now
learns from the first epoch) is still ahead: after 10 epochs, test MAE of dz 0.26 mm for
ConvNeXt, 0.19 for ResNet-50, 0.34 for the median predictor; dx, dy and the rotations stay
at the median predictor's for both (issue 7, helper H1's report).

Spatial pooling (``HVDSSNConfig.pool_grid``, ``convnext_output_stride``; an option this
package adds, 1 and 32 = the paper's GAP and ConvNeXt; ``"cpu"`` uses a 2 x 2 grid).
Each trunk's last feature map can be pooled to a g x g grid (capped at the map's side; each cell
normalised over the channels like the GAP vector, flattened, then the projection to K) so
that *where* a feature is survives the pooling; ``convnext_output_stride=16`` runs
ConvNeXt's last stage dilated at the third stage's resolution (same weights, a 4 x 4 map at
64 px instead of 2 x 2). Motivation, measured on ``simulate caec`` data (400 episodes x 6,
128 px rendered, fovy 34°, camera 95 mm from the connector axis): 2 * 95 * tan 17° = 58 mm
of scene height at the axis, 0.45 mm per pixel at 128 px, 0.91 at 64, 1.8 at 32, while the
deviations are small (test std 0.42-0.57 mm, 0.90-1.08°; the median predictor's MAE 0.29-0.35
mm, 0.65-0.67°): a deviation moves the male and the background by about one pixel or less
at 64 px. The information is in the images: a ridge regression on the camera pixel
differences cur - ref (episode-grouped split, seed 0, alpha chosen on an inner episode
split) reaches test MAE (dx dy dz mm, rx ry rz deg) 0.242 0.194 0.184 0.282 0.387 0.524 at
64 px and 0.214 0.186 0.172 0.266 0.351 0.486 at 32 px, against the median predictor's
0.350 0.291 0.339 0.645 0.670 0.657. A ridge probe of the *untrained* cpu ConvNeXt's pooled
features (cur - ref, both cameras) keeps more of it with the grid (ratio to the median
predictor's MAE, mean of the 6 axes): GAP 0.868, grid 2 0.826, output stride 16 + grid 4
0.803 (rx 0.80 -> 0.71 -> 0.70, dz 0.69 -> 0.59 -> 0.59; dx 0.96 -> 0.95 -> 0.89). Trained,
it does not help. Test MAE after 8 epochs (``"cpu"`` config, Adam lr 1e-3, batch 16,
``random_state=0``, ``fit(X[tr], y[tr], sequence_ids=episode[tr])`` on the train + val
part of ``assemblykit.data.train_val_test_split(n, (6, 2, 2), groups=episode,
random_state=0)``, ``predict(X[te], sequence_ids=episode[te])``; images pre-resized to 64 px
with the graph's antialiased bilinear resize; one run each, one CPU thread, 3-6 min):

    ======================================  =====  =====  =====  =====  =====  =====
    variant                                  dx     dy     dz     rx     ry     rz
    ======================================  =====  =====  =====  =====  =====  =====
    median predictor                        0.350  0.291  0.339  0.645  0.670  0.657
    hvdssn, GAP (the cpu config)            0.348  0.295  0.275  0.653  0.678  0.656
    hvdssn, pool_grid 2                     0.348  0.296  0.281  0.651  0.669  0.653
    hvdssn, output stride 16, pool_grid 4   0.351  0.295  0.278  0.650  0.671  0.660
    hvdssn, GAP, no softmax                 0.352  0.297  0.208  0.647  0.672  0.655
    hvdssn, pool_grid 2, no softmax         0.348  0.295  0.279  0.647  0.675  0.656
    vision only, FC head, no softmax, GAP   0.354  0.292  0.343  0.640  0.672  0.661
    the same, pool_grid 2                   0.352  0.290  0.343  0.629  0.706  0.657
    the same, pool_grid 2, 20 epochs        0.357  0.305  0.298  0.648  0.674  0.665
    ======================================  =====  =====  =====  =====  =====  =====

Every variant stays at the median predictor on dx, dy and the rotations; what dz they learn
comes from the tactile stream (these vision-only models do not learn dz in 8 epochs). The
vision-only models barely fit their *training* data (train loss 2.07 -> 2.04 in 8 epochs),
so the bottleneck is the training of the visual stream in this budget, not what the pooling
keeps; a vision-only model with the trunk frozen at its initialisation fits faster than one
that trains it (train loss 1.92 after 8 epochs). What did make the visual stream learn, as
a diagnostic outside this module's graph: the step input reparametrised as ``[fused_cur -
fused_ref, fused_ref]`` (the same information, an invertible linear map of ``[fused_cur,
fused_ref]``, so that the head need not discover the subtraction under the episode's shared
appearance, male position and camera mount variation). Vision only, FC head, no softmax,
8 epochs, ratio to the median predictor's MAE (dx dy dz rx ry rz): GAP 0.94 0.95 0.60 0.96
0.99 0.99; pool_grid 2 1.01 1.05 0.72 0.52 0.93 1.02; output stride 16 + pool_grid 4 0.99
1.02 0.69 0.69 0.88 1.01 (train loss after 8 epochs 1.77, 1.71, 1.61); with
``random_state=1`` GAP 0.99 0.94 0.72 1.04 1.06 1.02, pool_grid 2 0.89 1.00 0.61 0.84 0.92
0.99 (means of the six: GAP 0.905 and 0.963, grid 2 0.874 and 0.877). Once the visual
stream learns at all, the grid helps the rotations (in both seeds) and the mean, but it is
still far from the pixel ridge and none of it reaches the full model below. With the full ``hvdssn``
(BiLSTM, softmax, gated tactile fusion) the reparametrisation changed nothing on dx, dy and
the rotations in 8 epochs (GAP 0.349 0.292 0.243 0.648 0.674 0.656; pool_grid 2 0.349 0.293
0.252 0.652 0.670 0.654). The grid alone is therefore no reason to use it; with the
difference step input below (in ``"cpu"``) it helped the rotations in both seeds. Grid 2 costs
0.15 M parameters (cpu config: 1.69 M in all) and little ``predict_step`` time: batch 1, one
thread, reference features cached, 200 steps on a shared 2-core machine, p50 / p99 8.38 /
8.75 ms with GAP, 8.45 / 8.78 ms with grid 2, 10.2 / 10.7 ms with output stride 16 + grid 4
(10.5 / 11.0, 10.8 / 11.3, 14.1 / 14.6 ms when the reference is encoded too). Even the GAP
cpu config is at the 8 ms of a 125 Hz cycle there: about 3.6 ms for the two camera images'
ConvNeXt, 2.0 ms for the tactile SE-ResNet, 1.0 ms for the length-1 BiLSTM and FC head,
the rest Python and checks.

Step input (``HVDSSNConfig.step_input``; ``"concat"`` = ``[fused_cur, fused_ref]``, the
paper's as we read §3.3, in ``"paper"`` and ``"tiny"``; ``"difference"`` = ``[fused_cur -
fused_ref, fused_ref]``, with ``pool_grid=2``, in ``"cpu"``, a deviation of the CPU config).
The two carry the same information (an invertible linear map of each other), but what the
camera features of one episode share (lighting, textures, the male's and the cameras'
placement) is far larger than what the deviation changes in them, and the head has to find
the subtraction under it. On 6,000 ``simulate caec`` samples (1,000 episodes x 6, 64 px,
grasp settled 0.6 s; same split and training as the table above but 10 epochs on the
4,800 train + val samples, one run, seed 0), vision only, FC head, no softmax, pool_grid 2,
test MAE ratio to the median predictor (dx dy dz rx ry rz): ``"concat"`` 1.00 1.00 0.96
0.91 1.01 1.00 (train loss 2.09 -> 2.03), ``"difference"`` 0.83 0.57 0.48 0.43 0.72 1.01
(2.06 -> 1.25, still falling; MAE 0.277 0.178 0.158 mm, 0.286 0.501 0.650 deg). A ridge
regression on the pixel differences of the same data at 32 px: cameras 0.68 0.62 0.55 0.39
0.55 0.56, cameras and tactile images 0.67 0.62 0.54 0.40 0.55 0.40 (rz is the tactile
stream's). The full ``hvdssn`` (gated fusion, BiLSTM, softmax) with ``"difference"`` and
pool_grid 2 learns only dz in those 10 epochs (0.99 1.01 0.51 1.00 1.00 1.00; train loss
4.09 -> 3.72), and so does it without the softmax (1.00 1.00 0.58 1.00 1.02 1.00; 4.09 ->
3.88). The head is much of it: vision only with the BiLSTM head (no softmax, difference,
pool_grid 2) gives 0.97 0.93 0.45 1.00 0.93 1.00 against the FC head's 0.83 0.57 0.48 0.43
0.72 1.01 above, and the dual-stream model with the gates and the tactile stream but the FC
head (``head="fc"``, no softmax, difference, pool_grid 2) learns: 0.74 0.56 0.46 0.53 0.88
1.03 (MAE 0.248 0.173 0.149 mm, 0.350 0.614 0.659 deg). The BiLSTM head, not the gates or
the tactile stream, is what holds the cameras back in this budget.

Warm-up (``warmup_epochs``, default ``"auto"``: half of ``max_epochs``; our addition, the
text gives no training schedule and its encoders may have started from pretrained weights,
which this package never downloads). Trained from scratch through the (Bi)LSTM head, the
encoders learn nothing from the cameras: fed the features of the BiLSTM model above (the
0.99 1.01 0.51 row) with the encoders frozen, a fresh fusion + FC head reaches only 0.89
0.94 0.61 0.93 0.88 0.92 in 20 epochs, while a fresh fusion + BiLSTM head on the frozen
features of the FC-head model reaches 0.53 0.44 0.36 0.35 0.42 1.01 (sequence pass; its
length-1 pass 0.69 0.50 0.41 0.48 0.75 1.01). So the head can read good features; it cannot
teach the encoders to make them. ``fit`` therefore first trains the encoders and the fusion
through an :class:`FCHead` for ``warmup_epochs`` epochs (best validation epoch kept), hands
every weight but the head's to the recurrent graph and trains that for the remaining
epochs, encoders included. From the FC-head model above (10 epochs) then 10 epochs with the
BiLSTM head (no softmax, lr 1e-3, batch 16, seed 0, same split): offline 0.60 0.45 0.37
0.30 0.50 1.02 (MAE 0.200 0.139 0.121 mm, 0.202 0.352 0.659 deg), causal (the run-time
chain) 0.63 0.48 0.39 0.40 0.62 1.02, against the FC head's 0.74 0.56 0.46 0.53 0.88 1.03
and the pixel ridge's 0.67 0.62 0.54 0.40 0.55 0.40; train loss 3.64 -> 1.96, validation
3.18 -> 2.31 (653 s). rz is still learned by none. Every recurrent variant trains this way,
the Table 1 baselines with an LSTM head (``hv-dt-vgg16-lstm``, ``dssn-*``) included, so the
comparison holds the schedule fixed. ``history_`` numbers the epochs on through both phases
and tags each row with its ``head``; the losses of the two phases are on different scales
(the recurrent phase adds ``step_loss_weight`` times the length-1 pass's loss), and early
stopping keeps the best epoch of each phase, the recurrent phase's at the end.

Variants (seed 002 Tables 1 and 2) are parameters of one estimator: ``visual_encoder`` and
``tactile_encoder`` in :data:`ENCODERS`, ``head`` in {"fc", "lstm", "bilstm"}, ``fusion`` in
:data:`FUSIONS` ("vision": v only, the tactile stream is not built; "tactile": h only;
"equal": (v + h) / 2; "concat": FC 2K -> K of [v, h]; "gated": the proposed). Registered
names: see the bottom of this module. "DT" of Table 1's "DT+VGG-16+LSTM [32]" is never
expanded in the text; it is read here as a dual (vision + tactile) model with VGG-16 trunks
on both streams, concatenation + FC fusion and the LSTM head (the alternative reading, a
vision-only VGG-16 + LSTM, is ``hv-dt-vgg16-lstm:fusion=vision``). "VGG-16+FC [31]" is the
vision-only Siamese VGG-16 with the FC head.

Sizes (:data:`CONFIGS`): ``"paper"`` is K = 1024, 256 px, ConvNeXt-B (depths 3-3-27-3, widths
128-1024, DropPath 0.1 as §3.2.1 mentions), SE-ResNet-50 / ResNet-50 (timm's ``seresnet50``
/ ``resnet50`` layers) and VGG-16 (seed 003's, 4096-unit pre-logits): 158.2 M parameters in
all for ``hvdssn``; ``"cpu"`` K = 128, 64 px camera and 32 px tactile images, a ConvNeXt of
depths 1-1-3-1 and widths 24-48-96-192, one SE-bottleneck per stage of widths 8-64, a 2 x 2
pooling grid and the difference step input (1.69 M parameters for ``hvdssn``); ``"tiny"`` (tests) K = 16, 32 px. timm trunks are built with
random weights; ``visual_weights`` / ``tactile_weights`` name a local safetensors state dict
of the trunk to start from (nothing is downloaded).
"""

from __future__ import annotations

import dataclasses
import json
import os
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import skorch
import torch
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted
from skorch.helper import predefined_split
from torch import nn

from assemblykit.errors import ConfigError, DataError, FormatError
from assemblykit.models import _persist
from assemblykit.models import _siamese as siamese
from assemblykit.models._siamese import (
    _HISTORY,
    DSNNRegressor,
    ImagePreprocess,
    _SequenceNet,
    _sequences,
    sequences_per_batch,
)
from assemblykit.models._torch_base import (
    _COMMON_RULES,
    QUICK_MAX_EPOCHS,
    QUICK_PATIENCE,
    _is_int,
    _plain,
    check_params,
    count_parameters,
    nonneg_real,
    one_of,
    optional,
    positive_int,
    resolve_device,
    store_params,
)
from assemblykit.registry import MODELS

#: The 18 input channels (helper A's ``simulate caec`` writes the same names).
IMAGE_LAYOUT = tuple(
    f"{side}/{sensor}/{c}"
    for side, sensor in (
        ("ref", "cam_x"), ("ref", "cam_y"), ("cur", "cam_x"), ("cur", "cam_y"),
        ("ref", "tactile"), ("cur", "tactile"),
    )
    for c in "RGB"
)  # fmt: skip
N_CHANNELS = 18
SAVED_KIND = "torch-hvdssn"
MIN_IMAGE_SIZE = 32
#: Images encoded per forward pass when predicting (memory bound, not a result).
PREDICT_BATCH = 64
#: Training samples used for the per-channel image statistics.
STATS_SAMPLES = 512


#: The head's step inputs (:attr:`HVDSSNConfig.step_input`).
STEP_INPUTS = ("concat", "difference")


@dataclasses.dataclass(frozen=True)
class HVDSSNConfig:
    """Size of an HV-DSSN.

    Parameters
    ----------
    name : str
    n_features : int
        ``K``.
    image_size : int
        Camera and tactile images are resized to ``image_size x image_size`` in the graph.
    convnext_depths, convnext_dims : tuple of int
        timm ``ConvNeXt(depths=, dims=)`` (ConvNeXt-B: (3, 3, 27, 3), (128, 256, 512, 1024)).
    resnet_layers, resnet_channels : tuple of int
        timm ``ResNet(Bottleneck, layers=, channels=)`` for ResNet-50 / SE-ResNet-50.
    vgg_config : str
        The :data:`assemblykit.models._siamese.CONFIGS` entry whose VGG-16 is used.
    drop_path_rate : float
        ConvNeXt stochastic depth.
    tactile_image_size : int
        Side the tactile images are resized to (they are an interpolated 8 x 4 taxel map,
        so a small side loses nothing).
    pool_grid : int, default 1
        Each trunk's last feature map is pooled (the trunk's own pooling type) to a
        ``g x g`` grid, at most the map's side, before the projection to K; 1 is global
        pooling, the paper's (module docstring, "Spatial pooling"; 2 in ``"cpu"``, 1 in
        the others). ONNX export needs g to divide the map's sides (fixed pooling windows).
    convnext_output_stride : int, default 32
        timm ``ConvNeXt(output_stride=)``: 16 keeps the last stage at the third stage's
        resolution (dilated, same weights); 32 is the paper's ConvNeXt.
    step_input : {"concat", "difference"}, default "concat"
        The head's step input: ``[fused_cur, fused_ref]`` (our reading of §3.3) or
        ``[fused_cur - fused_ref, fused_ref]``, the same information through an invertible
        linear map, so that the head need not find the subtraction under the appearance
        the two observations share (module docstring, "Step input").
    """

    name: str
    n_features: int
    image_size: int
    convnext_depths: tuple[int, ...]
    convnext_dims: tuple[int, ...]
    resnet_layers: tuple[int, ...]
    resnet_channels: tuple[int, ...]
    vgg_config: str
    drop_path_rate: float
    tactile_image_size: int
    pool_grid: int = 1
    convnext_output_stride: int = 32
    step_input: str = "concat"

    def __post_init__(self) -> None:
        if self.step_input not in STEP_INPUTS:
            raise ConfigError(f"HVDSSNConfig.step_input must be one of {STEP_INPUTS}, got {self.step_input!r}")  # fmt: skip


CONFIGS: dict[str, HVDSSNConfig] = {
    # seed 002 §3.2.1 / §4.4.1: ConvNeXt-B, SE-ResNet-50, 256 x 256, K = 1024
    "paper": HVDSSNConfig(
        "paper", 1024, 256, (3, 3, 27, 3), (128, 256, 512, 1024), (3, 4, 6, 3),
        (64, 128, 256, 512), "paper", 0.1, 256,
    ),
    # a CPU run in minutes: shallow and narrow ConvNeXt, one bottleneck per stage, 64 px
    # cameras, 32 px tactile images; a 2 x 2 pooling grid and the difference step input
    # (module docstring, "Step input")
    "cpu": HVDSSNConfig(
        "cpu", 128, 64, (1, 1, 3, 1), (24, 48, 96, 192), (1, 1, 1, 1), (8, 16, 32, 64),
        "cpu", 0.0, 32, pool_grid=2, step_input="difference",
    ),
    # unit tests: seconds
    "tiny": HVDSSNConfig(
        "tiny", 16, 32, (1, 1, 1, 1), (8, 16, 16, 16), (1, 1, 1, 1), (4, 8, 8, 8), "tiny", 0.0, 32,
    ),
}  # fmt: skip


def resolve_config(config: str, quick: bool = False) -> HVDSSNConfig:
    """The :class:`HVDSSNConfig` named ``config``; ``"auto"`` is ``"cpu"`` when ``quick``
    else ``"paper"``."""
    name = ("cpu" if quick else "paper") if config == "auto" else config
    try:
        return CONFIGS[name]
    except KeyError:
        raise ConfigError(
            f"config must be 'auto' or one of {sorted(CONFIGS)}; got {config!r}"
        ) from None


# --------------------------------------------------------------------------- trunks


def _convnext(cfg: HVDSSNConfig) -> nn.Module:
    from timm.models.convnext import ConvNeXt

    return ConvNeXt(
        depths=cfg.convnext_depths, dims=cfg.convnext_dims, num_classes=0,
        drop_path_rate=cfg.drop_path_rate, output_stride=cfg.convnext_output_stride,
    )  # fmt: skip


def _resnet(cfg: HVDSSNConfig, attention: bool) -> nn.Module:
    from timm.models.resnet import Bottleneck, ResNet

    # timm's resnet50 / seresnet50 are exactly these with layers (3, 4, 6, 3)
    block_args = {"attn_layer": "se"} if attention else {}
    return ResNet(
        block=Bottleneck, layers=cfg.resnet_layers, channels=cfg.resnet_channels,
        block_args=block_args, num_classes=0, global_pool="avg",
    )  # fmt: skip


def _vgg(cfg: HVDSSNConfig) -> nn.Module:
    return siamese.ENCODERS["vgg16"](siamese.CONFIGS[cfg.vgg_config])


#: Trunk name -> builder ``(config) -> timm model`` giving pooled ``(m, C)`` features.
ENCODERS: dict[str, Callable[[HVDSSNConfig], nn.Module]] = {
    "convnext": _convnext,
    "seresnet50": lambda cfg: _resnet(cfg, attention=True),
    "resnet50": lambda cfg: _resnet(cfg, attention=False),
    "vgg16": _vgg,
}
#: Trunks whose pooled output already passed a LayerNorm (timm ConvNeXt's head norm).
_OWN_NORM = ("convnext",)


class StreamEncoder(nn.Module):
    """``(m * views, 3, S, S) -> (m, K)``: trunk, pooled features (LayerNorm if asked and the
    trunk has none), the ``views`` images of one observation concatenated, linear to K.

    ``grid`` g > 1 (:attr:`HVDSSNConfig.pool_grid`): the trunk's last feature map is pooled
    to ``g' x g'`` cells, ``g' = min(g, map side at image_size)``, with the trunk's own
    pooling type (average or max), each cell normalised over the channels (the trunk's head
    norm or the added LayerNorm), then flattened (channels x cells) per view. ``g' = 1`` is
    the trunk's own global-pooled forward, exactly."""

    def __init__(
        self, trunk: nn.Module, views: int, n_features: int, layer_norm: bool,
        grid: int = 1, image_size: int | None = None,
    ):  # fmt: skip
        super().__init__()
        self.trunk = trunk
        width = siamese._trunk_features(trunk)
        self.views = views
        self.grid = 1
        self.window: tuple[int, int] | None = None
        if grid > 1:
            if not image_size:
                raise ConfigError("pool_grid > 1 needs a fixed image_size")
            map_width, (h, w) = self._map_shape(int(image_size))
            self.grid = min(int(grid), h, w)
            if self.grid > 1:
                width = map_width
                # fixed windows when they tile the map (exportable to ONNX), else adaptive
                tiles = h % self.grid == 0 and w % self.grid == 0
                self.window = (h // self.grid, w // self.grid) if tiles else None
        self.cells = self.grid * self.grid
        self.pool_max = self._pool_type() == "max"
        self.norm = nn.LayerNorm(width) if layer_norm else nn.Identity()
        self.project = nn.Linear(views * width * self.cells, n_features)

    def _feature_map(self, x: torch.Tensor) -> torch.Tensor:
        z = self.trunk.forward_features(x)
        pre = getattr(self.trunk, "pre_logits", None)  # VGG's ConvMlp acts on the map
        if pre is not None and not isinstance(pre, nn.Identity):
            z = pre(z)
        return z

    def _map_shape(self, size: int) -> tuple[int, tuple[int, int]]:
        """(channels, (h, w)) of the trunk's last feature map for ``size`` px inputs."""
        param = next(self.trunk.parameters())
        was = self.trunk.training
        self.trunk.eval()
        with torch.no_grad():
            z = self._feature_map(torch.zeros(1, 3, size, size, device=param.device))
        self.trunk.train(was)
        return int(z.shape[1]), (int(z.shape[-2]), int(z.shape[-1]))

    def _pool_type(self) -> str:
        pool = getattr(self.trunk, "global_pool", None)
        if not isinstance(pool, nn.Module):
            pool = getattr(getattr(self.trunk, "head", None), "global_pool", None)
        return getattr(pool, "pool_type", "avg") or "avg"

    def _head_norm(self) -> nn.Module:
        head = getattr(self.trunk, "head", None)
        return getattr(head, "norm", None) or nn.Identity()

    def pool(self, fmap: torch.Tensor) -> torch.Tensor:
        """Last feature map ``(m, C, h, w)`` -> per-image features ``(m, C g'^2)``: pooled
        to the grid, each cell normalised over the channels, flattened (channels x cells)."""
        functional = nn.functional
        if self.window is not None and tuple(fmap.shape[-2:]) == tuple(
            self.grid * k for k in self.window
        ):
            pool = functional.max_pool2d if self.pool_max else functional.avg_pool2d
            cells = pool(fmap, self.window, self.window)
        elif self.pool_max:
            cells = functional.adaptive_max_pool2d(fmap, self.grid)
        else:
            cells = functional.adaptive_avg_pool2d(fmap, self.grid)
        cells = self._head_norm()(cells)  # timm ConvNeXt: LayerNorm2d over the channels
        cells = self.norm(cells.permute(0, 2, 3, 1))  # (m, g, g, C), the added LayerNorm
        return cells.flatten(1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.grid == 1:  # the trunk's own global pooling (the paper's GAP)
            z = self.norm(self.trunk(x))
        else:
            z = self.pool(self._feature_map(x))
        return self.project(z.reshape(-1, self.views * z.shape[-1]))


# --------------------------------------------------------------------------- fusion


class GatedFusion(nn.Module):
    """Seed 002 §3.2.2: ``c = [v, h, d]``, ``g_v = σ(FC_v c)``, ``g_h = σ(FC_h c)``,
    ``fused = g_v ⊙ v + g_h ⊙ h``; gates reported as their means over the K features."""

    def __init__(self, k: int, n_context: int):
        super().__init__()
        self.gate_v = nn.Sequential(nn.Linear(2 * k + n_context, k), nn.Sigmoid())
        self.gate_h = nn.Sequential(nn.Linear(2 * k + n_context, k), nn.Sigmoid())

    def forward(self, v, h, d):
        c = torch.cat([v, h, d], dim=-1)
        g_v, g_h = self.gate_v(c), self.gate_h(c)
        gates = torch.stack([g_v.mean(dim=-1), g_h.mean(dim=-1)], dim=-1)
        return g_v * v + g_h * h, gates


class EqualFusion(nn.Module):
    """Element-wise average ``(v + h) / 2`` (Table 2 "equal weighting")."""

    def __init__(self, k: int, n_context: int):
        super().__init__()

    def forward(self, v, h, d):
        return 0.5 * (v + h), torch.full_like(v[..., :2], 0.5)


class ConcatFusion(nn.Module):
    """``FC 2K -> K`` of ``[v, h]`` (Table 2 "concatenation + FC"); no gates (NaN)."""

    def __init__(self, k: int, n_context: int):
        super().__init__()
        self.fc = nn.Linear(2 * k, k)

    def forward(self, v, h, d):
        return self.fc(torch.cat([v, h], dim=-1)), torch.full_like(v[..., :2], float("nan"))


class VisionOnly(nn.Module):
    """``fused = v`` (Table 2 "vision only"); gates (1, 0)."""

    def __init__(self, k: int, n_context: int):
        super().__init__()

    def forward(self, v, h, d):
        gates = torch.stack([torch.ones_like(v[..., 0]), torch.zeros_like(v[..., 0])], dim=-1)
        return v, gates


class TactileOnly(nn.Module):
    """``fused = h`` (Table 2 "tactile only"); gates (0, 1)."""

    def __init__(self, k: int, n_context: int):
        super().__init__()

    def forward(self, v, h, d):
        gates = torch.stack([torch.zeros_like(h[..., 0]), torch.ones_like(h[..., 0])], dim=-1)
        return h, gates


FUSIONS: dict[str, type[nn.Module]] = {
    "gated": GatedFusion,
    "equal": EqualFusion,
    "concat": ConcatFusion,
    "vision": VisionOnly,
    "tactile": TactileOnly,
}


# ----------------------------------------------------------------------------- heads


class OutputStage(nn.Module):
    """FC ``in-K/2-32-d`` (ReLU between), softmax over the d values (optional), linear d->d."""

    def __init__(self, n_in: int, k: int, n_outputs: int, softmax: bool):
        super().__init__()
        self.fc = nn.Sequential(
            nn.Linear(n_in, k // 2), nn.ReLU(inplace=True), nn.Linear(k // 2, 32),
            nn.ReLU(inplace=True), nn.Linear(32, n_outputs),
        )  # fmt: skip
        self.softmax = softmax
        self.project = nn.Linear(n_outputs, n_outputs)
        if softmax:
            # centred: the untrained logits are near zero, so the softmax is near uniform
            # (1/d each) and a bias of -W 1/d puts the untrained output on the target mean;
            # with PyTorch's default bias the untrained model sat a constant ~0.3 standardised
            # units off it, which drove the ConvNeXt model into a constant output (module
            # docstring, "Initialisation of the output projection")
            with torch.no_grad():
                self.project.bias.copy_(-self.project.weight.mean(dim=1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = self.fc(x)
        return self.project(torch.softmax(z, dim=-1) if self.softmax else z)


class FCHead(nn.Module):
    """Every step on its own: FC 2K -> K (ReLU), then :class:`OutputStage` from K."""

    recurrent = False

    def __init__(self, k: int, n_outputs: int, softmax: bool):
        super().__init__()
        self.first = nn.Sequential(nn.Linear(2 * k, k), nn.ReLU(inplace=True))
        self.out = OutputStage(k, k, n_outputs, softmax)

    def forward(self, seq: torch.Tensor, lengths: torch.Tensor | None = None) -> torch.Tensor:
        return self.out(self.first(seq))


class RecurrentHead(nn.Module):
    """Two (Bi)LSTM layers 2K -> K -> K/2 (per direction) over the steps, then
    :class:`OutputStage`. Padded steps are packed away, so the backward direction of a
    sequence starts at its own last step."""

    recurrent = True

    def __init__(self, k: int, n_outputs: int, softmax: bool, bidirectional: bool):
        super().__init__()
        dirs = 2 if bidirectional else 1
        self.lstm1 = nn.LSTM(2 * k, k, batch_first=True, bidirectional=bidirectional)
        self.lstm2 = nn.LSTM(dirs * k, k // 2, batch_first=True, bidirectional=bidirectional)
        self.out = OutputStage(dirs * (k // 2), k, n_outputs, softmax)

    def forward(self, seq: torch.Tensor, lengths: torch.Tensor | None = None) -> torch.Tensor:
        t = seq.shape[1]
        if lengths is None or bool((lengths >= t).all()):
            h, _ = self.lstm2(self.lstm1(seq)[0])
            return self.out(h)
        pack = nn.utils.rnn.pack_padded_sequence(
            seq, lengths.cpu(), batch_first=True, enforce_sorted=False
        )
        h, _ = self.lstm2(self.lstm1(pack)[0])
        h, _ = nn.utils.rnn.pad_packed_sequence(h, batch_first=True, total_length=t)
        return self.out(h)


HEADS: dict[str, Callable[[int, int, bool], nn.Module]] = {
    "fc": FCHead,
    "lstm": lambda k, d, s: RecurrentHead(k, d, s, bidirectional=False),
    "bilstm": lambda k, d, s: RecurrentHead(k, d, s, bidirectional=True),
}


# ----------------------------------------------------------------------------- graph


class HVDSSNGraph(nn.Module):
    """Images and context deviations in, deviations (targets' units) out.

    ``forward(images (B, T, 18, H, W), lengths (B,), context (B, T, d))`` ->
    ``(B, T, 2, d)``: ``[..., 0, :]`` the sequence pass, ``[..., 1, :]`` each step passed as
    a sequence of one (what :meth:`step` computes; equal to the first for the FC head).
    :meth:`step` ``(images (B, 18, H, W), context (B, d)) -> (prediction (B, d), gates (B, 2))``.
    """

    def __init__(
        self,
        visual: str,
        tactile: str,
        head: str,
        fusion: str,
        config: HVDSSNConfig,
        *,
        n_features: int,
        image_size: int,
        n_outputs: int = 6,
        softmax_output: bool = True,
    ):
        super().__init__()
        k = n_features
        self.n_features, self.n_outputs = k, n_outputs
        self.camera_preprocess = ImagePreprocess(image_size)
        tactile_size = min(image_size, config.tactile_image_size) if image_size else None
        self.tactile_preprocess = ImagePreprocess(tactile_size)
        self.visual = None
        if fusion != "tactile":
            trunk = ENCODERS[visual](config)
            own_norm = visual in _OWN_NORM
            self.visual = StreamEncoder(trunk, 2, k, not own_norm, config.pool_grid, image_size)
        # §3.2.1: the tactile stream is GAP (or the pool grid) then FC (no LayerNorm)
        self.tactile = (
            StreamEncoder(ENCODERS[tactile](config), 1, k, False, config.pool_grid, tactile_size)
            if fusion != "vision"
            else None
        )
        self.fusion = FUSIONS[fusion](k, n_outputs)
        self.head = HEADS[head](k, n_outputs, softmax_output)
        self.register_buffer("target_mean", torch.zeros(n_outputs))
        self.register_buffer("target_scale", torch.ones(n_outputs))
        self.step_weight = 0.0  # training loss weight of the length-1 passes (set by fit)
        #: forward's contexts: the model's own previous predictions (True) or ``context``
        self.own_context = True
        self.difference = config.step_input == "difference"

    # -- encoders

    def encode_side(self, cams: torch.Tensor, tactile: torch.Tensor):
        """``cams (N, 6, H, W)`` (cam_x, cam_y RGB), ``tactile (N, 3, H, W)`` -> ``(v, h)``,
        ``(N, K)`` each (None for a stream the fusion does not use)."""
        n, _, hh, ww = cams.shape
        v = h = None
        if self.visual is not None:
            v = self.visual(self.camera_preprocess(cams.reshape(n * 2, 3, hh, ww)))
        if self.tactile is not None:
            h = self.tactile(self.tactile_preprocess(tactile))
        return v, h

    def encode(self, images: torch.Tensor):
        """``(N, 18, H, W)`` -> ``((v_ref, h_ref), (v_cur, h_cur))``: ref and cur in one
        batch through the shared encoders."""
        n = images.shape[0]
        cams = torch.cat([images[:, 0:6], images[:, 6:12]])
        tactile = torch.cat([images[:, 12:15], images[:, 15:18]])
        v, h = self.encode_side(cams, tactile)

        def split(z):
            return (None, None) if z is None else (z[:n], z[n:])

        (v_ref, v_cur), (h_ref, h_cur) = split(v), split(h)
        return (v_ref, h_ref), (v_cur, h_cur)

    # -- fusion, head

    def standardise(self, d: torch.Tensor) -> torch.Tensor:
        return (d - self.target_mean) / self.target_scale

    def _like(self, v, h):
        return v if v is not None else h

    def fuse(self, v, h, context: torch.Tensor | None):
        """Fused features ``(..., K)`` and gates ``(..., 2)``; ``context`` in target units
        (None: zero deviation)."""
        z = self._like(v, h)
        if context is None:
            context = torch.zeros(*z.shape[:-1], self.n_outputs, device=z.device, dtype=z.dtype)
        v = v if v is not None else torch.zeros_like(z)
        h = h if h is not None else torch.zeros_like(z)
        return self.fusion(v, h, self.standardise(context))

    def pair(self, ref, cur, context: torch.Tensor):
        """Step inputs ``(..., 2K)`` (``[fused_cur, fused_ref]``, or ``[fused_cur -
        fused_ref, fused_ref]`` with ``step_input="difference"``) and the cur gates."""
        fused_ref, _ = self.fuse(*ref, None)
        fused_cur, gates = self.fuse(*cur, context)
        first = fused_cur - fused_ref if self.difference else fused_cur
        return torch.cat([first, fused_ref], dim=-1), gates

    def run_head(self, seq: torch.Tensor, lengths: torch.Tensor | None = None) -> torch.Tensor:
        return self.head(seq, lengths) * self.target_scale + self.target_mean

    # -- passes

    def step(self, images: torch.Tensor, context: torch.Tensor):
        """One causal step: ``(B, 18, H, W)``, previous deviation ``(B, d)`` -> prediction
        ``(B, d)``, gates ``(B, 2)``."""
        ref, cur = self.encode(images)
        x, gates = self.pair(ref, cur, context)
        return self.run_head(x[:, None])[:, 0], gates

    def forward(
        self, images: torch.Tensor, lengths: torch.Tensor, context: torch.Tensor
    ) -> torch.Tensor:
        b, t = images.shape[:2]
        lengths = lengths.to(images.device).long()
        valid = (torch.arange(t, device=images.device)[None, :] < lengths[:, None]).reshape(-1)
        flat = images.reshape(b * t, *images.shape[2:])[valid]
        ref, cur = self.encode(flat)
        if self.own_context:
            return self._forward_own_context(ref, cur, valid, b, t, lengths)
        x, _ = self.pair(ref, cur, context.reshape(b * t, -1)[valid].to(flat.device).float())
        seq = x.new_zeros(b * t, x.shape[-1])
        seq[valid] = x
        seq = seq.reshape(b, t, -1)
        pred = self.run_head(seq, lengths)
        if self.head.recurrent and self.step_weight > 0:
            one = self.run_head(seq.reshape(b * t, 1, -1)).reshape(b, t, -1)
        else:
            one = pred
        return torch.stack([pred, one], dim=2)

    def _forward_own_context(self, ref, cur, valid, b: int, t: int, lengths: torch.Tensor):
        """:meth:`forward` with each step gated by the model's own (detached) length-1
        prediction for the previous step, zeros at the start: the contexts of
        ``predict(..., sequence_ids=...)`` and of the run-time steps."""
        like = self._like(*cur)

        def grid(z):
            if z is None:
                return None
            g = z.new_zeros(b * t, z.shape[-1])
            g[valid] = z
            return g.reshape(b, t, -1)

        ref_g, cur_g = [grid(z) for z in ref], [grid(z) for z in cur]
        ctx = like.new_zeros(b, self.n_outputs)
        xs, ones = [], []
        for s in range(t):
            at = [None if g is None else g[:, s] for g in (*ref_g, *cur_g)]
            x, _ = self.pair(tuple(at[:2]), tuple(at[2:]), ctx)
            p = self.run_head(x[:, None])[:, 0]
            xs.append(x)
            ones.append(p)
            ctx = p.detach()
        one = torch.stack(ones, dim=1)
        pred = self.run_head(torch.stack(xs, dim=1), lengths) if self.head.recurrent else one
        return torch.stack([pred, one], dim=2)


def parameter_counts(graph: HVDSSNGraph) -> dict[str, int]:
    """Trainable parameters: ``visual``, ``tactile`` (each shared by ref and cur, counted
    once; trunk + projection), ``fusion``, ``head``, ``total``."""
    return {
        "visual": count_parameters(graph.visual) if graph.visual is not None else 0,
        "tactile": count_parameters(graph.tactile) if graph.tactile is not None else 0,
        "fusion": count_parameters(graph.fusion),
        "head": count_parameters(graph.head),
        "total": count_parameters(graph),
    }


# ------------------------------------------------------------------------ training


class _HVNet(_SequenceNet):
    """Euclidean (L2-norm) loss on z-scored targets over valid steps; recurrent heads add
    ``step_weight`` times the loss of the length-1 passes."""

    def get_loss(self, y_pred, y_true, X=None, training=False):
        y_true = skorch.utils.to_tensor(y_true, device=self.device)
        lengths = skorch.utils.to_tensor(X["lengths"], device=self.device)
        steps = torch.arange(y_pred.shape[1], device=y_pred.device)
        mask = (steps[None, :] < lengths[:, None]).to(y_pred.dtype)
        residual = (y_pred - y_true[:, :, None]) / self.module_.target_scale
        dist = (residual.square().sum(dim=-1) + 1e-12).sqrt()  # (B, T, 2)
        per_pass = (dist * mask[..., None]).sum(dim=(0, 1)) / mask.sum()
        weight = float(self.module_.step_weight) if self.module_.head.recurrent else 0.0
        return per_pass[0] + weight * per_pass[1]


class _SequenceData(torch.utils.data.Dataset):
    """Sequences gathered on access (no copy of the whole image stack)."""

    def __init__(self, images, targets, context, index, lengths):
        self.images, self.targets, self.context = images, targets, context
        self.index, self.lengths = index, lengths

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int):
        idx = self.index[i]
        safe = np.where(idx >= 0, idx, idx[0])
        X = {
            "images": torch.from_numpy(np.ascontiguousarray(self.images[safe])),
            "lengths": torch.tensor(int(self.lengths[i])),
            "context": torch.from_numpy(self.context[safe]),
        }
        return X, torch.from_numpy(self.targets[safe])


def _hand_over(source: nn.Module, target: nn.Module) -> None:
    """Copy every weight and buffer but the head's from ``source`` to ``target`` (graphs
    that differ only in their head: the warm-up's hand-over)."""
    state = {k: v for k, v in source.state_dict().items() if not k.startswith("head.")}
    result = target.load_state_dict(state, strict=False)
    left = [k for k in result.missing_keys if not k.startswith("head.")]
    if left or result.unexpected_keys:  # pragma: no cover - the graphs are built alike
        raise RuntimeError(
            f"hand-over mismatch: missing {left}, unexpected {result.unexpected_keys}"
        )


def previous_targets(Y: np.ndarray, index: np.ndarray) -> np.ndarray:
    """The training context: each sample's previous target within its sequence (zeros at a
    sequence start). ``index`` ``(S, T)`` as from sequence ids (-1 padding)."""
    ctx = np.zeros_like(Y)
    for row in index:
        row = row[row >= 0]
        ctx[row[1:]] = Y[row[:-1]]
    return ctx


def check_hv_images(images: Any, *, name: str = "images") -> np.ndarray:
    """Validate HV-DSSN input ``(n, 18, H, W)`` uint8 (or float in [0, 1])."""
    arr = images.detach().cpu().numpy() if isinstance(images, torch.Tensor) else np.asarray(images)
    if arr.ndim != 4 or arr.shape[1] != N_CHANNELS:
        raise DataError(
            f"{name} must have shape (n, 18, H, W): [ref cam_x RGB, ref cam_y RGB, cur cam_x "
            f"RGB, cur cam_y RGB, ref tactile RGB, cur tactile RGB]; got shape {arr.shape}"
        )
    return siamese.check_images(arr, name=name)


def _load_trunk_weights(trunk: nn.Module, path: str, what: str) -> None:
    """Load a local safetensors state dict into a trunk (classifier keys dropped)."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    try:
        state = load_file(str(path))
    except (SafetensorError, OSError) as exc:
        raise ConfigError(f"{what}: {path}: not a readable safetensors file ({exc})") from None
    own = trunk.state_dict()
    state = {k: v for k, v in state.items() if k in own}
    try:
        trunk.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise ConfigError(f"{what}: {path} does not fit the {what} trunk: {exc}") from None


@dataclasses.dataclass(frozen=True, eq=False)
class HVDSSNState:
    """What :meth:`HVDSSNRegressor.predict_step` carries between cycles.

    Attributes
    ----------
    prediction : ndarray of shape (d,)
        The most recent prediction (the next step's gating context).
    ref_key : ndarray or None
        The reference channels (ref cameras, ref tactile) the cached features belong to.
    ref_features : Tensor or None
        Fused reference features (gated at zero deviation, so they depend on the reference
        images only); reused while the reference images are unchanged.
    """

    prediction: np.ndarray
    ref_key: np.ndarray | None = None
    ref_features: Any = None


_REF_CHANNELS = np.r_[0:6, 12:15]

_HV_RULES: dict[str, Callable[[Any], bool]] = {
    **{k: v for k, v in _COMMON_RULES.items() if k not in ("monitor", "standardize")},
    "visual_encoder": one_of(*ENCODERS),
    "tactile_encoder": one_of(*ENCODERS),
    "head": one_of(*HEADS),
    "fusion": one_of(*FUSIONS),
    "config": one_of("auto", *CONFIGS),
    "n_features": optional(lambda v: positive_int(v) and v >= 4 and v % 2 == 0),
    "image_size": optional(lambda v: positive_int(v) and v >= MIN_IMAGE_SIZE),
    "softmax_output": lambda v: isinstance(v, (bool, np.bool_)),
    "train_context": one_of("prediction", "target"),
    "step_loss_weight": nonneg_real,
    "warmup_epochs": lambda v: v == "auto" or (_is_int(v) and v >= 0),
    "weight_decay": nonneg_real,
    "visual_weights": optional(lambda v: isinstance(v, (str, os.PathLike))),
    "tactile_weights": optional(lambda v: isinstance(v, (str, os.PathLike))),
}
_HV_RULES["n_features"].__doc__ = "an even int >= 4 or None"
_HV_RULES["image_size"].__doc__ = f"an int >= {MIN_IMAGE_SIZE} or None"
_HV_RULES["softmax_output"].__doc__ = "True or False"
_HV_RULES["warmup_epochs"].__doc__ = "'auto' or an int >= 0"
_HV_RULES["visual_weights"].__doc__ = "a path to a safetensors file or None"
_HV_RULES["tactile_weights"].__doc__ = "a path to a safetensors file or None"

#: (visual, tactile, head, fusion) -> registered name; tactile None: not used.
_NAMES: dict[tuple[str, str | None, str, str], str] = {
    ("convnext", "seresnet50", "bilstm", "gated"): "hvdssn",
    ("vgg16", None, "fc", "vision"): "hv-vgg16-fc",
    ("vgg16", "vgg16", "lstm", "concat"): "hv-dt-vgg16-lstm",
    ("convnext", "convnext", "lstm", "gated"): "dssn-convnext-lstm",
    ("convnext", "convnext", "bilstm", "gated"): "dssn-convnext-bilstm",
    ("resnet50", "resnet50", "bilstm", "gated"): "dssn-resnet50-bilstm",
    ("seresnet50", "seresnet50", "bilstm", "gated"): "dssn-seresnet50-bilstm",
    ("convnext", None, "bilstm", "vision"): "hvdssn-vision-only",
    (None, "seresnet50", "bilstm", "tactile"): "hvdssn-tactile-only",
    ("convnext", "seresnet50", "bilstm", "equal"): "hvdssn-equal",
    ("convnext", "seresnet50", "bilstm", "concat"): "hvdssn-concat",
}


class HVDSSNRegressor(RegressorMixin, BaseEstimator):
    """HV-DSSN: camera and tactile image pairs -> 6-DoF deviation (seed 002).

    Parameters
    ----------
    visual_encoder, tactile_encoder : {"convnext", "seresnet50", "resnet50", "vgg16"}
        Trunks of the two streams (:data:`ENCODERS`); default ConvNeXt and SE-ResNet-50.
    head : {"bilstm", "lstm", "fc"}, default="bilstm"
    fusion : {"gated", "equal", "concat", "vision", "tactile"}, default="gated"
    config : {"auto", "paper", "cpu", "tiny"}, default="auto"
        Network size (:data:`CONFIGS`); ``"auto"`` is ``"cpu"`` with ``quick=True``, else
        ``"paper"``.
    n_features : int or None
        ``K``; None takes the config's.
    image_size : int or None
        Side images are resized to; None takes the config's.
    softmax_output : bool, default=True
        Softmax before the final linear projection, as §3.3 writes (see the module docstring
        for what it costs).
    train_context : {"prediction", "target"}, default="prediction"
        The gating context at training: the model's own detached prediction for the
        previous step (what it gets at run time), or the previous step's true target
        (teacher forcing; leaks the answer on servo sequences, see the module docstring).
    step_loss_weight : float, default=1.0
        Weight of the length-1 (run-time) passes in the loss of a recurrent head.
    warmup_epochs : int or "auto", default="auto"
        Recurrent heads only: the first this many of the ``max_epochs`` train the encoders
        and the fusion through a per-step FC head (:class:`FCHead`), whose weights but the
        head's the (Bi)LSTM head then starts from; ``"auto"`` is half of them. Trained
        from scratch through the BiLSTM head alone, the encoders learned nothing from the
        cameras (module docstring, "Warm-up"). 0: no warm-up; the FC head has none.
    visual_weights, tactile_weights : path or None
        Local safetensors state dicts of the trunks to start from (default: random init).
    max_epochs : int, default=100
    batch_size : int, default=8
        Samples per optimiser step; with ``sequence_ids`` whole sequences of about that
        many samples in all (:func:`assemblykit.models._siamese.sequences_per_batch`).
    lr : float or None, default=1e-4
        §4.4.1's learning rate (Adam).
    optimizer : {"adam", "sgd"}, default="adam"
    weight_decay : float, default=0.0
    patience : int or None
        Early stopping on ``valid_loss``; the best epoch's weights are restored in any case.
    valid_fraction : float, default=0.2
        Random hold-out of whole sequences.
    clip_norm : float or None
    random_state : int or None
    device : str, default="auto"
        ``"auto"``: CUDA when present.
    quick : bool, default=False
        Cap epochs (20) and patience (5); ``config="auto"`` becomes ``"cpu"``.
    verbose : int, default=0

    Attributes
    ----------
    config_ : HVDSSNConfig
    n_outputs_ : int
    image_shape_ : tuple of int
        ``(18, H, W)`` of the training images.
    net_ : skorch net; ``net_.module_`` is the :class:`HVDSSNGraph`.
    history_ : list of dict
    """

    def __init__(
        self,
        *,
        visual_encoder: str = "convnext",
        tactile_encoder: str = "seresnet50",
        head: str = "bilstm",
        fusion: str = "gated",
        config: str = "auto",
        n_features: int | None = None,
        image_size: int | None = None,
        softmax_output: bool = True,
        train_context: str = "prediction",
        step_loss_weight: float = 1.0,
        warmup_epochs: int | str = "auto",
        visual_weights: str | None = None,
        tactile_weights: str | None = None,
        max_epochs: int = 100,
        batch_size: int = 8,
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

    # ---------------------------------------------------------------- building

    def registry_name(self) -> str:
        """The :data:`~assemblykit.registry.MODELS` name of this variant (``"hvdssn"`` with
        its parameters for combinations no table row names)."""
        vis = None if self.fusion == "tactile" else self.visual_encoder
        tac = None if self.fusion == "vision" else self.tactile_encoder
        return _NAMES.get((vis, tac, self.head, self.fusion), "hvdssn")

    def _resolved(self) -> tuple[HVDSSNConfig, int, int]:
        cfg = resolve_config(self.config, bool(self.quick))
        k = cfg.n_features if self.n_features is None else int(self.n_features)
        size = cfg.image_size if self.image_size is None else int(self.image_size)
        return cfg, k, size

    def build_graph(
        self, n_outputs: int = 6, config: HVDSSNConfig | None = None, *, head: str | None = None
    ) -> HVDSSNGraph:
        """The untrained graph (parameter counts, tests); ``config`` replaces the named
        config's sizes (a saved model's, see :func:`load_hvdssn`); ``head`` replaces
        :attr:`head` (the warm-up's FC head)."""
        check_params(self, _HV_RULES)
        cfg, k, size = self._resolved()
        if config is not None:
            cfg = config
        return HVDSSNGraph(
            self.visual_encoder, self.tactile_encoder, head or self.head, self.fusion, cfg,
            n_features=k, image_size=size, n_outputs=n_outputs,
            softmax_output=bool(self.softmax_output),
        )  # fmt: skip

    def _make_net(self, module: nn.Module, callbacks: list[Any], **kw: Any) -> _HVNet:
        return siamese.make_sequence_net(self, _HVNet, module, callbacks, **kw)

    def _check_y(self, y: Any, n: int) -> np.ndarray:
        if y is None:
            raise ValueError(f"{type(self).__name__} requires y to be passed, but y is None")
        y = np.asarray(y, dtype=np.float32)
        if y.ndim == 1:
            y = y[:, None]
        if y.ndim != 2 or len(y) != n:
            raise DataError(
                f"y must have shape ({n}, 6) (dx, dy, dz, rx, ry, rz); got {np.shape(y)}"
            )
        if not np.isfinite(y).all():
            raise DataError("y has NaN or inf")
        return np.ascontiguousarray(y)

    # --------------------------------------------------------------------- fit

    def fit(self, X: Any, y: Any, *, sequence_ids: Any = None) -> HVDSSNRegressor:
        """Train on observation pairs ``X`` and deviations ``y``.

        Parameters
        ----------
        X : array-like of shape (n, 18, H, W)
            uint8 (or float in [0, 1]) in :data:`IMAGE_LAYOUT`.
        y : array-like of shape (n, 6)
            Current minus target TCP pose (dx, dy, dz [mm], rx, ry, rz [deg]).
        sequence_ids : array-like of shape (n,), optional
            Samples sharing an id are the successive steps (in array order) of one alignment;
            None: every sample is a sequence of one step (zero context).

        Returns
        -------
        self
        """
        check_params(self, _HV_RULES)
        X = check_hv_images(X, name="X")
        n, c, h, w = X.shape
        if n < 2:
            raise DataError(f"got {n} sample(s); {type(self).__name__} needs at least 2")
        Y = self._check_y(y, n)
        cfg, _, _ = self._resolved()
        index, lengths = _sequences(n, sequence_ids)
        context = previous_targets(Y, index)
        self.config_ = cfg
        self.n_outputs_ = Y.shape[1]
        self.image_shape_ = (c, h, w)
        self.n_features_in_ = c * h * w

        seed = int(check_random_state(self.random_state).randint(np.iinfo(np.int32).max))
        rng = np.random.default_rng(seed)
        valid_seq, train_seq = siamese.hold_out_sequences(len(index), self.valid_fraction, rng)
        train_samples = index[train_seq][index[train_seq] >= 0]
        epochs, patience = int(self.max_epochs), self.patience
        if self.quick:
            epochs = min(epochs, QUICK_MAX_EPOCHS)
            patience = QUICK_PATIENCE if patience is None else min(patience, QUICK_PATIENCE)

        def data(seqs: np.ndarray) -> _SequenceData:
            return _SequenceData(X, Y, context, index[seqs], lengths[seqs])

        warm = self._warmup(epochs)
        device = resolve_device(self.device)
        with torch.random.fork_rng(devices=[] if device == "cpu" else None):
            torch.manual_seed(seed)
            module = self.build_graph(self.n_outputs_)
            module.step_weight = float(self.step_loss_weight)
            module.own_context = self.train_context == "prediction"
            stats = rng.choice(train_samples, min(len(train_samples), STATS_SAMPLES), replace=False)
            stats = np.sort(stats)
            for pre, lo, hi in ((module.camera_preprocess, 0, 12), (module.tactile_preprocess, 12, 18)):  # fmt: skip
                DSNNRegressor._set_image_stats(
                    types.SimpleNamespace(preprocess=pre), X[stats, lo:hi].reshape(-1, 3, h, w)
                )
            mean = Y[train_samples].mean(axis=0)
            scale = Y[train_samples].std(axis=0)
            scale[~(scale > 1e-8)] = 1.0
            module.target_mean.copy_(torch.as_tensor(mean))
            module.target_scale.copy_(torch.as_tensor(scale))
            for path, stream, what in (
                (self.visual_weights, module.visual, "visual_weights"),
                (self.tactile_weights, module.tactile, "tactile_weights"),
            ):
                if path is not None and stream is not None:
                    _load_trunk_weights(stream.trunk, path, what)
            train, valid = data(train_seq), None if valid_seq is None else data(valid_seq)
            batch = sequences_per_batch(self.batch_size, lengths[train_seq])
            history: list[dict[str, Any]] = []
            if warm:
                # the encoders and the fusion first learn through a per-step FC head, then
                # the recurrent head starts from them (module docstring, "Warm-up")
                first = self.build_graph(self.n_outputs_, head="fc")
                _hand_over(module, first)
                first.own_context = module.own_context
                net = self._train(first, warm, patience, train, valid, batch)
                history += self._history(net, "fc", 0)
                _hand_over(net.module_, module)
                # the FC graph, its optimizer state and early stopping's best weights are
                # not needed any more: free them before the recurrent phase
                del first, net
                if str(device).startswith("cuda"):
                    torch.cuda.empty_cache()
            net = self._train(module, epochs - warm, patience, train, valid, batch)
            # numbered after the warm-up epochs that ran (early stopping may end it early)
            history += self._history(net, self.head, len(history))
        net.train_split = None
        net.batch_size = int(self.batch_size)  # inference batches as a restored net's
        net.module_.eval()
        self.net_ = net
        self.history_ = history
        return self

    def _warmup(self, epochs: int) -> int:
        """Epochs of the FC-head warm-up within ``epochs``: none for the FC head;
        ``"auto"`` half of them (none with a single epoch). Under ``quick`` an int that
        the epoch cap leaves no room for is scaled with it (to ``warmup_epochs *
        epochs / max_epochs``), so that a valid spec runs quick too."""
        if self.head == "fc":
            return 0
        if self.warmup_epochs == "auto":
            return epochs // 2
        warm = int(self.warmup_epochs)
        if self.quick and warm >= epochs and warm < int(self.max_epochs):
            return warm * epochs // int(self.max_epochs)
        if warm >= epochs:
            raise ConfigError(
                f"warmup_epochs={warm} leaves no epoch for the {self.head!r} head "
                f"(max_epochs={epochs}); it must be smaller than max_epochs"
            )
        return warm

    def _train(self, module, epochs: int, patience, train, valid, batch: int) -> _HVNet:
        callbacks = siamese.sequence_callbacks(valid is not None, epochs, patience, self.clip_norm)
        net = self._make_net(
            module,
            callbacks,
            batch_size=batch,
            max_epochs=epochs,
            train_split=predefined_split(valid) if valid is not None else None,
            iterator_train__shuffle=True,
        )
        net.fit(train, None)
        return net

    @staticmethod
    def _history(net, head: str, offset: int) -> list[dict[str, Any]]:
        rows = [{k_: _plain(row.get(k_)) for k_ in _HISTORY} for row in net.history]
        for row in rows:
            if row.get("epoch") is not None:
                row["epoch"] += offset
            row["head"] = head
        return rows

    # ----------------------------------------------------------------- predict

    def _check_X(self, X: Any, name: str = "X") -> np.ndarray:
        X = check_hv_images(X, name=name)
        if tuple(X.shape[1:]) != tuple(self.image_shape_):
            raise DataError(
                f"{name} has images of shape {tuple(X.shape[1:])} (channels, H, W); "
                f"{type(self).__name__} was fitted on {tuple(self.image_shape_)}"
            )
        return X

    def _module(self) -> tuple[HVDSSNGraph, torch.device]:
        module = self.net_.module_
        if module.training:  # eval() walks every submodule: not on each control cycle
            module.eval()
        return module, module.target_mean.device

    def _encode_all(self, X: np.ndarray):
        module, device = self._module()
        refs, curs = [], []
        for start in range(0, len(X), PREDICT_BATCH):
            ref, cur = module.encode(torch.as_tensor(X[start : start + PREDICT_BATCH]).to(device))
            refs.append(ref)
            curs.append(cur)

        def cat(parts, i):
            return None if parts[0][i] is None else torch.cat([p[i] for p in parts])

        return (cat(refs, 0), cat(refs, 1)), (cat(curs, 0), cat(curs, 1))

    def _run(self, X: Any, sequence_ids: Any, causal: bool):
        """Predictions, gates and contexts ``(n, d), (n, 2), (n, d)``."""
        check_is_fitted(self, "net_")
        X = self._check_X(X)
        n, d = len(X), self.n_outputs_
        module, device = self._module()
        index, lengths = _sequences(n, sequence_ids)
        with torch.no_grad():
            (v_ref, h_ref), (v_cur, h_cur) = self._encode_all(X)

            def rows(z, idx):
                return None if z is None else z[idx]

            context = torch.zeros(n, d, device=device)
            step_pred = torch.zeros(n, d, device=device)
            gates = torch.zeros(n, 2, device=device)
            for t in range(index.shape[1]):  # causal, autoregressive rollout over the steps
                alive = index[:, t] >= 0
                idx = torch.as_tensor(index[alive, t], device=device)
                if t > 0:
                    context[idx] = step_pred[torch.as_tensor(index[alive, t - 1], device=device)]
                x, g = module.pair(
                    (rows(v_ref, idx), rows(h_ref, idx)),
                    (rows(v_cur, idx), rows(h_cur, idx)),
                    context[idx],
                )
                step_pred[idx] = module.run_head(x[:, None])[:, 0]
                gates[idx] = g
            pred = step_pred
            if not causal and module.head.recurrent and index.shape[1] > 1:
                safe = torch.as_tensor(np.where(index >= 0, index, 0), device=device)
                x, _ = module.pair(
                    (rows(v_ref, safe), rows(h_ref, safe)),
                    (rows(v_cur, safe), rows(h_cur, safe)),
                    context[safe],
                )
                seq = module.run_head(x, torch.as_tensor(lengths, device=device))
                pred = torch.zeros(n, d, device=device)
                valid = index >= 0
                pred[torch.as_tensor(index[valid], device=device)] = seq[
                    torch.as_tensor(valid, device=device)
                ]
        as_np = lambda t: t.cpu().numpy().astype(np.float64)  # noqa: E731
        return as_np(pred), as_np(gates), as_np(context)

    def predict(self, X: Any, *, sequence_ids: Any = None, causal: bool = False) -> np.ndarray:
        """Deviations ``(n, d)`` in the targets' units.

        Parameters
        ----------
        X : array-like of shape (n, 18, H, W)
        sequence_ids : array-like of shape (n,), optional
            Steps of one alignment share an id (array order is time order); each step's
            context is the model's own prediction for the previous step. None: each sample
            alone, zero context.
        causal : bool, default=False
            True: the chained run-time steps (exactly :meth:`predict_step` over each
            sequence). False: the (Bi)LSTM over each whole sequence with those contexts.
        """
        return self._run(X, sequence_ids, bool(causal))[0]

    def gates(self, images: Any, *, sequence_ids: Any = None) -> np.ndarray:
        """Mean gate values ``(n, 2)`` = (g_v, g_h) of each current observation, with the
        contexts of :meth:`predict` (autoregressive with ``sequence_ids``, else zero).
        Fixed fusions give (1, 0), (0, 1), (0.5, 0.5); concatenation has none (NaN)."""
        return self._run(images, sequence_ids, True)[1]

    def predict_step(self, obs: Any, state: Any = None) -> tuple[np.ndarray, HVDSSNState]:
        """One control cycle (seed 002 §3.3 run time, Algorithm 1 line 4).

        A length-1 pass (zero LSTM state) over the current observation, gated with the most
        recent prediction as the context; nothing else is carried. The reference features
        are cached while the reference channels stay identical (they do not depend on the
        context), which does not change the result.

        Parameters
        ----------
        obs : array-like of shape (18, H, W) or (1, 18, H, W)
        state : HVDSSNState, array-like of shape (d,), or None
            What the previous call returned, or a previous deviation to use as the context;
            None at the first step (zero context).

        Returns
        -------
        pred : ndarray of shape (d,)
        state : HVDSSNState
        """
        check_is_fitted(self, "net_")
        obs = np.asarray(obs)
        if obs.ndim == 3:
            obs = obs[None]
        if obs.ndim != 4 or len(obs) != 1:
            raise DataError(f"obs must have shape (18, H, W) or (1, 18, H, W); got {obs.shape}")
        X = self._check_X(obs, name="obs")
        d = self.n_outputs_
        cached = None
        if state is None:
            prev = np.zeros(d)
        elif isinstance(state, HVDSSNState):
            prev = state.prediction
            if state.ref_key is not None and np.array_equal(state.ref_key, X[0, _REF_CHANNELS]):
                cached = state.ref_features
        else:
            prev = np.asarray(state, dtype=np.float64)
        if prev.shape != (d,) or not np.isfinite(prev).all():
            raise DataError(f"state must be the previous HVDSSNState or a finite ({d},) deviation")
        module, device = self._module()
        with torch.no_grad():
            x = torch.as_tensor(X).to(device)
            ctx = torch.as_tensor(prev[None], dtype=torch.float32, device=device)
            if cached is None:
                ref, cur = module.encode(x)
                cached, _ = module.fuse(*ref, None)
            else:
                cur = module.encode_side(x[:, 6:12], x[:, 15:18])
            fused_cur, _ = module.fuse(*cur, ctx)
            seq = torch.cat([fused_cur, cached], dim=-1)[:, None]
            pred = module.run_head(seq)[0, 0].cpu().numpy().astype(np.float64)
        return pred, HVDSSNState(pred, X[0, _REF_CHANNELS].copy(), cached)

    def n_parameters(self) -> int:
        """Trainable parameters of the fitted network."""
        check_is_fitted(self, "net_")
        return count_parameters(self.net_.module_)

    def parameter_counts(self) -> dict[str, int]:
        """:func:`parameter_counts` of the fitted graph."""
        check_is_fitted(self, "net_")
        return parameter_counts(self.net_.module_)

    def restore(
        self,
        n_outputs: int,
        image_shape: tuple[int, int, int],
        state_dict: dict[str, torch.Tensor],
        history: list[dict[str, Any]] | None = None,
        config: HVDSSNConfig | None = None,
    ) -> HVDSSNRegressor:
        """Rebuild a fitted estimator from saved weights (used by :func:`load_hvdssn`);
        ``config``: the sizes it was trained with (default: its named config's now)."""
        check_params(self, _HV_RULES)
        self.config_ = resolve_config(self.config, bool(self.quick)) if config is None else config
        self.n_outputs_ = int(n_outputs)
        self.image_shape_ = tuple(int(v) for v in image_shape)
        self.n_features_in_ = int(np.prod(self.image_shape_))
        module = self.build_graph(self.n_outputs_, self.config_)
        module.load_state_dict(state_dict, strict=True)
        net = self._make_net(module, [], max_epochs=1, train_split=None)
        net.initialize()
        net.module_.eval()
        self.net_ = net
        self.history_ = list(history or [])
        return self

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.three_d_array = True
        tags.target_tags.multi_output = True
        tags.non_deterministic = self.random_state is None
        return tags


# ---------------------------------------------------------------------- persistence


def save_hvdssn(estimator: HVDSSNRegressor, directory: str | os.PathLike) -> Path:
    """Save a fitted :class:`HVDSSNRegressor` as ``model.json`` + ``weights.safetensors``
    (the family-saved layout of :func:`assemblykit.models._siamese.save_siamese`; ``kind``
    ``"torch-hvdssn"``; no pickle)."""
    from safetensors.torch import save_file

    check_is_fitted(estimator, "net_")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    params = estimator.get_params(deep=False)
    if not isinstance(params.get("random_state"), (int, type(None))):
        params["random_state"] = None
    for key in ("visual_weights", "tactile_weights"):
        if params.get(key) is not None:
            params[key] = str(params[key])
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
        "image_layout": list(IMAGE_LAYOUT),
        "n_outputs": int(estimator.n_outputs_),
        "image_shape": list(estimator.image_shape_),
        "parameter_counts": parameter_counts(module),
        "history": estimator.history_,
        "sha256": _persist._sha256(weights),
    }
    _persist._write_atomic(
        directory / _persist.CONFIG_FILE,
        lambda p: p.write_text(json.dumps(config, indent=2, allow_nan=True)),
    )
    return directory


def _saved_config(doc: Any, where: Path) -> HVDSSNConfig | None:
    """The :class:`HVDSSNConfig` recorded in ``model.json`` (fields added since it was
    written take their defaults, which are the earlier behaviour); None if absent."""
    if doc is None:
        return None
    path = where.parent / _persist.CONFIG_FILE
    names = {f.name for f in dataclasses.fields(HVDSSNConfig)}
    if not isinstance(doc, dict) or not set(doc) <= names:
        raise FormatError(f"{path}: field 'config' is not an HV-DSSN config")
    try:
        return HVDSSNConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in doc.items()})
    except (TypeError, ConfigError) as exc:
        raise FormatError(f"{path}: field 'config': {exc}") from None


def load_hvdssn(directory: str | os.PathLike) -> HVDSSNRegressor:
    """Load a model saved by :func:`save_hvdssn` (no code is run from the files). The graph
    is rebuilt with the sizes recorded in its ``model.json`` (``config``), so a model saved
    before a change of a named config's defaults (e.g. the ``"cpu"`` ``pool_grid``) loads
    as it was trained."""
    fields = {"n_outputs": int, "image_shape": list}
    config, est, state, weights = _persist.read_torch_dir(
        Path(directory), SAVED_KIND, fields, HVDSSNRegressor, "an HV-DSSN regressor"
    )
    try:
        return est.restore(
            config["n_outputs"], tuple(config["image_shape"]), state,
            history=config.get("history"), config=_saved_config(config.get("config"), weights),
        )  # fmt: skip
    except RuntimeError as exc:
        raise FormatError(
            f"{weights}: weights do not fit model {config['name']!r}: {exc}"
        ) from None


# --------------------------------------------------------------------------- ONNX

#: Largest |ONNX - torch| accepted on the gate means (absolute).
GATES_ATOL = 1e-4


class _StepGraph(nn.Module):
    """``(images (b, 18, H, W), context (b, d)) -> (prediction (b, d), gates (b, 2))``."""

    def __init__(self, graph: HVDSSNGraph):
        super().__init__()
        self.graph = graph

    def forward(self, images: torch.Tensor, context: torch.Tensor):
        return self.graph.step(images, context)


def _gate_error(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if not np.array_equal(np.isnan(a), np.isnan(b)):
        return float("inf")
    finite = ~np.isnan(b)
    return float(np.abs(a[finite] - b[finite]).max()) if finite.any() else 0.0


def export_step_onnx(
    estimator: HVDSSNRegressor,
    path: str | os.PathLike,
    *,
    example: Any = None,
    opset: int | None = None,
) -> Path:
    """Export the causal step graph to ONNX: inputs ``images`` (batch, 18, H, W) (the
    example's dtype, uint8 by default) and ``context`` (batch, d) float32 (the previous
    prediction); outputs ``prediction`` (batch, d) and ``gates`` (batch, 2).

    Traced with :mod:`assemblykit.models._export`'s tracer (opset 18 for the antialiased
    resize). Parity with torch is checked on the example (full batch and first sample,
    random contexts): predictions within ``_export.REGRESSION_RTOL`` relative to
    ``max(1, max |torch|)``, gates within :data:`GATES_ATOL`; an export that misses raises
    :class:`~assemblykit.models._export.OnnxExportError` and writes nothing. ``<path>.json``
    records the parity error, tolerances and SHA-256.
    """
    import onnx
    import onnxruntime

    from assemblykit._io import write_json
    from assemblykit.models import _export

    check_is_fitted(estimator, "net_")
    opset = _export.DEFAULT_OPSET if opset is None else opset
    if not isinstance(opset, int) or isinstance(opset, bool) or opset < 18:
        raise ConfigError(f"opset must be an int >= 18 (antialiased resize); got {opset!r}")
    if example is None:
        rng = np.random.default_rng(0)
        example = rng.integers(0, 256, (2, *estimator.image_shape_), dtype=np.uint8)
    X = estimator._check_X(example, name="example")
    d = estimator.n_outputs_
    ctx = np.random.default_rng(1).standard_normal((len(X), d)).astype(np.float32)
    ctx *= estimator.net_.module_.target_scale.cpu().numpy()
    graph = _export._cpu_copy(estimator.net_.module_)
    spec = _export._GraphSpec(
        # eval(): the exporter restores the wrapper's mode afterwards, and a fresh module
        # is in training mode (batch-norm statistics would then move under the check)
        module=_StepGraph(graph).eval(),
        args=(torch.from_numpy(X), torch.from_numpy(ctx)),
        input_names=["images", "context"],
        output_names=["prediction", "gates"],
        dynamic_axes={k: {0: "batch"} for k in ("images", "context", "prediction", "gates")},
        meta={},
        parity=lambda model: 0.0,
        metric="max_rel_error",
        tolerance=_export.REGRESSION_RTOL,
    )
    meta = {
        "format": _export.FORMAT,
        "version": _export.FORMAT_VERSION,
        "name": estimator.registry_name(),
        "kind": "hvdssn-step",
        "inputs": spec.input_names,
        "outputs": spec.output_names,
        "image_shape": list(estimator.image_shape_),
        "image_dtype": str(X.dtype),
        "n_outputs": int(d),
        "image_layout": list(IMAGE_LAYOUT),
    }
    data = _export._with_metadata(_export._trace(spec, opset), meta)
    session = onnxruntime.InferenceSession(
        data, sess_options=_export._session_options(1, 1), providers=["CPUExecutionProvider"]
    )
    declared = {i.name for i in session.get_inputs()}  # an unread context is dropped
    with torch.no_grad():
        errors = {"prediction": 0.0, "gates": 0.0}
        for xs, cs in ((X, ctx), (X[:1], ctx[:1])):
            want_p, want_g = (
                t.numpy() for t in graph.step(torch.from_numpy(xs), torch.from_numpy(cs))
            )
            feed = {k: v for k, v in (("images", xs), ("context", cs)) if k in declared}
            got_p, got_g = session.run(None, feed)
            errors["prediction"] = max(
                errors["prediction"], _export._regression_error(got_p, want_p)
            )
            errors["gates"] = max(errors["gates"], _gate_error(got_g, want_g))
    if not (errors["prediction"] <= _export.REGRESSION_RTOL and errors["gates"] <= GATES_ATOL):
        raise _export.OnnxExportError(
            f"{meta['name']}: ONNX Runtime and torch disagree on the step graph: {errors}; "
            "nothing written"
        )
    path = Path(path)
    info = {
        "format": _export.EXPORT_FORMAT,
        "version": _export.FORMAT_VERSION,
        "onnx_file": path.name,
        "sha256": _export._sha256_bytes(data),
        "opset": int(opset),
        "name": meta["name"],
        "kind": meta["kind"],
        **_export._io_description(session),
        "parity": {
            "prediction_max_rel_error": errors["prediction"],
            "prediction_tolerance": _export.REGRESSION_RTOL,
            "gates_max_abs_error": errors["gates"],
            "gates_tolerance": GATES_ATOL,
            "batch_sizes": [len(X), 1],
            "provider": "CPUExecutionProvider",
        },
        "versions": {
            "torch": torch.__version__,
            "onnx": onnx.__version__,
            "onnxruntime": onnxruntime.__version__,
        },
        "metadata": meta,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    _persist._write_atomic(path, lambda p: p.write_bytes(data))
    write_json(_export.info_path(path), info)
    return path


class HVDSSNOnnxStep:
    """An exported step graph run by ONNX Runtime (CPU), with ``predict_step``.

    Parameters
    ----------
    path : path
        ``model.onnx`` from :func:`export_step_onnx`; its SHA-256 must match ``<path>.json``.
    intra_op_threads : int, default=1
    """

    def __init__(self, path: str | os.PathLike, *, intra_op_threads: int = 1):
        import onnxruntime

        from assemblykit.models import _export

        path = Path(path)
        info = _export._read_json(_export.info_path(path))
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise FormatError(f"{path}: missing") from None
        if _export._sha256_bytes(data) != info.get("sha256"):
            raise FormatError(f"{path}: SHA-256 does not match {_export.info_path(path)}")
        meta = info.get("metadata")
        if not isinstance(meta, dict) or meta.get("kind") != "hvdssn-step":
            raise FormatError(f"{_export.info_path(path)}: not an HV-DSSN step export")
        self.info, self.meta = info, meta
        self.image_shape = tuple(meta["image_shape"])
        self.n_outputs = int(meta["n_outputs"])
        self.image_dtype = np.dtype(meta["image_dtype"])
        self.session = onnxruntime.InferenceSession(
            data,
            sess_options=_export._session_options(intra_op_threads, 1),
            providers=["CPUExecutionProvider"],
        )
        self._inputs = {i.name for i in self.session.get_inputs()}

    def step(self, images: Any, context: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(b, 18, H, W)``, ``(b, d)`` -> prediction ``(b, d)``, gates ``(b, 2)``."""
        X = np.ascontiguousarray(np.asarray(images), dtype=self.image_dtype)
        if X.ndim != 4 or tuple(X.shape[1:]) != self.image_shape:
            raise DataError(f"images must have shape (b, {self.image_shape}); got {X.shape}")
        ctx = np.ascontiguousarray(np.asarray(context, dtype=np.float32).reshape(len(X), -1))
        feed = {"images": X, "context": ctx}
        # a fusion without gates (concat, equal, unimodal) never reads the context, and the
        # exporter drops an unused graph input
        pred, gates = self.session.run(None, {k: v for k, v in feed.items() if k in self._inputs})
        return pred.astype(np.float64), gates.astype(np.float64)

    def predict_step(self, obs: Any, state: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`HVDSSNRegressor.predict_step`; the state is the previous prediction."""
        obs = np.asarray(obs)
        obs = obs[None] if obs.ndim == 3 else obs
        prev = np.zeros(self.n_outputs) if state is None else np.asarray(state, np.float64)
        if hasattr(state, "prediction"):
            prev = np.asarray(state.prediction, np.float64)
        pred, _ = self.step(obs, prev[None])
        return pred[0], pred[0]


# ------------------------------------------------------------------------- registry

_TAGS = dict(kind="regressor", family="hvdssn", seed="002", input="images")


def _register(name: str, modality: str, defaults: dict[str, Any], doc: str) -> None:
    def factory(**params: Any) -> HVDSSNRegressor:
        return HVDSSNRegressor(**{**defaults, **params})

    factory.__name__ = name.replace("-", "_")
    factory.__doc__ = doc
    MODELS.register(name, modality=modality, **_TAGS)(factory)


_register(
    "hvdssn", "visuo-tactile", {},
    "HV-DSSN, the proposed model: ConvNeXt + SE-ResNet-50, gated fusion, BiLSTM (seed 002 "
    "Table 1 'Proposed', Table 2 'Gated attention'); any variant through its parameters.",
)  # fmt: skip
_register(
    "hv-vgg16-fc", "vision",
    {"visual_encoder": "vgg16", "tactile_encoder": "vgg16", "fusion": "vision", "head": "fc"},
    "Siamese VGG-16 + FC on the cameras only (seed 002 Table 1 'VGG-16+FC [31]').",
)  # fmt: skip
_register(
    "hv-dt-vgg16-lstm", "visuo-tactile",
    {"visual_encoder": "vgg16", "tactile_encoder": "vgg16", "fusion": "concat", "head": "lstm"},
    "Table 1 'DT+VGG-16+LSTM [32]', read as vision + tactile VGG-16 streams, concatenation "
    "+ FC, LSTM (the text never expands 'DT').",
)  # fmt: skip
for _enc, _head in (("convnext", "lstm"), ("convnext", "bilstm"), ("resnet50", "bilstm"),
                    ("seresnet50", "bilstm")):  # fmt: skip
    _register(
        f"dssn-{_enc}-{_head}", "visuo-tactile",
        {"visual_encoder": _enc, "tactile_encoder": _enc, "head": _head},
        f"DSSN with {_enc} on both streams, gated fusion, {_head} (seed 002 Table 1).",
    )  # fmt: skip
for _fusion, _name, _modality in (("vision", "vision-only", "vision"),
                                  ("tactile", "tactile-only", "tactile"),
                                  ("equal", "equal", "visuo-tactile"),
                                  ("concat", "concat", "visuo-tactile")):  # fmt: skip
    _register(
        f"hvdssn-{_name}",
        _modality,
        {"fusion": _fusion},
        f"HV-DSSN with fusion={_fusion!r} (seed 002 Table 2 ablation).",
    )
