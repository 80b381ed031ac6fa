"""Export fitted networks to ONNX and run them with ONNX Runtime.

An exported model is the whole inference graph, raw input in, the estimator's answer out, so
the ``.onnx`` file runs in any ONNX Runtime (Python, C++, C#) without torch or the encodings::

    classifiers   x (batch, c, L) float32 -> z-score -> [encoding] -> backbone -> softmax
                  (ensemble members averaged)                        -> proba (batch, K)
    dnn-regression x (batch, c, L) float32 -> z-score -> dense net -> de-standardise -> y (batch, d)
    DSNN           images (batch, 6m, H, W) uint8 -> /255, resize, z-score -> encoder -> head
                   -> offset (batch, d); the LSTM head is its causal *step*: the state of its
                   two layers goes in and out (h1, c1, h2, c2: (1, batch, hidden) each)

Only the batch axis is dynamic: channels, length and image size are those of the fitted model
(the encodings' index plans and the first dense layer depend on them).

Files, written next to ``weights.safetensors`` / ``model.json`` of a saved model::

    model.onnx        the graph; its metadata (key "assemblykit") says what it predicts
                      (kind, classes, input geometry), so it is self-describing
    model.onnx.json   opset, input / output names, shapes and dtypes, the parity error
                      measured at export, the SHA-256 of model.onnx and of the weights it
                      was exported from

:class:`OnnxModel` refuses a file whose SHA-256 differs from its ``.json`` (a tampered or
truncated export) with :class:`~assemblykit.errors.FormatError`; it exposes the estimator's
``predict`` / ``predict_proba`` (and ``predict_step`` for the DSNN), so it drops into
:class:`~assemblykit.control.predictor.Predictor` or the mpcc strategy in place of the torch
model.

Parity: at export the ONNX Runtime outputs are compared with the torch estimator's on the
example (its full batch and its first sample alone, which also checks the dynamic batch axis;
two carried steps for the LSTM head). Probabilities must agree within
:data:`PROBA_ATOL` (absolute); regression outputs within :data:`REGRESSION_RTOL` relative to
``max(1, max |torch output|)``. An export that misses is not written.

Tracing notes (torch's TorchScript exporter, ``dynamo=False``; the dynamo exporter would
need onnxscript and cannot trace the encodings' data-dependent input checks):

- tensor sizes are traced as tensors; the encodings compute their index plans in numpy from
  the series length, which is fixed in an exported model, so during export the length is
  taken as an int (:func:`_integer_lengths`);
- the recurrence plot writes into ``out=`` buffers without autograd and switches to the
  same arithmetic without ``out=`` when its input requires grad; float inputs are traced
  with ``requires_grad`` so the exportable branch is the one recorded;
- the DSNN resizes with antialiased bilinear interpolation, which ONNX has only from opset
  18 (``Resize(antialias=1, exclude_outside=1)`` equals torch's to float rounding);
  :data:`DEFAULT_OPSET` is therefore 18.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import io
import json
import os
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from assemblykit.errors import AssemblyKitError, ConfigError, DataError, FormatError

__all__ = [
    "DEFAULT_OPSET",
    "ONNX_FILE",
    "PROBA_ATOL",
    "REGRESSION_RTOL",
    "OnnxExportError",
    "OnnxModel",
    "example_input",
    "export_onnx",
    "export_run_dir",
    "load_saved_model",
    "onnx_path",
    "resolve_model_dir",
]

DEFAULT_OPSET = 18
MIN_OPSET = 17
ONNX_FILE = "model.onnx"
METADATA_KEY = "assemblykit"
FORMAT = "assemblykit-onnx"
EXPORT_FORMAT = "assemblykit-onnx-export"
FORMAT_VERSION = 1
#: Largest |ONNX - torch| accepted on class probabilities.
PROBA_ATOL = 1e-4
#: Largest |ONNX - torch| / max(1, max |torch|) accepted on regression outputs.
REGRESSION_RTOL = 1e-4


class OnnxExportError(AssemblyKitError, RuntimeError):
    """A model that cannot be exported, or whose export disagrees with torch."""


def info_path(path: str | os.PathLike) -> Path:
    """The ``.json`` written beside an exported ``.onnx`` file (``model.onnx.json``)."""
    path = Path(path)
    return path.with_name(path.name + ".json")


def _sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


# ------------------------------------------------------------------------ saved models


def _loaders() -> dict[str, Callable[[Path], Any]]:
    """``model.json`` field ``kind`` -> loader of that saved-model layout."""
    from assemblykit.models import _hvdssn
    from assemblykit.models._dnn import REGRESSOR_KIND, load_regressor
    from assemblykit.models._persist import load_model
    from assemblykit.models._siamese import SAVED_KIND, load_siamese

    return {
        "torch": load_model,
        "skops": load_model,
        REGRESSOR_KIND: load_regressor,
        SAVED_KIND: load_siamese,
        _hvdssn.SAVED_KIND: _hvdssn.load_hvdssn,
    }


def _read_json(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FormatError(f"{path}: missing") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FormatError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise FormatError(f"{path}: must hold a JSON object")
    return doc


def resolve_model_dir(run_dir: str | os.PathLike) -> Path:
    """The directory holding ``model.json`` of a run: ``run_dir`` itself (``assemblykit
    train``) or its ``model/`` (a predictor directory: ``predictor.json`` + ``model/``)."""
    run_dir = Path(run_dir)
    predictor = run_dir / "predictor.json"
    if predictor.is_file():
        doc = _read_json(predictor)
        model_dir = run_dir / str(doc.get("model_dir", "model"))
        if not (model_dir / "model.json").is_file():
            raise FormatError(f"{model_dir / 'model.json'}: missing (named by {predictor})")
        return model_dir
    if (run_dir / "model.json").is_file():
        return run_dir
    raise FormatError(
        f"{run_dir}: neither a saved model (model.json, from `assemblykit train`) nor a "
        "predictor directory (predictor.json + model/)"
    )


def load_saved_model(model_dir: str | os.PathLike) -> Any:
    """Load any saved assemblykit model directory (classifier, DNN regressor, DSNN)."""
    model_dir = Path(model_dir)
    kind = _read_json(model_dir / "model.json").get("kind")
    loaders = _loaders()
    if kind not in loaders:
        raise FormatError(
            f"{model_dir / 'model.json'}: field 'kind' must be one of {sorted(loaders)}; "
            f"got {kind!r}"
        )
    return loaders[kind](model_dir)


def onnx_path(run_dir: str | os.PathLike) -> Path | None:
    """``model.onnx`` of a run directory (train run or predictor directory), or None."""
    path = resolve_model_dir(run_dir) / ONNX_FILE
    return path if path.is_file() else None


# ------------------------------------------------------------------------- the graphs


def _graph_modules():
    """The wrapper modules (built lazily: importing this module does not need torch)."""
    import torch
    from torch import nn

    from assemblykit.models._torch_base import scores_to_proba

    class ProbaGraph(nn.Module):
        """Series classifier graph followed by the estimator's softmax (and member mean)."""

        def __init__(self, graph: nn.Module):
            super().__init__()
            self.graph = graph

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return scores_to_proba(self.graph(x))

    class SiameseStep(nn.Module):
        """One alignment step of a DSNN; the LSTM head's state as explicit tensors."""

        def __init__(self, graph: nn.Module, stateful: bool):
            super().__init__()
            self.graph = graph
            self.stateful = stateful

        def forward(self, images: torch.Tensor, *state: torch.Tensor):
            if not self.stateful:
                return self.graph.step(images, None)[0]
            h1, c1, h2, c2 = state
            pred, ((h1, c1), (h2, c2)) = self.graph.step(images, ((h1, c1), (h2, c2)))
            return pred, h1, c1, h2, c2

    return ProbaGraph, SiameseStep


