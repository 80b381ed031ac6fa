"""Lens distortion model, its inverse, image undistortion and intrinsic calibration."""

from __future__ import annotations

import numpy as np
import pytest

from assemblykit.errors import ConfigError, DataError
from assemblykit.vision import (
    CameraIntrinsics,
    board_points,
    calibrate_intrinsics,
    distort_points,
    undistort_image,
    undistort_points,
)

CAM = CameraIntrinsics(fx=600.0, fy=590.0, cx=321.5, cy=238.2, k1=-0.25, k2=0.08, p1=8e-4, p2=-5e-4)


def _grid(step=20):
    u, v = np.meshgrid(np.arange(10, 631, step, dtype=float), np.arange(10, 471, step, dtype=float))
    return np.c_[u.ravel(), v.ravel()]


def test_forward_model_matches_cv2_projectpoints():
    import cv2

    pts = _grid()
    xy = np.c_[(pts[:, 0] - CAM.cx) / CAM.fx, (pts[:, 1] - CAM.cy) / CAM.fy, np.ones(len(pts))]
    cam3 = CameraIntrinsics(**{**CAM.to_dict(), "k3": 0.01})
    for cam in (CAM, cam3):
        want, _ = cv2.projectPoints(xy, np.zeros(3), np.zeros(3), cam.matrix, cam.dist_coeffs)
        np.testing.assert_allclose(distort_points(pts, cam), want.reshape(-1, 2), atol=1e-9)


def test_undistort_points_inverts_distortion_to_micro_pixels():
    pts = _grid()
    back = undistort_points(distort_points(pts, CAM), CAM)
    assert np.abs(back - pts).max() < 1e-4
    again = distort_points(undistort_points(pts, CAM), CAM)
    assert np.abs(again - pts).max() < 1e-4


def _pattern(u, v):
    # smooth test pattern, sampled analytically at any (u, v)
    return 127.5 + 100 * np.sin(u / 9.0) * np.cos(v / 13.0)


def test_undistort_image_recovers_the_pinhole_image():
    h, w = 480, 640
    vv, uu = np.mgrid[0:h, 0:w].astype(float)
    # what the lens records at distorted pixel p is the scene at the ideal point undistort(p)
    ideal_at = undistort_points(np.c_[uu.ravel(), vv.ravel()], CAM)
    distorted = np.clip(np.round(_pattern(*ideal_at.T)), 0, 255).reshape(h, w).astype(np.uint8)
    fixed = undistort_image(distorted, CAM).astype(float)
    ideal = _pattern(uu, vv)
    inner = np.s_[60:420, 80:560]
    assert np.abs(fixed[inner] - ideal[inner]).mean() < 1.5
    assert np.abs(distorted.astype(float)[inner] - ideal[inner]).mean() > 10  # it did need fixing
    rgb = np.repeat(distorted[:, :, None], 3, axis=2)
    assert undistort_image(rgb, CAM).shape == rgb.shape


def test_calibrate_intrinsics_recovers_camera_from_synthetic_views():
    import cv2

    obj = np.c_[board_points((6, 8), 25.0) - [87.5, 62.5], np.zeros(48)]
    rng = np.random.default_rng(4)
    views = []
    for _ in range(10):
        rvec = rng.uniform(-0.35, 0.35, 3)
        tvec = np.array([rng.uniform(-30, 30), rng.uniform(-20, 20), rng.uniform(380, 480)])
        img, _ = cv2.projectPoints(obj, rvec, tvec, CAM.matrix, CAM.dist_coeffs)
        views.append(img.reshape(-1, 2) + rng.normal(0, 0.05, (48, 2)))
    cam, rms = calibrate_intrinsics(obj[:, :2], views, (480, 640))
    assert rms < 0.1
    assert abs(cam.fx / CAM.fx - 1) < 0.01 and abs(cam.fy / CAM.fy - 1) < 0.01
    assert abs(cam.cx - CAM.cx) < 3 and abs(cam.cy - CAM.cy) < 3
    assert abs(cam.k1 - CAM.k1) < 0.02
    pts = _grid(40)
    assert np.abs(distort_points(pts, cam) - distort_points(pts, CAM)).max() < 1.0
    with pytest.raises(DataError, match="at least 3 views"):
        calibrate_intrinsics(obj[:, :2], views[:2], (480, 640))
    with pytest.raises(DataError, match="expected 48 points"):
        calibrate_intrinsics(obj[:, :2], [v[:40] for v in views], (480, 640))


def test_intrinsics_config_round_trip_and_validation():
    assert CameraIntrinsics.from_dict(CAM.to_dict()) == CAM
    assert CameraIntrinsics.from_matrix(CAM.matrix, CAM.dist_coeffs[:4]) == CAM
    with pytest.raises(ConfigError, match="positive focal"):
        CameraIntrinsics(fx=0.0, fy=500.0, cx=1.0, cy=1.0)
    with pytest.raises(ConfigError, match="finite"):
        CameraIntrinsics(fx=500.0, fy=500.0, cx=np.nan, cy=1.0)
    with pytest.raises(ConfigError, match="unknown"):
        CameraIntrinsics.from_dict({**CAM.to_dict(), "k4": 0.1})
    with pytest.raises(DataError, match="dtype uint8"):
        undistort_image(np.zeros((10, 10), np.float64), CAM)
