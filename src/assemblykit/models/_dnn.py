"""Dense networks of seed 001 (§3.2, §4.3): DNN regression of the position error and DNN
classification of the error area, on force/torque and joint-torque readings.

Seed 001 feeds the readings of Eq. 1 (``tau_ext``, ``tau_in``, ``Fx..Mz``) to dense layers;
its best networks (Table 1) are 3 layers of 128, 96, 128 units (regression, MSE loss, MAE
metric, error in mm) and 448, 512, 96 units (classification, cross-entropy, accuracy),
found by a random search over 1–5 layers of 32–512 units, ReLU / sigmoid / tanh and Adam
with a learning rate in [1e-4, 1e-2], 10 trials x 30 epochs.

The graph, raw windows in::

    (n, c, L) -> per-channel z-score -> reduce over time -> (n, c) [or (n, c*L)]
              -> [dense -> activation -> dropout] x layers -> dense -> (n, K) or (n, d)

``reduce="mean"`` takes the steady-state value of each channel over the window (what the
paper's DNN sees at a 20 ms control cycle), ``"last"`` the newest sample, ``"flatten"`` every
sample. The regressor's output is de-standardised inside the graph (buffers fitted on the
training targets), so predictions and the MSE loss are in the targets' unit (mm).

The classifier is a :class:`~assemblykit.models._torch_base.SeriesNetClassifier` (saved and
loaded by :func:`~assemblykit.models.save_model`). The regressor uses skorch's
``NeuralNetRegressor`` with the same callbacks; until the zoo's persistence handles
regressors it is saved with :func:`save_regressor` / :func:`load_regressor` (same file
layout, ``kind = "torch-regressor"``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import skorch
import torch
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.model_selection import train_test_split
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted
from skorch.callbacks import EarlyStopping, EpochScoring, GradientNormClipping
from skorch.dataset import Dataset as SkorchDataset
from skorch.helper import predefined_split
from torch import nn

from assemblykit.errors import DataError, FormatError
from assemblykit.models import _persist
from assemblykit.models._torch_base import (
    _COMMON_RULES,
    _HISTORY_KEYS,
    _OPTIMIZERS,
    QUICK_MAX_EPOCHS,
    QUICK_PATIENCE,
    SeriesNetClassifier,
    Standardize,
    _channel_stats,
    _plain,
    _RecordLR,
    check_params,
    check_series,
    count_parameters,
    int_tuple,
    net_outputs,
    one_of,
    probability,
    resolve_device,
    store_params,
)
from assemblykit.registry import MODELS

ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "sigmoid": nn.Sigmoid, "tanh": nn.Tanh}
REDUCTIONS = ("mean", "last", "flatten")


def hidden_layers(v: Any) -> tuple[int, ...]:
    """Layer widths from a tuple, one int, or a spec-string form ``"128-96-128"``."""
    if isinstance(v, str):
        try:
            v = tuple(int(p) for p in v.replace("x", "-").split("-"))
        except ValueError:
            return ()
    elif isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        v = (int(v),)
    return tuple(v) if int_tuple(v) else ()


def _layers_rule(v: Any) -> bool:
    return bool(hidden_layers(v))


_layers_rule.__doc__ = "a tuple of ints >= 1, an int, or a string like '128-96-128'"

_DNN_RULES = {
    "hidden_units": _layers_rule,
    "activation": one_of(*ACTIVATIONS),
    "reduce": one_of(*REDUCTIONS),
    "dropout": probability,
}


class DenseNet(nn.Module):
    """``(n, c, L) -> (n, out)``: reduce over time, then dense layers.

    Parameters
    ----------
    n_channels, length : int
        Input geometry.
    n_outputs : int
        Classes (scores) or target columns.
    hidden_units : tuple of int
        Width of each hidden layer.
    activation : {"relu", "sigmoid", "tanh"}
    reduce : {"mean", "last", "flatten"}
    dropout : float
    """

    def __init__(
        self,
        n_channels: int,
        length: int,
        n_outputs: int,
        *,
        hidden_units: tuple[int, ...] = (128, 96, 128),
        activation: str = "relu",
        reduce: str = "mean",
        dropout: float = 0.0,
    ):
        super().__init__()
        self.reduce = reduce
        width = n_channels * length if reduce == "flatten" else n_channels
        layers: list[nn.Module] = []
        for units in hidden_units:
            layers += [nn.Linear(width, units), ACTIVATIONS[activation]()]
            if dropout > 0:
                layers.append(nn.Dropout(dropout))
            width = units
        layers.append(nn.Linear(width, n_outputs))
        self.layers = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.reduce == "mean":
            x = x.mean(dim=-1)  # (n, c, L) -> (n, c)
        elif self.reduce == "last":
            x = x[..., -1]
        else:
            x = x.flatten(1)  # (n, c * L)
        return self.layers(x)


# ------------------------------------------------------------------------- classifier


class DNNClassifier(SeriesNetClassifier):
    """Dense classifier of the error area (seed 001 "DNN Classification").

    Parameters
    ----------
    hidden_units : tuple of int, default=(448, 512, 96)
        Seed 001 Table 1's best classifier; an int (one layer) or ``"448-512-96"`` (spec
        strings) also work.
    activation : {"relu", "sigmoid", "tanh"}, default="relu"
    reduce : {"mean", "last", "flatten"}, default="mean"
        How the window becomes the dense input (see the module docstring).
    dropout : float, default=0.0
    max_epochs : int, default=30
        The paper's 30 epochs per trial.
    batch_size, lr, optimizer, patience, monitor, valid_fraction, clip_norm, standardize,
    random_state, device, quick, verbose
        See :class:`~assemblykit.models._torch_base.SeriesNetClassifier`.
    """

    _registry_name = "dnn-classifier"
    _rules = _DNN_RULES

    def __init__(
        self,
        *,
        hidden_units: tuple[int, ...] = (448, 512, 96),
        activation: str = "relu",
        reduce: str = "mean",
        dropout: float = 0.0,
        max_epochs: int = 30,
        batch_size: int = 32,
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
        return DenseNet(
            n_channels, length, n_classes, hidden_units=hidden_layers(self.hidden_units),
            activation=self.activation, reduce=self.reduce, dropout=self.dropout,
        )  # fmt: skip


# -------------------------------------------------------------------------- regressor


class RegressionGraph(nn.Module):
    """Raw windows in, targets (in their unit) out: z-score, dense net, de-standardise."""

    def __init__(self, n_channels: int, backbone: nn.Module, n_outputs: int):
        super().__init__()
        self.standardize = Standardize(n_channels)
        self.backbone = backbone
        self.register_buffer("target_mean", torch.zeros(n_outputs))
        self.register_buffer("target_scale", torch.ones(n_outputs))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim == 2:
            x = x.unsqueeze(1)
        return self.backbone(self.standardize(x)) * self.target_scale + self.target_mean


def _silent(*args: Any, **kwargs: Any) -> None:
    """Early stopping's message sink (a module function, so the estimator pickles)."""


