"""Normalised DLT homography (seed 003 Eq. 2) with cv2.findHomography as the oracle."""

from __future__ import annotations

import numpy as np
import pytest

from assemblykit.errors import DataError
from assemblykit.vision import (
    apply_homography,
    board_points,
    calibrate_board,
    fit_homography,
    reprojection_error,
)


def _random_homography(rng) -> np.ndarray:
    # image (px) -> world (mm): ~0.2 mm/px, rotation, a little perspective
    a = rng.uniform(-np.pi, np.pi)
    s = rng.uniform(0.15, 0.3)
    h = np.array(
        [
            [s * np.cos(a), -s * np.sin(a), rng.uniform(-50, 50)],
            [s * np.sin(a), s * np.cos(a), rng.uniform(-50, 50)],
            [rng.uniform(-2e-4, 2e-4), rng.uniform(-2e-4, 2e-4), 1.0],
        ]
    )
    return h


@pytest.mark.parametrize("n", [4, 9, 30])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dlt_is_exact_on_exact_points(n, seed):
    rng = np.random.default_rng(seed)
    h_true = _random_homography(rng)
    src = rng.uniform([0, 0], [640, 480], size=(n, 2))
    h = fit_homography(src, apply_homography(h_true, src))
    np.testing.assert_allclose(h, h_true, rtol=1e-7, atol=1e-10)
    assert h[2, 2] == 1.0


@pytest.mark.parametrize("n", [4, 9, 30])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dlt_equals_cv2_findhomography_up_to_scale(n, seed):
    import cv2

    # cv2.findHomography works on float32 copies of the points; float32-exact inputs make both
    # solvers see the same data.
    rng = np.random.default_rng(seed)
    h_true = _random_homography(rng)
    src = rng.uniform([0, 0], [640, 480], size=(n, 2)).astype(np.float32).astype(np.float64)
    dst = apply_homography(h_true, src).astype(np.float32).astype(np.float64)
    h = fit_homography(src, dst)
    h_cv, _ = cv2.findHomography(src, dst, 0)
    rel = np.linalg.norm(h / np.linalg.norm(h) - h_cv / np.linalg.norm(h_cv))
    assert rel < 1e-6
    np.testing.assert_allclose(h, h_cv / h_cv[2, 2], rtol=1e-5)


def test_refined_fit_on_noisy_points_matches_cv2_and_beats_plain_dlt():
    import cv2

    rng = np.random.default_rng(7)
    h_true = _random_homography(rng)
    src = rng.uniform([0, 0], [640, 480], size=(40, 2))
    dst = apply_homography(h_true, src) + rng.normal(0, 0.05, (40, 2))
    h_dlt = fit_homography(src, dst)
    h_ref = fit_homography(src, dst, refine=True)
    h_cv, _ = cv2.findHomography(src, dst, 0)
    e_dlt = reprojection_error(h_dlt, src, dst).rms
    e_ref = reprojection_error(h_ref, src, dst).rms
    e_cv = reprojection_error(h_cv, src, dst).rms
    assert e_ref <= e_dlt + 1e-12
    assert e_ref <= e_cv * (1 + 1e-6)
    assert e_dlt < 1.02 * e_cv  # normalised DLT is already near the geometric optimum


def test_seed_row_vector_form_is_the_transpose():
    # seed 003 Eq. 2: P H = R with rows [u, v, 1]; ours is column form, so H_paper = H.T
    rng = np.random.default_rng(3)
    h = _random_homography(rng)
    p = np.c_[rng.uniform(0, 500, (5, 2)), np.ones(5)]
    r = p @ h.T
    np.testing.assert_allclose(r[:, :2] / r[:, 2:], apply_homography(h, p[:, :2]))


def test_board_calibration_recovers_world_points_to_hundredths_of_a_mm(synth):
    world = board_points((3, 3), 30.0)
    h_w2i = synth.H_BOARD.copy()
    h_w2i[:2, 2] += (3.3, -2.7)
    img = synth.render_board(h_w2i, world, 6.0, noise=6.0, blur=1.0, seed=11)
    cal = calibrate_board(img, world, grid_shape=(3, 3))
    assert cal.error.max < 0.05  # mm, on the board circles
    # held-out points: the whole board area, through the true mapping
    rng = np.random.default_rng(0)
    test_world = rng.uniform(-5, 65, size=(200, 2))
    got = cal.image_to_world(synth.apply_h(h_w2i, test_world))
    err = np.hypot(*(got - test_world).T)
    assert err.max() < 0.05, err.max()
    np.testing.assert_allclose(
        cal.world_to_image(test_world[:5]), synth.apply_h(h_w2i, test_world[:5]), atol=0.3
    )
    assert set(cal.error.as_dict()) == {"mean", "rms", "max", "n"}
    import json

    d = json.loads(json.dumps(cal.as_dict()))
    np.testing.assert_allclose(d["homography"], cal.homography)
    assert d["error_mm"]["n"] == 9


def test_board_with_3d_world_points_takes_the_plane_height(synth):
    world = board_points((3, 3), 30.0)
    img = synth.render_board(synth.H_BOARD, world, 6.0)
    cal = calibrate_board(img, np.c_[world, np.full(9, 12.5)])
    assert cal.plane_z_mm == 12.5
    with pytest.raises(DataError, match="z must be constant"):
        calibrate_board(img, np.c_[world, np.arange(9.0)])


def test_errors_on_too_few_collinear_or_degenerate_points():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]])
    with pytest.raises(DataError, match="at least 4"):
        fit_homography(sq[:3], sq[:3])
    line = np.c_[np.arange(6.0), 2 * np.arange(6.0) + 1]
    with pytest.raises(DataError, match="collinear"):
        fit_homography(line, np.random.default_rng(0).uniform(size=(6, 2)))
    three_on_a_line = np.array([[0, 0], [1, 0], [2, 0], [0, 1.0]])
    with pytest.raises(DataError, match="degenerate|singular"):
        fit_homography(three_on_a_line, sq)
    with pytest.raises(DataError, match="as many points"):
        fit_homography(sq, np.r_[sq, [[2.0, 2.0]]])
    with pytest.raises(DataError, match=r"\(n, 2\)"):
        fit_homography(np.zeros((5, 3)), np.zeros((5, 3)))
    with pytest.raises(DataError, match="NaN"):
        fit_homography(np.r_[sq, [[np.nan, 1.0]]], np.r_[sq, [[1.0, 1.0]]])


def test_perspective_shift_of_circle_centres_is_corrected(synth):
    # steep view: the ellipse centres lie ~0.17 px off the projected circle centres, a bias the
    # board's own reprojection error cannot show; correcting it removes most of the error
    world = board_points((3, 3), 30.0)
    h_w2i = synth.H_BOARD.copy()
    h_w2i[2, :2] *= 4.0
    img = synth.render_board(h_w2i, world, 6.0, noise=6.0, blur=1.0, seed=5)
    test_world = np.random.default_rng(1).uniform(-5, 65, size=(200, 2))
    test_image = synth.apply_h(h_w2i, test_world)
    errs = {}
    for r in (None, 6.0):
        cal = calibrate_board(img, world, circle_radius_mm=r)
        errs[r] = np.hypot(*(cal.image_to_world(test_image) - test_world).T).max()
    assert errs[None] > 0.02
    assert errs[6.0] < 0.01
    assert errs[6.0] < errs[None] / 3
