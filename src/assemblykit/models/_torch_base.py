"""The bridge from torch networks to scikit-learn classifiers (through skorch).

Every network estimator here is a :class:`SeriesNetClassifier`: ``fit(X, y)`` on float32
series ``(n, c, L)`` (or ``(n, L)``, one channel), ``predict``, ``predict_proba``, ``score`` and
``loss(X, y)`` (the mean loss with the network's own criterion, the *test loss* of the papers'
tables). Training is a skorch :class:`~skorch.NeuralNetClassifier` with the usual callbacks
(early stopping that restores the best-validation weights, gradient-norm clipping, LR
schedules) rather than a hand-written loop.

The fitted network is one graph, raw series in and class scores out::

    (n, c, L) -> Standardize -> [encoding, e.g. recurrence plot] -> backbone -> (n, K) scores
                                                                    (or (n, m, K) for an
                                                                     ensemble of m members)

so the per-channel z-score fitted on the training series (and an image encoding, for the image
CNNs) travels with the weights when a model is exported.

Also here: the squared hinge loss of an L2-SVM output layer (Tang 2013; Keras'
``squared_hinge``), used by the seed-000 RP-CNN.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable
from math import ceil
from typing import Any

import numpy as np
import skorch
import torch
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.model_selection import train_test_split
from sklearn.utils import check_random_state
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_array, check_is_fitted, column_or_1d
from skorch.callbacks import Callback, EarlyStopping, EpochScoring, GradientNormClipping
from skorch.dataset import Dataset
from skorch.helper import predefined_split
from torch import nn

from assemblykit.errors import ConfigError, DataError

# Caps applied by ``quick=True``: enough epochs to see a learning curve on a CPU in seconds,
# never more than the configured values.
QUICK_MAX_EPOCHS = 20
QUICK_PATIENCE = 5

_OPTIMIZERS: dict[str, tuple[type[torch.optim.Optimizer], float]] = {
    # name: (class, default learning rate) -- Keras' defaults, which the seed papers used.
    "adam": (torch.optim.Adam, 1e-3),
    "sgd": (torch.optim.SGD, 1e-2),
}
_MONITORS = ("valid_loss", "valid_acc")
_HISTORY_KEYS = ("epoch", "train_loss", "valid_loss", "train_acc", "valid_acc", "lr", "dur")


# --------------------------------------------------------------------------------- losses


def squared_hinge(scores: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Squared hinge loss on one-vs-rest ``±1`` targets (Keras' ``squared_hinge``).

    ``mean_{i,k} max(0, 1 - t_ik * s_ik)^2`` over samples ``i`` and classes ``k``, where
    ``t_ik = +1`` for the true class and ``-1`` otherwise: the loss of an L2-SVM output layer
    (Tang, "Deep learning using linear support vector machines", 2013).

    Parameters
    ----------
    scores : Tensor of shape (n, K)
        Raw class scores (no softmax).
    target : Tensor of shape (n,) or (n, K)
        Class indices, or a ``±1`` matrix (a ``0/1`` matrix is mapped to ``±1`` as Keras does).

    Returns
    -------
    Tensor
        Scalar mean loss.
    """
    if scores.ndim != 2:
        raise DataError(f"scores must have shape (n, K); got {tuple(scores.shape)}")
    if target.ndim == 1:
        signs = 2.0 * nn.functional.one_hot(target.long(), scores.shape[1]).to(scores.dtype) - 1.0
    elif target.shape == scores.shape:
        signs = target.to(scores.dtype)
        if bool(((signs == 0) | (signs == 1)).all()):
            signs = 2.0 * signs - 1.0
    else:
        raise DataError(
            f"target must be class indices (n,) or a ±1 matrix {tuple(scores.shape)}; "
            f"got shape {tuple(target.shape)}"
        )
    return torch.clamp(1.0 - signs * scores, min=0.0).square().mean()


