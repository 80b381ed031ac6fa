"""The encoding gallery writes a PNG laid out as rows of examples x (series + encodings)."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.image import imread

from assemblykit.encode import GramianAngularField, RecurrencePlot
from assemblykit.encode.gallery import CELL_INCHES, DPI, TITLE_INCHES, draw_gallery, gallery_shape


@pytest.fixture
def labelled_series():
    rng = np.random.default_rng(0)
    X = np.cumsum(rng.normal(size=(10, 1, 32)), axis=-1).astype(np.float32)
    y = np.array([0, 1, 2, 0, 1, 2, 0, 1, 2, 0])
    return X, y, ["first", "second", "third"]


def test_gallery_png_has_one_row_per_example_and_one_column_per_encoding(labelled_series, tmp_path):
    X, y, names = labelled_series
    out = draw_gallery(
        X, y, names, ["rp", "gasf", "mtf"], tmp_path / "sub" / "g.png", n_per_class=2, title="t"
    )
    assert out == tmp_path / "sub" / "g.png"
    assert out.stat().st_size > 1000
    assert [p.name for p in out.parent.iterdir()] == ["g.png"]  # no temp file left
    img = imread(out)[..., :3]
    n_rows, n_cols = 3 * 2, 1 + 3
    assert img.shape[:2] == gallery_shape(n_rows, n_cols, title=True)
    cell = int(CELL_INCHES * DPI)
    top = int(TITLE_INCHES * DPI)
    # every panel (row r, column c) has drawing in its centre: not blank white
    for r in range(n_rows):
        for c in range(n_cols):
            y0, x0 = top + r * cell, c * cell
            patch = img[y0 + cell // 4 : y0 + 3 * cell // 4, x0 + cell // 4 : x0 + 3 * cell // 4]
            assert patch.std() > 0.01 or patch.mean() < 0.95, (r, c)
    # image panels are colour maps: their centres are far from white
    centre = img[top + cell // 2, cell + cell // 2]
    assert centre.mean() < 0.95


def test_gallery_accepts_a_dict_of_transformers(labelled_series, tmp_path):
    X, y, names = labelled_series
    encoders = {"RP eps": RecurrencePlot(threshold="point"), "GADF": GramianAngularField()}
    out = draw_gallery(X[:, 0], y, names, encoders, tmp_path / "g.png")
    assert imread(out).shape[:2] == gallery_shape(3, 3, title=False)


def test_gallery_rejects_labels_outside_class_names(labelled_series, tmp_path):
    X, y, names = labelled_series
    with pytest.raises(ValueError, match="class_names"):
        draw_gallery(X, y + 1, names, ["rp"], tmp_path / "g.png")
    assert not (tmp_path / "g.png").exists()