def _mae(net, X, y) -> float:
    pred = net.predict(X)
    return float(np.abs(pred - np.asarray(y)).mean())


class DNNRegressor(RegressorMixin, BaseEstimator):
    """Dense regressor of the position error (seed 001 "DNN Regression").

    Loss MSE, metric MAE (recorded per epoch as ``train_mae`` / ``valid_mae``); targets
    ``(n, d)`` keep their unit (mm for the peg error vector).

    Parameters
    ----------
    hidden_units : tuple of int, default=(128, 96, 128)
        Seed 001 Table 1's best regressor; an int or ``"128-96-128"`` also work.
    activation : {"relu", "sigmoid", "tanh"}, default="relu"
    reduce : {"mean", "last", "flatten"}, default="mean"
    dropout : float, default=0.0
    max_epochs : int, default=30
    batch_size : int, default=32
    lr : float or None, default=1e-3
    optimizer : {"adam", "sgd"}, default="adam"
    patience : int or None, default=None
        Early stopping on ``valid_loss``; in all cases the best epoch's weights are restored.
    valid_fraction : float, default=0.2
        Random hold-out of the training data for validation.
    clip_norm : float or None, default=None
    standardize : bool, default=True
        Per-channel input z-score and per-column target z-score inside the graph.
    random_state : int or None
    device : str, default="auto"
    quick : bool, default=False
        Cap epochs and patience (tests, CPU demos).
    verbose : int, default=0

    Attributes
    ----------
    n_channels_, n_timepoints_, n_outputs_ : int
    net_ : skorch.NeuralNetRegressor
    history_ : list of dict
    """

    _registry_name = "dnn-regression"

    def __init__(
        self,
        *,
        hidden_units: tuple[int, ...] = (128, 96, 128),
        activation: str = "relu",
        reduce: str = "mean",
        dropout: float = 0.0,
        max_epochs: int = 30,
        batch_size: int = 32,
        lr: float | None = 1e-3,
        optimizer: str = "adam",
        patience: int | None = None,
        valid_fraction: float = 0.2,
        clip_norm: float | None = None,
        standardize: bool = True,
        random_state: Any = None,
        device: str = "auto",
        quick: bool = False,
        verbose: int = 0,
    ):
        store_params(self, locals())

    _rules = {k: v for k, v in {**_COMMON_RULES, **_DNN_RULES}.items() if k != "monitor"}

    def registry_name(self) -> str:
        """The name under which :data:`assemblykit.registry.MODELS` builds this estimator."""
        return self._registry_name

    def build_graph(self, n_channels: int, length: int, n_outputs: int) -> RegressionGraph:
        backbone = DenseNet(
            n_channels, length, n_outputs, hidden_units=hidden_layers(self.hidden_units),
            activation=self.activation, reduce=self.reduce, dropout=self.dropout,
        )  # fmt: skip
        return RegressionGraph(n_channels, backbone, n_outputs)

    def _make_net(self, module: nn.Module, callbacks: list[Any], **kw: Any):
        optimizer, default_lr = _OPTIMIZERS[self.optimizer]
        return skorch.NeuralNetRegressor(
            module,
            criterion=nn.MSELoss(),
            optimizer=optimizer,
            lr=default_lr if self.lr is None else float(self.lr),
            batch_size=int(self.batch_size),
            callbacks=callbacks,
            device=resolve_device(self.device),
            verbose=int(self.verbose),
            **kw,
        )

    def _check_y(self, y: Any, n: int) -> np.ndarray:
        y = np.asarray(y, dtype=np.float32)
        if y.ndim == 1:
            y = y[:, None]
        if y.ndim != 2 or len(y) != n:
            raise DataError(f"y must have shape ({n},) or ({n}, d); got {np.shape(y)}")
        if not np.isfinite(y).all():
            raise DataError("y has NaN or inf")
        return np.ascontiguousarray(y)

    def fit(self, X: Any, y: Any) -> DNNRegressor:
        """Train on windows ``X`` (n, c, L) and targets ``y`` (n,) or (n, d).

        Returns
        -------
        self
        """
        check_params(self, self._rules)
        if y is None:
            raise ValueError("DNNRegressor requires y to be passed, but the target y is None")
        X = check_series(X)
        n, c, length = X.shape
        if n < 2:
            raise DataError(f"got {n} sample(s); DNNRegressor needs at least 2 samples")
        Y = self._check_y(y, n)
        self._y_1d = np.asarray(y).ndim == 1
        self.n_channels_, self.n_timepoints_, self.n_outputs_ = c, length, Y.shape[1]
        self.n_features_in_ = c * length
        seed = int(check_random_state(self.random_state).randint(np.iinfo(np.int32).max))
        all_idx = np.arange(n)
        n_valid = int(np.ceil(self.valid_fraction * n))
        if self.valid_fraction > 0 and 1 <= n_valid < n:
            train_idx, valid_idx = train_test_split(all_idx, test_size=n_valid, random_state=seed)
            train_idx, valid_idx = np.sort(train_idx), np.sort(valid_idx)
        else:
            train_idx, valid_idx = all_idx, None
        has_valid = valid_idx is not None
        epochs, patience = int(self.max_epochs), self.patience
        if self.quick:
            epochs = min(epochs, QUICK_MAX_EPOCHS)
            patience = QUICK_PATIENCE if patience is None else min(patience, QUICK_PATIENCE)
        monitor = "valid_loss" if has_valid else "train_loss"
        callbacks: list[Any] = [
            (
                "train_mae",
                EpochScoring(_mae, lower_is_better=True, on_train=True, name="train_mae"),
            ),
            (
                "best",
                EarlyStopping(
                    monitor=monitor,
                    patience=epochs + 1 if patience is None else int(patience),
                    lower_is_better=True,
                    load_best=True,
                    sink=_silent,
                ),
            ),
            ("record_lr", _RecordLR()),
        ]
        if has_valid:
            callbacks.insert(
                1, ("valid_mae", EpochScoring(_mae, lower_is_better=True, name="valid_mae"))
            )
        if self.clip_norm is not None:
            callbacks.append(("clip", GradientNormClipping(float(self.clip_norm))))
        device = resolve_device(self.device)
        with torch.random.fork_rng(devices=[] if device == "cpu" else None):
            torch.manual_seed(seed)
            module = self.build_graph(c, length, Y.shape[1])
            if self.standardize:
                module.standardize.set_stats(*_channel_stats(X[train_idx]))
                mean = Y[train_idx].mean(axis=0)
                scale = Y[train_idx].std(axis=0)
                scale[~(scale > 1e-8)] = 1.0
                module.target_mean.copy_(torch.as_tensor(mean))
                module.target_scale.copy_(torch.as_tensor(scale))
            n_train = len(train_idx)
            net = self._make_net(
                module,
                callbacks,
                max_epochs=epochs,
                train_split=(
                    predefined_split(SkorchDataset(X[valid_idx], Y[valid_idx]))
                    if has_valid
                    else None
                ),
                iterator_train__shuffle=True,
                iterator_train__drop_last=n_train % int(self.batch_size) == 1 and n_train > 1,
            )
            net.fit(X[train_idx], Y[train_idx])
        net.train_split = None
        self.net_ = net
        keys = (*_HISTORY_KEYS, "train_mae", "valid_mae")
        self.history_ = [{k: _plain(row.get(k)) for k in keys} for row in net.history]
        return self

    def _check_X(self, X: Any) -> np.ndarray:
        X = check_series(X)
        if X.shape[1] != self.n_channels_ or X.shape[2] != self.n_timepoints_:
            raise DataError(
                f"X has {X.shape[1] * X.shape[2]} features, but DNNRegressor is expecting "
                f"{self.n_features_in_} features as input ({X.shape[1]} channels x "
                f"{X.shape[2]} time points given; fitted on {self.n_channels_} x "
                f"{self.n_timepoints_})"
            )
        return X

    def predict(self, X: Any) -> np.ndarray:
        """Predicted targets, ``(n, d)`` (``(n,)`` when fitted on a 1-D ``y``)."""
        check_is_fitted(self, "net_")
        X = self._check_X(X)
        pred = net_outputs(self.net_, X).astype(np.float64)
        return pred[:, 0] if getattr(self, "_y_1d", False) else pred

    def loss(self, X: Any, y: Any) -> float:
        """Mean squared error on ``(X, y)`` in the target unit squared (the training loss)."""
        pred = np.atleast_2d(np.asarray(self.predict(X)).reshape(len(X), -1))
        Y = self._check_y(y, len(pred))
        return float(((pred - Y) ** 2).mean())

    def n_parameters(self) -> int:
        check_is_fitted(self, "net_")
        return count_parameters(self.net_.module_)

    def restore(
        self,
        n_channels: int,
        n_timepoints: int,
        n_outputs: int,
        state_dict: dict[str, torch.Tensor],
        history: list[dict[str, Any]] | None = None,
        y_1d: bool = False,
    ) -> DNNRegressor:
        """Rebuild a fitted estimator from saved weights (used by :func:`load_regressor`)."""
        check_params(self, self._rules)
        self.n_channels_, self.n_timepoints_ = int(n_channels), int(n_timepoints)
        self.n_outputs_ = int(n_outputs)
        self.n_features_in_ = self.n_channels_ * self.n_timepoints_
        self._y_1d = bool(y_1d)
        module = self.build_graph(self.n_channels_, self.n_timepoints_, self.n_outputs_)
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


