"""A gallery of encodings: one row per example, the series then each encoding's image.

Reproduces the figures of seed 000 (Figures 17-22: RP / GASF / GADF / MTF encodings in each
class) for any dataset.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from assemblykit.encode._base import as_series_array
from assemblykit.errors import DataError

# Fixed geometry so the PNG's pixel grid is known: every panel is CELL_INCHES square, the
# title (if any) adds TITLE_INCHES on top.
CELL_INCHES = 2.0
TITLE_INCHES = 0.5
DPI = 80


def gallery_shape(n_rows: int, n_cols: int, title: bool) -> tuple[int, int]:
    """Pixel ``(height, width)`` of a gallery of ``n_rows`` x ``n_cols`` panels."""
    height = n_rows * CELL_INCHES + (TITLE_INCHES if title else 0.0)
    return round(height * DPI), round(n_cols * CELL_INCHES * DPI)


def _resolve_encodings(encodings: Mapping[str, Any] | Sequence[str]) -> dict[str, Any]:
    if isinstance(encodings, Mapping):
        resolved = dict(encodings)
    else:
        from assemblykit.registry import ENCODINGS

        resolved = {name: ENCODINGS.create(name) for name in encodings}
    if not resolved:
        raise DataError("encodings is empty; give a dict of name -> transformer or a list of names")
    return resolved


def draw_gallery(
    X: Any,
    y: Any,
    class_names: Sequence[str],
    encodings: Mapping[str, Any] | Sequence[str],
    out_path: str | os.PathLike,
    n_per_class: int = 1,
    title: str | None = None,
) -> Path:
    """Draw example series of each class beside their encodings and save a PNG.

    Parameters
    ----------
    X : array-like of shape (n, c, L) or (n, L)
        Series; every channel is plotted, images show channel 0.
    y : array-like of int of shape (n,)
        Class ids indexing ``class_names``.
    class_names : sequence of str
        Name of each class id.
    encodings : dict of str -> transformer, or list of str
        Encoders with ``fit_transform`` returning ``(n, c, S, S)``, or names in
        :data:`assemblykit.registry.ENCODINGS` (created with their defaults).
    out_path : path
        PNG file to write; written to a temporary name in the same folder, then renamed.
    n_per_class : int, default=1
        Examples per class (the first ones of each class); one row each.
    title : str, optional
        Figure title.

    Returns
    -------
    Path
        ``out_path``.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    X = as_series_array(X)
    y = np.asarray(y)
    if y.shape != (X.shape[0],) or y.dtype.kind not in "iu":
        raise DataError(
            f"y must be int class ids of shape ({X.shape[0]},); got {y.dtype} {y.shape}"
        )
    if not isinstance(n_per_class, int) or n_per_class < 1:
        raise DataError(f"n_per_class must be an int >= 1; got {n_per_class!r}")
    if y.size and (y.min() < 0 or y.max() >= len(class_names)):
        raise DataError(
            f"y holds class ids in [{y.min()}, {y.max()}] but class_names has {len(class_names)}"
        )
    encoders = _resolve_encodings(encodings)

    rows = [(k, i) for k in range(len(class_names)) for i in np.flatnonzero(y == k)[:n_per_class]]
    if not rows:
        raise DataError("no examples to draw: y matches none of class_names")
    index = np.array([i for _, i in rows])
    images = {name: enc.fit_transform(X[index])[:, 0] for name, enc in encoders.items()}

    n_rows, n_cols = len(rows), 1 + len(encoders)
    height, width = gallery_shape(n_rows, n_cols, title is not None)
    fig = Figure(figsize=(width / DPI, height / DPI), dpi=DPI)
    FigureCanvasAgg(fig)
    top = 1 - (TITLE_INCHES * DPI / height if title is not None else 0.0)
    grid = fig.add_gridspec(n_rows, n_cols, left=0.04, right=0.99, bottom=0.02, top=top - 0.03)
    grid.update(wspace=0.25, hspace=0.35)
    for r, (k, i) in enumerate(rows):
        ax = fig.add_subplot(grid[r, 0])
        for ch in range(X.shape[1]):
            ax.plot(X[i, ch], lw=1)
        ax.set_title(f"{class_names[k]} (#{i})", fontsize=8)
        ax.tick_params(labelsize=6)
        for c, (name, img) in enumerate(images.items(), start=1):
            ax = fig.add_subplot(grid[r, c])
            ax.imshow(img[r], cmap="viridis", origin="lower", interpolation="nearest")
            ax.set_title(name, fontsize=8)
            ax.set_xticks([])
            ax.set_yticks([])
    if title is not None:
        fig.suptitle(title, fontsize=10, y=1 - 0.5 * TITLE_INCHES * DPI / height)

    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out_path.name}.", suffix=".tmp", dir=out_path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fig.savefig(fh, format="png", dpi=DPI)
        os.replace(tmp, out_path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out_path
