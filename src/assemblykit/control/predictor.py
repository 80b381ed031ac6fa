"""Predictor: a saved model together with the preprocessing it was trained with.

A strategy hands the predictor the robot's newest sensor samples; the predictor picks the
input channels the model was trained on (seed 001 Eq. 1: any subset of external joint
torques, internal joint torques, TCP forces and torques), cuts the newest ``window``
samples and returns the model's answer: an error-area class (classifier) or a position
error vector in mm (regressor).

A predictor directory::

    predictor.json    kind, input channels, window, class / target names, provenance
    model/            the model, saved by assemblykit.models.save_model (classifiers) or
                      assemblykit.models.save_regressor (the DNN regressor)
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from assemblykit._io import json_safe, write_json
from assemblykit.errors import ConfigError, DataError, FormatError

__all__ = [
    "INPUT_GROUPS",
    "INPUT_SETS",
    "Prediction",
    "Predictor",
    "input_channels",
]

N_JOINTS = 7
#: Channel-name groups of seed 001 Eq. 1 (the names the peg Dataset uses).
INPUT_GROUPS: dict[str, tuple[str, ...]] = {
    "tau_ext": tuple(f"tau_ext{i + 1}" for i in range(N_JOINTS)),
    "tau_in": tuple(f"tau_in{i + 1}" for i in range(N_JOINTS)),
    "tcp_ft": ("Fx", "Fy", "Fz", "Mx", "My", "Mz"),
}
#: Named input sets of the ablation (seed 001 §4.3 compares these three).
INPUT_SETS: dict[str, tuple[str, ...]] = {
    "all": ("tau_ext", "tau_in", "tcp_ft"),
    "tcp_ft": ("tcp_ft",),
    "joint_torques": ("tau_ext", "tau_in"),
}

PREDICTOR_FILE = "predictor.json"
MODEL_DIR = "model"
KINDS = ("classifier", "regressor")


def input_channels(inputs: str | Sequence[str]) -> tuple[str, ...]:
    """Channel names of an input selection.

    Parameters
    ----------
    inputs : str or sequence of str
        A set name of :data:`INPUT_SETS` (``"all"``, ``"tcp_ft"``, ``"joint_torques"``),
        group names of :data:`INPUT_GROUPS` joined by ``+`` (``"tau_ext+tcp_ft"``) or given
        as a list, or single channel names (``"Fz"``).

    Returns
    -------
    tuple of str
        In Eq. 1 order within each group, groups in the order given.
    """
    items = inputs.split("+") if isinstance(inputs, str) else list(inputs)
    out: list[str] = []
    every = {c for g in INPUT_GROUPS.values() for c in g}
    for item in (i.strip() for i in items):
        if item in INPUT_SETS:
            names = [c for g in INPUT_SETS[item] for c in INPUT_GROUPS[g]]
        elif item in INPUT_GROUPS:
            names = list(INPUT_GROUPS[item])
        elif item in every:
            names = [item]
        else:
            raise ConfigError(
                f"unknown input {item!r}; use a set ({', '.join(INPUT_SETS)}), groups "
                f"({', '.join(INPUT_GROUPS)}) joined by '+', or channel names"
            )
        out += [c for c in names if c not in out]
    if not out:
        raise ConfigError("the input selection is empty")
    return tuple(out)


def channel_index(
    available: Sequence[str], wanted: Sequence[str], where: str = "data"
) -> np.ndarray:
    """Indices of ``wanted`` channels in ``available``; DataError naming what is missing."""
    available = list(available)
    missing = [c for c in wanted if c not in available]
    if missing:
        raise DataError(f"{where} has no channel(s) {missing}; it has {available}")
    return np.array([available.index(c) for c in wanted], dtype=np.int64)


@dataclass
class Prediction:
    """What a predictor says about one window.

    Attributes
    ----------
    kind : {"classifier", "regressor"}
    label : str or None
        Predicted class name (classifier); None when the model's output is not finite.
    proba : ndarray or None
        Class probabilities in ``class_names`` order (classifier).
    error_mm : ndarray of shape (d,) or None
        Predicted error vector (regressor), in ``target_units``.
    """

    kind: str
    label: str | None = None
    proba: np.ndarray | None = None
    error_mm: np.ndarray | None = None


class Predictor:
    """A fitted model plus its input selection and window.

    Parameters
    ----------
    model : fitted estimator
        Takes ``(n, len(channels), window)`` float32 windows.
    channels : sequence of str
        Input channels, in the order the model was trained on.
    window : int
        Samples per window.
    kind : {"classifier", "regressor"}
    class_names : sequence of str, optional
        Names of the model's classes (``classes_`` are ids into it).
    target_names, target_units : sequence of str, optional
        Regressor outputs.
    info : dict, optional
        Provenance (dataset, spec, scores), saved in ``predictor.json``.
    """

    def __init__(
        self,
        model: Any,
        *,
        channels: Sequence[str],
        window: int,
        kind: str,
        class_names: Sequence[str] = (),
        target_names: Sequence[str] = (),
        target_units: Sequence[str] = (),
        info: dict[str, Any] | None = None,
    ):
        if kind not in KINDS:
            raise ConfigError(f"Predictor kind must be one of {KINDS}, got {kind!r}")
        if not isinstance(window, (int, np.integer)) or window < 1:
            raise ConfigError(f"Predictor window must be an int >= 1, got {window!r}")
        self.model = model
        self.channels = tuple(channels)
        self.window = int(window)
        self.kind = kind
        self.class_names = tuple(class_names)
        self.target_names = tuple(target_names)
        self.target_units = tuple(target_units)
        self.info = dict(info or {})
        self._index_cache: tuple[tuple[str, ...], np.ndarray] | None = None

    # ---- prediction ---------------------------------------------------------------------
    def predict_window(self, window: np.ndarray) -> Prediction:
        """Predict from one window ``(len(channels), window)`` already selected."""
        x = np.asarray(window, dtype=np.float32)[None]
        if self.kind == "regressor":
            err = np.asarray(self.model.predict(x), dtype=float).reshape(-1)
            return Prediction("regressor", error_mm=err)
        proba = np.asarray(self.model.predict_proba(x), dtype=float)[0]
        if not np.all(np.isfinite(proba)):
            # no class: argmax would read all-NaN as class 0 and send the robot that way;
            # label None makes the strategies pass a NaN move, which the safety layer stops
            full = np.full(max(len(self.class_names), len(proba)), np.nan)
            return Prediction("classifier", label=None, proba=full)
        cls = np.asarray(self.model.classes_)[int(np.argmax(proba))]
        label = self.class_names[int(cls)] if self.class_names else str(cls)
        full = np.zeros(max(len(self.class_names), len(proba)))
        for p, c in zip(proba, np.asarray(self.model.classes_), strict=True):
            full[int(c) if self.class_names else list(self.model.classes_).index(c)] = p
        return Prediction("classifier", label=label, proba=full)

    def __call__(self, history: np.ndarray, channel_names: Sequence[str]) -> Prediction:
        """Predict from a robot's sensor history ``(len(channel_names), n >= window)``."""
        names = tuple(channel_names)
        if self._index_cache is None or self._index_cache[0] != names:
            self._index_cache = (names, channel_index(names, self.channels, "the robot's history"))
        h = np.asarray(history)
        if h.ndim != 2 or h.shape[1] < self.window:
            raise DataError(f"history must have shape (channels, >= {self.window}); got {h.shape}")
        return self.predict_window(h[self._index_cache[1], -self.window :])

    # ---- files --------------------------------------------------------------------------
    def save(self, directory: str | Path, *, model_dir: str = MODEL_DIR) -> Path:
        """Write ``predictor.json`` and the model (in ``model_dir``, default ``model/``).

        ``model_dir="."`` keeps the model files beside ``predictor.json`` (what
        ``assemblykit train`` writes, so its directory also drives ``assemble``).
        """
        from assemblykit.models import save_model
        from assemblykit.models._dnn import DNNRegressor, save_regressor

        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        if isinstance(self.model, DNNRegressor):
            save_regressor(self.model, directory / model_dir)
        else:
            save_model(self.model, directory / model_dir)
        doc = {
            "format": "assemblykit-predictor",
            "version": 1,
            "kind": self.kind,
            "channels": list(self.channels),
            "window": self.window,
            "class_names": list(self.class_names),
            "target_names": list(self.target_names),
            "target_units": list(self.target_units),
            "model_dir": model_dir,
            "info": self.info,
        }
        write_json(directory / PREDICTOR_FILE, json_safe(doc))
        return directory

    @classmethod
    def load(cls, directory: str | Path) -> Predictor:
        """Read a predictor directory written by :meth:`save` (no code runs from files)."""
        from assemblykit.models import load_model
        from assemblykit.models._dnn import REGRESSOR_KIND, load_regressor

        directory = Path(directory)
        path = directory / PREDICTOR_FILE
        if not path.is_file():
            raise FormatError(
                f"{path}: missing; --model must be a run directory holding {PREDICTOR_FILE} "
                "and model/ (written by `assemblykit tune` or assemblykit.tasks.peg.train_predictor)"
            )
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise FormatError(f"{path}: not valid JSON ({exc})") from None
        if not isinstance(doc, dict) or doc.get("format") != "assemblykit-predictor":
            raise FormatError(f"{path}: field 'format' must be 'assemblykit-predictor'")
        if doc.get("kind") not in KINDS:
            raise FormatError(
                f"{path}: field 'kind' must be one of {KINDS}, got {doc.get('kind')!r}"
            )
        w = doc.get("window")
        if isinstance(w, bool) or not isinstance(w, int) or w < 1:
            raise FormatError(f"{path}: field 'window' must be an int >= 1, got {w!r}")
        for key, required in (("channels", True), ("class_names", False),
                              ("target_names", False), ("target_units", False)):  # fmt: skip
            v = doc.get(key, None if required else [])
            if (
                not isinstance(v, list)
                or not all(isinstance(c, str) for c in v)
                or (required and not v)
            ):
                raise FormatError(f"{path}: field {key!r} must be a list of strings, got {v!r}")
        if not isinstance(doc.get("info", {}), dict):
            raise FormatError(f"{path}: field 'info' must be an object, got {doc.get('info')!r}")
        mname = doc.get("model_dir", MODEL_DIR)
        if (
            not isinstance(mname, str)
            or not mname
            or Path(mname).is_absolute()
            or ".." in Path(mname).parts
        ):
            raise FormatError(
                f"{path}: field 'model_dir' must be a relative folder name, got {mname!r}"
            )
        mdir = directory / mname
        if not mdir.is_dir():
            raise FormatError(f"{path}: field 'model_dir' names {mdir}, which is not a folder")
        try:
            mkind = json.loads((mdir / "model.json").read_text(encoding="utf-8")).get("kind")
        except (OSError, json.JSONDecodeError, UnicodeDecodeError):
            mkind = None
        model = load_regressor(mdir) if mkind == REGRESSOR_KIND else load_model(mdir)
        return cls(
            model,
            channels=doc["channels"],
            window=doc["window"],
            kind=doc["kind"],
            class_names=doc.get("class_names", ()),
            target_names=doc.get("target_names", ()),
            target_units=doc.get("target_units", ()),
            info=doc.get("info", {}),
        )
