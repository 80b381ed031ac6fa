"""The Dataset container that every reader, recorder and estimator shares.

Shapes (aeon's convention):

- ``X``        (n, channels, length) float32 — time series; equal length (readers pad or
  truncate explicitly and keep the original lengths in ``lengths``).
- ``y``        (n,) int64 class ids in ``[0, len(class_names))``, or ``None``.
- ``targets``  (n, d) float32 regression targets, units in ``target_units``, or ``None``.
- ``images``   (n, C, H, W) uint8 or float32 (finite unless ``nan_policy='allow'``), or
  ``None``; ``meta["image_layout"]``, when set, names each of the C channels.
- ``groups``   (n,) int64 or str: samples sharing a group (grid position, demonstration id)
  never straddle a train/test split.
- ``split``    (n,) str, ``"train"``/``"test"``: an official split (archives), or ``None``.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from assemblykit.errors import DataError

NAN_POLICIES = ("raise", "allow")
_SPLIT_VALUES = ("train", "test")


@dataclass
class Dataset:
    """Samples of one task, validated on construction.

    Parameters
    ----------
    X : ndarray of shape (n, channels, length)
        Time series; cast to float32.
    y : ndarray of shape (n,), optional
        Class ids (int64) indexing ``class_names``.
    class_names : sequence of str
        Names of the classes; required when ``y`` is given.
    targets : ndarray of shape (n, d), optional
        Regression targets; cast to float32.
    target_names, target_units : sequence of str
        One name and one unit (``"mm"``, ``"rad"``, ``"N"``, ...) per target column.
    images : ndarray of shape (n, C, H, W), optional
        uint8 is kept; any other real dtype is cast to float32 (finite unless
        ``nan_policy='allow'``). ``meta["image_layout"]``, when set, must name the C channels.
    groups : ndarray of shape (n,), optional
    split : ndarray of shape (n,) of {"train", "test"}, optional
    lengths : ndarray of shape (n,), optional
        Original series lengths before padding/truncation (int64).
    channel_names, channel_units : sequence of str
        One per channel (default ``ch0``.. and ``""``).
    sample_rate : float, optional
        Samples per second of the series, if they are sampled in time.
    meta : dict
        Task, provenance, anything JSON-serialisable.
    nan_policy : {"raise", "allow"}
        Whether NaN/inf in ``X``, ``targets`` or float ``images`` is an error (default) or allowed
        (e.g. missing values that a later step imputes).
    """

    X: np.ndarray
    y: np.ndarray | None = None
    class_names: Sequence[str] = ()
    targets: np.ndarray | None = None
    target_names: Sequence[str] = ()
    target_units: Sequence[str] = ()
    images: np.ndarray | None = None
    groups: np.ndarray | None = None
    split: np.ndarray | None = None
    lengths: np.ndarray | None = None
    channel_names: Sequence[str] = ()
    channel_units: Sequence[str] = ()
    sample_rate: float | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    nan_policy: str = "raise"

    def __post_init__(self) -> None:
        if self.nan_policy not in NAN_POLICIES:
            raise DataError(f"nan_policy must be one of {NAN_POLICIES}, got {self.nan_policy!r}")
        X = np.asarray(self.X)
        if X.ndim == 2:
            X = X[:, None, :]
        if X.ndim != 3:
            raise DataError(f"X must have shape (n, channels, length), got shape {X.shape}")
        if not np.issubdtype(X.dtype, np.number) or np.issubdtype(X.dtype, np.complexfloating):
            raise DataError(f"X must be real numbers, got dtype {X.dtype}")
        self.X = np.ascontiguousarray(X, dtype=np.float32)
        n, c, _ = self.X.shape
        if self.nan_policy == "raise" and not np.isfinite(self.X).all():
            bad = np.argwhere(~np.isfinite(self.X))[0]
            raise DataError(
                f"X has NaN or inf (first at sample {bad[0]}, channel {bad[1]}, step {bad[2]}); "
                "clean the data or pass nan_policy='allow'"
            )
        self.y = self._check_labels(self.y, n)
        self.class_names = tuple(str(s) for s in self.class_names)
        if self.y is not None:
            if not self.class_names:
                self.class_names = tuple(str(i) for i in range(int(self.y.max(initial=-1)) + 1))
            if len(self.y) and (self.y.min() < 0 or self.y.max() >= len(self.class_names)):
                raise DataError(
                    f"y must hold class ids in [0, {len(self.class_names)}) for class_names "
                    f"{list(self.class_names)}, got range [{self.y.min()}, {self.y.max()}]"
                )
        if self.targets is not None:
            t = np.asarray(self.targets, dtype=np.float32)
            if t.ndim == 1:
                t = t[:, None]
            if t.ndim != 2 or t.shape[0] != n:
                raise DataError(f"targets must have shape ({n}, d), got {np.shape(self.targets)}")
            if self.nan_policy == "raise" and not np.isfinite(t).all():
                raise DataError("targets have NaN or inf")
            self.targets = np.ascontiguousarray(t)
            d = t.shape[1]
            self.target_names = tuple(self.target_names) or tuple(f"target{i}" for i in range(d))
            self.target_units = tuple(self.target_units) or ("",) * d
            if len(self.target_names) != d or len(self.target_units) != d:
                raise DataError(
                    f"targets have {d} columns but {len(self.target_names)} target_names and "
                    f"{len(self.target_units)} target_units"
                )
        if self.images is not None:
            self.images = self._check_images(self.images, n, self.nan_policy)
        if not isinstance(self.meta, Mapping):
            raise DataError(f"meta must be a dict, got {type(self.meta).__name__}")
        self.meta = dict(self.meta)
        if self.images is not None and "image_layout" in self.meta:
            self._check_layout(self.meta["image_layout"], self.images.shape[1])
        if self.groups is not None:
            g = np.asarray(self.groups)
            if g.shape != (n,):
                raise DataError(f"groups must have shape ({n},), got {g.shape}")
            self.groups = (
                g.astype(np.int64) if np.issubdtype(g.dtype, np.integer) else g.astype(str)
            )
        if self.split is not None:
            s = np.asarray(self.split).astype(str)
            if s.shape != (n,) or not np.isin(s, _SPLIT_VALUES).all():
                raise DataError(f"split must have shape ({n},) with values 'train'/'test'")
            self.split = s
        if self.lengths is not None:
            ln = np.asarray(self.lengths, dtype=np.int64)
            if ln.shape != (n,) or (ln < 1).any():
                raise DataError(f"lengths must be positive with shape ({n},)")
            self.lengths = ln
        self.channel_names = tuple(self.channel_names) or tuple(f"ch{i}" for i in range(c))
        self.channel_units = tuple(self.channel_units) or ("",) * c
        if len(self.channel_names) != c or len(self.channel_units) != c:
            raise DataError(
                f"X has {c} channels but {len(self.channel_names)} channel_names and "
                f"{len(self.channel_units)} channel_units"
            )
        if self.sample_rate is not None:
            self.sample_rate = float(self.sample_rate)
            if not self.sample_rate > 0:
                raise DataError(f"sample_rate must be positive, got {self.sample_rate}")

    @staticmethod
    def _check_images(images: Any, n: int, nan_policy: str) -> np.ndarray:
        """``images`` as uint8 (kept) or float32 (any other real dtype), shape (n, C, H, W)."""
        im = np.asarray(images)
        if im.ndim != 4 or im.shape[0] != n:
            raise DataError(f"images must have shape ({n}, C, H, W), got {im.shape}")
        if min(im.shape[1:]) < 1:
            raise DataError(f"images must have C, H, W >= 1, got shape {im.shape}")
        if im.dtype == np.uint8:
            return np.ascontiguousarray(im)
        if im.dtype.kind not in "iuf":
            raise DataError(
                f"images must be uint8 or real numbers (stored as float32), got dtype {im.dtype}"
            )
        if nan_policy == "raise":
            if im.dtype.kind == "f" and not np.isfinite(im).all():
                bad = np.argwhere(~np.isfinite(im))[0]
                raise DataError(
                    f"images have NaN or inf (first at sample {bad[0]}, channel {bad[1]}); "
                    "clean the data or pass nan_policy='allow'"
                )
            with np.errstate(over="ignore"):
                out = im.astype(np.float32)
            if not np.isfinite(out).all():
                big = float(np.abs(im.astype(np.float64)).max())
                raise DataError(
                    f"images hold values beyond float32's range (|value| up to {big:.3g}); "
                    "images are uint8 or float32"
                )
            return np.ascontiguousarray(out)
        with np.errstate(over="ignore", invalid="ignore"):
            return np.ascontiguousarray(im, dtype=np.float32)

    @staticmethod
    def _check_layout(layout: Any, channels: int) -> None:
        """``meta["image_layout"]`` names every channel of ``images``, one str each."""
        if not isinstance(layout, (list, tuple)) or not all(isinstance(s, str) for s in layout):
            raise DataError(
                f"meta['image_layout'] must be a list of channel names (str), got {layout!r:.80}"
            )
        if len(layout) != channels:
            raise DataError(
                f"meta['image_layout'] names {len(layout)} channels but images have {channels}"
            )

    @staticmethod
    def _check_labels(y: Any, n: int) -> np.ndarray | None:
        if y is None:
            return None
        y = np.asarray(y)
        if y.shape != (n,):
            raise DataError(f"y must have shape ({n},), got {y.shape}")
        if y.dtype.kind == "f":
            if not np.isfinite(y).all() or (y != np.round(y)).any():
                raise DataError("y must hold integer class ids; map class names with class_names")
        elif y.dtype.kind not in "iu":
            raise DataError(f"y must hold integer class ids, got dtype {y.dtype}")
        return y.astype(np.int64)

    # ---- views -------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.X.shape[0]

    @property
    def n_channels(self) -> int:
        return self.X.shape[1]

    @property
    def length(self) -> int:
        return self.X.shape[2]

    @property
    def n_classes(self) -> int:
        return len(self.class_names)

    def subset(self, index: Any) -> Dataset:
        """A new Dataset with the samples ``index`` selects (int array or boolean mask)."""
        idx = np.asarray(index)
        if idx.dtype == bool:
            if idx.shape != (len(self),):
                raise DataError(f"boolean index must have shape ({len(self)},), got {idx.shape}")
            idx = np.flatnonzero(idx)
        kwargs = {}
        for f in fields(self):
            v = getattr(self, f.name)
            kwargs[f.name] = v[idx] if f.name in _PER_SAMPLE and v is not None else copy.deepcopy(v)
        return Dataset(**kwargs)

    def train_test(self) -> tuple[Dataset, Dataset]:
        """The official train and test parts (``split`` must be set)."""
        if self.split is None:
            raise DataError("this dataset has no official split; use assemblykit.data.splits")
        return self.subset(self.split == "train"), self.subset(self.split == "test")

    @classmethod
    def concat(cls, parts: Sequence[Dataset]) -> Dataset:
        """Stack datasets with the same channels, classes and target columns."""
        if not parts:
            raise DataError("concat needs at least one dataset")
        first = parts[0]
        for p in parts[1:]:
            for name in ("class_names", "channel_names", "target_names", "target_units"):
                if tuple(getattr(p, name)) != tuple(getattr(first, name)):
                    raise DataError(f"cannot concat datasets with different {name}")
        kwargs = {f.name: getattr(first, f.name) for f in fields(cls)}
        for name in _PER_SAMPLE:
            values = [getattr(p, name) for p in parts]
            if all(v is None for v in values):
                kwargs[name] = None
            elif any(v is None for v in values):
                raise DataError(f"cannot concat: {name} is set in some parts and not others")
            else:
                kwargs[name] = np.concatenate(values)
        return cls(**kwargs)

    # ---- persistence -------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write to HDF5 atomically (see :mod:`assemblykit.data._store`)."""
        from assemblykit.data._store import save_dataset

        return save_dataset(self, path)

    @classmethod
    def load(cls, path: str | Path) -> Dataset:
        """Read a Dataset written by :meth:`save` or :class:`DatasetWriter`."""
        from assemblykit.data._store import load_dataset

        return load_dataset(path)

    def describe(self) -> dict[str, Any]:
        """A short JSON-able summary (for listings and reports)."""
        out: dict[str, Any] = {
            "n": len(self),
            "channels": self.n_channels,
            "length": self.length,
        }
        if self.y is not None:
            out["classes"] = self.n_classes
            out["class_counts"] = np.bincount(self.y, minlength=self.n_classes).tolist()
        if self.targets is not None:
            out["targets"] = [
                f"{n} [{u}]" for n, u in zip(self.target_names, self.target_units, strict=True)
            ]
        if self.split is not None:
            out["train"] = int((self.split == "train").sum())
            out["test"] = int((self.split == "test").sum())
        return out


# Fields indexed by sample, in the order the HDF5 store writes them.
_PER_SAMPLE = ("X", "y", "targets", "images", "groups", "split", "lengths")
