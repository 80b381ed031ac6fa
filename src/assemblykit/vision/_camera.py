"""Pinhole camera with Brown-Conrady lens distortion; undistortion and intrinsic calibration.

Seed 001 §4.4 corrects lens distortion before detection. The model is OpenCV's: a point
``(x, y)`` on the normalised image plane (``z = 1``) is distorted to

    x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²)
    y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 y²) + 2 p2 x y,   r² = x² + y²

and projected to px by ``u = fx x_d + cx``, ``v = fy y_d + cy``. "Undistorted" pixel coordinates
are those of an ideal pinhole camera with the same matrix ``K``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from assemblykit.errors import ConfigError, DataError
from assemblykit.vision._checks import check_image, check_points, check_size


@dataclass(frozen=True)
class CameraIntrinsics:
    """Camera matrix and distortion coefficients (OpenCV conventions).

    Parameters
    ----------
    fx, fy : float
        Focal lengths in px.
    cx, cy : float
        Principal point in px.
    k1, k2, k3 : float, default=0.0
        Radial distortion coefficients.
    p1, p2 : float, default=0.0
        Tangential distortion coefficients.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0

    def __post_init__(self):
        for name, value in asdict(self).items():
            if not isinstance(value, int | float | np.floating | np.integer) or not np.isfinite(
                value
            ):
                raise ConfigError(
                    f"CameraIntrinsics.{name}: expected a finite number, got {value!r}"
                )
        if self.fx <= 0 or self.fy <= 0:
            raise ConfigError(
                f"CameraIntrinsics.fx/fy: expected positive focal lengths in px, got {self.fx}, {self.fy}"
            )

    @property
    def matrix(self) -> np.ndarray:
        """``K``, shape (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        """``(k1, k2, p1, p2, k3)``, OpenCV's order."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3])

    @classmethod
    def from_matrix(cls, matrix, dist_coeffs=None) -> CameraIntrinsics:
        """From ``K`` (3, 3) and up to five coefficients ``(k1, k2, p1, p2, k3)``."""
        k = np.asarray(matrix, dtype=np.float64)
        if k.shape != (3, 3):
            raise ConfigError(f"matrix: expected a (3, 3) camera matrix, got shape {k.shape}")
        d = np.zeros(5) if dist_coeffs is None else np.ravel(np.asarray(dist_coeffs, np.float64))
        if d.size > 5:
            if np.any(d[5:] != 0):
                raise ConfigError("dist_coeffs: only (k1, k2, p1, p2, k3) are supported")
            d = d[:5]
        d = np.r_[d, np.zeros(5 - d.size)]
        return cls(k[0, 0], k[1, 1], k[0, 2], k[1, 2], *(float(x) for x in d))

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> CameraIntrinsics:
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise ConfigError(f"CameraIntrinsics: unknown field(s) {sorted(unknown)}")
        return cls(**data)


def distort_points(points, camera: CameraIntrinsics) -> np.ndarray:
    """Ideal (undistorted) pixel points -> where the real lens images them, px, ``(n, 2)``."""
    pts = check_points(points, "points")
    x = (pts[:, 0] - camera.cx) / camera.fx
    y = (pts[:, 1] - camera.cy) / camera.fy
    r2 = x * x + y * y
    radial = 1.0 + r2 * (camera.k1 + r2 * (camera.k2 + r2 * camera.k3))
    xd = x * radial + 2.0 * camera.p1 * x * y + camera.p2 * (r2 + 2.0 * x * x)
    yd = y * radial + camera.p1 * (r2 + 2.0 * y * y) + 2.0 * camera.p2 * x * y
    return np.c_[camera.fx * xd + camera.cx, camera.fy * yd + camera.cy]