@dataclass
class _GraphSpec:
    """What :func:`export_onnx` traces for one estimator family."""

    module: Any
    args: tuple[Any, ...]
    input_names: list[str]
    output_names: list[str]
    dynamic_axes: dict[str, dict[int, str]]
    meta: dict[str, Any]
    #: (loaded OnnxModel) -> parity error on the example
    parity: Callable[[OnnxModel], float]
    metric: str
    tolerance: float


def _cpu_copy(module: Any) -> Any:
    return copy.deepcopy(module).cpu().eval()


def _regression_error(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return float(np.abs(a - b).max() / max(1.0, float(np.abs(b).max())))


def _series_example(estimator: Any, example: Any) -> np.ndarray:
    X = np.asarray(example, dtype=np.float32)
    if X.ndim == 2:
        X = X[:, None, :]
    expected = (estimator.n_channels_, estimator.n_timepoints_)
    if X.ndim != 3 or X.shape[1:] != expected or len(X) < 1:
        raise DataError(
            f"example must have shape (n >= 1, {expected[0]}, {expected[1]}) (the fitted "
            f"geometry); got {X.shape}"
        )
    return np.ascontiguousarray(X)


def _classifier_spec(estimator: Any, example: Any) -> _GraphSpec:
    import torch

    X = _series_example(estimator, example)
    ProbaGraph, _ = _graph_modules()
    classes = np.asarray(estimator.classes_)

    def parity(model: OnnxModel) -> float:
        return max(
            float(np.abs(model.predict_proba(x) - estimator.predict_proba(x)).max())
            for x in (X, X[:1])
        )

    return _GraphSpec(
        module=ProbaGraph(_cpu_copy(estimator.net_.module_)),
        args=(torch.from_numpy(X),),
        input_names=["x"],
        output_names=["proba"],
        dynamic_axes={"x": {0: "batch"}, "proba": {0: "batch"}},
        meta={
            "kind": "classifier",
            "classes": classes.tolist(),
            "classes_dtype": classes.dtype.str,
            "n_channels": int(estimator.n_channels_),
            "n_timepoints": int(estimator.n_timepoints_),
        },
        parity=parity,
        metric="max_abs_error_proba",
        tolerance=PROBA_ATOL,
    )


def _regressor_spec(estimator: Any, example: Any) -> _GraphSpec:
    import torch

    X = _series_example(estimator, example)

    def parity(model: OnnxModel) -> float:
        return max(_regression_error(model.predict(x), estimator.predict(x)) for x in (X, X[:1]))

    return _GraphSpec(
        module=_cpu_copy(estimator.net_.module_),
        args=(torch.from_numpy(X),),
        input_names=["x"],
        output_names=["y"],
        dynamic_axes={"x": {0: "batch"}, "y": {0: "batch"}},
        meta={
            "kind": "regressor",
            "n_channels": int(estimator.n_channels_),
            "n_timepoints": int(estimator.n_timepoints_),
            "n_outputs": int(estimator.n_outputs_),
            "y_1d": bool(getattr(estimator, "_y_1d", False)),
        },
        parity=parity,
        metric="max_rel_error",
        tolerance=REGRESSION_RTOL,
    )


_STATE_NAMES = ("h1", "c1", "h2", "c2")


def _siamese_spec(estimator: Any, example: Any) -> _GraphSpec:
    import torch

    from assemblykit.models._siamese import check_images

    X = check_images(example, name="example")
    if tuple(X.shape[1:]) != tuple(estimator.image_shape_) or len(X) < 1:
        raise DataError(
            f"example must have shape (n >= 1, {', '.join(map(str, estimator.image_shape_))}) "
            f"(the fitted image stack); got {X.shape}"
        )
    _, SiameseStep = _graph_modules()
    graph = _cpu_copy(estimator.net_.module_)
    stateful = estimator.head == "lstm"
    half = X.shape[1] // 2
    inputs, outputs, axes = ["images"], ["offset"], {"images": {0: "batch"}, "offset": {0: "batch"}}
    args: list[Any] = [torch.from_numpy(X)]
    state_sizes: list[int] = []
    if stateful:
        state_sizes = [graph.head.lstm1.hidden_size] * 2 + [graph.head.lstm2.hidden_size] * 2
        for name, size in zip(_STATE_NAMES, state_sizes, strict=True):
            args.append(torch.zeros(1, len(X), size))
            inputs.append(name)
            outputs.append(name + "_out")
            axes[name] = {1: "batch"}
            axes[name + "_out"] = {1: "batch"}

    def parity(model: OnnxModel) -> float:
        errors = []
        for x in (X, X[:1]):
            torch_state = onnx_state = None
            for _ in range(2 if stateful else 1):  # a second step checks the carried state
                ref, torch_state = estimator.predict_step(x[:, :half], x[:, half:], torch_state)
                got, onnx_state = model.predict_step(x[:, :half], x[:, half:], onnx_state)
                errors.append(_regression_error(got, ref))
        return max(errors)

    return _GraphSpec(
        module=SiameseStep(graph, stateful),
        args=tuple(args),
        input_names=inputs,
        output_names=outputs,
        dynamic_axes=axes,
        meta={
            "kind": "siamese",
            "head": estimator.head,
            "image_shape": [int(v) for v in estimator.image_shape_],
            "image_dtype": X.dtype.str,
            "n_outputs": int(estimator.n_outputs_),
            "state_sizes": state_sizes,
        },
        parity=parity,
        metric="max_rel_error",
        tolerance=REGRESSION_RTOL,
    )


def _families() -> dict[type, Callable[[Any, Any], _GraphSpec]]:
    """Estimator base class -> builder of its inference graph (looked up along the MRO)."""
    from assemblykit.models._dnn import DNNRegressor
    from assemblykit.models._siamese import DSNNRegressor
    from assemblykit.models._torch_base import SeriesNetClassifier

    return {
        SeriesNetClassifier: _classifier_spec,
        DNNRegressor: _regressor_spec,
        DSNNRegressor: _siamese_spec,
    }


def _spec_builder(estimator: Any) -> Callable[[Any, Any], _GraphSpec]:
    families = _families()
    for cls in type(estimator).__mro__:
        if cls in families:
            return families[cls]
    name = estimator.registry_name() if hasattr(estimator, "registry_name") else None
    raise OnnxExportError(
        f"{type(estimator).__name__}"
        + (f" ({name!r})" if name else "")
        + " is not a network: ONNX export covers the torch models (series classifiers, "
        "dnn-regression, the DSNN aligners); scikit-learn / aeon / DTW models are deployed "
        "as saved (skops)"
    )


def example_input(estimator: Any, n: int = 4, *, random_state: int = 0) -> np.ndarray:
    """A synthetic input batch in the fitted geometry (used when no example is given).

    Series are drawn around the training statistics that the graph's z-score holds (mean +
    scale x N(0, 1) per channel), so the encodings see values of the usual range; DSNN inputs
    are random uint8 image stacks of the fitted shape.
    """
    from sklearn.utils.validation import check_is_fitted

    check_is_fitted(estimator, "net_")
    rng = np.random.default_rng(random_state)
    module = estimator.net_.module_
    if hasattr(estimator, "image_shape_"):
        return rng.integers(0, 256, (n, *estimator.image_shape_), dtype=np.uint8)
    shape = (n, estimator.n_channels_, estimator.n_timepoints_)
    mean = module.standardize.mean.detach().cpu().numpy()
    scale = module.standardize.scale.detach().cpu().numpy()
    return (mean + scale * rng.standard_normal(shape)).astype(np.float32)


# --------------------------------------------------------------------------- tracing


@contextlib.contextmanager
def _integer_lengths() -> Iterator[None]:
    """Make the encodings' index plans see an int series length while tracing.

    The tracer returns tensor sizes as 0-d tensors; the plans (PAA segments, percentile
    ranks) are numpy arithmetic on the length. An exported graph has a fixed length, so the
    int is the right constant.
    """
    from assemblykit.encode import _base

    get, plan = _base.PlanCache.get, _base.percentile_plan

    def plan_get(self, length, device, dtype):
        return get(self, int(length), device, dtype)

    _base.PlanCache.get = plan_get
    _base.percentile_plan = lambda n, percents: plan(int(n), percents)
    try:
        yield
    finally:
        _base.PlanCache.get = get
        _base.percentile_plan = plan


_SYMBOLICS_REGISTERED = False


def _register_symbolics() -> None:
    """ONNX for torch's antialiased bilinear resize (opset 18 ``Resize`` with antialias)."""
    global _SYMBOLICS_REGISTERED
    if _SYMBOLICS_REGISTERED:
        return
    import torch
    from torch.onnx import symbolic_helper

    def upsample_bilinear2d_aa(g, x, output_size, align_corners, scale_factors):
        if symbolic_helper._maybe_get_const(align_corners, "b"):
            return symbolic_helper._unimplemented("upsample_bilinear2d_aa", "align_corners")
        sizes = symbolic_helper._maybe_get_const(output_size, "is")
        if not isinstance(sizes, list | tuple):
            return symbolic_helper._unimplemented("upsample_bilinear2d_aa", "dynamic size")
        empty = g.op("Constant", value_t=torch.tensor([], dtype=torch.float32))
        size = g.op("Constant", value_t=torch.tensor(list(sizes), dtype=torch.int64))
        # exclude_outside: taps beyond the border get weight 0 and the rest are renormalised,
        # as torch (and PIL) do; half_pixel is align_corners=False.
        return g.op(
            "Resize",
            x,
            empty,
            empty,
            size,
            axes_i=[2, 3],
            mode_s="linear",
            coordinate_transformation_mode_s="half_pixel",
            antialias_i=1,
            exclude_outside_i=1,
        )

    torch.onnx.register_custom_op_symbolic(
        "aten::_upsample_bilinear2d_aa", upsample_bilinear2d_aa, 18
    )
    _SYMBOLICS_REGISTERED = True


def _trace(spec: _GraphSpec, opset: int) -> bytes:
    import torch

    _register_symbolics()
    args = tuple(a.clone().requires_grad_(True) if a.is_floating_point() else a for a in spec.args)
    buffer = io.BytesIO()
    with warnings.catch_warnings(), _integer_lengths(), torch.enable_grad():
        # TracerWarnings are expected: the input checks of the encodings are constant in the
        # graph (the parity check below is what guards the result).
        warnings.simplefilter("ignore")
        try:
            torch.onnx.export(
                spec.module,
                args,
                buffer,
                dynamo=False,
                opset_version=opset,
                input_names=spec.input_names,
                output_names=spec.output_names,
                dynamic_axes=spec.dynamic_axes,
                do_constant_folding=True,
            )
        except Exception as exc:  # torch.onnx raises UnsupportedOperatorError, TypeError, ...
            hint = " (antialiased resize needs opset >= 18)" if "_aa" in str(exc) else ""
            raise OnnxExportError(
                f"torch.onnx.export failed at opset {opset}{hint}: {type(exc).__name__}: "
                f"{str(exc).strip().splitlines()[-1] if str(exc).strip() else exc!r}"
            ) from exc
    return buffer.getvalue()


def _with_metadata(data: bytes, meta: dict[str, Any]) -> bytes:
    import onnx

    model = onnx.load_from_string(data)
    entry = model.metadata_props.add()
    entry.key = METADATA_KEY
    entry.value = json.dumps(meta)
    model.producer_name = "assemblykit"
    onnx.checker.check_model(model)
    return model.SerializeToString()


def _io_description(session: Any) -> dict[str, list[dict[str, Any]]]:
    def describe(nodes):
        return [
            {"name": n.name, "dtype": n.type, "shape": [d if d else "?" for d in n.shape]}
            for n in nodes
        ]

    return {"inputs": describe(session.get_inputs()), "outputs": describe(session.get_outputs())}


def export_onnx(
    estimator: Any,
    path: str | os.PathLike,
    *,
    example: Any = None,
    opset: int = DEFAULT_OPSET,
    source: dict[str, Any] | None = None,
) -> Path:
    """Export a fitted network, input normalisation and encoding included, to ONNX.

    Parameters
    ----------
    estimator : fitted network estimator
        A series classifier (every image CNN, recurrent, conv, InceptionTime, LSTM-FCN and
        dense classifier), :class:`~assemblykit.models._dnn.DNNRegressor` or
        :class:`~assemblykit.models._siamese.DSNNRegressor`, or
        :class:`~assemblykit.models._hvdssn.HVDSSNRegressor` (its causal step graph, via
        :func:`~assemblykit.models._hvdssn.export_step_onnx`; run it with
        :class:`~assemblykit.models._hvdssn.HVDSSNOnnxStep`).
    path : path
        The ``.onnx`` file to write; ``<path>.json`` is written beside it.
    example : array-like, optional
        An input batch in the fitted geometry: series ``(n, c, L)`` float32, or DSNN image
        stacks ``(n, 6m, H, W)`` (uint8 or float in [0, 1]; the exported graph takes that
        dtype). None: :func:`example_input`.
    opset : int, default=18
        ONNX opset (>= 17; the DSNN's antialiased resize needs 18).
    source : dict, optional
        Provenance stored in the ``.json`` (``export_run_dir`` puts the weights' SHA-256).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    OnnxExportError
        Not a network, an operator ONNX cannot express, or ONNX Runtime outputs differing
        from torch beyond :data:`PROBA_ATOL` / :data:`REGRESSION_RTOL` (nothing is written).
    """
    import onnx
    import onnxruntime
    import torch
    from sklearn.utils.validation import check_is_fitted

    from assemblykit._io import write_json
    from assemblykit.models._persist import _write_atomic

    if not isinstance(opset, int) or isinstance(opset, bool) or opset < MIN_OPSET:
        raise ConfigError(f"opset must be an int >= {MIN_OPSET}; got {opset!r}")
    from assemblykit.models._hvdssn import HVDSSNRegressor, export_step_onnx

    if isinstance(estimator, HVDSSNRegressor):
        # its deployed graph is the causal step (images + previous prediction in,
        # prediction + gates out), exported and parity-checked by its own family
        return export_step_onnx(estimator, path, example=example, opset=opset)
    build = _spec_builder(estimator)
    check_is_fitted(estimator, "net_")
    if example is None:
        example = example_input(estimator)
    spec = build(estimator, example)
    meta = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "name": estimator.registry_name(),
        "inputs": spec.input_names,
        "outputs": spec.output_names,
        **spec.meta,
    }
    data = _with_metadata(_trace(spec, opset), meta)
    path = Path(path)
    model = OnnxModel._from_bytes(data, where=str(path))
    error = spec.parity(model)
    if not error <= spec.tolerance:  # also catches NaN
        raise OnnxExportError(
            f"{meta['name']}: ONNX Runtime and torch disagree: {spec.metric} {error:.3g} > "
            f"{spec.tolerance:g}; nothing written"
        )
    batch = int(spec.args[0].shape[0])
    info = {
        "format": EXPORT_FORMAT,
        "version": FORMAT_VERSION,
        "onnx_file": path.name,
        "sha256": _sha256_bytes(data),
        "opset": int(opset),
        "name": meta["name"],
        "kind": meta["kind"],
        **_io_description(model.session),
        "parity": {
            "metric": spec.metric,
            "error": error,
            "tolerance": spec.tolerance,
            "batch_sizes": [batch, 1],
            "provider": "CPUExecutionProvider",
        },
        "versions": {
            "torch": torch.__version__,
            "onnx": onnx.__version__,
            "onnxruntime": onnxruntime.__version__,
        },
        "source": dict(source or {}),
        "metadata": meta,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    _write_atomic(path, lambda p: p.write_bytes(data))
    write_json(info_path(path), info)
    return path


def export_run_dir(
    run_dir: str | os.PathLike, *, opset: int = DEFAULT_OPSET, example: Any = None
) -> dict[str, Any]:
    """Export the model of a run directory; ``model.onnx`` goes beside its ``model.json``.

    Parameters
    ----------
    run_dir : path
        A directory written by ``assemblykit train`` (``model.json``), or a predictor
        directory (``predictor.json`` + ``model/``; the files go into ``model/``).
    opset : int, default=18
    example : array-like, optional
        See :func:`export_onnx`; None draws :func:`example_input`.

    Returns
    -------
    dict
        The contents of ``model.onnx.json`` plus ``path`` (the ``.onnx`` file).
    """
    model_dir = resolve_model_dir(run_dir)
    config = _read_json(model_dir / "model.json")
    estimator = load_saved_model(model_dir)
    path = export_onnx(
        estimator,
        model_dir / ONNX_FILE,
        example=example,
        opset=opset,
        source={"weights_sha256": config.get("sha256"), "model_json": "model.json"},
    )
    return {**_read_json(info_path(path)), "path": str(path)}


# --------------------------------------------------------------------------- runtime


def _session_options(intra_op_threads: int, inter_op_threads: int) -> Any:
    import onnxruntime

    for name, value in (
        ("intra_op_threads", intra_op_threads),
        ("inter_op_threads", inter_op_threads),
    ):
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise ConfigError(
                f"{name} must be an int >= 0 (0: ONNX Runtime's default); got {value!r}"
            )
    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = intra_op_threads
    options.inter_op_num_threads = inter_op_threads
    options.execution_mode = onnxruntime.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_ENABLE_ALL
    return options


class OnnxModel:
    """An exported model run by ONNX Runtime (CPUExecutionProvider), with the estimator's API.

    Parameters
    ----------
    path : path
        ``model.onnx`` (with its ``model.onnx.json`` beside it) or a directory holding them.
    intra_op_threads : int, default=1
        Threads inside one operator (1: one core, what a control loop per process wants;
        0: ONNX Runtime's default, all cores).
    inter_op_threads : int, default=1

    Attributes
    ----------
    kind : {"classifier", "regressor", "siamese"}
    classes_ : ndarray
        Classifier labels, in the order of ``predict_proba``'s columns.
    n_channels_, n_timepoints_ : int
        Series geometry (classifier, regressor).
    n_outputs_ : int
        Regressor / DSNN outputs.
    image_shape_ : tuple of int
        DSNN image stack ``(6m, H, W)``.
    info : dict
        ``model.onnx.json`` (opset, inputs, parity at export, provenance).
    session : onnxruntime.InferenceSession

    Raises
    ------
    FormatError
        Missing ``.json``, a SHA-256 mismatch (tampered or truncated file), a file ONNX Runtime
        cannot read, or one without assemblykit metadata.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        intra_op_threads: int = 1,
        inter_op_threads: int = 1,
    ):
        path = Path(path)
        if path.is_dir():
            path = path / ONNX_FILE
        if not path.is_file():
            raise FormatError(f"{path}: missing; write it with `assemblykit export RUN_DIR --onnx`")
        side = info_path(path)
        if not side.is_file():
            raise FormatError(
                f"{side}: missing; an exported model is {path.name} plus {side.name} (its "
                "checksum and parity record), both written by export_onnx"
            )
        info = _read_json(side)
        if info.get("format") != EXPORT_FORMAT or not isinstance(info.get("sha256"), str):
            raise FormatError(
                f"{side}: field 'format' must be {EXPORT_FORMAT!r} with a 'sha256' string"
            )
        data = path.read_bytes()
        digest = _sha256_bytes(data)
        if digest != info["sha256"]:
            raise FormatError(
                f"{path}: SHA-256 {digest} does not match field 'sha256' {info['sha256']} of "
                f"{side}; the file was changed or is damaged (re-run the export)"
            )
        self.path = path
        self._setup(data, str(path), intra_op_threads, inter_op_threads)
        self.info = info

    @classmethod
    def _from_bytes(cls, data: bytes, *, where: str, intra_op_threads: int = 1) -> OnnxModel:
        obj = cls.__new__(cls)
        obj.path = None
        obj.info = {}
        obj._setup(data, where, intra_op_threads, 1)
        return obj

    def _setup(self, data: bytes, where: str, intra: int, inter: int) -> None:
        import onnxruntime

        options = _session_options(intra, inter)
        try:
            session = onnxruntime.InferenceSession(
                data, sess_options=options, providers=["CPUExecutionProvider"]
            )
        except Exception as exc:  # InvalidProtobuf, Fail, InvalidGraph: all from one binding
            raise FormatError(
                f"{where}: not a valid ONNX model ({type(exc).__name__}: {exc})"
            ) from None
        raw = session.get_modelmeta().custom_metadata_map.get(METADATA_KEY)
        try:
            meta = json.loads(raw) if raw is not None else None
        except json.JSONDecodeError:
            meta = None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise FormatError(
                f"{where}: no assemblykit metadata (key {METADATA_KEY!r}); export the model "
                "with assemblykit.models._export.export_onnx"
            )
        if meta.get("version") != FORMAT_VERSION or meta.get("kind") not in _KINDS:
            raise FormatError(
                f"{where}: metadata version {meta.get('version')!r} / kind "
                f"{meta.get('kind')!r} not readable by this assemblykit"
            )
        names = [i.name for i in session.get_inputs()]
        if names != meta.get("inputs"):
            raise FormatError(f"{where}: graph inputs {names} differ from its metadata")
        self.session = session
        self.meta = meta
        self.kind = meta["kind"]
        self.name = meta.get("name", "")
        self._input_names = names
        self._output_names = [o.name for o in session.get_outputs()]
        _KINDS[self.kind](self, meta, where)

    # ----------------------------------------------------------------- geometry

    def _init_series(self, meta: dict[str, Any], where: str) -> None:
        try:
            self.n_channels_ = int(meta["n_channels"])
            self.n_timepoints_ = int(meta["n_timepoints"])
        except (KeyError, TypeError, ValueError):
            raise FormatError(f"{where}: metadata lacks n_channels / n_timepoints") from None
        self.n_features_in_ = self.n_channels_ * self.n_timepoints_

    def _init_classifier(self, meta: dict[str, Any], where: str) -> None:
        from assemblykit.models._persist import _classes

        self._init_series(meta, where)
        try:
            self.classes_ = _classes(meta)
        except (KeyError, TypeError, ValueError) as exc:
            raise FormatError(f"{where}: metadata 'classes' unreadable ({exc})") from None

    def _init_regressor(self, meta: dict[str, Any], where: str) -> None:
        self._init_series(meta, where)
        self.n_outputs_ = int(meta.get("n_outputs", 1))
        self._y_1d = bool(meta.get("y_1d", False))

    def _init_siamese(self, meta: dict[str, Any], where: str) -> None:
        try:
            self.image_shape_ = tuple(int(v) for v in meta["image_shape"])
            self._image_dtype = np.dtype(meta["image_dtype"])
            self.n_outputs_ = int(meta["n_outputs"])
            self._state_sizes = [int(v) for v in meta.get("state_sizes", [])]
        except (KeyError, TypeError, ValueError):
            raise FormatError(f"{where}: metadata lacks the DSNN image geometry") from None
        self.head = meta.get("head")
        self.n_features_in_ = int(np.prod(self.image_shape_))

    # ----------------------------------------------------------------- inputs

    def _series(self, X: Any) -> np.ndarray:
        try:
            X = np.asarray(X, dtype=np.float32)
        except (TypeError, ValueError) as exc:
            raise DataError(f"X must be numeric series (n, c, L); {exc}") from None
        if X.ndim == 2:
            X = X[:, None, :]
        expected = (self.n_channels_, self.n_timepoints_)
        if X.ndim != 3 or X.shape[1:] != expected:
            raise DataError(
                f"X must have shape (n, {expected[0]}, {expected[1]}) (the exported model's "
                f"channels x time points); got {X.shape}"
            )
        if not np.isfinite(X).all():
            raise DataError("X contains NaN or infinity")
        return np.ascontiguousarray(X)

    def _run(self, feeds: dict[str, np.ndarray]) -> list[np.ndarray]:
        return self.session.run(self._output_names, feeds)

    # ----------------------------------------------------------------- API

    def predict_proba(self, X: Any) -> np.ndarray:
        """Class probabilities ``(n, K)`` in the order of ``classes_`` (classifiers)."""
        if self.kind != "classifier":
            raise ConfigError(
                f"{self.name}: predict_proba needs a classifier; this is a {self.kind}"
            )
        return self._run({"x": self._series(X)})[0].astype(np.float64)

    def predict(self, X: Any) -> np.ndarray:
        """Labels (classifier), targets ``(n, d)`` / ``(n,)`` (regressor) or DSNN offsets
        ``(n, d)`` of one-step sequences (as ``DSNNRegressor.predict`` without sequence ids)."""
        if self.kind == "classifier":
            return self.classes_[np.argmax(self.predict_proba(X), axis=1)]
        if self.kind == "regressor":
            pred = self._run({"x": self._series(X)})[0].astype(np.float64)
            return pred[:, 0] if self._y_1d else pred
        X = self._images(X, "X")
        half = X.shape[1] // 2
        return self.predict_step(X[:, :half], X[:, half:])[0]

    def _images(self, X: Any, name: str) -> np.ndarray:
        X = np.asarray(X)
        if X.ndim != 4 or tuple(X.shape[1:]) != self.image_shape_:
            raise DataError(
                f"{name} must have shape (n, {', '.join(map(str, self.image_shape_))}); got {X.shape}"
            )
        if self._image_dtype == np.uint8:
            if X.dtype != np.uint8:
                raise DataError(
                    f"{name} must be uint8 images: the model was exported for uint8 input "
                    f"(got {X.dtype}; export with a float example for [0, 1] floats)"
                )
        elif X.dtype == np.uint8 or not np.issubdtype(X.dtype, np.floating):
            raise DataError(
                f"{name} must be float images in [0, 1] (the exported dtype); got {X.dtype}"
            )
        X = X.astype(self._image_dtype, copy=False)
        if X.dtype.kind == "f" and not np.isfinite(X).all():
            raise DataError(f"{name} has NaN or inf")
        return np.ascontiguousarray(X)

    def predict_step(self, ref: Any, dev: Any, state: Any = None) -> tuple[np.ndarray, Any]:
        """One alignment cycle (DSNN), as ``DSNNRegressor.predict_step``.

        Parameters
        ----------
        ref, dev : array-like of shape (3m, H, W) or (b, 3m, H, W)
        state : tuple of 4 arrays or None
            What the previous call returned; None at the first step (zeros). The FC head
            keeps no state (always None).

        Returns
        -------
        pred : ndarray of shape (d,) or (b, d)
        state : tuple of ndarray (h1, c1, h2, c2), each (1, b, hidden), or None
        """
        if self.kind != "siamese":
            raise ConfigError(
                f"{self.name}: predict_step needs a DSNN model; this is a {self.kind}"
            )
        ref, dev = np.asarray(ref), np.asarray(dev)
        single = ref.ndim == 3
        if single:
            ref, dev = ref[None], dev[None]
        if ref.shape != dev.shape or ref.ndim != 4:
            raise DataError(
                f"ref and dev must both have shape (3m, H, W) or (b, 3m, H, W); got "
                f"{ref.shape} and {dev.shape}"
            )
        images = self._images(np.concatenate([ref, dev], axis=1), "[ref, dev]")
        feeds = {"images": images}
        b = len(images)
        if self._state_sizes:
            if state is None:
                state = tuple(np.zeros((1, b, s), np.float32) for s in self._state_sizes)
            state = tuple(np.asarray(s, dtype=np.float32) for s in state)
            shapes = [(1, b, s) for s in self._state_sizes]
            if len(state) != 4 or [s.shape for s in state] != shapes:
                raise DataError(
                    f"state must be the (h1, c1, h2, c2) returned by the previous step, shapes "
                    f"{shapes}; got {[np.shape(s) for s in state]}"
                )
            feeds.update(zip(_STATE_NAMES, state, strict=True))
        out = self._run(feeds)
        pred = out[0].astype(np.float64)
        new_state = tuple(out[1:]) if self._state_sizes else None
        return (pred[0] if single else pred), new_state


_KINDS: dict[str, Callable[[OnnxModel, dict[str, Any], str], None]] = {
    "classifier": OnnxModel._init_classifier,
    "regressor": OnnxModel._init_regressor,
    "siamese": OnnxModel._init_siamese,
}
