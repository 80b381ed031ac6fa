"""Save and load fitted classifiers without pickle.

A saved model is a directory::

    model.json            registry name, parameters, classes, input geometry, checksums
    weights.safetensors   network state_dict (networks), incl. the z-score buffers
    model.skops           scikit-learn / aeon estimators (skops, explicit type allowlist)

Loading rebuilds the estimator from its registry name and parameters and then fills in the
weights: safetensors holds only tensors, and skops refuses any type not listed in
:data:`TRUSTED_TYPES`, so no code is run from the files. The SHA-256 of the weights file is
kept in ``model.json``; a mismatch (a tampered or truncated file) raises
:class:`~assemblykit.errors.FormatError`. Files are written under temporary names and renamed,
``model.json`` last, so an interrupted save never looks complete.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.utils.validation import check_is_fitted

from assemblykit.errors import FormatError, UnknownNameError
from assemblykit.models._torch_base import SeriesNetClassifier
from assemblykit.registry import MODELS

FORMAT = "assemblykit-model"
FORMAT_VERSION = 1
CONFIG_FILE = "model.json"
WEIGHTS_FILE = "weights.safetensors"
SKOPS_FILE = "model.skops"

# Every type a saved non-network model may contain. skops reports the types of a file before
# loading it; anything outside this list is refused.
TRUSTED_TYPES: frozenset[str] = frozenset(
    {
        # skops trusts builtins, numpy arrays and dtypes, and scikit-learn's estimators by
        # default; these are the rest of what our baselines contain.
        "assemblykit.models._baselines.MiniRocketSeriesClassifier",
        "assemblykit.models._knn_dtw.KNeighborsDTWClassifier",
        "assemblykit.models._baselines.RandomForestSeriesClassifier",
        "aeon.classification.convolution_based._minirocket.MiniRocketClassifier",
        "aeon.transformations.collection.convolution_based._minirocket.MiniRocket",
        "sklearn.tree._tree.Tree",
    }
)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _jsonable(value: Any, where: str) -> Any:
    """Parameters as JSON: tuples become lists (restored on load); other objects refused."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, (list, tuple)):
        return [_jsonable(v, where) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v, where) for k, v in value.items()}
    raise FormatError(
        f"cannot save parameter {where}={value!r}: only None, bool, numbers, strings, lists, "
        "tuples and dicts are stored (e.g. pass random_state as an int)"
    )


def _from_json(value: Any) -> Any:
    if isinstance(value, list):
        return tuple(_from_json(v) for v in value)
    if isinstance(value, dict):
        return {k: _from_json(v) for k, v in value.items()}
    return value


def _write_atomic(path: Path, write) -> None:
    tmp = path.with_name(path.name + ".tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def save_model(estimator: Any, directory: str | os.PathLike) -> Path:
    """Save a fitted assemblykit classifier into ``directory`` (created if needed).

    Parameters
    ----------
    estimator : fitted estimator from :data:`assemblykit.registry.MODELS`
        Networks (:class:`SeriesNetClassifier`) are stored as safetensors + JSON; the others
        with skops.
    directory : path

    Returns
    -------
    Path
        The directory.
    """
    if not hasattr(estimator, "registry_name"):
        raise FormatError(
            f"{type(estimator).__name__} is not an assemblykit model (no registry_name); "
            "save scikit-learn objects with skops directly"
        )
    check_is_fitted(estimator)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    name = estimator.registry_name()
    params = estimator.get_params(deep=False)
    if not isinstance(params.get("random_state"), (int, type(None))):
        params["random_state"] = None  # a RandomState object cannot be stored; fitting is done
    config: dict[str, Any] = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "name": name,
        "params": {k: _jsonable(v, k) for k, v in params.items()},
        "classes": np.asarray(estimator.classes_).tolist(),
        "classes_dtype": np.asarray(estimator.classes_).dtype.str,
        "n_channels": int(estimator.n_channels_),
        "n_timepoints": int(estimator.n_timepoints_),
    }
    if isinstance(estimator, SeriesNetClassifier):
        from safetensors.torch import save_file

        module = estimator.net_.module_
        state = {k: v.detach().cpu().contiguous() for k, v in module.state_dict().items()}
        _write_atomic(directory / WEIGHTS_FILE, lambda p: save_file(state, str(p)))
        config |= {
            "kind": "torch",
            "file": WEIGHTS_FILE,
            "normalization": {
                "mean": module.standardize.mean.flatten().tolist(),
                "scale": module.standardize.scale.flatten().tolist(),
            },
            "n_parameters": estimator.n_parameters(),
            "history": estimator.history_,
        }
    else:
        import skops.io as sio

        _write_atomic(directory / SKOPS_FILE, lambda p: sio.dump(estimator, p))
        config |= {"kind": "skops", "file": SKOPS_FILE}
    config["sha256"] = _sha256(directory / config["file"])
    _write_atomic(
        directory / CONFIG_FILE,
        lambda p: p.write_text(json.dumps(config, indent=2, allow_nan=True)),
    )
    return directory


