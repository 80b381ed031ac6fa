"""Predictors backed by an ONNX export: the same :class:`Predictor`, run by ONNX Runtime.

``assemblykit export RUN_DIR --onnx`` writes ``model/model.onnx`` into a predictor directory;
:func:`onnx_predictor` returns a :class:`~assemblykit.control.predictor.Predictor` whose model
is the :class:`~assemblykit.models._export.OnnxModel`, so strategies call it exactly as the torch
one (``predictor(history, channel_names) -> Prediction``). :func:`load_predictor` picks the
backend: ``"auto"`` uses the export when one is present and was made from the saved weights,
the torch model otherwise.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from assemblykit.control.predictor import Predictor
from assemblykit.errors import ConfigError, FormatError

__all__ = ["BACKENDS", "load_predictor", "onnx_predictor"]

BACKENDS = ("auto", "torch", "onnx")


def _fresh_onnx(run_dir: Path) -> Path | None:
    """``model.onnx`` of the run if it was exported from the weights saved there, else None."""
    from assemblykit.models._export import info_path, onnx_path

    path = onnx_path(run_dir)
    if path is None or not info_path(path).is_file():
        return None
    import json

    try:
        info = json.loads(info_path(path).read_text(encoding="utf-8"))
        weights = json.loads((path.parent / "model.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    source = info.get("source", {}) if isinstance(info, dict) else {}
    return path if source.get("weights_sha256") == weights.get("sha256") else None


def onnx_predictor(
    run_dir: str | os.PathLike, *, intra_op_threads: int = 1, inter_op_threads: int = 1
) -> Predictor:
    """The predictor of ``run_dir`` with its model run by ONNX Runtime.

    Parameters
    ----------
    run_dir : path
        A predictor directory (``predictor.json`` + ``model/``) whose ``model/model.onnx``
        was written by ``assemblykit export RUN_DIR --onnx``.
    intra_op_threads, inter_op_threads : int, default=1
        ONNX Runtime threads (1: one core per control loop).

    Returns
    -------
    Predictor
        Same channels, window, kind and names as ``Predictor.load(run_dir)``; ``info`` gains
        ``"backend": "onnxruntime"``. Calling it returns the same
        :class:`~assemblykit.control.predictor.Prediction`.

    Raises
    ------
    FormatError
        No export, an export of other weights (re-run the export after retraining), or an
        export whose geometry or classes differ from the predictor's.
    """
    from assemblykit.models._export import OnnxModel, info_path, onnx_path

    run_dir = Path(run_dir)
    torch_predictor = Predictor.load(run_dir)
    path = onnx_path(run_dir)
    if path is None:
        raise FormatError(
            f"{run_dir}: no model/model.onnx; run `assemblykit export {run_dir} --onnx` first"
        )
    if _fresh_onnx(run_dir) is None:
        raise FormatError(
            f"{path}: exported from other weights than {path.parent / 'model.json'} (field "
            f"'source.weights_sha256' of {info_path(path).name}); re-run "
            f"`assemblykit export {run_dir} --onnx`"
        )
    model = OnnxModel(path, intra_op_threads=intra_op_threads, inter_op_threads=inter_op_threads)
    torch_model = torch_predictor.model
    geometry = (len(torch_predictor.channels), torch_predictor.window)
    if model.kind == "siamese" or (model.n_channels_, model.n_timepoints_) != geometry:
        raise FormatError(
            f"{path}: takes {getattr(model, 'n_channels_', '?')} x "
            f"{getattr(model, 'n_timepoints_', '?')} windows; the predictor feeds "
            f"{geometry[0]} x {geometry[1]}"
        )
    if torch_predictor.kind == "classifier" and not np.array_equal(
        np.asarray(model.classes_), np.asarray(torch_model.classes_)
    ):
        raise FormatError(f"{path}: classes differ from those of {path.parent}")
    return Predictor(
        model,
        channels=torch_predictor.channels,
        window=torch_predictor.window,
        kind=torch_predictor.kind,
        class_names=torch_predictor.class_names,
        target_names=torch_predictor.target_names,
        target_units=torch_predictor.target_units,
        info={**torch_predictor.info, "backend": "onnxruntime", "onnx": str(path)},
    )


def load_predictor(run_dir: str | os.PathLike, backend: str = "auto", **threads: Any) -> Predictor:
    """Load a predictor with the torch model or its ONNX export.

    Parameters
    ----------
    run_dir : path
    backend : {"auto", "torch", "onnx"}, default="auto"
        ``"auto"``: ONNX Runtime when ``model/model.onnx`` exists and was exported from the
        saved weights, torch otherwise; ``"onnx"`` fails without such an export.
    **threads
        ``intra_op_threads`` / ``inter_op_threads`` for ONNX Runtime.
    """
    if backend not in BACKENDS:
        raise ConfigError(f"predictor backend must be one of {BACKENDS}; got {backend!r}")
    if backend == "torch" or (backend == "auto" and _fresh_onnx(Path(run_dir)) is None):
        return Predictor.load(run_dir)
    return onnx_predictor(run_dir, **threads)
