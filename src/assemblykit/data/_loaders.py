"""One door to every dataset: an HDF5 file, a CSV file or folder, or an archive name."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from assemblykit.data._archives import list_archive_datasets, load_archive
from assemblykit.data._csv import read_series_csv
from assemblykit.data._dataset import Dataset
from assemblykit.errors import ConfigError, FormatError

HDF5_SUFFIXES = (".h5", ".hdf5")
CSV_SUFFIXES = (".csv",)


def _looks_like_path(text: str) -> bool:
    return (
        os.sep in text
        or (os.altsep is not None and os.altsep in text)
        or Path(text).suffix.lower() in (*HDF5_SUFFIXES, *CSV_SUFFIXES)
    )


def load(name_or_path: str | os.PathLike, **options: Any) -> Dataset:
    """Load a dataset by path or archive name.

    - an existing ``.h5``/``.hdf5`` file -> :meth:`Dataset.load` (takes no options);
    - an existing ``.csv`` file -> :func:`read_series_csv` (``options`` pass through);
    - an existing directory -> :func:`read_series_csv` with ``layout="files"`` unless
      ``options`` name another layout;
    - anything else that looks like a path (has a separator or one of those suffixes, or
      is a :class:`os.PathLike`) -> :class:`FormatError` "no such file";
    - otherwise an archive name -> :func:`load_archive` (``options`` pass through).

    Parameters
    ----------
    name_or_path : str or path-like
    **options
        Keyword options of the reader chosen.

    Returns
    -------
    Dataset
    """
    is_pathlike = isinstance(name_or_path, os.PathLike)
    text = os.fspath(name_or_path)
    path = Path(text)
    if path.is_dir():
        options.setdefault("layout", "files")
        return read_series_csv(path, **options)
    if path.is_file():
        suffix = path.suffix.lower()
        if suffix in HDF5_SUFFIXES:
            if options:
                raise ConfigError(
                    f"{path}: an HDF5 dataset is read as saved; options {sorted(options)} "
                    "do not apply"
                )
            return Dataset.load(path)
        if suffix in CSV_SUFFIXES:
            return read_series_csv(path, **options)
        raise FormatError(
            f"{path}: unknown file type {suffix!r}; expected .h5/.hdf5 (assemblykit dataset) "
            "or .csv, or a directory of .csv files"
        )
    if is_pathlike or _looks_like_path(text):
        raise FormatError(f"{path}: no such file or directory")
    return load_archive(text, **options)


def list_datasets() -> list[dict[str, Any]]:
    """Every dataset :func:`load` finds by name (now: the shipped archive sets)."""
    return list_archive_datasets()
