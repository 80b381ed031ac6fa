"""HDF5 storage of :class:`Dataset` (h5py): chunked, compressed, atomic, appendable.

Layout of a file::

    /            attrs: format="assemblykit.dataset", version, header (JSON: names, units,
                        sample_rate, meta, which per-sample fields are present)
    /X           float32 (n, c, L)      gzip, chunked by samples
    /y /targets /images /groups /split /lengths   as present
    /_keys       str (k,)               keys of appended batches (resumable recorders)

Loading never executes code from the file: only arrays and a JSON header are read.
A whole-file write goes to a temporary name in the same folder and is renamed into place,
so a crash never leaves a partial file under the final name. :class:`DatasetWriter`
appends batches to ``<path>.partial`` and renames it on :meth:`DatasetWriter.close`; a
writer opened on a path whose ``.partial`` exists resumes it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from assemblykit.data._dataset import _PER_SAMPLE, Dataset
from assemblykit.errors import DataError, FormatError

FORMAT = "assemblykit.dataset"
VERSION = 1
_HEADER_FIELDS = (
    "class_names",
    "target_names",
    "target_units",
    "channel_names",
    "channel_units",
    "sample_rate",
    "meta",
    "nan_policy",
)
_STR = None  # set lazily to h5py's utf-8 string dtype


def _h5py():
    import h5py

    global _STR
    if _STR is None:
        _STR = h5py.string_dtype("utf-8")
    return h5py


def _header(ds: Dataset) -> dict[str, Any]:
    h = {name: getattr(ds, name) for name in _HEADER_FIELDS}
    for k in ("class_names", "target_names", "target_units", "channel_names", "channel_units"):
        h[k] = list(h[k])
    h["fields"] = [f for f in _PER_SAMPLE if getattr(ds, f) is not None]
    h["dtypes"] = {f: str(getattr(ds, f).dtype) for f in h["fields"]}
    h["shapes"] = {f: list(getattr(ds, f).shape[1:]) for f in h["fields"]}
    try:
        json.dumps(h)
    except TypeError as exc:
        raise DataError(f"Dataset.meta must be JSON-serialisable: {exc}") from None
    return h


def _create_field(f, name: str, value: np.ndarray, extendable: bool) -> None:
    _h5py()
    if value.dtype.kind in "US":
        data = value.astype(object)
        dtype = _STR
    else:
        data, dtype = value, value.dtype
    per_sample = int(np.prod(value.shape[1:], dtype=np.int64)) * max(value.dtype.itemsize, 1)
    rows = int(max(1, min(len(value) or 1, (1 << 20) // max(per_sample, 1))))
    kwargs: dict[str, Any] = {"dtype": dtype, "chunks": (rows, *value.shape[1:])}
    if dtype is not _STR:
        kwargs.update(compression="gzip", compression_opts=4, shuffle=True)
    if extendable:
        kwargs["maxshape"] = (None, *value.shape[1:])
    f.create_dataset(name, data=data, **kwargs)


def save_dataset(ds: Dataset, path: str | Path) -> Path:
    """Write ``ds`` to ``path`` (HDF5) atomically; returns the path."""
    h5py = _h5py()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT
            f.attrs["version"] = VERSION
            f.attrs["header"] = json.dumps(_header(ds))
            for name in _PER_SAMPLE:
                value = getattr(ds, name)
                if value is not None:
                    _create_field(f, name, value, extendable=False)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _open_checked(path: Path, mode: str = "r"):
    h5py = _h5py()
    if not path.exists():
        raise FormatError(f"{path}: no such dataset file")
    try:
        f = h5py.File(path, mode)
    except OSError as exc:
        raise FormatError(f"{path}: not a readable HDF5 file ({exc})") from None
    if f.attrs.get("format") != FORMAT:
        f.close()
        raise FormatError(f"{path}: not an assemblykit dataset (attribute 'format' is missing)")
    version = int(f.attrs.get("version", -1))
    if version > VERSION:
        f.close()
        raise FormatError(
            f"{path}: written by a newer assemblykit (format version {version}, "
            f"this one reads up to {VERSION}); upgrade assemblykit"
        )
    return f


def _read_header(f, path: Path) -> dict[str, Any]:
    try:
        header = json.loads(f.attrs["header"])
        for k in ("fields", *_HEADER_FIELDS):
            header[k]
    except (KeyError, ValueError, TypeError) as exc:
        raise FormatError(f"{path}: corrupt header ({exc})") from None
    return header


def load_dataset(path: str | Path) -> Dataset:
    """Read a Dataset from an HDF5 file written by :func:`save_dataset`/:class:`DatasetWriter`."""
    path = Path(path)
    f = _open_checked(path)
    with f:
        header = _read_header(f, path)
        kwargs: dict[str, Any] = {k: header[k] for k in _HEADER_FIELDS}
        for name in header["fields"]:
            try:  # a corrupted group index fails already in the membership test
                if name not in f:
                    raise FormatError(f"{path}: field {name!r} is listed in the header but missing")
                value = f[name][()]
            except (OSError, RuntimeError, KeyError) as exc:
                raise FormatError(
                    f"{path}: field {name!r} cannot be read ({exc}); truncated?"
                ) from None
            if value.dtype == object:
                value = np.array(
                    [v.decode() if isinstance(v, bytes) else v for v in value], dtype=str
                )
            kwargs[name] = value
        if "X" not in kwargs:
            raise FormatError(f"{path}: no X field")
    try:
        return Dataset(**kwargs)
    except DataError as exc:
        raise FormatError(f"{path}: {exc}") from None


class DatasetWriter:
    """Append batches of samples to an HDF5 dataset as a recorder produces them.

    Batches go to ``<path>.partial`` and are flushed after each :meth:`append`; the file is
    renamed to ``path`` on :meth:`close`. Opening a writer on a path whose ``.partial``
    exists resumes it: :attr:`done_keys` says which batches (episodes) are already there,
    so a recorder skips them.

    Parameters
    ----------
    path : path-like
        Final file name.
    template : Dataset
        Gives the header (names, units, meta) and which per-sample fields every batch has;
        its samples are not written.
    """

    def __init__(self, path: str | Path, template: Dataset):
        h5py = _h5py()
        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + ".partial")
        self._header = _header(template)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.partial.exists():
            self._f = _open_checked(self.partial, "a")
            old = _read_header(self._f, self.partial)
            for k in ("fields", "class_names", "channel_names", "target_names", "shapes"):
                if old.get(k) != self._header.get(k):
                    self._f.close()
                    raise FormatError(
                        f"{self.partial}: cannot resume, its {k} {old.get(k)} differs from "
                        f"{self._header.get(k)}; delete it to start again"
                    )
            keys = self._f["_keys"][()] if "_keys" in self._f else []
            self.done_keys = {k.decode() if isinstance(k, bytes) else str(k) for k in keys}
        else:
            self._f = h5py.File(self.partial, "w")
            self._f.attrs["format"] = FORMAT
            self._f.attrs["version"] = VERSION
            self._f.attrs["header"] = json.dumps(self._header)
            self.done_keys = set()

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        # On error or interrupt keep the partial file so the run can resume.
        self.close(finalize=exc_type is None)

    def __len__(self) -> int:
        return int(self._f["X"].shape[0]) if "X" in self._f else 0

    def append(self, batch: Dataset, key: str | None = None) -> None:
        """Append the samples of ``batch`` (same fields as the template) under ``key``."""
        if key is not None and key in self.done_keys:
            return
        for name in self._header["fields"]:
            if getattr(batch, name) is None:
                raise DataError(f"batch lacks field {name!r} that the writer's template has")
        for name in self._header["fields"]:
            value = getattr(batch, name)
            if list(value.shape[1:]) != self._header["shapes"][name]:
                raise DataError(
                    f"batch field {name!r} has per-sample shape {list(value.shape[1:])}, "
                    f"expected {self._header['shapes'][name]}"
                )
        for name in self._header["fields"]:
            value = getattr(batch, name)
            if name not in self._f:
                _create_field(self._f, name, value, extendable=True)
            else:
                d = self._f[name]
                n0 = d.shape[0]
                d.resize(n0 + len(value), axis=0)
                d[n0:] = value.astype(object) if value.dtype.kind in "US" else value
        if key is not None:
            k = np.array([key], dtype=object)
            if "_keys" not in self._f:
                self._f.create_dataset("_keys", data=k, dtype=_STR, maxshape=(None,), chunks=(256,))
            else:
                d = self._f["_keys"]
                d.resize(d.shape[0] + 1, axis=0)
                d[-1] = key
            self.done_keys.add(key)
        self._f.flush()

    def close(self, finalize: bool = True) -> Path | None:
        """Close; with ``finalize`` rename the partial file to the final name."""
        if self._f is None:
            return self.path if finalize else None
        empty = "X" not in self._f
        self._f.close()
        self._f = None
        if finalize:
            if empty:
                self.partial.unlink()
                raise DataError(f"{self.path}: nothing was appended; no file written")
            os.replace(self.partial, self.path)
            return self.path
        return None