def _read_config(directory: Path) -> dict[str, Any]:
    path = directory / CONFIG_FILE
    if not path.is_file():
        raise FormatError(f"{path}: missing; a saved model directory holds {CONFIG_FILE}")
    try:
        config = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FormatError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(config, dict) or config.get("format") != FORMAT:
        raise FormatError(f"{path}: field 'format' must be {FORMAT!r}")
    if config.get("version") != FORMAT_VERSION:
        raise FormatError(
            f"{path}: field 'version' is {config.get('version')!r}; this assemblykit reads "
            f"version {FORMAT_VERSION}"
        )
    required = {
        "name": str,
        "params": dict,
        "classes": list,
        "classes_dtype": str,
        "kind": str,
        "file": str,
        "sha256": str,
        "n_channels": int,
        "n_timepoints": int,
    }
    for field, kind in required.items():
        if not isinstance(config.get(field), kind):
            raise FormatError(f"{path}: field {field!r} must be a {kind.__name__}")
    if config["kind"] not in ("torch", "skops"):
        raise FormatError(
            f"{path}: field 'kind' must be 'torch' or 'skops'; got {config['kind']!r}"
        )
    if config["file"] not in (WEIGHTS_FILE, SKOPS_FILE):
        raise FormatError(f"{path}: field 'file' must be {WEIGHTS_FILE!r} or {SKOPS_FILE!r}")
    return config


