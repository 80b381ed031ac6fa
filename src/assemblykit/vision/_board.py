"""Calibration board of seed 003 Fig. 3: circles on a grid at known mm positions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from assemblykit.errors import ConfigError, DataError
from assemblykit.vision._camera import CameraIntrinsics, undistort_points
from assemblykit.vision._checks import check_points, check_positive
from assemblykit.vision._circles import find_circles
from assemblykit.vision._homography import (
    ReprojectionError,
    apply_homography,
    fit_homography,
    reprojection_error,
)


def board_points(
    grid_shape: tuple[int, int] = (3, 3),
    spacing_mm: float | tuple[float, float] = 30.0,
    origin_mm: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """World centres of a ``rows x cols`` circle grid, row-major, in mm.

    Point ``(r, c)`` is at ``origin + (c * spacing_x, r * spacing_y)``: the row index runs
    along world y, matching :func:`~assemblykit.vision.find_circles`' order when world y points
    "down" in the image.

    Returns
    -------
    ndarray of shape (rows * cols, 2)
    """
    rows, cols = (int(g) for g in grid_shape)
    if rows < 1 or cols < 1:
        raise ConfigError(f"grid_shape: expected (rows, cols) >= 1, got {grid_shape}")
    sx, sy = (spacing_mm, spacing_mm) if np.isscalar(spacing_mm) else spacing_mm
    sx, sy = check_positive(sx, "spacing_mm"), check_positive(sy, "spacing_mm")
    r, c = np.mgrid[0:rows, 0:cols]
    return np.c_[c.ravel() * sx, r.ravel() * sy] + np.asarray(origin_mm, dtype=np.float64)


@dataclass(frozen=True)
class BoardCalibration:
    """Image -> board-plane calibration from one view of the board.

    Attributes
    ----------
    homography : ndarray of shape (3, 3)
        Image px (undistorted if a camera was given) -> world mm.
    image_points : ndarray of shape (n, 2)
        Circle centres used, px (undistorted if a camera was given).
    world_points : ndarray of shape (n, 2)
        Their world positions, mm.
    error : ReprojectionError
        Transfer error on the board points, mm.
    plane_z_mm : float
        Height of the board plane in world coordinates (seed 003: z constant).
    camera : CameraIntrinsics or None
        If set, image points are undistorted with it before the homography.
    """

    homography: np.ndarray
    image_points: np.ndarray
    world_points: np.ndarray
    error: ReprojectionError
    plane_z_mm: float = 0.0
    camera: CameraIntrinsics | None = None

    def as_dict(self) -> dict:
        """Plain values for ``metrics.json``: H, the points and the error summary (mm)."""
        return {
            "homography": self.homography.tolist(),
            "image_points_px": self.image_points.tolist(),
            "world_points_mm": self.world_points.tolist(),
            "error_mm": self.error.as_dict(),
            "plane_z_mm": self.plane_z_mm,
            "camera": None if self.camera is None else self.camera.to_dict(),
        }

    def image_to_world(self, points) -> np.ndarray:
        """Raw image px ``(n, 2)`` -> world ``(x, y)`` mm on the board plane, ``(n, 2)``."""
        pts = check_points(points, "points")
        if self.camera is not None:
            pts = undistort_points(pts, self.camera)
        return apply_homography(self.homography, pts)

    def world_to_image(self, points) -> np.ndarray:
        """World ``(x, y)`` mm -> image px (ideal, undistorted if a camera is set), ``(n, 2)``."""
        return apply_homography(np.linalg.inv(self.homography), points)


def _ellipse_centre_shift(h_world_to_image: np.ndarray, centres_mm, radius_mm: float):
    """Image of each circle's centre minus the centre of the circle's image (an ellipse), px.

    Under perspective the ellipse that a circle projects to is not centred on the projection
    of the circle's centre; detectors find the ellipse centre.
    """
    t = np.linspace(0.0, 2.0 * np.pi, 256, endpoint=False)
    ring = radius_mm * np.c_[np.cos(t), np.sin(t)]
    out = []
    for c in centres_mm:
        x, y = apply_homography(h_world_to_image, c + ring).T
        x1, y1 = np.roll(x, -1), np.roll(y, -1)
        cross = x * y1 - x1 * y
        area = cross.sum() / 2.0
        centroid = np.array([((x + x1) * cross).sum(), ((y + y1) * cross).sum()]) / (6.0 * area)
        out.append(apply_homography(h_world_to_image, c)[0] - centroid)
    return np.array(out)


def calibrate_board(
    image,
    world_points=None,
    *,
    grid_shape: tuple[int, int] = (3, 3),
    plane_z_mm: float = 0.0,
    camera: CameraIntrinsics | None = None,
    refine: bool = False,
    circle_radius_mm: float | None = None,
    **circle_params,
) -> BoardCalibration:
    """Find the board's circles and fit the image -> world homography (seed 003 §3.1.1).

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8
        One view of the board.
    world_points : array-like of shape (rows * cols, 2), optional
        World centres in mm, row-major as :func:`board_points` (default: ``board_points
        (grid_shape)``, 30 mm spacing). ``(n, 3)`` is accepted if z is constant; it sets
        ``plane_z_mm``.
    grid_shape : (int, int), default=(3, 3)
        ``(rows, cols)`` of the board.
    plane_z_mm : float, default=0.0
        Board height in world coordinates.
    camera : CameraIntrinsics, optional
        Undistort the detected centres before fitting.
    refine : bool, default=False
        Levenberg-Marquardt polish of the DLT (see :func:`fit_homography`).
    circle_radius_mm : float, optional
        Radius of the board's circles. If given, the detected centres are corrected for the
        perspective shift of an ellipse centre (the first fit predicts it; then H is fitted
        again); it matters for steep views of large circles.
    **circle_params
        Passed to :func:`~assemblykit.vision.find_circles` (method, radius range, ...).
    """
    rows, cols = (int(g) for g in grid_shape)
    world = board_points(grid_shape) if world_points is None else world_points
    world = check_points(world, "world_points", dims=(2, 3))
    if world.shape[1] == 3:
        z = world[:, 2]
        if np.ptp(z) > 1e-9 * max(1.0, np.abs(z).max()):
            raise DataError("world_points: z must be constant (the board is a plane)")
        plane_z_mm, world = float(z[0]), world[:, :2]
    if len(world) != rows * cols:
        raise DataError(
            f"world_points: expected {rows * cols} points for grid_shape {grid_shape}, got {len(world)}"
        )
    centres = find_circles(image, rows * cols, grid_shape=(rows, cols), **circle_params)
    if camera is not None:
        centres = undistort_points(centres, camera)
    h = fit_homography(centres, world, refine=refine)
    if circle_radius_mm is not None:
        r = check_positive(circle_radius_mm, "circle_radius_mm")
        centres = centres + _ellipse_centre_shift(np.linalg.inv(h), world, r)
        h = fit_homography(centres, world, refine=refine)
    return BoardCalibration(
        homography=h,
        image_points=centres,
        world_points=world,
        error=reprojection_error(h, centres, world),
        plane_z_mm=float(plane_z_mm),
        camera=camera,
    )
