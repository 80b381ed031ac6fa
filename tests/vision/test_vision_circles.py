"""Circle centres on a synthetic calibration board (seed 003 Fig. 3)."""

from __future__ import annotations

import numpy as np
import pytest

from assemblykit.errors import ConfigError, DataError
from assemblykit.vision import board_points, find_circles, find_circular_blobs, sort_grid

WORLD = board_points((3, 3), 30.0)
RADIUS_MM = 6.0


def _board(synth, shift=(0.0, 0.0), **kw):
    h = synth.H_BOARD.copy()
    h[:2, 2] += shift
    return h, synth.render_board(h, WORLD, RADIUS_MM, **kw)


@pytest.mark.parametrize("method", ["edges", "moments"])
@pytest.mark.parametrize(
    ("shift", "noise", "blur"),
    [((0.3, 0.7), 0.0, 0.0), ((-6.4, 3.2), 6.0, 1.0), ((5.55, -4.1), 10.0, 1.5)],
)
def test_centres_are_subpixel_under_perspective_noise_and_blur(synth, method, shift, noise, blur):
    h, img = _board(synth, shift, noise=noise, blur=blur, seed=3)
    truth = synth.apply_h(h, WORLD)
    got = find_circles(img, 9, method=method)
    err = np.hypot(*(got - truth).T)
    # ~0.04 px of the error is the perspective shift of an ellipse centre, not the detector.
    assert err.max() < 0.2, err


def test_seed_edge_mean_is_close_but_less_accurate_than_the_ellipse_fit(synth):
    h, img = _board(synth, (2.3, -1.6))
    truth = synth.apply_h(h, WORLD)
    e_mean = np.hypot(*(find_circles(img, 9, method="edge_mean") - truth).T)
    e_fit = np.hypot(*(find_circles(img, 9, method="edges") - truth).T)
    assert e_mean.max() < 0.5
    assert e_fit.mean() < e_mean.mean()


def test_centres_come_back_row_major(synth):
    h, img = _board(synth)
    got = find_circles(img, 9)
    # nearest true centre of each detection is the one with the same index
    truth = synth.apply_h(h, WORLD)
    d = np.hypot(*(got[:, None, :] - truth[None, :, :]).transpose(2, 0, 1))
    np.testing.assert_array_equal(d.argmin(axis=1), np.arange(9))


def test_sort_grid_orders_shuffled_points_and_rejects_overlapping_rows():
    pts = board_points((3, 4), (10.0, 8.0)) + 0.3 * np.sin(np.arange(12))[:, None]
    shuffled = pts[np.random.default_rng(0).permutation(12)]
    np.testing.assert_array_equal(sort_grid(shuffled, (3, 4)), pts)

    def rotated(deg):
        a = np.deg2rad(deg)
        return board_points((3, 3), 10.0) @ np.array(
            [[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]]
        )

    np.testing.assert_array_equal(sort_grid(rotated(10)[::-1], (3, 3)), rotated(10))
    np.testing.assert_array_equal(sort_grid(rotated(-10)[::-1], (3, 3)), rotated(-10))
    with pytest.raises(DataError, match="not separated"):
        sort_grid(rotated(45), (3, 3))
    with pytest.raises(DataError, match="does not match"):
        sort_grid(pts, (3, 3))


def test_blobs_filter_by_circularity_and_radius(synth):
    import cv2

    img = np.full((200, 300, 3), 230, np.uint8)
    cv2.circle(img, (60, 100), 25, (20, 20, 20), -1, lineType=cv2.LINE_AA)
    cv2.rectangle(img, (130, 70), (190, 130), (20, 20, 20), -1)  # square: circularity pi/4
    cv2.circle(img, (250, 100), 4, (20, 20, 20), -1, lineType=cv2.LINE_AA)  # too small
    for method in ("edges", "moments"):
        blobs = find_circular_blobs(img, method=method, min_radius_px=8)
        assert len(blobs) == 1
        np.testing.assert_allclose(blobs[0].centre, (60, 100), atol=0.1)
        assert 24 < blobs[0].radius < 27
        # light circles on a dark ground: the edges are the same, and Otsu's contours include holes
        light = find_circular_blobs(255 - img, method=method, min_radius_px=8)
        np.testing.assert_allclose(light[0].centre, blobs[0].centre, atol=0.05)


def test_gray_input_gives_the_same_centres(synth):
    _, img = _board(synth, (1.1, 0.4))
    np.testing.assert_allclose(find_circles(img[:, :, 0], 9), find_circles(img, 9))


def test_errors_on_bad_input(synth):
    _, img = _board(synth)
    with pytest.raises(DataError, match="no circle found"):
        find_circles(np.full((100, 120, 3), 128, np.uint8))
    with pytest.raises(DataError, match="expected 4 circles, found 9"):
        find_circles(img, 4)
    with pytest.raises(DataError, match="dtype uint8"):
        find_circles(img.astype(np.float32))
    with pytest.raises(DataError, match="shape"):
        find_circles(np.zeros((50, 50, 4), np.uint8))
    with pytest.raises(ConfigError, match="method"):
        find_circles(img, method="hough")
    with pytest.raises(ConfigError, match="min_circularity"):
        find_circles(img, min_circularity=1.5)