def read_torch_dir(
    directory: Path, kind: str, fields: dict[str, type], model_class: type, what: str
) -> tuple[dict[str, Any], Any, dict[str, Any], Path]:
    """Checked parts of a network directory written by a family's own saver.

    Reads ``model.json`` (its ``kind`` must be ``kind``; ``name``, ``params`` and ``sha256``
    plus ``fields`` must have their types), verifies the weights' SHA-256, creates the
    registered estimator (it must be a ``model_class``, described as ``what``) and loads the
    safetensors state. Returns ``(config, estimator, state, weights_path)``.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    from assemblykit.registry import MODELS

    path = directory / CONFIG_FILE
    try:
        config = json.loads(path.read_text())
    except FileNotFoundError:
        raise FormatError(f"{path}: missing; a saved model directory holds {CONFIG_FILE}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FormatError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(config, dict) or config.get("kind") != kind:
        raise FormatError(f"{path}: field 'kind' must be {kind!r}")
    for field, typ in {"name": str, "params": dict, "sha256": str, **fields}.items():
        if not isinstance(config.get(field), typ):
            raise FormatError(f"{path}: field {field!r} must be a {typ.__name__}")
    weights = directory / WEIGHTS_FILE
    if not weights.is_file():
        raise FormatError(f"{weights}: missing (named in {path})")
    if _sha256(weights) != config["sha256"]:
        raise FormatError(f"{weights}: SHA-256 does not match field 'sha256' of {path}")
    params = {k: _from_json(v) for k, v in config["params"].items()}
    est = MODELS.create(config["name"], **params)
    if not isinstance(est, model_class):
        raise FormatError(f"{path}: model {config['name']!r} is not {what}")
    try:
        state = load_file(str(weights))
    except (SafetensorError, OSError) as exc:
        raise FormatError(f"{weights}: not a safetensors file ({exc})") from None
    return config, est, state, weights


def _classes(config: dict[str, Any]) -> np.ndarray:
    dtype = np.dtype(config["classes_dtype"])
    if dtype.kind == "O":
        return np.asarray(config["classes"], dtype=object)
    if dtype.kind not in "biufU":
        raise FormatError(f"field 'classes_dtype' {config['classes_dtype']!r} is not supported")
    return np.asarray(config["classes"], dtype=dtype)


def load_model(directory: str | os.PathLike) -> Any:
    """Load a model saved by :func:`save_model`.

    Parameters
    ----------
    directory : path

    Returns
    -------
    estimator
        Fitted, predicting exactly as the saved one.

    Raises
    ------
    FormatError
        Missing or malformed files, unknown model name, a weights checksum mismatch, or (skops)
        a type outside :data:`TRUSTED_TYPES`.
    """
    directory = Path(directory)
    config = _read_config(directory)
    weights = directory / config["file"]
    if not weights.is_file():
        raise FormatError(f"{weights}: missing (named in {directory / CONFIG_FILE})")
    digest = _sha256(weights)
    if digest != config["sha256"]:
        raise FormatError(
            f"{weights}: SHA-256 {digest} does not match field 'sha256' {config['sha256']} of "
            f"{directory / CONFIG_FILE}; the file was changed or is damaged"
        )
    params = {k: _from_json(v) for k, v in config["params"].items()}
    try:
        estimator = MODELS.create(config["name"], **params)
    except UnknownNameError as exc:
        raise FormatError(f"{directory / CONFIG_FILE}: field 'name': {exc}") from None
    except TypeError as exc:
        raise FormatError(
            f"{directory / CONFIG_FILE}: field 'params' does not fit: {exc}"
        ) from None
    classes = _classes(config)
    if config["kind"] == "torch":
        if not isinstance(estimator, SeriesNetClassifier):
            raise FormatError(f"{weights}: model {config['name']!r} is not a network")
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        try:
            state = load_file(str(weights))
        except (SafetensorError, OSError) as exc:
            raise FormatError(f"{weights}: not a safetensors file ({exc})") from None
        try:
            return estimator.restore(
                classes,
                config["n_channels"],
                config["n_timepoints"],
                state,
                history=config.get("history"),
            )
        except RuntimeError as exc:  # load_state_dict: missing / unexpected / mis-shaped keys
            raise FormatError(
                f"{weights}: weights do not fit model {config['name']!r}: {exc}"
            ) from None
    import skops.io as sio

    try:
        untrusted = sio.get_untrusted_types(file=weights)
    except Exception as exc:  # skops raises zipfile / json / KeyError variants
        raise FormatError(f"{weights}: not a skops file ({exc})") from None
    refused = sorted(set(untrusted) - TRUSTED_TYPES)
    if refused:
        raise FormatError(f"{weights}: refusing to load untrusted types {refused}")
    loaded = sio.load(weights, trusted=list(untrusted))
    if type(loaded) is not type(estimator):
        raise FormatError(
            f"{weights}: holds a {type(loaded).__name__}, but field 'name' says "
            f"{config['name']!r} ({type(estimator).__name__})"
        )
    if not np.array_equal(np.asarray(loaded.classes_), classes):
        raise FormatError(f"{weights}: classes differ from field 'classes' of {CONFIG_FILE}")
    return loaded
