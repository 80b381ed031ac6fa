"""HDF5 storage of :class:`Dataset` (h5py): chunked, compressed, atomic, appendable.

Layout of a file::

    /            attrs: format="assemblykit.dataset", version, header (JSON: names, units,
                        sample_rate, meta, which per-sample fields are present)
    /X           float32 (n, c, L)      gzip, chunked by samples
    /y /targets /images /groups /split /lengths   as present
    /_keys       str (k,)               keys of appended batches (resumable recorders)

Loading never executes code from the file: only arrays and a JSON header are read.
A whole-file write goes to a temporary name in the same folder and is renamed into place,
so a crash never leaves a partial file under the final name.

:class:`DatasetWriter` appends batches crash-safely. HDF5 itself is not: a process killed
(SIGKILL, power loss) while it extends a dataset can leave a file whose metadata no reader
can open. So an unfinished recording is a folder ``<path>.partial/`` of small files, each
written whole to a temporary name, fsync'ed and renamed into place::

    <path>.partial/header.json     the header (names, units, meta, fields, shapes)
    <path>.partial/000000.h5       one appended batch: its per-sample fields and /_keys
    <path>.partial/000001.h5       ...

A rename is atomic, so a kill at any instant leaves only whole segments plus, at most, one
``.*.tmp-*`` file: that torn tail is detected by its name and deleted when the writer is
opened again, and the batch it held is recomputed. :meth:`DatasetWriter.close` streams the
segments in order into one HDF5 file (again through a temporary name and a rename), then
renames the folder away and deletes it (a kill at any step leaves either the whole
folder, which a rerun joins again, or the final file). :func:`load_dataset` reads a ``.partial`` folder as well as a file. A
``.partial`` *file* of the older one-file layout is resumed too (it becomes segment 0).
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
import shutil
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
#: HDF5 file-format versions written: 1.10's object headers, B-trees and superblock carry
#: checksums, so damaged metadata is refused by the library instead of being followed (the
#: 1.8 defaults have none, and a flipped byte in an attribute can crash the reader).
_LIBVER = ("v110", "latest")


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


def _create_field(
    f, name: str, value: np.ndarray, extendable: bool, n_rows: int | None = None
) -> None:
    _h5py()
    if value.dtype.kind in "US":
        data = value.astype(object)
        dtype = _STR
    else:
        data, dtype = value, value.dtype
    per_sample = int(np.prod(value.shape[1:], dtype=np.int64)) * max(value.dtype.itemsize, 1)
    n = len(value) if n_rows is None else n_rows
    rows = int(max(1, min(n or 1, (1 << 20) // max(per_sample, 1))))
    kwargs: dict[str, Any] = {"dtype": dtype, "chunks": (rows, *value.shape[1:])}
    if dtype is not _STR:
        kwargs.update(compression="gzip", compression_opts=4, shuffle=True)
    if extendable:
        kwargs["maxshape"] = (None, *value.shape[1:])
    f.create_dataset(name, data=data, **kwargs)


def _write_attrs(f, header: dict[str, Any]) -> None:
    """The root attributes. Text goes in as fixed-length UTF-8 bytes: stored in the
    (checksummed) object header, not in HDF5's global heap, which has no checksum and
    whose damaged entries the library can follow into a crash or an endless read."""
    f.attrs["format"] = np.bytes_(FORMAT.encode())
    f.attrs["version"] = VERSION
    f.attrs["header"] = np.bytes_(json.dumps(header).encode())


def _text(value: Any) -> Any:
    """An attribute read back as str (fixed-length bytes or h5py's variable-length str)."""
    return value.decode("utf-8") if isinstance(value, bytes) else value


def save_dataset(ds: Dataset, path: str | Path) -> Path:
    """Write ``ds`` to ``path`` (HDF5) atomically; returns the path."""
    h5py = _h5py()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with h5py.File(tmp, "w", libver=_LIBVER) as f:
            _write_attrs(f, _header(ds))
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
    try:
        fmt = _text(f.attrs.get("format"))
        version = int(f.attrs.get("version", -1))
    except (OSError, RuntimeError, KeyError, ValueError, TypeError) as exc:
        f.close()
        raise FormatError(f"{path}: damaged HDF5 metadata ({exc})") from None
    if fmt != FORMAT:
        f.close()
        raise FormatError(f"{path}: not an assemblykit dataset (attribute 'format' is missing)")
    if version > VERSION:
        f.close()
        raise FormatError(
            f"{path}: written by a newer assemblykit (format version {version}, "
            f"this one reads up to {VERSION}); upgrade assemblykit"
        )
    return f


_NAME_LISTS = ("class_names", "target_names", "target_units", "channel_names", "channel_units")


def _header_problem(header: Any) -> str | None:
    """What is wrong with a parsed header (None: its fields have the types a reader needs)."""
    if not isinstance(header, dict):
        return f"it is a {type(header).__name__}, not an object"
    missing = [k for k in ("fields", *_HEADER_FIELDS) if k not in header]
    if missing:
        return f"missing {', '.join(missing)}"
    fields = header["fields"]
    if not isinstance(fields, list) or not all(f in _PER_SAMPLE for f in fields):
        return f"'fields' must list some of {list(_PER_SAMPLE)}, got {fields!r:.80}"
    if len(set(fields)) != len(fields):
        return f"'fields' lists a field twice: {fields}"
    for k in _NAME_LISTS:
        v = header[k]
        if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
            return f"{k!r} must be a list of str, got {v!r:.80}"
    rate = header["sample_rate"]
    if rate is not None and (isinstance(rate, bool) or not isinstance(rate, (int, float))):
        return f"'sample_rate' must be a number or null, got {rate!r:.40}"
    if not isinstance(header["meta"], dict):
        return f"'meta' must be an object, got {type(header['meta']).__name__}"
    shapes = header.get("shapes", {})
    if not isinstance(shapes, dict) or not all(
        isinstance(v, list) and all(isinstance(d, int) and d >= 0 for d in v)
        for v in shapes.values()
    ):
        return f"'shapes' must map fields to lists of sizes, got {shapes!r:.80}"
    return None


def _read_header(f, path: Path) -> dict[str, Any]:
    try:
        header = json.loads(f.attrs["header"])
    except (KeyError, ValueError, TypeError, OSError) as exc:
        raise FormatError(f"{path}: corrupt header ({exc})") from None
    problem = _header_problem(header)
    if problem:
        raise FormatError(f"{path}: corrupt header ({problem})")
    return header


def _decode(value: np.ndarray, where: str) -> np.ndarray:
    """A string field read from HDF5 (bytes objects) as a str array."""
    try:
        return np.array([v.decode() if isinstance(v, bytes) else v for v in value], dtype=str)
    except (UnicodeDecodeError, ValueError, TypeError) as exc:
        raise FormatError(f"{where}: holds text that is not UTF-8 ({exc})") from None


def _check_field(f, name: str, path: Path, shapes: dict[str, Any]) -> Any:
    """The HDF5 dataset of field ``name``, checked before any sample data are read: an
    array (not a group) of a plain dtype, its per-sample shape the header's, and every
    chunk of it stored (a forged or cut-short field would otherwise read as fill values,
    or ask for more memory than the file could ever hold)."""
    h5py = _h5py()
    if name not in f:
        raise FormatError(f"{path}: field {name!r} is listed in the header but missing")
    d = f[name]
    if not isinstance(d, h5py.Dataset):
        raise FormatError(f"{path}: field {name!r} is a {type(d).__name__}, not an array")
    if d.dtype.kind not in "biufSUO" or d.dtype.fields is not None or d.dtype.subdtype:
        raise FormatError(f"{path}: field {name!r} has unsupported dtype {d.dtype}")
    want = shapes.get(name)
    if d.ndim == 0:
        raise FormatError(f"{path}: field {name!r} is a scalar, not one row per sample")
    if want is not None and list(d.shape[1:]) != list(want):
        raise FormatError(
            f"{path}: field {name!r} has per-sample shape {list(d.shape[1:])}, "
            f"the header says {list(want)}"
        )
    size = int(np.prod(d.shape, dtype=np.int64))
    if size and d.chunks is not None:
        per_axis = [-(-n // c) for n, c in zip(d.shape, d.chunks, strict=True)]
        expected = int(np.prod(per_axis, dtype=np.int64))
        stored = d.id.get_num_chunks()
        if stored != expected:
            raise FormatError(
                f"{path}: field {name!r} of shape {d.shape} has {stored} of its {expected} "
                "data chunks; truncated or damaged"
            )
    elif size and d.dtype.kind != "O" and d.id.get_storage_size() < d.nbytes:
        raise FormatError(
            f"{path}: field {name!r} of shape {d.shape} stores {d.id.get_storage_size()} of "
            f"its {d.nbytes} bytes; truncated or damaged"
        )
    return d


def _read_field(f, name: str, path: Path, shapes: dict[str, Any]) -> np.ndarray:
    d = None
    try:  # a corrupted group index fails already in the membership test
        d = _check_field(f, name, path, shapes)
        value = d[()]
    except (OSError, RuntimeError, KeyError, ValueError, TypeError) as exc:
        if isinstance(exc, FormatError):
            raise
        raise FormatError(f"{path}: field {name!r} cannot be read ({exc}); truncated?") from None
    except MemoryError:
        size = f" of shape {d.shape} ({d.nbytes / 2**30:.1f} GiB)" if d is not None else ""
        raise FormatError(f"{path}: field {name!r}{size} does not fit in memory") from None
    if value.dtype == object or value.dtype.kind == "S":
        value = _decode(value, f"{path}: field {name!r}")
    return value


def _to_dataset(kwargs: dict[str, Any], where: Path) -> Dataset:
    try:
        return Dataset(**kwargs)
    except (DataError, TypeError, ValueError) as exc:
        raise FormatError(f"{where}: {exc}") from None


def load_dataset(path: str | Path) -> Dataset:
    """Read a Dataset from an HDF5 file written by :func:`save_dataset`/:class:`DatasetWriter`
    (or from the ``.partial`` folder of an unfinished :class:`DatasetWriter`)."""
    path = Path(path)
    if path.is_dir():
        return _load_partial_dir(path)
    f = _open_checked(path)
    with f:
        header = _read_header(f, path)
        kwargs: dict[str, Any] = {k: header[k] for k in _HEADER_FIELDS}
        if "X" not in header["fields"]:
            raise FormatError(f"{path}: no X field")
        shapes = header.get("shapes", {})
        for name in header["fields"]:
            kwargs[name] = _read_field(f, name, path, shapes)
    return _to_dataset(kwargs, path)


def dataset_digest(path: str | Path) -> str:
    """SHA-256 of a dataset file's **content**: its header and, per field in the header's
    order, the field's name, dtype, shape and values. How HDF5 encoded them does not count
    (library version, file-format bookkeeping, compression, chunking), so two files written
    from the same samples by other h5py / HDF5 builds have one digest while their bytes
    differ (the caec data of ``benchmarks/configs/simulate_caec1000_64.toml``: five byte
    streams from h5py 3.12-3.16, one content). The batch keys of a recorder
    (``/_keys``) are bookkeeping, not samples, and do not count either. Fields are read a
    block of rows at a time, so memory stays bounded on large image datasets.

    Raises
    ------
    FormatError
        ``path`` is not a readable assemblykit dataset file.
    """
    path = Path(path)
    f = _open_checked(path)
    with f:
        header = _read_header(f, path)
        shapes = header.get("shapes", {})
        h = hashlib.sha256(FORMAT.encode() + b"\0")
        h.update(json.dumps(header, sort_keys=True, allow_nan=True).encode())
        for name in header["fields"]:
            d = _check_field(f, name, path, shapes)
            text = d.dtype.kind in "OS"
            h.update(f"\0{name}\0{'text' if text else d.dtype.str}\0{list(d.shape)}\0".encode())
            per_row = max(1, int(np.prod(d.shape[1:], dtype=np.int64)) * max(d.dtype.itemsize, 1))
            step = max(1, (64 << 20) // per_row)
            try:
                for i in range(0, int(d.shape[0]), step):
                    block = d[i : i + step]
                    if text:
                        for v in _decode(np.asarray(block).reshape(-1), f"{path}: field {name!r}"):
                            b = str(v).encode()
                            h.update(len(b).to_bytes(8, "little") + b)
                    else:
                        h.update(np.ascontiguousarray(block).tobytes())
            except (OSError, RuntimeError, ValueError, TypeError) as exc:
                if isinstance(exc, FormatError):
                    raise
                raise FormatError(f"{path}: field {name!r} cannot be read ({exc}); truncated?") from None  # fmt: skip
    return h.hexdigest()


_HEADER_JSON = "header.json"


def recorded_state(path: str | Path) -> tuple[dict[str, Any], int]:
    """``(meta, n_samples)`` of a dataset file or the ``.partial`` folder of an unfinished
    recording, read from headers and shapes only (no sample data is loaded)."""
    path = Path(path)
    if path.is_dir():
        header = _read_dir_header(path)
        if header is None:
            return {}, 0
        n = 0
        for seg in _segments(path):
            try:
                with _h5py().File(seg, "r") as f:
                    n += _rows(f, seg)
            except (OSError, KeyError, RuntimeError) as exc:
                raise FormatError(f"{seg}: segment of an unfinished recording ({exc})") from None
        return dict(header.get("meta") or {}), n
    f = _open_checked(path)
    with f:
        header = _read_header(f, path)
        n = _rows(f, path)
    return dict(header.get("meta") or {}), n


def _rows(f, path: Path) -> int:
    """Samples in an open file or segment (0 without an X array)."""
    d = f.get("X") if "X" in f else None
    if d is None:
        return 0
    if not isinstance(d, _h5py().Dataset) or d.ndim == 0:
        raise FormatError(f"{path}: field 'X' is not an array of samples")
    return int(d.shape[0])


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _segments(folder: Path) -> list[Path]:
    """Whole segments of a ``.partial`` folder, in append order."""
    return sorted(p for p in folder.glob("[0-9]*.h5") if p.stem.isdigit())


def _read_dir_header(folder: Path) -> dict[str, Any] | None:
    path = folder / _HEADER_JSON
    if not path.exists():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        if doc.get("format") != FORMAT:
            raise ValueError("attribute 'format' is missing")
        header = doc["header"]
        problem = _header_problem(header)
        if problem:
            raise ValueError(problem)
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise FormatError(f"{path}: corrupt header of an unfinished recording ({exc})") from None
    if int(doc.get("version", -1)) > VERSION:
        raise FormatError(f"{path}: written by a newer assemblykit; upgrade assemblykit")
    return header


def _segment_keys(f) -> list[str]:
    keys = f["_keys"][()] if "_keys" in f else []
    return [k.decode() if isinstance(k, bytes) else str(k) for k in keys]


def _read_segment(
    path: Path, fields: list[str], shapes: dict[str, Any] | None = None
) -> tuple[dict[str, np.ndarray], list[str]]:
    """One segment's fields (checked against the header's per-sample ``shapes``; every
    field one row per sample) and its batch keys."""
    h5py = _h5py()
    again = "; delete it and rerun to record its batch again"
    try:
        with h5py.File(path, "r") as f:
            arrays = {name: _read_field(f, name, path, shapes or {}) for name in fields}
            keys = _segment_keys(f)
    except FormatError as exc:
        raise FormatError(f"{exc} (a segment of an unfinished recording{again})") from None
    except (OSError, KeyError, RuntimeError, UnicodeDecodeError) as exc:
        raise FormatError(
            f"{path}: segment of an unfinished recording cannot be read ({exc}){again}"
        ) from None
    rows = {name: len(v) for name, v in arrays.items()}
    if len(set(rows.values())) > 1:
        raise FormatError(f"{path}: fields of a segment differ in samples {rows}{again}")
    return arrays, keys


def _load_partial_dir(folder: Path) -> Dataset:
    header = _read_dir_header(folder)
    if header is None:
        raise FormatError(f"{folder}: not an unfinished assemblykit recording (no {_HEADER_JSON})")
    parts: dict[str, list[np.ndarray]] = {name: [] for name in header["fields"]}
    shapes = header.get("shapes", {})
    for seg in _segments(folder):
        arrays, _ = _read_segment(seg, header["fields"], shapes)
        for name, value in arrays.items():
            parts[name].append(value)
    kwargs: dict[str, Any] = {k: header[k] for k in _HEADER_FIELDS}
    for name, values in parts.items():
        if not values:  # nothing recorded yet: an empty dataset of the header's shapes
            shape = shapes.get(name, [])
            try:
                values = [np.zeros((0, *shape), dtype=header.get("dtypes", {}).get(name, "f4"))]
            except TypeError as exc:
                raise FormatError(f"{folder / _HEADER_JSON}: corrupt dtype of {name!r} ({exc})") from None  # fmt: skip
        try:
            kwargs[name] = np.concatenate(values)
        except ValueError as exc:  # segments of different per-sample shapes (no header shapes)
            raise FormatError(f"{folder}: segments of field {name!r} do not fit together ({exc})") from None  # fmt: skip
    return _to_dataset(kwargs, folder)


class DatasetWriter:
    """Append batches of samples to an HDF5 dataset as a recorder produces them; crash-safe.

    Each :meth:`append` writes one segment file into the folder ``<path>.partial/`` (to a
    temporary name, fsync'ed, then renamed: a kill at any instant leaves whole segments
    only; a torn temporary file is deleted on the next open). :meth:`close` joins the
    segments into ``path``. Opening a writer on a path whose ``.partial`` exists resumes
    it: :attr:`done_keys` says which batches (episodes) are already there, so a recorder
    skips them.

    Parameters
    ----------
    path : path-like
        Final file name.
    template : Dataset
        Gives the header (names, units, meta) and which per-sample fields every batch has;
        its samples are not written.
    resume_key : dict, optional
        What else the batches depend on (a recorder passes the simulator's version): kept
        beside the header of ``.partial``, and a resume under another value is refused
        (the finished file does not hold it, so its bytes do not depend on it).
    """

    def __init__(self, path: str | Path, template: Dataset, resume_key: dict[str, Any] | None = None):
        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + ".partial")
        self._header = _header(template)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.partial.is_file():
            self._adopt_file()
        self.partial.mkdir(exist_ok=True)
        for torn in self.partial.glob(".*.tmp-*"):
            torn.unlink()  # a batch whose write a kill interrupted: recomputed
        for stale in self.path.parent.glob(f".{glob.escape(self.path.name)}.tmp-*"):
            stale.unlink()  # a join (close) that a kill interrupted: joined again
        for stale in self.path.parent.glob(f"{glob.escape(self.partial.name)}.done-*"):
            shutil.rmtree(stale, ignore_errors=True)  # a delete a kill interrupted
        old = _read_dir_header(self.partial)
        if old is None:
            doc = {"format": FORMAT, "version": VERSION, "header": self._header}
            if resume_key is not None:
                doc["resume_key"] = resume_key
            tmp = self.partial / f".{_HEADER_JSON}.tmp-{os.getpid()}"
            tmp.write_text(json.dumps(doc), encoding="utf-8")
            _fsync(tmp)
            os.replace(tmp, self.partial / _HEADER_JSON)
        else:
            for k in ("fields", "class_names", "channel_names", "target_names", "shapes"):
                if old.get(k) != self._header.get(k):
                    raise FormatError(
                        f"{self.partial}: cannot resume, its {k} {old.get(k)} differs from "
                        f"{self._header.get(k)}; delete it to start again"
                    )
            was = json.loads((self.partial / _HEADER_JSON).read_text(encoding="utf-8")).get("resume_key")
            if resume_key is not None and was is not None and was != resume_key:
                raise FormatError(
                    f"{self.partial}: cannot resume, it was recorded under {was}, this run has "
                    f"{resume_key}; its episodes would not match the rest: delete it to start again"
                )
        self.done_keys: set[str] = set()
        self._n = 0
        self._next = 0
        h5py = _h5py()
        for seg in _segments(self.partial):
            try:
                with h5py.File(seg, "r") as f:
                    self._n += _rows(f, seg)
                    self.done_keys.update(_segment_keys(f))
            except (OSError, KeyError, RuntimeError) as exc:
                raise FormatError(
                    f"{seg}: segment of an unfinished recording cannot be read ({exc}); "
                    "delete it and rerun to record its batch again"
                ) from None
            self._next = max(self._next, int(seg.stem) + 1)
        self._open = True

    def _adopt_file(self) -> None:
        """Resume a ``.partial`` file of the one-file layout: it becomes segment 0."""
        f = _open_checked(self.partial)
        with f:
            old = _read_header(f, self.partial)
        moved = self.partial.with_name(self.partial.name + ".adopt")
        os.replace(self.partial, moved)
        self.partial.mkdir()
        doc = {"format": FORMAT, "version": VERSION, "header": old}
        (self.partial / _HEADER_JSON).write_text(json.dumps(doc), encoding="utf-8")
        os.replace(moved, self.partial / "000000.h5")

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        # On error or interrupt keep the partial folder so the run can resume.
        self.close(finalize=exc_type is None)

    def __len__(self) -> int:
        return self._n

    def append(self, batch: Dataset, key: str | None = None) -> None:
        """Append the samples of ``batch`` (same fields as the template) under ``key``.

        The batch is on disk (one whole segment) when this returns.
        """
        if not self._open:
            raise DataError(f"{self.path}: writer is closed")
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
        h5py = _h5py()
        final = self.partial / f"{self._next:06d}.h5"
        tmp = self.partial / f".{final.name}.tmp-{os.getpid()}"
        try:
            with h5py.File(tmp, "w", libver=_LIBVER) as f:
                for name in self._header["fields"]:  # uncompressed: joined on close
                    value = getattr(batch, name)
                    data = value.astype(object) if value.dtype.kind in "US" else value
                    f.create_dataset(name, data=data, dtype=_STR if data is not value else None)
                keys = [] if key is None else [key]
                f.create_dataset("_keys", data=np.array(keys, dtype=object), dtype=_STR)
            _fsync(tmp)
            os.replace(tmp, final)
        finally:
            if tmp.exists():
                tmp.unlink()
        self._next += 1
        self._n += len(batch)
        if key is not None:
            self.done_keys.add(key)

    def close(self, finalize: bool = True) -> Path | None:
        """Close; with ``finalize`` join the segments into the final file (atomically) and
        remove the ``.partial`` folder."""
        if not self._open:
            return self.path if finalize else None
        self._open = False
        if not finalize:
            return None
        segments = _segments(self.partial)
        if not segments or self._n == 0 and not self.done_keys:
            shutil.rmtree(self.partial)
            raise DataError(f"{self.path}: nothing was appended; no file written")
        self._join(segments)
        # rename, then delete: a kill while deleting leaves no half-emptied .partial that
        # a rerun would take for an unfinished recording
        trash = self.partial.with_name(f"{self.partial.name}.done-{os.getpid()}")
        os.replace(self.partial, trash)
        shutil.rmtree(trash)
        return self.path

    def _join(self, segments: list[Path], buffer_bytes: int = 64 << 20) -> None:
        """Stream the segments, in order, into one file: read into memory up to
        ``buffer_bytes`` at a time, each block one write per field."""
        h5py = _h5py()
        header = _read_dir_header(self.partial) or self._header
        fields = header["fields"]
        tmp = self.path.with_name(f".{self.path.name}.tmp-{os.getpid()}")
        keys: list[str] = []
        block: dict[str, list[np.ndarray]] = {name: [] for name in fields}
        size = 0

        def flush(f) -> None:
            for name in fields:
                if not block[name]:
                    continue
                value = np.concatenate(block[name])
                block[name] = []
                if value.dtype == object:
                    value = np.array(
                        [v.decode() if isinstance(v, bytes) else v for v in value], dtype=str
                    )
                if name not in f:
                    _create_field(f, name, value, extendable=True, n_rows=self._n)
                elif len(value):
                    d = f[name]
                    n0 = d.shape[0]
                    d.resize(n0 + len(value), axis=0)
                    d[n0:] = value.astype(object) if value.dtype.kind in "US" else value

        try:
            with h5py.File(tmp, "w", libver=_LIBVER) as f:
                _write_attrs(f, header)
                for seg in segments:
                    arrays, seg_keys = _read_segment(seg, fields)
                    keys.extend(seg_keys)
                    for name, value in arrays.items():
                        block[name].append(value)
                        size += value.nbytes
                    if size >= buffer_bytes:
                        flush(f)
                        size = 0
                flush(f)
                f.create_dataset(
                    "_keys", data=np.array(keys, dtype=object), dtype=_STR, maxshape=(None,)
                )
            _fsync(tmp)
            os.replace(tmp, self.path)
        finally:
            if tmp.exists():
                tmp.unlink()
