"""ROI crop/resize (seed 003: crop and resize to 224 x 224) and the vision figure panel."""

from __future__ import annotations

import numpy as np
import pytest

from assemblykit.errors import ConfigError, DataError
from assemblykit.vision import bbox_centre, crop_bbox, crop_roi, plot_vision_panel, roi_box


def _ramp(h=100, w=150):
    v, u = np.mgrid[0:h, 0:w]
    return np.stack([u % 256, v % 256, (u + v) % 256], axis=2).astype(np.uint8)


def test_crop_is_centred_on_the_nearest_pixel():
    img = _ramp()
    roi = crop_roi(img, (40.4, 30.6), (11, 21))
    assert roi.shape == (11, 21, 3)
    assert tuple(roi[5, 10, :2]) == (40, 31)  # centre pixel (u=40, v=31)
    assert roi_box((40.4, 30.6), (11, 21), img.shape) == (30, 26, 51, 37)


def test_border_pads_or_shifts_and_output_size_is_fixed():
    img = _ramp()
    padded = crop_roi(img, (2, 3), 20, pad_value=7)
    assert padded.shape == (20, 20, 3)
    assert np.all(padded[:7, :, :] == 7) and np.all(padded[:, :8, :] == 7)
    np.testing.assert_array_equal(padded[7:, 8:], img[:13, :12])
    shifted = crop_roi(img, (2, 3), 20, border="shift")
    np.testing.assert_array_equal(shifted, img[:20, :20])
    far = crop_roi(img, (1000, 1000), 16, output_size=(224, 224))
    assert far.shape == (224, 224, 3) and far.max() == 0
    big = crop_roi(img, (75, 50), (60, 60), output_size=224)
    assert big.shape == (224, 224, 3) and big.dtype == np.uint8
    mask = np.zeros((100, 150), bool)
    mask[40:60, 60:90] = True
    m = crop_roi(mask, (75, 50), 40, output_size=(10, 10), interpolation="nearest")
    assert m.dtype == bool and m.shape == (10, 10) and 0 < m.sum() < 100
    with pytest.raises(DataError, match="does not fit"):
        crop_roi(img, (10, 10), 200, border="shift")


def test_crop_bbox_uses_the_box_centre_and_a_square_window():
    img = _ramp(200, 300)
    assert tuple(bbox_centre((10, 20, 50, 60))) == (30.0, 40.0)
    out = crop_bbox(img, (100, 50, 160, 90), output_size=(224, 224))
    assert out.shape == (224, 224, 3)
    exact = crop_bbox(img, (100, 50, 160, 90), output_size=None, margin=0.0)
    assert exact.shape == (60, 60, 3)
    assert tuple(exact[30, 30, :2]) == (130, 70)
    with pytest.raises(DataError, match="min <= max"):
        bbox_centre((10, 20, 5, 60))


def test_bad_arguments():
    img = _ramp()
    with pytest.raises(ConfigError, match="size"):
        crop_roi(img, (10, 10), (0, 5))
    with pytest.raises(ConfigError, match="border"):
        crop_roi(img, (10, 10), 5, border="wrap")
    with pytest.raises(DataError, match="shape"):
        crop_roi(np.zeros(5), (1, 1), 3)


def test_plot_vision_panel_writes_a_png(tmp_path, synth):
    raw = synth.render_connector((160, 120), 30.0)
    roi = crop_roi(raw, (160, 120), 128, output_size=64)
    mask = roi.mean(axis=2) > 100
    ref = crop_roi(raw, (160, 120), 128)
    dev = crop_roi(raw, (166, 117), 128)
    path = plot_vision_panel(
        raw, roi, mask, ref, dev, tmp_path / "fig" / "panel.png", title="t", centre=(160, 120)
    )
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert not list((tmp_path / "fig").glob(".*tmp*"))
    with pytest.raises(DataError, match="same shape"):
        plot_vision_panel(raw, roi, mask, ref, dev[:10], tmp_path / "x.png")
