"""Recurrent classifiers: seed 000's LSTM, seed 004's BiLSTM + attention, and a GRU baseline.

One network, :class:`RecurrentNet`, configured by a small dict per variant (timm-style)::

    (n, c, L) -> (n, L, c) -> RNN (layers x hidden, optionally bidirectional) -> (n, L, H)
      -> pooling: last time step, or additive attention over time -> (n, H)
      -> [dense -> ReLU -> dropout] x len(dense_units) -> dense K

Variants
--------
``lstm`` (seed 000 §3.7.6 / §4.4)
    Two LSTM layers of 50 cells, the last step's output, three dense layers (two hidden, the
    output) with dropouts 0.2 and 0.2 between them. Hidden widths are not stated: 50 each
    (the cell count). Adam; epochs / batch not stated: 200 epochs with patience 40, batch 32.
``bilstm-attention`` (seed 004 §2.4.2-2.4.3)
    Two BiLSTM layers of 128 units per direction (256 per step); attention: a 256 -> 128 tanh
    layer and a 128 -> 1 score, softmax over time, weighted sum of the BiLSTM outputs; FC
    classifier 128 -> 64 -> K with ReLU and dropout 0.3. Adam 1e-3, cross-entropy, 50 epochs,
    batch 16, gradient-norm clipping 1.0, best *validation accuracy* checkpoint.
``gru`` (seed 004 Table 5 baseline; configuration not published)
    Two GRU layers of 64 units, last step, one hidden dense layer of 64, dropout 0.3; training
    as ``bilstm-attention``.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from assemblykit.models._torch_base import (
    SeriesNetClassifier,
    int_tuple,
    one_of,
    positive_int,
    probability,
    store_params,
)
from assemblykit.registry import MODELS

CELLS = {"lstm": nn.LSTM, "gru": nn.GRU}
POOLINGS = ("last", "attention")


class TemporalAttention(nn.Module):
    """Additive attention over time: ``(n, L, H) -> (n, H)``.

    Scores ``v^T tanh(W h_t)`` (Bahdanau-style; seed 004: a ``H -> units`` tanh layer), softmax
    over the ``L`` steps, weighted sum of the ``h_t``.
    """

    def __init__(self, hidden: int, units: int):
        super().__init__()
        self.project = nn.Linear(hidden, units)
        self.score = nn.Linear(units, 1)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        weights = torch.softmax(self.score(torch.tanh(self.project(h))), dim=1)  # (n, L, 1)
        return (weights * h).sum(dim=1)


class RecurrentNet(nn.Module):
    """``(n, c, L) -> (n, K)`` recurrent classifier.

    Parameters
    ----------
    n_channels, n_classes : int
    cell : {"lstm", "gru"}
    hidden_size : int
        Units per direction.
    num_layers : int
    bidirectional : bool
    pooling : {"last", "attention"}
        ``"last"``: the output at the last step (for a bidirectional RNN, the forward
        direction's last step and the backward direction's first, i.e. both final states).
    attention_units : int
    dense_units : tuple of int
        Hidden dense layers after pooling.
    dropout : float
        After every hidden dense layer.
    """

    def __init__(
        self,
        n_channels: int,
        n_classes: int,
        *,
        cell: str = "lstm",
        hidden_size: int = 50,
        num_layers: int = 2,
        bidirectional: bool = False,
        pooling: str = "last",
        attention_units: int = 128,
        dense_units: tuple[int, ...] = (50, 50),
        dropout: float = 0.2,
    ):
        super().__init__()
        self.rnn = CELLS[cell](
            n_channels, hidden_size, num_layers=num_layers, batch_first=True,
            bidirectional=bidirectional,
        )  # fmt: skip
        self.hidden_size = hidden_size
        self.bidirectional = bidirectional
        width = hidden_size * (2 if bidirectional else 1)
        self.attention = (
            TemporalAttention(width, attention_units) if pooling == "attention" else None
        )
        layers: list[nn.Module] = []
        for units in dense_units:
            layers += [nn.Linear(width, units), nn.ReLU(), nn.Dropout(dropout)]
            width = units
        layers.append(nn.Linear(width, n_classes))
        self.head = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out, _ = self.rnn(x.transpose(1, 2))  # (n, L, c) -> (n, L, H * directions)
        if self.attention is not None:
            pooled = self.attention(out)
        elif self.bidirectional:
            pooled = torch.cat(
                [out[:, -1, : self.hidden_size], out[:, 0, self.hidden_size :]], dim=1
            )
        else:
            pooled = out[:, -1]
        return self.head(pooled)  # (n, K)


class RecurrentClassifier(SeriesNetClassifier):
    """A :class:`RecurrentNet` as a scikit-learn classifier (see the module docstring).

    Parameters
    ----------
    cell, hidden_size, num_layers, bidirectional, pooling, attention_units, dense_units, dropout
        See :class:`RecurrentNet`.
    max_epochs, batch_size, lr, optimizer, patience, monitor, valid_fraction, clip_norm,
    standardize, random_state, device, quick, verbose
        See :class:`~assemblykit.models._torch_base.SeriesNetClassifier`.
    """

    _rules = {
        "cell": one_of(*CELLS),
        "hidden_size": positive_int,
        "num_layers": positive_int,
        "bidirectional": lambda v: isinstance(v, bool),
        "pooling": one_of(*POOLINGS),
        "attention_units": positive_int,
        "dense_units": lambda v: isinstance(v, (tuple, list)) and (len(v) == 0 or int_tuple(v)),
        "dropout": probability,
    }
    _rules["bidirectional"].__doc__ = "True or False"
    _rules["dense_units"].__doc__ = "a tuple of ints >= 1"

    def __init__(
        self,
        *,
        cell: str = "lstm",
        hidden_size: int = 50,
        num_layers: int = 2,
        bidirectional: bool = False,
        pooling: str = "last",
        attention_units: int = 128,
        dense_units: tuple[int, ...] = (50, 50),
        dropout: float = 0.2,
        max_epochs: int = 200,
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
        name: str = "lstm",
    ):
        store_params(self, locals())

    def registry_name(self) -> str:
        return self.name

    def _build_backbone(self, n_channels: int, length: int, n_classes: int) -> nn.Module:
        return RecurrentNet(
            n_channels,
            n_classes,
            cell=self.cell,
            hidden_size=self.hidden_size,
            num_layers=self.num_layers,
            bidirectional=self.bidirectional,
            pooling=self.pooling,
            attention_units=self.attention_units,
            dense_units=tuple(self.dense_units),
            dropout=self.dropout,
        )


RECURRENT_VARIANTS: dict[str, dict[str, Any]] = {
    "lstm": dict(
        cell="lstm", hidden_size=50, num_layers=2, bidirectional=False, pooling="last",
        dense_units=(50, 50), dropout=0.2, max_epochs=200, batch_size=32, patience=40,
    ),
    "bilstm-attention": dict(
        cell="lstm", hidden_size=128, num_layers=2, bidirectional=True, pooling="attention",
        attention_units=128, dense_units=(128, 64), dropout=0.3, max_epochs=50, batch_size=16,
        lr=1e-3, clip_norm=1.0, patience=None, monitor="valid_acc",
    ),
    "gru": dict(
        cell="gru", hidden_size=64, num_layers=2, bidirectional=False, pooling="last",
        dense_units=(64,), dropout=0.3, max_epochs=50, batch_size=16, lr=1e-3, clip_norm=1.0,
        patience=None, monitor="valid_acc",
    ),
}  # fmt: skip


def _variant(name: str, params: dict[str, Any]) -> RecurrentClassifier:
    return RecurrentClassifier(**{**RECURRENT_VARIANTS[name], "name": name, **params})


@MODELS.register("lstm", kind="classifier", family="recurrent", seed="000")
def lstm(**params: Any) -> RecurrentClassifier:
    """Two-layer LSTM (50 cells) with three dense layers (seed 000 §3.7.6)."""
    return _variant("lstm", params)


@MODELS.register("bilstm-attention", kind="classifier", family="recurrent", seed="004")
def bilstm_attention(**params: Any) -> RecurrentClassifier:
    """Two-layer BiLSTM (128) with temporal attention and a 128-64-K classifier (seed 004)."""
    return _variant("bilstm-attention", params)


@MODELS.register("gru", kind="classifier", family="recurrent", seed="004")
def gru(**params: Any) -> RecurrentClassifier:
    """Two-layer GRU (64) baseline of seed 004 Table 5."""
    return _variant("gru", params)