# ------------------------------------------------------------------- regressor files

REGRESSOR_KIND = "torch-regressor"


def save_regressor(estimator: DNNRegressor, directory: str | os.PathLike) -> Path:
    """Save a fitted :class:`DNNRegressor` as ``model.json`` + ``weights.safetensors``.

    The layout and checks are those of :func:`assemblykit.models.save_model` (SHA-256 of the
    weights in the JSON, atomic writes, JSON last); ``kind`` is ``"torch-regressor"``.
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
    config = {
        "format": _persist.FORMAT,
        "version": _persist.FORMAT_VERSION,
        "name": estimator.registry_name(),
        "kind": REGRESSOR_KIND,
        "file": _persist.WEIGHTS_FILE,
        "params": {k: _persist._jsonable(v, k) for k, v in params.items()},
        "n_channels": int(estimator.n_channels_),
        "n_timepoints": int(estimator.n_timepoints_),
        "n_outputs": int(estimator.n_outputs_),
        "y_1d": bool(getattr(estimator, "_y_1d", False)),
        "n_parameters": estimator.n_parameters(),
        "history": estimator.history_,
        "sha256": _persist._sha256(weights),
    }
    _persist._write_atomic(
        directory / _persist.CONFIG_FILE,
        lambda p: p.write_text(json.dumps(config, indent=2, allow_nan=True)),
    )
    return directory


def load_regressor(directory: str | os.PathLike) -> DNNRegressor:
    """Load a regressor saved by :func:`save_regressor` (no code is run from the files)."""
    config, est, state, weights = _persist.read_torch_dir(
        Path(directory), REGRESSOR_KIND, {"n_outputs": int}, DNNRegressor, "a DNN regressor"
    )
    try:
        return est.restore(
            config["n_channels"], config["n_timepoints"], config["n_outputs"], state,
            history=config.get("history"), y_1d=bool(config.get("y_1d", False)),
        )  # fmt: skip
    except RuntimeError as exc:
        raise FormatError(
            f"{weights}: weights do not fit model {config['name']!r}: {exc}"
        ) from None


@MODELS.register("dnn-regression", kind="regressor", family="dense", seed="001")
def dnn_regression(**params: Any) -> DNNRegressor:
    """Dense regressor of the position error (seed 001 Table 1: 128-96-128, MSE, MAE)."""
    return DNNRegressor(**params)


@MODELS.register("dnn-classifier", kind="classifier", family="dense", seed="001")
def dnn_classifier(**params: Any) -> DNNClassifier:
    """Dense error-area classifier (seed 001 Table 1: 448-512-96, cross-entropy)."""
    return DNNClassifier(**params)
