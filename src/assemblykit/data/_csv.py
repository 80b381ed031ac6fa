"""Generic CSV readers and writer for labelled time series.

Three layouts (``read_series_csv(..., layout=...)``):

``"long"``
    One row per time step: a sample-id column, optionally a time column (rows are ordered
    by it within a sample; otherwise file order), optionally label / group / target
    columns that are constant within a sample, and one numeric column per channel::

        sample,t,label,fz
        s0,0.00,RP,0.12
        s0,0.01,RP,0.15

``"wide"``
    One row per sample (the UCR text layout): id / label / group / target columns, then
    the values. Univariate: every other column is a time step, in file order.
    Multivariate: pass ``channels=["fx", "fz"]`` and name the columns ``fx_0, fx_1, ...``.
    A shorter series leaves its trailing cells empty.

``"files"``
    A directory with one CSV per sample (searched recursively, sorted by path), each in
    the long layout without a sample column. The label comes from ``label_col`` (constant
    within the file) or, when ``name_pattern`` has a ``(?P<label>...)`` group, from the
    file's path relative to the directory (``r"(?P<label>[^/]+)/.*"`` reads class
    sub-folders, ``r"(?P<label>[a-z]+)_\\d+\\.csv"`` reads ``push_07.csv``); a
    ``(?P<group>...)`` group gives ``groups`` the same way.

Named columns must exist (pass ``None`` for a column the file does not have). Every bad
input raises one :class:`~assemblykit.errors.FormatError` naming the file, the column and
data row (counted from 1 after the header) and the expected form.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from assemblykit.data._archives import LENGTH_POLICIES, _fit_length
from assemblykit.data._dataset import Dataset
from assemblykit.errors import DataError, FormatError

LAYOUTS = ("long", "wide", "files")


# ---- low-level helpers ---------------------------------------------------------------------
def _read_table(path: Path, text_cols: Sequence[str], delimiter: str):
    import pandas as pd

    if not path.is_file():
        raise FormatError(f"{path}: no such CSV file")
    try:
        df = pd.read_csv(
            path,
            sep=delimiter,
            dtype={c: str for c in text_cols},
            keep_default_na=False,
            na_values=["", "nan", "NaN", "NA"],
        )
    except pd.errors.EmptyDataError:
        raise FormatError(
            f"{path}: the file is empty; expected a header row and data rows"
        ) from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise FormatError(f"{path}: not a readable CSV file ({exc})") from None
    if len(df) == 0:
        raise FormatError(f"{path}: the file has a header but no data rows")
    df.columns = [str(c).strip() for c in df.columns]
    return df


def _require(df, path: Path, columns: Sequence[str], role: str) -> None:
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise FormatError(
            f"{path}: missing {role} column(s) {missing}; the file has columns {list(df.columns)}"
        )


def _numeric(df, col: str, path: Path, *, allow_trailing_nan: bool = False) -> np.ndarray:
    import pandas as pd

    s = df[col]
    values = pd.to_numeric(s, errors="coerce").to_numpy(dtype=np.float64)
    bad_text = np.isnan(values) & s.notna().to_numpy() & (s.astype(str).str.lower() != "nan")
    if bad_text.any():
        row = int(np.flatnonzero(bad_text)[0])
        raise FormatError(
            f"{path}: column {col!r}, data row {row + 1}: {s.iloc[row]!r} is not a number; "
            "expected a numeric value"
        )
    if not allow_trailing_nan:
        bad = ~np.isfinite(values)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise FormatError(
                f"{path}: column {col!r}, data row {row + 1}: missing value, NaN or inf; "
                "expected a finite number"
            )
    return values


def _text(df, col: str, path: Path) -> np.ndarray:
    s = df[col]
    empty = s.isna().to_numpy() | (s.astype(str).str.strip() == "").to_numpy()
    if empty.any():
        row = int(np.flatnonzero(empty)[0])
        raise FormatError(f"{path}: column {col!r}, data row {row + 1}: empty; expected a value")
    return s.astype(str).str.strip().to_numpy()


def _constant_per_sample(
    values: np.ndarray, codes: np.ndarray, ids: np.ndarray, col: str, path: Path
) -> np.ndarray:
    """The one value each sample has in ``col``; FormatError if a sample has two."""
    _, first = np.unique(codes, return_index=True)  # first row of each sample (codes 0..k-1)
    ref = values[first[codes]]
    same = ref == values
    if not same.all():
        row = int(np.flatnonzero(~same)[0])
        k = codes[row]
        raise FormatError(
            f"{path}: column {col!r} must be constant within a sample, but sample "
            f"{ids[k]!r} has {values[first[k]]!r} (data row {first[k] + 1}) and "
            f"{values[row]!r} (data row {row + 1})"
        )
    return values[first]


def _infer_channels(df, path: Path, used: Sequence[str], channels: Sequence[str] | None):
    if channels is not None:
        channels = [str(c) for c in channels]
        _require(df, path, channels, "channel")
        return channels
    channels = [c for c in df.columns if c not in used]
    if not channels:
        raise FormatError(
            f"{path}: no channel columns left after {list(used)}; expected numeric columns"
        )
    return channels


def _group_values(values: np.ndarray) -> np.ndarray:
    try:
        return values.astype(np.int64)
    except ValueError:
        return values.astype(str)


def _assemble(
    series: list[np.ndarray],
    ids: Sequence[str],
    where: Sequence[str],
    *,
    labels: np.ndarray | None,
    class_names: Sequence[str] | None,
    groups: np.ndarray | None,
    targets: np.ndarray | None,
    target_cols: Sequence[str],
    target_units: Sequence[str] | None,
    channels: Sequence[str],
    channel_units: Sequence[str] | None,
    length_policy: str,
    pad_value: str | float,
    sample_rate: float | None,
    meta: dict[str, Any],
) -> Dataset:
    lengths = np.array([x.shape[1] for x in series], dtype=np.int64)
    lo, hi = int(lengths.min()), int(lengths.max())
    if lo != hi and length_policy == "error":
        a, b = int(np.argmin(lengths)), int(np.argmax(lengths))
        raise FormatError(
            f"{where[a]}: sample {ids[a]!r} has {lo} time steps but sample {ids[b]!r} "
            f"({where[b]}) has {hi}; expected equal lengths, or pass length_policy='pad' "
            "or 'truncate'"
        )
    target = hi if length_policy == "pad" else lo
    X = _fit_length(series, target, length_policy, pad_value, str(where[0]))
    kwargs: dict[str, Any] = {}
    if labels is not None:
        if class_names is None:
            class_names = np.unique(labels).tolist()
        class_names = [str(c) for c in class_names]
        index = {c: i for i, c in enumerate(class_names)}
        for k, lab in enumerate(labels):
            if lab not in index:
                raise FormatError(
                    f"{where[k]}: sample {ids[k]!r} has label {lab!r}; expected one of "
                    f"class_names {class_names}"
                )
        kwargs.update(y=np.array([index[lab] for lab in labels]), class_names=class_names)
    if targets is not None:
        kwargs.update(
            targets=targets,
            target_names=list(target_cols),
            target_units=list(target_units) if target_units is not None else (),
        )
    nan_pad = (
        pad_value != "last" and np.isnan(float(pad_value)) and lo != hi and length_policy == "pad"
    )
    meta = {**meta, "sample_ids": [str(i) for i in ids]}
    try:
        return Dataset(
            X=X,
            groups=groups,
            lengths=lengths if lo != hi else None,
            channel_names=list(channels),
            channel_units=list(channel_units) if channel_units is not None else (),
            sample_rate=sample_rate,
            meta=meta,
            nan_policy="allow" if nan_pad else "raise",
            **kwargs,
        )
    except DataError as exc:
        raise FormatError(f"{where[0]}: {exc}") from None


# ---- layouts -------------------------------------------------------------------------------
def _read_long_frame(df, path: Path, codes, ids, time_col, channels):
    order = np.argsort(codes, kind="stable")
    if time_col is not None:
        t = _numeric(df, time_col, path)
        order = np.lexsort((t, codes))
        ts, cs = t[order], codes[order]
        dup = (np.diff(ts) == 0) & (np.diff(cs) == 0)
        if dup.any():
            row = int(order[np.flatnonzero(dup)[0] + 1])
            raise FormatError(
                f"{path}: column {time_col!r}, data row {row + 1}: time {t[row]:g} repeats "
                f"within sample {ids[codes[row]]!r}; expected increasing times"
            )
    values = np.stack([_numeric(df, c, path) for c in channels])  # (c, rows)
    counts = np.bincount(codes, minlength=len(ids))
    bounds = np.concatenate([[0], np.cumsum(counts)])
    ordered = values[:, order]
    return [ordered[:, bounds[k] : bounds[k + 1]] for k in range(len(ids))]


def _read_long(path: Path, opts: dict[str, Any]) -> Dataset:
    import pandas as pd

    sample_col, label_col, group_col = opts["sample_col"], opts["label_col"], opts["group_col"]
    if sample_col is None:
        raise DataError("layout='long' needs sample_col naming the sample-id column")
    text_cols = [c for c in (sample_col, label_col, group_col) if c is not None]
    df = _read_table(path, text_cols, opts["delimiter"])
    used = [*text_cols, *([opts["time_col"]] if opts["time_col"] else []), *opts["target_cols"]]
    _require(df, path, used, "required")
    channels = _infer_channels(df, path, used, opts["channels"])
    codes, ids = pd.factorize(_text(df, sample_col, path), sort=False)
    ids = np.asarray(ids, dtype=str)
    series = _read_long_frame(df, path, codes, ids, opts["time_col"], channels)
    labels = groups = targets = None
    if label_col is not None:
        labels = _constant_per_sample(_text(df, label_col, path), codes, ids, label_col, path)
    if group_col is not None:
        g = _constant_per_sample(_text(df, group_col, path), codes, ids, group_col, path)
        groups = _group_values(g)
    if opts["target_cols"]:
        targets = np.stack(
            [
                _constant_per_sample(_numeric(df, c, path), codes, ids, c, path)
                for c in opts["target_cols"]
            ],
            axis=1,
        )
    return _assemble(
        series,
        ids,
        [str(path)] * len(ids),
        labels=labels,
        groups=groups,
        targets=targets,
        channels=channels,
        meta={"source": "csv", "layout": "long", "files": [str(path)]},
        **_assemble_opts(opts),
    )


def _wide_columns(df, path: Path, used: Sequence[str], channels: Sequence[str] | None):
    rest = [c for c in df.columns if c not in used]
    if channels is None:
        if not rest:
            raise FormatError(f"{path}: no value columns after {list(used)}")
        return ["ch0"], [rest]
    out = []
    for ch in channels:
        pattern = re.compile(rf"{re.escape(str(ch))}_(\d+)")
        steps = {int(m.group(1)): c for c in rest if (m := pattern.fullmatch(c))}
        if not steps:
            raise FormatError(
                f"{path}: no columns for channel {ch!r}; expected columns {ch}_0, {ch}_1, ..."
            )
        if sorted(steps) != list(range(len(steps))):
            raise FormatError(
                f"{path}: channel {ch!r} has step columns {sorted(steps)}; expected "
                f"{ch}_0 .. {ch}_{len(steps) - 1} without gaps"
            )
        out.append([steps[i] for i in range(len(steps))])
    return [str(c) for c in channels], out


def _read_wide(path: Path, opts: dict[str, Any]) -> Dataset:
    sample_col, label_col, group_col = opts["sample_col"], opts["label_col"], opts["group_col"]
    if opts["time_col"] is not None:
        raise DataError("layout='wide' has no time column; pass time_col=None")
    text_cols = [c for c in (sample_col, label_col, group_col) if c is not None]
    df = _read_table(path, text_cols, opts["delimiter"])
    used = [*text_cols, *opts["target_cols"]]
    _require(df, path, used, "required")
    channels, columns = _wide_columns(df, path, used, opts["channels"])
    ids = _text(df, sample_col, path) if sample_col else np.arange(len(df)).astype(str)
    if len(set(ids)) != len(ids):
        _, first = np.unique(ids, return_index=True)
        row = int(np.setdiff1d(np.arange(len(ids)), first)[0])
        raise FormatError(
            f"{path}: column {sample_col!r}, data row {row + 1}: sample id {ids[row]!r} repeats; "
            "expected one row per sample in layout='wide'"
        )
    blocks = [
        np.stack([_numeric(df, c, path, allow_trailing_nan=True) for c in cols], axis=1)
        for cols in columns
    ]  # each (n, L_c)
    series = []
    for k in range(len(df)):
        chans = []
        for block, cols in zip(blocks, columns, strict=True):
            row = block[k]
            finite = np.isfinite(row)
            n = int(finite.sum())
            if n == 0 or not finite[:n].all():
                step = int(np.flatnonzero(~finite)[0])
                raise FormatError(
                    f"{path}: column {cols[step]!r}, data row {k + 1}: missing value or NaN "
                    "inside the series; expected numbers, with empty cells only at the end"
                )
            chans.append(row[:n])
        if len({len(c) for c in chans}) != 1:
            raise FormatError(
                f"{path}: data row {k + 1}: channels {channels} have lengths "
                f"{[len(c) for c in chans]}; expected equal lengths within a sample"
            )
        series.append(np.stack(chans))
    labels = _text(df, label_col, path) if label_col else None
    groups = _group_values(_text(df, group_col, path)) if group_col else None
    targets = (
        np.stack([_numeric(df, c, path) for c in opts["target_cols"]], axis=1)
        if opts["target_cols"]
        else None
    )
    return _assemble(
        series,
        ids,
        [str(path)] * len(ids),
        labels=labels,
        groups=groups,
        targets=targets,
        channels=channels,
        meta={"source": "csv", "layout": "wide", "files": [str(path)]},
        **_assemble_opts(opts),
    )


def _read_files(folder: Path, opts: dict[str, Any]) -> Dataset:
    if not folder.is_dir():
        raise FormatError(f"{folder}: no such directory; layout='files' expects a directory")
    files = sorted(folder.rglob("*.csv"), key=lambda p: p.relative_to(folder).as_posix())
    if not files:
        raise FormatError(f"{folder}: no .csv files found (searched sub-folders too)")
    pattern = re.compile(opts["name_pattern"]) if opts["name_pattern"] else None
    label_from_name = pattern is not None and "label" in pattern.groupindex
    group_from_name = pattern is not None and "group" in pattern.groupindex
    label_col = None if label_from_name else opts["label_col"]
    group_col = None if group_from_name else opts["group_col"]
    text_cols = [c for c in (label_col, group_col) if c is not None]
    skip = [c for c in (opts["label_col"], opts["group_col"]) if c is not None]
    series, ids, labels, groups, targets = [], [], [], [], []
    channels = opts["channels"]
    for path in files:
        rel = path.relative_to(folder).as_posix()
        match = pattern.fullmatch(rel) if pattern is not None else None
        if pattern is not None and match is None:
            raise FormatError(
                f"{path}: file name {rel!r} does not match name_pattern {pattern.pattern!r}"
            )
        df = _read_table(path, text_cols, opts["delimiter"])
        used = [*text_cols, *([opts["time_col"]] if opts["time_col"] else []), *opts["target_cols"]]
        _require(df, path, used, "required")
        if opts["channels"] is None:
            found = [c for c in df.columns if c not in used and c not in skip]
            if not found:
                raise FormatError(f"{path}: no channel columns left after {used}")
            if channels is not None and found != channels:
                raise FormatError(
                    f"{path}: channel columns {found} differ from {channels} in {files[0]}; "
                    "expected the same columns in every file (or pass channels=)"
                )
            channels = found
        else:
            _require(df, path, channels, "channel")
        codes = np.zeros(len(df), dtype=np.int64)
        one = np.array([rel])
        series.extend(_read_long_frame(df, path, codes, one, opts["time_col"], channels))
        ids.append(rel.removesuffix(".csv"))
        if label_from_name:
            labels.append(match.group("label"))
        elif label_col is not None:
            labels.append(
                _constant_per_sample(_text(df, label_col, path), codes, one, label_col, path)[0]
            )
        if group_from_name:
            groups.append(match.group("group"))
        elif group_col is not None:
            groups.append(
                _constant_per_sample(_text(df, group_col, path), codes, one, group_col, path)[0]
            )
        if opts["target_cols"]:
            targets.append(
                [
                    _constant_per_sample(_numeric(df, c, path), codes, one, c, path)[0]
                    for c in opts["target_cols"]
                ]
            )
    return _assemble(
        series,
        ids,
        [str(p) for p in files],
        labels=np.array(labels, dtype=str) if labels else None,
        groups=_group_values(np.array(groups, dtype=str)) if groups else None,
        targets=np.array(targets, dtype=np.float64) if targets else None,
        channels=channels,
        meta={"source": "csv", "layout": "files", "files": [str(folder)]},
        **_assemble_opts(opts),
    )


def _assemble_opts(opts: dict[str, Any]) -> dict[str, Any]:
    keys = ("class_names", "target_cols", "target_units", "channel_units", "length_policy")
    return {k: opts[k] for k in (*keys, "pad_value", "sample_rate")}


_LAYOUT_READERS = {"long": _read_long, "wide": _read_wide, "files": _read_files}


def read_series_csv(
    path_or_dir: str | os.PathLike,
    *,
    layout: str = "long",
    sample_col: str | None = "sample",
    time_col: str | None = None,
    label_col: str | None = "label",
    group_col: str | None = None,
    target_cols: Sequence[str] = (),
    channels: Sequence[str] | None = None,
    name_pattern: str | None = None,
    class_names: Sequence[str] | None = None,
    length_policy: str = "error",
    pad_value: str | float = "last",
    sample_rate: float | None = None,
    channel_units: Sequence[str] | None = None,
    target_units: Sequence[str] | None = None,
    delimiter: str = ",",
) -> Dataset:
    """Read labelled time series from CSV (see the module docstring for the layouts).

    Parameters
    ----------
    path_or_dir : path-like
        A CSV file (``"long"``, ``"wide"``) or a directory of CSV files (``"files"``).
    layout : {"long", "wide", "files"}, default="long"
    sample_col : str or None, default="sample"
        Sample-id column (``"long"``; optional in ``"wide"``; unused by ``"files"``, where
        the file's relative path without ``.csv`` is the id). Ids go to
        ``meta["sample_ids"]``; samples keep the order of their first row.
    time_col : str or None
        Numeric column ordering the rows of a sample (``"long"``, ``"files"``).
    label_col : str or None, default="label"
        Class-label column, read as text, constant within a sample; None = unlabelled.
    group_col : str or None
        Group column (grid position, demonstration id), constant within a sample; gives
        ``Dataset.groups`` (int64 when every value is an integer).
    target_cols : sequence of str
        Numeric regression-target columns, constant within a sample.
    channels : sequence of str, optional
        Channel columns; default every column not named above (all must be numeric).
        In ``"wide"`` these are column prefixes (``fz`` -> ``fz_0, fz_1, ...``).
    name_pattern : str, optional
        ``"files"`` only: regex that the relative path must match in full; its named
        groups ``label`` / ``group`` replace ``label_col`` / ``group_col``.
    class_names : sequence of str, optional
        Class order; default the sorted label strings.
    length_policy : {"error", "pad", "truncate"}, default="error"
        Samples of different lengths: raise, pad to the longest, or cut to the shortest;
        ``Dataset.lengths`` keeps the originals.
    pad_value : "last" or float, default="last"
        Value that padding repeats (see :func:`assemblykit.data.load_archive`).
    sample_rate : float, optional
    channel_units, target_units : sequence of str, optional
    delimiter : str, default=","

    Returns
    -------
    Dataset

    Raises
    ------
    FormatError
        Missing or empty file, missing column, non-numeric or missing value, a label /
        group / target that changes within a sample, repeated times, unequal lengths
        under ``length_policy="error"``.
    """
    if layout not in LAYOUTS:
        raise DataError(f"layout must be one of {LAYOUTS}, got {layout!r}")
    if length_policy not in LENGTH_POLICIES:
        raise DataError(f"length_policy must be one of {LENGTH_POLICIES}, got {length_policy!r}")
    if pad_value != "last":
        try:
            float(pad_value)
        except (TypeError, ValueError):
            raise DataError(f"pad_value must be 'last' or a number, got {pad_value!r}") from None
    if name_pattern is not None and layout != "files":
        raise DataError("name_pattern applies to layout='files' only")
    opts = {
        "sample_col": sample_col,
        "time_col": time_col,
        "label_col": label_col,
        "group_col": group_col,
        "target_cols": [str(c) for c in target_cols],
        "channels": None if channels is None else [str(c) for c in channels],
        "name_pattern": name_pattern,
        "class_names": class_names,
        "length_policy": length_policy,
        "pad_value": pad_value,
        "sample_rate": sample_rate,
        "channel_units": channel_units,
        "target_units": target_units,
        "delimiter": delimiter,
    }
    return _LAYOUT_READERS[layout](Path(path_or_dir), opts)


def write_series_csv(
    ds: Dataset,
    path: str | os.PathLike,
    *,
    layout: str = "long",
    sample_col: str = "sample",
    time_col: str | None = "step",
    label_col: str = "label",
    group_col: str = "group",
    sample_ids: Sequence[str] | Mapping[int, str] | None = None,
) -> Path:
    """Write ``ds`` as a long or wide CSV that :func:`read_series_csv` reads back.

    Labels are written as class names, groups and targets as columns, and each series
    only up to its original length (``ds.lengths``), so reading with
    ``length_policy="pad"`` restores the lengths. Floats keep 9 significant digits, which
    round-trips float32 exactly. The file is written to a temporary name and renamed.

    Parameters
    ----------
    ds : Dataset
    path : path-like
    layout : {"long", "wide"}, default="long"
    sample_col, time_col, label_col, group_col : str
        Column names; ``time_col`` (long only; the step index) may be None.
    sample_ids : sequence of str, optional
        Default ``ds.meta["sample_ids"]`` if it has one per sample, else ``0..n-1``.

    Returns
    -------
    Path
    """
    import pandas as pd

    if layout not in ("long", "wide"):
        raise DataError(f"write_series_csv layout must be 'long' or 'wide', got {layout!r}")
    n, _, L = ds.X.shape
    if sample_ids is None:
        meta_ids = ds.meta.get("sample_ids")
        sample_ids = meta_ids if meta_ids is not None and len(meta_ids) == n else range(n)
    ids = np.array([str(s) for s in sample_ids])
    lengths = ds.lengths if ds.lengths is not None else np.full(n, L, dtype=np.int64)
    per_sample: dict[str, np.ndarray] = {sample_col: ids}
    if ds.y is not None:
        per_sample[label_col] = np.asarray(ds.class_names, dtype=str)[ds.y]
    if ds.groups is not None:
        per_sample[group_col] = ds.groups
    if ds.targets is not None:
        for j, name in enumerate(ds.target_names):
            per_sample[name] = ds.targets[:, j]
    if layout == "long":
        rep = np.repeat(np.arange(n), lengths)
        step = np.concatenate([np.arange(min(int(k), L)) for k in lengths])
        cols: dict[str, Any] = {k: v[rep] for k, v in per_sample.items()}
        if time_col is not None:
            cols[time_col] = step
        for j, name in enumerate(ds.channel_names):
            cols[name] = ds.X[rep, j, step]
    else:
        cols = dict(per_sample)
        for j, name in enumerate(ds.channel_names):
            for t in range(L):
                v = ds.X[:, j, t].astype(np.float64)
                v[lengths <= t] = np.nan
                cols[f"{name}_{t}"] = v
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        pd.DataFrame(cols).to_csv(tmp, index=False, float_format="%.9g")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path
