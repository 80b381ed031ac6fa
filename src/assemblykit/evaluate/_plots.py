"""Figures for reports (matplotlib, Agg backend), each saved as PNG atomically."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from assemblykit._io import atomic_path


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    _plt().close(fig)
    return Path(path)


def plot_accuracy_ci(
    rows: Sequence[dict[str, Any]],
    path: str | Path,
    metric: str = "test_accuracy",
    title: str = "",
    *,
    xlim: tuple[float, float] | None = (0.0, 1.0),
    label_key: str = "spec",
) -> Path:
    """Horizontal bars: mean ``metric`` per row with its 95% CI; per-seed values as dots.

    ``xlim`` None scales the axis to the data (for errors in mm); ``label_key`` names the
    row field that labels each bar.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 0.45 * len(rows) + 1.4))
    y = np.arange(len(rows))
    means = np.array([r[metric] if r[metric] is not None else np.nan for r in rows], dtype=float)
    lo = [r.get(f"{metric}_ci95") for r in rows]
    ax.barh(y, means, color="#4c72b0", alpha=0.8)
    # CI whiskers drawn by hand: matplotlib's xerr on a single bar (a (2, 1) array) trips
    # a NumPy deprecation inside matplotlib.cbook
    ci = [(i, c) for i, c in enumerate(lo) if c]
    if ci:
        yi = np.array([i for i, _ in ci], dtype=float)
        lo_hi = np.array([c for _, c in ci], dtype=float)
        ax.hlines(yi, lo_hi[:, 0], lo_hi[:, 1], color="k", lw=1.2)
        ax.plot(lo_hi.ravel(), np.repeat(yi, 2), "k|", ms=10)
    for i, r in enumerate(rows):
        vals = r.get(f"{metric}_per_seed") or []
        ax.plot(vals, [i] * len(vals), "k.", ms=4)
    ax.set_yticks(y, [r[label_key] for r in rows])
    ax.invert_yaxis()
    ax.set_xlabel(f"{metric.replace('_', ' ')} (mean, 95% CI; dots = seeds)")
    if xlim is not None:
        ax.set_xlim(*xlim)
    ax.grid(axis="x", alpha=0.3)
    ax.set_title(title)
    return _save(fig, path)


def plot_confusion(
    cm: np.ndarray, class_names: Sequence[str], path: str | Path, title: str = ""
) -> Path:
    """Row-normalised confusion matrix with counts."""
    plt = _plt()
    cm = np.asarray(cm, dtype=float)
    n = len(class_names)
    fig, ax = plt.subplots(figsize=(1.0 + 0.6 * n, 0.8 + 0.6 * n))
    norm = cm / np.maximum(cm.sum(axis=1, keepdims=True), 1)
    ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    for i in range(n):
        for j in range(n):
            ax.text(
                j,
                i,
                f"{int(cm[i, j])}",
                ha="center",
                va="center",
                color="white" if norm[i, j] > 0.5 else "black",
                fontsize=8,
            )
    ax.set_xticks(range(n), class_names, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(n), class_names, fontsize=8)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(title, fontsize=9)
    return _save(fig, path)


def plot_learning_curves(
    histories: dict[str, list[dict[str, Any]]], path: str | Path
) -> Path | None:
    """Train/validation loss (and accuracy where recorded) per epoch, one panel per model."""
    histories = {k: h for k, h in histories.items() if h}
    if not histories:
        return None
    plt = _plt()
    n = len(histories)
    cols = min(3, n)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
    for ax, (name, hist) in zip(axes.flat, histories.items(), strict=False):
        epochs = [h.get("epoch", i + 1) for i, h in enumerate(hist)]
        for key, style in (("train_loss", "-"), ("valid_loss", "--")):
            vals = [h.get(key) for h in hist]
            if any(v is not None for v in vals):
                ax.plot(epochs, [np.nan if v is None else v for v in vals], style, label=key)
        ax2 = None
        for key, style in (("train_acc", ":"), ("valid_acc", "-.")):
            vals = [h.get(key) for h in hist]
            if any(v is not None for v in vals):
                ax2 = ax2 or ax.twinx()
                ax2.plot(
                    epochs,
                    [np.nan if v is None else v for v in vals],
                    style,
                    color="tab:green",
                    label=key,
                )
                ax2.set_ylim(0, 1.02)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("epoch")
        ax.set_ylabel("loss")
        ax.legend(fontsize=7, loc="upper right")
        if ax2 is not None:
            ax2.legend(fontsize=7, loc="center right")
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    return _save(fig, path)
