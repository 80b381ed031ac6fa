"""Plane-to-plane homography image -> world (seed 003 §3.1.1, Eq. 2).

Seed 003 writes Eq. 2 with row vectors, ``P H = R`` (``P`` rows ``[u, v, 1]``, ``R`` rows
``[x, y, 1]``). Here points are column vectors, ``[x, y, 1]^T ~ H [u, v, 1]^T``, so our ``H`` is
the transpose of the paper's; it has 8 degrees of freedom and is scaled to ``H[2, 2] = 1``.
The world plane is the calibration board (z constant, seed 003: the panel height); world
coordinates are in mm, image coordinates in px (see :mod:`assemblykit.vision._circles` for the
pixel convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from assemblykit.errors import DataError
from assemblykit.vision._checks import check_points

_REL_EPS = 1e-10


def _hartley(points: np.ndarray) -> np.ndarray:
    """Similarity that moves the centroid to 0 and the mean distance to sqrt(2) (Hartley 1997)."""
    c = points.mean(axis=0)
    d = np.mean(np.hypot(*(points - c).T))
    s = np.sqrt(2.0) / d
    return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])


def _check_not_collinear(points: np.ndarray, name: str) -> None:
    centred = points - points.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[0] == 0 or sv[1] / sv[0] < 1e-9:
        raise DataError(f"{name}: points are collinear (or coincide); a homography needs a plane")


def _scale(h: np.ndarray) -> np.ndarray:
    return h / h[2, 2] if abs(h[2, 2]) > _REL_EPS * np.abs(h).max() else h / np.linalg.norm(h)


def apply_homography(h, points) -> np.ndarray:
    """Map points through a homography.

    Parameters
    ----------
    h : array-like of shape (3, 3)
        Homography, column-vector convention.
    points : array-like of shape (n, 2) or (2,)
        Points in the source plane.

    Returns
    -------
    ndarray of shape (n, 2)
        Points in the target plane.
    """
    h = np.asarray(h, dtype=np.float64)
    if h.shape != (3, 3) or not np.all(np.isfinite(h)):
        raise DataError(f"h: expected a finite (3, 3) homography, got shape {h.shape}")
    pts = check_points(points, "points")
    p = pts @ h[:, :2].T + h[:, 2]
    w = p[:, 2]
    if np.any(np.abs(w) < _REL_EPS * np.abs(p).max(axis=1).clip(min=1.0)):
        raise DataError(
            "apply_homography: a point maps to infinity (it lies on the vanishing line)"
        )
    return p[:, :2] / w[:, None]


def _check_pairs(src, dst) -> tuple[np.ndarray, np.ndarray]:
    src = check_points(src, "image_points")
    dst = check_points(dst, "world_points")
    if len(src) != len(dst):
        raise DataError(
            f"image_points and world_points: expected as many points, got {len(src)} and {len(dst)}"
        )
    if len(src) < 4:
        raise DataError(f"fit_homography: needs at least 4 correspondences, got {len(src)}")
    _check_not_collinear(src, "image_points")
    _check_not_collinear(dst, "world_points")
    return src, dst


def fit_homography(image_points, world_points, *, refine: bool = False) -> np.ndarray:
    """Homography from >= 4 point correspondences by the normalised DLT (seed 003 Eq. 2).

    Both point sets are first normalised (Hartley: centroid at the origin, mean distance
    sqrt(2)), which keeps the 2n x 9 DLT system well conditioned when px and mm differ by
    orders of magnitude; ``H`` is the right singular vector of the smallest singular value,
    de-normalised. With exact correspondences it is the exact homography (``cv2.findHomography``
    agrees to ~1e-10).

    Parameters
    ----------
    image_points : array-like of shape (n, 2)
        Source points ``(u, v)`` in px, ``n >= 4``, not all on one line.
    world_points : array-like of shape (n, 2)
        Target points ``(x, y)`` in mm on the board plane.
    refine : bool, default=False
        Polish the DLT solution by Levenberg-Marquardt on the transfer error in the world
        plane (mm), what ``cv2.findHomography`` does after its DLT; helps only with noisy
        points.

    Returns
    -------
    ndarray of shape (3, 3)
        ``H`` with ``[x, y, 1]^T ~ H [u, v, 1]^T``, scaled to ``H[2, 2] = 1``.
    """
    src, dst = _check_pairs(image_points, world_points)
    ts, td = _hartley(src), _hartley(dst)
    s = src @ ts[:2, :2].T + ts[:2, 2]
    d = dst @ td[:2, :2].T + td[:2, 2]
    n = len(s)
    a = np.zeros((2 * n, 9))
    one = np.ones(n)
    a[0::2, 0:3] = -np.c_[s, one]
    a[0::2, 6:9] = d[:, :1] * np.c_[s, one]
    a[1::2, 3:6] = -np.c_[s, one]
    a[1::2, 6:9] = d[:, 1:2] * np.c_[s, one]
    _, sv, vt = np.linalg.svd(a)
    # A unique homography leaves a one-dimensional null space: the second-smallest singular
    # value must stay clear of zero (it vanishes when e.g. three of four points are collinear).
    if n == 4:
        sv = np.r_[sv, 0.0]
    if sv[-2] < 1e-8 * sv[0]:
        raise DataError("fit_homography: degenerate configuration (three or more points collinear)")
    hn = vt[-1].reshape(3, 3)
    h = np.linalg.solve(td, hn @ ts)
    h = _scale(h)
    if abs(np.linalg.det(h)) < 1e-12 * np.abs(h).max() ** 3:
        raise DataError("fit_homography: the fitted homography is singular (degenerate points)")
    if refine:
        h = _refine(h, src, dst)
    return h


def _refine(h: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    from scipy.optimize import least_squares

    def residual(p):
        hh = np.r_[p, 1.0].reshape(3, 3)
        q = src @ hh[:, :2].T + hh[:, 2]
        return (q[:, :2] / q[:, 2:3] - dst).ravel()

    if len(src) == 4:
        return h
    sol = least_squares(residual, h.ravel()[:8], method="lm", xtol=1e-14, ftol=1e-14)
    return np.r_[sol.x, 1.0].reshape(3, 3)


@dataclass(frozen=True)
class ReprojectionError:
    """Transfer error of a homography on its correspondences, in target units (mm).

    Attributes
    ----------
    per_point : ndarray of shape (n,)
        Euclidean distance between ``H(image_point)`` and ``world_point``.
    mean, rms, max : float
        Summaries of ``per_point``.
    """

    per_point: np.ndarray
    mean: float
    rms: float
    max: float

    def as_dict(self) -> dict[str, float]:
        return {"mean": self.mean, "rms": self.rms, "max": self.max, "n": len(self.per_point)}


def reprojection_error(h, image_points, world_points) -> ReprojectionError:
    """Distances ``|H(image_points) - world_points|`` (mm for an image -> world ``H``)."""
    src = check_points(image_points, "image_points")
    dst = check_points(world_points, "world_points")
    if len(src) != len(dst):
        raise DataError(
            f"image_points and world_points: expected as many points, got {len(src)} and {len(dst)}"
        )
    e = np.hypot(*(apply_homography(h, src) - dst).T)
    return ReprojectionError(
        per_point=e, mean=float(e.mean()), rms=float(np.sqrt(np.mean(e**2))), max=float(e.max())
    )