class SquaredHinge(nn.Module):
    """:func:`squared_hinge` as a criterion module."""

    def forward(self, scores: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return squared_hinge(scores, target)


def scores_to_proba(scores: torch.Tensor) -> torch.Tensor:
    """Softmax of class scores; an ensemble's ``(n, m, K)`` member scores are averaged.

    For an L2-SVM head the softmax of the margins is only a monotone normalisation (the
    ranking of classes, hence ``predict``, is that of the raw scores).
    """
    proba = torch.softmax(scores, dim=-1)
    return proba.mean(dim=1) if proba.ndim == 3 else proba


# ----------------------------------------------------------------------------- the graph


class Standardize(nn.Module):
    """Per-channel z-score with statistics fitted on the training series.

    ``(n, c, L) -> (n, c, L)``; the statistics are buffers, so they are part of the
    ``state_dict`` (and of an exported model).
    """

    def __init__(self, n_channels: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(1, n_channels, 1))
        self.register_buffer("scale", torch.ones(1, n_channels, 1))

    def set_stats(self, mean: np.ndarray, scale: np.ndarray) -> None:
        self.mean.copy_(torch.as_tensor(mean, dtype=torch.float32).view(1, -1, 1))
        self.scale.copy_(torch.as_tensor(scale, dtype=torch.float32).view(1, -1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.scale


class SeriesClassifierGraph(nn.Module):
    """Raw series in, class scores out: standardise, optionally encode, run the backbone.

    Parameters
    ----------
    n_channels : int
        Channels ``c`` of the input series.
    backbone : nn.Module
        ``(n, c, L)`` (or the encoder's output) -> ``(n, K)`` or ``(n, m, K)`` scores. If it
        has a ``penalty()`` method (a weight regulariser), the training loss adds it.
    encoder : nn.Module or None
        Series -> image encoding applied after standardisation.
    """

    def __init__(self, n_channels: int, backbone: nn.Module, encoder: nn.Module | None = None):
        super().__init__()
        self.standardize = Standardize(n_channels)
        self.encoder = encoder if encoder is not None else nn.Identity()
        self.backbone = backbone

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim == 2:  # (n, L) -> (n, 1, L)
            x = x.unsqueeze(1)
        return self.backbone(self.encoder(self.standardize(x)))

    def penalty(self) -> torch.Tensor:
        penalty = getattr(self.backbone, "penalty", None)
        if penalty is None:
            return torch.zeros((), device=self.standardize.mean.device)
        return penalty()


def same_conv1d(in_channels: int, out_channels: int, kernel_size: int, bias: bool = True):
    """Conv1d with Keras' "same" padding: ``(n, C, L) -> (n, C', L)``.

    An even kernel pads one more step at the end (as TensorFlow does), explicitly, instead of
    torch's ``padding="same"`` that copies the input for even kernels.
    """
    total = kernel_size - 1
    return nn.Sequential(
        nn.ConstantPad1d((total // 2, total - total // 2), 0.0),
        nn.Conv1d(in_channels, out_channels, kernel_size, bias=bias),
    )


def count_parameters(module: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


# ----------------------------------------------------------------------------- skorch net


class _SeriesNet(skorch.NeuralNetClassifier):
    """NeuralNetClassifier whose loss averages ensemble members and adds the weight penalty."""

    def get_loss(self, y_pred, y_true, X=None, training=False):
        y_true = skorch.utils.to_tensor(y_true, device=self.device)
        if y_pred.ndim == 3:  # (n, m, K): members trained side by side, each on its own loss
            loss = torch.stack(
                [self.criterion_(y_pred[:, j], y_true) for j in range(y_pred.shape[1])]
            ).mean()
        else:
            loss = self.criterion_(y_pred, y_true)
        return loss + self.module_.penalty()


class _RecordLR(Callback):
    """Write the learning rate of each epoch into the history (LR schedules change it)."""

    def on_epoch_end(self, net, **kwargs):
        net.history.record("lr", float(net.optimizer_.param_groups[0]["lr"]))


def resolve_device(device: str) -> str:
    """``"auto"`` -> ``"cuda"`` when a GPU is visible, else ``"cpu"``; other names as given."""
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return device


# ------------------------------------------------------------------------ param checking


def _is_int(v: Any) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def _is_real(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def positive_int(v: Any) -> bool:
    return _is_int(v) and v >= 1


def nonneg_real(v: Any) -> bool:
    return _is_real(v) and v >= 0 and np.isfinite(v)


def positive_real(v: Any) -> bool:
    return _is_real(v) and v > 0 and np.isfinite(v)


def probability(v: Any) -> bool:
    return _is_real(v) and 0 <= v < 1


def int_tuple(v: Any) -> bool:
    return isinstance(v, (tuple, list)) and len(v) > 0 and all(positive_int(x) for x in v)


def prob_tuple(v: Any) -> bool:
    return isinstance(v, (tuple, list)) and all(probability(x) for x in v)


def one_of(*choices: Any) -> Callable[[Any], bool]:
    def check(v: Any) -> bool:
        return isinstance(v, str) and v in choices

    check.__doc__ = "one of " + ", ".join(map(repr, choices))
    return check


def optional(check: Callable[[Any], bool]) -> Callable[[Any], bool]:
    def wrapped(v: Any) -> bool:
        return v is None or check(v)

    wrapped.__doc__ = (check.__doc__ or check.__name__.replace("_", " ")) + " or None"
    return wrapped


def _describe(check: Callable[[Any], bool]) -> str:
    return check.__doc__ or check.__name__.replace("_", " ")


#: Inputs of at most this many samples skip skorch's DataLoader (:func:`net_outputs`).
SMALL_BATCH = 64


def net_outputs(net: Any, X: np.ndarray) -> np.ndarray:
    """``net.predict_proba(X)`` (the module's first output after skorch's predict
    non-linearity), computed without a DataLoader when ``X`` holds at most
    :data:`SMALL_BATCH` samples.

    The closed loops predict one window per control cycle; skorch builds a Dataset and a
    DataLoader for every call, which cost about 1 ms per window against 0.2 ms for the
    network itself (``benchmarks/control_latency.py``). The small-batch path runs the same
    module in eval mode on the same float32 batch (one batch, as skorch's own iterator
    would make it for so few samples), so the outputs are the same.
    """
    if len(X) > SMALL_BATCH or not isinstance(X, np.ndarray):
        return net.predict_proba(X)
    net.check_is_fitted()
    nonlin = net._get_predict_nonlinearity()
    with torch.inference_mode():
        net._set_training(False)
        out = net.infer(torch.from_numpy(np.ascontiguousarray(X)))
        out = out[0] if isinstance(out, tuple) else out
        return nonlin(out).detach().cpu().numpy()


def check_params(estimator: BaseEstimator, rules: dict[str, Callable[[Any], bool]]) -> None:
    """Raise :class:`ConfigError` naming the first parameter that breaks its rule."""
    params = estimator.get_params(deep=False)
    for name, rule in rules.items():
        if not rule(params[name]):
            raise ConfigError(
                f"{type(estimator).__name__}: {name} must be {_describe(rule)}; "
                f"got {params[name]!r}"
            )


_COMMON_RULES: dict[str, Callable[[Any], bool]] = {
    "max_epochs": positive_int,
    "batch_size": positive_int,
    "lr": optional(positive_real),
    "optimizer": one_of(*_OPTIMIZERS),
    "patience": optional(positive_int),
    "monitor": one_of(*_MONITORS),
    "valid_fraction": probability,
    "clip_norm": optional(positive_real),
    "standardize": lambda v: isinstance(v, (bool, np.bool_)),
    "quick": lambda v: isinstance(v, (bool, np.bool_)),
    "verbose": lambda v: _is_int(v) and v >= 0,
    "device": lambda v: isinstance(v, str) and bool(v),
}
_COMMON_RULES["standardize"].__doc__ = "True or False"
_COMMON_RULES["quick"].__doc__ = "True or False"
_COMMON_RULES["verbose"].__doc__ = "an int >= 0"
_COMMON_RULES["device"].__doc__ = "'auto', 'cpu', 'cuda' or another torch device name"


def store_params(estimator: Any, local_vars: dict[str, Any]) -> None:
    """Store ``__init__`` arguments unchanged (scikit-learn's contract)."""
    for key, value in local_vars.items():
        if key not in ("self", "__class__"):
            setattr(estimator, key, value)


# ---------------------------------------------------------------------------- inputs


def check_series(X: Any, *, name: str = "X") -> np.ndarray:
    """Validate series ``(n, c, L)`` or ``(n, L)`` and return float32 ``(n, c, L)``."""
    X = check_array(
        X,
        dtype=np.float32,
        allow_nd=True,
        ensure_all_finite=True,
        input_name=name,
    )
    if X.ndim == 2:
        X = X[:, None, :]
    if X.ndim != 3:
        raise DataError(f"{name} must have shape (n, c, L) or (n, L); got shape {X.shape}")
    return np.ascontiguousarray(X)


class SeriesNetClassifier(ClassifierMixin, BaseEstimator):
    """Base of the network classifiers: fitting, prediction, test loss and history.

    Subclasses define ``__init__`` (keyword-only, storing every parameter, including the
    common ones below), :meth:`_build_backbone`, and optionally :meth:`_build_encoder`,
    :meth:`_criterion`, :meth:`_extra_callbacks` and ``_rules``.

    Common parameters
    -----------------
    max_epochs : int
        Epochs at most (the paper's count; early stopping may end sooner).
    batch_size : int
    lr : float or None
        Learning rate; None is the optimizer's Keras default (Adam 1e-3, SGD 1e-2).
    optimizer : {"adam", "sgd"}
    patience : int or None
        Early-stopping patience in epochs on ``monitor``; None trains all ``max_epochs``. In
        both cases the weights of the best epoch on ``monitor`` are restored at the end.
    monitor : {"valid_loss", "valid_acc"}
        What selects the best epoch. Without a validation split (``valid_fraction=0`` or too
        few samples per class) the training loss / accuracy is monitored instead.
    valid_fraction : float in [0, 1)
        Stratified fraction of the training data held out for validation.
    clip_norm : float or None
        Gradient-norm clipping threshold (None: no clipping).
    standardize : bool
        Per-channel z-score fitted on the training series, inside the graph.
    random_state : int, RandomState or None
        Seeds torch (weights, dropout, batch order) and the validation split; with an int, CPU
        runs repeat exactly.
    device : str
        ``"auto"`` (CUDA when available), ``"cpu"``, ``"cuda"``, ...
    quick : bool
        Cap epochs at :data:`QUICK_MAX_EPOCHS` and patience at :data:`QUICK_PATIENCE` (CPU demos
        and tests); the defaults stay the paper's configuration.
    verbose : int
        skorch's per-epoch table when > 0.

    Attributes
    ----------
    classes_ : ndarray
    n_channels_, n_timepoints_ : int
        Geometry of the training series; prediction needs the same.
    n_features_in_ : int
        ``n_channels_ * n_timepoints_``.
    net_ : skorch.NeuralNetClassifier
        The trained network (``net_.module_`` is the :class:`SeriesClassifierGraph`).
    history_ : list of dict
        Per epoch: ``epoch``, ``train_loss``, ``valid_loss``, ``train_acc``, ``valid_acc``,
        ``lr``, ``dur`` (seconds); ``None`` where not measured.
    """

    _rules: dict[str, Callable[[Any], bool]] = {}
    #: Shortest series the network accepts.
    _min_length = 1
    #: Registry name (image CNNs derive theirs from the encoding).
    _registry_name = ""

    # ------------------------------------------------------------------ subclass hooks

    def _build_backbone(self, n_channels: int, length: int, n_classes: int) -> nn.Module:
        raise TypeError(f"{type(self).__name__} does not define _build_backbone")

    def _build_encoder(self) -> nn.Module | None:
        return None

    def _criterion(self) -> nn.Module:
        return nn.CrossEntropyLoss()

    def _extra_callbacks(self) -> list[Any]:
        return []

    def registry_name(self) -> str:
        """The name under which :data:`assemblykit.registry.MODELS` builds this estimator."""
        return self._registry_name

    # ------------------------------------------------------------------ helpers

    def _effective_schedule(self) -> tuple[int, int | None]:
        epochs, patience = int(self.max_epochs), self.patience
        if self.quick:
            epochs = min(epochs, QUICK_MAX_EPOCHS)
            patience = QUICK_PATIENCE if patience is None else min(patience, QUICK_PATIENCE)
        return epochs, patience

    def build_graph(self, n_channels: int, length: int, n_classes: int) -> SeriesClassifierGraph:
        """The untrained graph for series of ``n_channels`` x ``length`` and ``n_classes``."""
        encoder = self._build_encoder()
        backbone = self._build_backbone(n_channels, length, n_classes)
        return SeriesClassifierGraph(n_channels, backbone, encoder)

    def _make_net(self, module: nn.Module, n_classes: int, callbacks: list[Any], **kw: Any):
        optimizer, default_lr = _OPTIMIZERS[self.optimizer]
        return _SeriesNet(
            module,
            criterion=self._criterion(),
            optimizer=optimizer,
            lr=default_lr if self.lr is None else float(self.lr),
            batch_size=int(self.batch_size),
            classes=list(range(n_classes)),
            predict_nonlinearity=scores_to_proba,
            callbacks=callbacks,
            device=resolve_device(self.device),
            verbose=int(self.verbose),
            **kw,
        )

    def _check_X(self, X: Any) -> np.ndarray:
        X = check_series(X)
        if X.shape[1] != self.n_channels_ or X.shape[2] != self.n_timepoints_:
            raise DataError(
                f"X has {X.shape[1] * X.shape[2]} features, but {type(self).__name__} is "
                f"expecting {self.n_features_in_} features as input ({X.shape[1]} channels x "
                f"{X.shape[2]} time points given; fitted on {self.n_channels_} x "
                f"{self.n_timepoints_})"
            )
        return X

    def _encode_y(self, y: Any) -> np.ndarray:
        y = column_or_1d(y)
        idx = np.searchsorted(self.classes_, y)
        idx = np.clip(idx, 0, len(self.classes_) - 1)
        if not np.array_equal(self.classes_[idx], y):
            unknown = sorted(set(np.asarray(y).tolist()) - set(self.classes_.tolist()))
            raise DataError(f"y has labels not seen in fit: {unknown[:5]}")
        return idx.astype(np.int64)

    # ------------------------------------------------------------------ API

    def fit(self, X: Any, y: Any) -> SeriesNetClassifier:
        """Train the network on series ``X`` with labels ``y``.

        Parameters
        ----------
        X : array-like of shape (n, c, L) or (n, L)
            Training series (float32 is used inside).
        y : array-like of shape (n,)
            Class labels (any sortable type).

        Returns
        -------
        self
        """
        check_params(self, {**_COMMON_RULES, **self._rules})
        if y is None:
            raise ValueError(
                f"{type(self).__name__} requires y to be passed, but the target y is None"
            )
        X = check_series(X)
        y = column_or_1d(y, warn=True)
        if len(y) != len(X):
            raise DataError(f"X has {len(X)} samples but y has {len(y)}")
        check_classification_targets(y)
        n, c, length = X.shape
        if n < 2:
            raise DataError(f"got 1 sample; {type(self).__name__} needs at least 2 samples")
        if length < self._min_length:
            raise DataError(
                f"X has {length} feature(s) (time points per channel); "
                f"{type(self).__name__} needs series of length >= {self._min_length}"
            )
        classes, y_idx = np.unique(y, return_inverse=True)
        if len(classes) < 2:
            raise DataError(
                f"y has only one class ({classes[0]!r}); a classifier needs at least 2 classes"
            )
        self.classes_ = classes
        self.n_channels_, self.n_timepoints_ = c, length
        self.n_features_in_ = c * length
        n_classes = len(classes)
        y_idx = y_idx.astype(np.int64)

        seed = int(check_random_state(self.random_state).randint(np.iinfo(np.int32).max))
        train_idx, valid_idx = self._split(y_idx, seed)
        has_valid = valid_idx is not None
        epochs, patience = self._effective_schedule()
        monitor = self.monitor if has_valid else self.monitor.replace("valid_", "train_")
        callbacks: list[Any] = [
            (
                "train_acc",
                EpochScoring("accuracy", lower_is_better=False, on_train=True, name="train_acc"),
            ),
            (
                "best",
                EarlyStopping(
                    monitor=monitor,
                    patience=epochs + 1 if patience is None else int(patience),
                    lower_is_better=monitor.endswith("loss"),
                    load_best=True,
                    sink=_silent,
                ),
            ),
        ]
        if self.clip_norm is not None:
            callbacks.append(("clip", GradientNormClipping(float(self.clip_norm))))
        callbacks.extend(self._extra_callbacks())
        callbacks.append(("record_lr", _RecordLR()))

        n_train = len(train_idx)
        device = resolve_device(self.device)
        with torch.random.fork_rng(devices=[] if device == "cpu" else None):
            torch.manual_seed(seed)
            module = self.build_graph(c, length, n_classes)
            if self.standardize:
                mean, scale = _channel_stats(X[train_idx])
                module.standardize.set_stats(mean, scale)
            net = self._make_net(
                module,
                n_classes,
                callbacks,
                max_epochs=epochs,
                train_split=(
                    predefined_split(Dataset(X[valid_idx], y_idx[valid_idx])) if has_valid else None
                ),
                iterator_train__shuffle=True,
                # a last batch of one sample breaks batch norm in training mode
                iterator_train__drop_last=n_train % int(self.batch_size) == 1 and n_train > 1,
            )
            net.fit(X[train_idx], y_idx[train_idx])
        net.train_split = None  # drop the reference to the validation data
        self.net_ = net
        self.history_ = [
            {key: _plain(row.get(key)) for key in _HISTORY_KEYS} for row in net.history
        ]
        return self

    def _split(self, y_idx: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray | None]:
        n = len(y_idx)
        all_idx = np.arange(n)
        if self.valid_fraction == 0:
            return all_idx, None
        n_classes = int(y_idx.max()) + 1
        n_valid = ceil(self.valid_fraction * n)
        counts = np.bincount(y_idx, minlength=n_classes)
        if counts.min() < 2 or n_valid < n_classes or n - n_valid < n_classes:
            return all_idx, None  # too few samples for a stratified hold-out
        train_idx, valid_idx = train_test_split(
            all_idx, test_size=n_valid, stratify=y_idx, random_state=seed
        )
        return np.sort(train_idx), np.sort(valid_idx)

    def predict_proba(self, X: Any) -> np.ndarray:
        """Class probabilities ``(n, K)`` in the order of ``classes_``."""
        check_is_fitted(self, "net_")
        X = self._check_X(X)
        return net_outputs(self.net_, X).astype(np.float64)

    def predict(self, X: Any) -> np.ndarray:
        """Predicted class labels ``(n,)``."""
        proba = self.predict_proba(X)
        return self.classes_[np.argmax(proba, axis=1)]

    def loss(self, X: Any, y: Any) -> float:
        """Mean loss on ``(X, y)`` with the training criterion (incl. any weight penalty).

        This is the *test loss* reported next to accuracy in the seed papers (Keras'
        ``evaluate`` also adds the kernel regularisers).
        """
        check_is_fitted(self, "net_")
        X = self._check_X(X)
        y_idx = self._encode_y(y)
        if len(y_idx) != len(X):
            raise DataError(f"X has {len(X)} samples but y has {len(y_idx)}")
        net = self.net_
        with torch.no_grad():
            scores = net.forward(X, training=False, device=net.device)
            value = net.get_loss(scores, torch.as_tensor(y_idx), X=X, training=False)
        return float(value)

    def n_parameters(self) -> int:
        """Trainable parameters of the fitted network."""
        check_is_fitted(self, "net_")
        return count_parameters(self.net_.module_)

    def restore(
        self,
        classes: np.ndarray,
        n_channels: int,
        n_timepoints: int,
        state_dict: dict[str, torch.Tensor],
        history: list[dict[str, Any]] | None = None,
    ) -> SeriesNetClassifier:
        """Rebuild a fitted estimator from saved weights (used by ``load_model``)."""
        check_params(self, {**_COMMON_RULES, **self._rules})
        self.classes_ = np.asarray(classes)
        self.n_channels_, self.n_timepoints_ = int(n_channels), int(n_timepoints)
        self.n_features_in_ = self.n_channels_ * self.n_timepoints_
        module = self.build_graph(self.n_channels_, self.n_timepoints_, len(self.classes_))
        module.load_state_dict(state_dict, strict=True)
        net = self._make_net(module, len(self.classes_), [], max_epochs=1, train_split=None)
        net.initialize()
        net.module_.eval()
        self.net_ = net
        self.history_ = list(history or [])
        return self

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.three_d_array = True
        tags.non_deterministic = self.random_state is None
        return tags


def _silent(*args: Any, **kwargs: Any) -> None:
    """A sink for skorch messages (module-level, so fitted nets pickle)."""


def _channel_stats(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation per channel over samples and time (constant -> scale 1)."""
    mean = X.mean(axis=(0, 2), dtype=np.float64)
    std = X.std(axis=(0, 2), dtype=np.float64)
    std[~(std > 1e-8)] = 1.0
    return mean.astype(np.float32), std.astype(np.float32)


def _plain(value: Any) -> Any:
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    return value