def undistort_points(points, camera: CameraIntrinsics, *, iterations: int = 100) -> np.ndarray:
    """Distorted pixel points -> ideal pinhole pixel points (same ``K``), px, ``(n, 2)``.

    Inverts the distortion model iteratively (OpenCV's ``undistortPoints`` with a criteria); ``iterations``
    bounds the fixed-point iterations (OpenCV's default of 5 leaves ~0.1 px at the corners of a
    strongly distorted lens).
    """
    import cv2

    pts = check_points(points, "points")
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, int(iterations), 1e-12)
    src, k, d = pts.reshape(-1, 1, 2), camera.matrix, camera.dist_coeffs
    if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4.x
        out = cv2.undistortPointsIter(src, k, d, None, k, criteria)
    else:  # OpenCV 5 folded the criteria into undistortPoints
        out = cv2.undistortPoints(src, k, d, R=None, P=k, criteria=criteria)
    return out.reshape(-1, 2).astype(np.float64)


_INTERPOLATION = {"nearest": 0, "linear": 1, "cubic": 2}


def undistort_image(
    image, camera: CameraIntrinsics, *, interpolation: str = "linear"
) -> np.ndarray:
    """Remove lens distortion from an image; output has the same size and camera matrix ``K``.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3) or (H, W), uint8
        Image as the real lens formed it.
    camera : CameraIntrinsics
        Calibrated intrinsics.
    interpolation : {"nearest", "linear", "cubic"}, default="linear"
        Resampling.

    Returns
    -------
    ndarray, same shape and dtype
        Pixel ``(u, v)`` holds what an ideal pinhole camera with ``K`` would see there; areas
        that the lens did not image are black.
    """
    import cv2

    img = check_image(image)
    if interpolation not in _INTERPOLATION:
        raise ConfigError(
            f"interpolation: expected one of {sorted(_INTERPOLATION)}, got {interpolation!r}"
        )
    h, w = img.shape[:2]
    mx, my = cv2.initUndistortRectifyMap(
        camera.matrix, camera.dist_coeffs, None, camera.matrix, (w, h), cv2.CV_32FC1
    )
    return cv2.remap(img, mx, my, _INTERPOLATION[interpolation])


def calibrate_intrinsics(
    object_points,
    image_points: Sequence,
    image_size: tuple[int, int],
    *,
    fix_k3: bool = True,
    tangential: bool = True,
) -> tuple[CameraIntrinsics, float]:
    """Camera intrinsics from several views of a planar board (``cv2.calibrateCamera``).

    Parameters
    ----------
    object_points : array-like of shape (n, 2) or (n, 3)
        Board points in mm (z = 0 if 2-D), the same for every view.
    image_points : sequence of array-like of shape (n, 2)
        Detected points per view, px, in the order of ``object_points``; at least 3 views.
    image_size : (int, int)
        ``(height, width)`` in px.
    fix_k3 : bool, default=True
        Keep ``k3 = 0`` (recommended unless the lens is wide-angle).
    tangential : bool, default=True
        Estimate ``p1, p2``; otherwise they stay 0.

    Returns
    -------
    camera : CameraIntrinsics
    rms_px : float
        RMS reprojection error over all views, px.
    """
    import cv2

    obj = check_points(object_points, "object_points", dims=(2, 3))
    if obj.shape[1] == 2:
        obj = np.c_[obj, np.zeros(len(obj))]
    if len(obj) < 6:
        raise DataError(f"object_points: need at least 6 board points, got {len(obj)}")
    views = [check_points(v, f"image_points[{i}]") for i, v in enumerate(image_points)]
    if len(views) < 3:
        raise DataError(f"image_points: need at least 3 views, got {len(views)}")
    for i, v in enumerate(views):
        if len(v) != len(obj):
            raise DataError(
                f"image_points[{i}]: expected {len(obj)} points (as object_points), got {len(v)}"
            )
    h, w = check_size(image_size, "image_size")
    flags = (cv2.CALIB_FIX_K3 if fix_k3 else 0) | (0 if tangential else cv2.CALIB_ZERO_TANGENT_DIST)
    rms, k, d, _, _ = cv2.calibrateCamera(
        [obj.astype(np.float32)] * len(views),
        [v.astype(np.float32).reshape(-1, 1, 2) for v in views],
        (w, h),
        None,
        None,
        flags=flags,
    )
    return CameraIntrinsics.from_matrix(k, d), float(rms)
