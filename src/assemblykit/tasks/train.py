"""``assemblykit train`` / ``predict``: fit one model and save it; load it and predict.

The model is fitted on the dataset's official training part when it has one (and scored on
its test part), otherwise on every sample. The model directory holds the saved estimator
(see :mod:`assemblykit.models._persist`: safetensors + JSON for networks, skops for
scikit-learn models) and ``train.json`` (dataset, spec, seed, scores, class names).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from assemblykit._io import json_safe, write_json
from assemblykit.errors import DataError


def _parts(ds):
    if ds.split is not None:
        tr, te = ds.train_test()
        return tr, te
    return ds, None


def train_model(
    dataset: str,
    spec: str,
    out: str | Path,
    *,
    seed: int = 0,
    quick: bool = False,
    device: str = "auto",
) -> dict[str, Any]:
    """Fit ``spec`` on ``dataset`` and save it under ``out``; returns the training summary."""
    from assemblykit.control.predictor import Predictor
    from assemblykit.data import load
    from assemblykit.evaluate import classification_metrics
    from assemblykit.tasks.bench import make_estimator
    from assemblykit.tasks.peg import _kind

    ds = load(dataset)
    if ds.meta.get("task") == "peg-in-hole":
        return _train_peg(ds, dataset, spec, out, seed=seed, quick=quick, device=device)
    if _kind(spec) == "regressor":
        raise DataError(
            f"{spec!r} is a regressor; `train` fits it on the error targets of a peg dataset "
            f"(`assemblykit simulate peg`), and {dataset!r} is not one (train a classifier "
            "on its class labels instead)"
        )
    if ds.y is None:
        raise DataError(f"dataset {dataset!r} has no class labels to train a classifier on")
    train, test = _parts(ds)
    est = make_estimator(spec, seed=seed, quick=quick, device=device)
    t0 = time.perf_counter()
    est.fit(train.X, train.y)
    fit_s = time.perf_counter() - t0
    out = Path(out)
    # a predictor manifest beside the model: `assemble btb --model OUT` runs it directly
    Predictor(
        est, channels=ds.channel_names, window=ds.length, kind="classifier",
        class_names=ds.class_names, info={"spec": spec, "dataset": dataset,
                                          "dataset_config": ds.meta.get("config")},
    ).save(out, model_dir=".")  # fmt: skip
    summary: dict[str, Any] = {
        "dataset": dataset,
        "spec": spec,
        "seed": seed,
        "quick": quick,
        "class_names": list(ds.class_names),
        "n_train": len(train),
        "fit_seconds": fit_s,
        "train_accuracy": float(np.mean(est.predict(train.X) == train.y)),
    }
    if test is not None:
        pred = est.predict(test.X)
        m = classification_metrics(test.y, pred, ds.n_classes)
        summary.update(
            n_test=len(test),
            test_accuracy=m["accuracy"],
            mean_class_accuracy=m["mean_class_accuracy"],
        )
    write_json(out / "train.json", json_safe(summary))
    return summary


def _train_peg(ds: Any, dataset: str, spec: str, out: str | Path, *, seed: int, quick: bool,
               device: str) -> dict[str, Any]:  # fmt: skip
    """A peg dataset: the closed loop's predictor (seed 001's 20 ms windows of the hold,
    every episode; a regressor on the error targets, a classifier on the error areas), the
    directory ``assemble peg --model`` runs, as ``tune`` writes it."""
    from assemblykit.tasks.peg import train_predictor

    t0 = time.perf_counter()
    pred = train_predictor(ds, spec, out, seed=seed, quick=quick, device=device)
    summary = {
        "dataset": dataset,
        "spec": spec,
        "seed": seed,
        "quick": quick,
        "kind": pred.kind,
        "window": pred.window,
        "channels": list(pred.channels),
        "n_train_episodes": len(ds),
        "fit_seconds": time.perf_counter() - t0,
    }
    write_json(Path(out) / "train.json", json_safe(summary))
    return summary


def predict_model(model_dir: str | Path, dataset: str) -> dict[str, Any]:
    """Load a saved model and predict the dataset's test part (or every sample)."""
    from assemblykit.data import load
    from assemblykit.models import load_model

    est = load_model(model_dir)
    ds = load(dataset)
    part = _parts(ds)[1] or ds
    n_in = getattr(est, "n_channels_in_", None)
    if n_in is not None and n_in != part.n_channels:
        raise DataError(
            f"model in {model_dir} expects {n_in} channel(s), dataset {dataset!r} has "
            f"{part.n_channels}"
        )
    t0 = time.perf_counter()
    pred = np.asarray(est.predict(part.X))
    out: dict[str, Any] = {
        "model": str(model_dir),
        "dataset": dataset,
        "n": len(part),
        "predict_seconds": time.perf_counter() - t0,
        "predictions": pred.tolist(),
    }
    if part.y is not None:
        out["accuracy"] = float(np.mean(pred == part.y))
    return out
