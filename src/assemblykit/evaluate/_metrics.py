"""Per-fit metrics: the columns of seed 000 Table 14 and seed 004 Table 4."""

from __future__ import annotations

from typing import Any

import numpy as np

from assemblykit.errors import DataError


def confusion_matrix(y_true: np.ndarray, y_pred: np.ndarray, n_classes: int) -> np.ndarray:
    """Counts ``C[i, j]`` of samples of true class ``i`` predicted as ``j``."""
    y_true = np.asarray(y_true, dtype=np.int64)
    y_pred = np.asarray(y_pred, dtype=np.int64)
    if y_true.shape != y_pred.shape:
        raise DataError(f"y_true {y_true.shape} and y_pred {y_pred.shape} differ in shape")
    for name, y in (("y_true", y_true), ("y_pred", y_pred)):
        if len(y) and (y.min() < 0 or y.max() >= n_classes):
            raise DataError(f"{name} has class ids outside [0, {n_classes})")
    cm = np.zeros((n_classes, n_classes), dtype=np.int64)
    np.add.at(cm, (y_true, y_pred), 1)
    return cm


def classification_metrics(
    y_true: np.ndarray, y_pred: np.ndarray, n_classes: int
) -> dict[str, Any]:
    """Accuracy, per-class accuracy, precision, recall, F1 and the confusion matrix.

    ``mean_class_accuracy`` is the mean of the per-class accuracies (recall of each class)
    over the classes present in ``y_true``; ``class_accuracy_std`` is their sample standard
    deviation (ddof=1), which is how seed 000 Table 14 computes its "Std." column from the
    per-class values of Tables 8–10 (RP SoftMax: 0.91, 0.70, 0.56, 0.80 → 74.25 ± 14.88).
    Classes absent from ``y_true`` get ``nan`` accuracy/recall and are left out of the mean.
    """
    cm = confusion_matrix(y_true, y_pred, n_classes)
    support = cm.sum(axis=1)
    predicted = cm.sum(axis=0)
    tp = np.diag(cm).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        recall = np.where(support > 0, tp / support, np.nan)
        precision = np.where(predicted > 0, tp / predicted, 0.0)
        f1 = np.where(
            precision + np.nan_to_num(recall) > 0,
            2 * precision * recall / (precision + recall),
            0.0,
        )
    present = support > 0
    per_class = recall[present]
    return {
        "accuracy": float(tp.sum() / max(cm.sum(), 1)),
        "per_class_accuracy": recall.tolist(),
        "mean_class_accuracy": float(per_class.mean()) if per_class.size else float("nan"),
        "class_accuracy_std": float(per_class.std(ddof=1)) if per_class.size > 1 else 0.0,
        "precision": precision.tolist(),
        "recall": recall.tolist(),
        "f1": np.where(present, f1, np.nan).tolist(),
        "macro_f1": float(np.nanmean(np.where(present, f1, np.nan))) if present.any() else 0.0,
        "support": support.tolist(),
        "confusion_matrix": cm.tolist(),
    }


def regression_metrics(y_true: np.ndarray, y_pred: np.ndarray) -> dict[str, Any]:
    """Per-column MAE, RMSE, max and min absolute error (seed 003 Eq. 12–14)."""
    y_true = np.atleast_2d(np.asarray(y_true, dtype=float))
    y_pred = np.atleast_2d(np.asarray(y_pred, dtype=float))
    if y_true.shape != y_pred.shape:
        raise DataError(f"y_true {y_true.shape} and y_pred {y_pred.shape} differ in shape")
    err = np.abs(y_pred - y_true)
    return {
        "mae": err.mean(axis=0).tolist(),
        "rmse": np.sqrt((err**2).mean(axis=0)).tolist(),
        "max_abs_error": err.max(axis=0).tolist(),
        "min_abs_error": err.min(axis=0).tolist(),
        "mean_euclidean_error": float(np.linalg.norm(y_pred - y_true, axis=1).mean()),
    }
