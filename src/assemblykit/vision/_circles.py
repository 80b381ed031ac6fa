"""Circle centres on a calibration board (seed 003 §3.1.1, Fig. 3).

Pixel convention used throughout :mod:`assemblykit.vision`: a point is ``(u, v)`` in px, ``u``
along image columns (to the right), ``v`` along rows (downwards), and integer coordinates are
pixel *centres* (OpenCV's convention): pixel ``image[i, j]`` covers ``u in [j - 0.5, j + 0.5]``.

Three centre estimators, chosen by name. All start from edge points or contours:

- ``"edge_mean"`` (seed 003 §3.1.1 literally): Canny edges, grouped per closed contour, each
  edge pixel moved to the gradient peak along its gradient (sub-pixel); the centre is the
  mean of those points. The mean weights the rim by how densely Canny samples it, which is
  not uniform on the pixel grid, so it stays ~0.1-0.3 px off on a 30 px circle.
- ``"edges"`` (default): the same sub-pixel edge points, centre of a least-squares ellipse
  through them (``cv2.fitEllipse``): ~0.01 px on the same circle.
- ``"moments"``: Otsu threshold, contours, centroid ``(M10 / M00, M01 / M00)`` of the contour
  polygon (the same moments as seed 003 Eq. 3): ~0.05-0.08 px, the contour runs through
  boundary pixel centres and ignores the anti-aliased grey levels.

All three keep only blobs whose equivalent radius ``sqrt(area / pi)`` lies in
``[min_radius_px, max_radius_px]`` and whose circularity ``4 pi area / perimeter**2`` is at
least ``min_circularity`` (1 for a disc, ~0.98 for a digitised one, 0.84 for a 2:1 ellipse,
0.785 for a square; the perimeter is measured on the contour simplified to 1 px).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from assemblykit.errors import ConfigError, DataError
from assemblykit.vision._checks import check_image, check_points, to_gray


@dataclass(frozen=True)
class Blob:
    """A closed, roughly circular image region.

    Attributes
    ----------
    centre : ndarray of shape (2,)
        Sub-pixel centre ``(u, v)`` in px.
    radius : float
        Equivalent radius ``sqrt(area / pi)`` in px.
    area : float
        Area enclosed by the outer contour in px².
    circularity : float
        ``4 pi area / perimeter**2``, 1 for an ideal disc.
    """

    centre: np.ndarray
    radius: float
    area: float
    circularity: float


# Edge pixels within this many px of a contour count as that contour's edge points.
_EDGE_BAND_PX = 2


def _contour_shape(contour: np.ndarray) -> tuple[float, float, float]:
    import cv2

    area = float(cv2.contourArea(contour))
    # The perimeter of the raw pixel chain counts the staircase of a digitised curve (a disc
    # of radius 25 px would score 0.88); a polygon within 1 px of the chain removes it (0.985).
    perimeter = float(cv2.arcLength(cv2.approxPolyDP(contour, 1.0, True), True))
    circ = 4.0 * math.pi * area / perimeter**2 if perimeter > 0 else 0.0
    return area, math.sqrt(max(area, 0.0) / math.pi), circ


def _edge_contours(gray: np.ndarray, canny_thresholds: tuple[float, float]):
    """Canny edges, the contours of the edge map (gaps of one pixel closed) and the gradient."""
    import cv2

    lo, hi = canny_thresholds
    edges = cv2.Canny(gray, lo, hi, L2gradient=True)
    closed = cv2.morphologyEx(edges, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    contours, _ = cv2.findContours(closed, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    g = gray.astype(np.float32)
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3)
    return _EdgeMap(edges=edges, gx=gx, gy=gy, mag=np.hypot(gx, gy)), contours


@dataclass(frozen=True)
class _EdgeMap:
    edges: np.ndarray  # (H, W) uint8, Canny output
    gx: np.ndarray  # (H, W) float32 Sobel derivatives
    gy: np.ndarray
    mag: np.ndarray


def _bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    h, w = img.shape
    u = np.clip(u, 0, w - 1.000001)
    v = np.clip(v, 0, h - 1.000001)
    u0, v0 = np.floor(u).astype(int), np.floor(v).astype(int)
    a, b = u - u0, v - v0
    return (
        img[v0, u0] * (1 - a) * (1 - b)
        + img[v0, u0 + 1] * a * (1 - b)
        + img[v0 + 1, u0] * (1 - a) * b
        + img[v0 + 1, u0 + 1] * a * b
    )


def _subpixel_edges(em: _EdgeMap, uu: np.ndarray, vv: np.ndarray) -> np.ndarray:
    """Move each Canny pixel to the gradient-magnitude peak along its gradient direction.

    A parabola through the magnitude one pixel before, at and after the pixel along the
    gradient puts the edge where the intensity step really is (Devernay's sub-pixel Canny);
    without it the edge-point mean keeps up to ~0.3 px of the pixel grid's quantisation.
    """
    gx, gy = em.gx[vv, uu].astype(np.float64), em.gy[vv, uu].astype(np.float64)
    norm = np.hypot(gx, gy)
    norm[norm == 0] = 1.0
    nx, ny = gx / norm, gy / norm
    m0 = em.mag[vv, uu].astype(np.float64)
    mp = _bilinear(em.mag, uu + nx, vv + ny)
    mm = _bilinear(em.mag, uu - nx, vv - ny)
    denom = mm - 2.0 * m0 + mp
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(denom < 0, 0.5 * (mm - mp) / denom, 0.0)
    delta = np.clip(delta, -0.5, 0.5)
    return np.c_[uu + delta * nx, vv + delta * ny]


def _contour_edge_points(contour: np.ndarray, em: _EdgeMap) -> np.ndarray | None:
    """Sub-pixel Canny edge points lying on ``contour``, shape ``(m, 2)``."""
    import cv2

    edges = em.edges
    x, y, w, h = cv2.boundingRect(contour)
    b = _EDGE_BAND_PX + 1
    x0, y0 = max(x - b, 0), max(y - b, 0)
    x1, y1 = min(x + w + b, edges.shape[1]), min(y + h + b, edges.shape[0])
    band = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.drawContours(band, [contour - [x0, y0]], -1, 255, thickness=2 * _EDGE_BAND_PX + 1)
    vv, uu = np.nonzero((band > 0) & (edges[y0:y1, x0:x1] > 0))
    if uu.size < 8:
        return None
    return _subpixel_edges(em, uu + x0, vv + y0)


def _centre_edge_mean(contour: np.ndarray, em: _EdgeMap) -> np.ndarray | None:
    """Mean of the edge points on ``contour``, as seed 003 §3.1.1 does."""
    pts = _contour_edge_points(contour, em)
    return None if pts is None else pts.mean(axis=0)


def _centre_edge_ellipse(contour: np.ndarray, em: _EdgeMap) -> np.ndarray | None:
    """Centre of the least-squares ellipse through the edge points on ``contour``.

    Unlike the plain mean, the fitted centre does not depend on how densely Canny samples
    each part of the rim (8-connected chains put more pixels per mm along the axes than
    along the diagonals), which leaves the mean up to ~0.3 px off on a 30 px circle.
    """
    import cv2

    pts = _contour_edge_points(contour, em)
    if pts is None:
        return None
    (cu, cv), _, _ = cv2.fitEllipse(pts.astype(np.float32))
    return np.array([cu, cv], dtype=np.float64)


def _centre_contour_moments(contour: np.ndarray, _edges) -> np.ndarray | None:
    """Centroid of the contour polygon, ``(M10 / M00, M01 / M00)`` (seed 003 Eq. 3)."""
    import cv2

    m = cv2.moments(contour)
    if m["m00"] <= 0:
        return None
    return np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])


def _threshold_contours(gray: np.ndarray):
    """Contours of the Otsu-thresholded image, outer boundaries and holes alike.

    With holes included, dark circles on a light board and light circles on a dark one are
    both found, so no polarity needs choosing.
    """
    import cv2

    _, binary = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    contours, _ = cv2.findContours(binary, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    return contours


# Name -> (contour extraction, centre estimator); a new estimator is one entry here.
_METHODS: dict[str, tuple[str, Callable]] = {
    "edges": ("edges", _centre_edge_ellipse),
    "edge_mean": ("edges", _centre_edge_mean),
    "moments": ("threshold", _centre_contour_moments),
}


def find_circular_blobs(
    image,
    *,
    method: str = "edges",
    min_radius_px: float = 3.0,
    max_radius_px: float | None = None,
    min_circularity: float = 0.9,
    blur_sigma: float = 1.0,
    canny_thresholds: tuple[float, float] = (20.0, 60.0),
) -> list[Blob]:
    """All circular blobs in ``image``, largest first.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3) RGB or (H, W), uint8
        The image.
    method : {"edges", "edge_mean", "moments"}, default="edges"
        Centre estimator (see the module docstring).
    min_radius_px, max_radius_px : float, default=3.0 and None
        Range of the equivalent radius in px; ``None`` means half the shorter image side.
    min_circularity : float, default=0.9
        Smallest ``4 pi area / perimeter**2`` accepted.
    blur_sigma : float, default=1.0
        Gaussian pre-blur in px against noise (0 disables).
    canny_thresholds : (float, float), default=(20.0, 60.0)
        Hysteresis thresholds on the L2 Sobel gradient magnitude ("edges" only).

    Returns
    -------
    list of Blob
        Concentric duplicates (the inner and outer contour of one edge ring) are merged,
        keeping the outer one.
    """
    import cv2

    if method not in _METHODS:
        raise ConfigError(f"method: expected one of {sorted(_METHODS)}, got {method!r}")
    if not 0.0 < float(min_circularity) <= 1.0:
        raise ConfigError(f"min_circularity: expected a value in (0, 1], got {min_circularity!r}")
    try:
        lo, hi = (float(t) for t in canny_thresholds)
    except (TypeError, ValueError):
        lo = hi = -1.0
    if not 0.0 <= lo <= hi:
        raise ConfigError(
            f"canny_thresholds: expected (low, high) with 0 <= low <= high, got {canny_thresholds!r}"
        )
    gray = to_gray(check_image(image))
    r_max = 0.5 * min(gray.shape) if max_radius_px is None else float(max_radius_px)
    if not 0.0 <= float(min_radius_px) < r_max:
        raise ConfigError(
            f"min_radius_px/max_radius_px: expected 0 <= min < max, got {min_radius_px}, {r_max}"
        )
    if blur_sigma and blur_sigma > 0:
        gray = cv2.GaussianBlur(gray, (0, 0), float(blur_sigma))
    source, centre_of = _METHODS[method]
    if source == "edges":
        edge_map, contours = _edge_contours(gray, (lo, hi))
    else:
        edge_map, contours = None, _threshold_contours(gray)

    blobs: list[Blob] = []
    for contour in contours:
        if len(contour) < 8:
            continue
        area, radius, circ = _contour_shape(contour)
        if not (min_radius_px <= radius <= r_max) or circ < min_circularity:
            continue
        centre = centre_of(contour, edge_map)
        if centre is not None:
            blobs.append(Blob(centre=centre, radius=radius, area=area, circularity=circ))
    blobs.sort(key=lambda b: -b.area)
    kept: list[Blob] = []
    for b in blobs:
        if all(np.hypot(*(b.centre - k.centre)) > 0.5 * k.radius for k in kept):
            kept.append(b)
    return kept


def sort_grid(points, grid_shape: tuple[int, int]) -> np.ndarray:
    """Order points of a ``rows x cols`` grid row-major: top row first, left to right.

    "Top" is the smallest ``v``. The board must be roughly upright in the image: each row's
    spread in ``v`` must be smaller than the gap to the next row (with equal spacing, a tilt up
    to ``atan(1 / (2 (cols - 1)))``, 14° for a 3x3 board), else a DataError.

    Parameters
    ----------
    points : array-like of shape (rows * cols, 2)
        Points ``(u, v)`` in px, any order.
    grid_shape : (int, int)
        ``(rows, cols)``.

    Returns
    -------
    ndarray of shape (rows * cols, 2)
    """
    pts = check_points(points, "points")
    rows, cols = (int(g) for g in grid_shape)
    if rows < 1 or cols < 1 or rows * cols != len(pts):
        raise DataError(f"grid_shape {grid_shape}: does not match {len(pts)} points")
    by_v = pts[np.argsort(pts[:, 1], kind="stable")].reshape(rows, cols, 2)
    # Rows are only well defined if each row's spread in v is smaller than the gaps between
    # rows; with equal spacing that allows a tilt up to atan(1 / (2 (cols - 1))).
    spread = np.ptp(by_v[:, :, 1], axis=1).max()
    gaps = by_v[1:, :, 1].min(axis=1) - by_v[:-1, :, 1].max(axis=1)
    if rows > 1 and gaps.min() <= spread:
        raise DataError(
            "sort_grid: grid rows are not separated in v; the board is tilted too far "
            f"(> ~{np.degrees(np.arctan(0.5 / max(cols - 1, 1))):.0f}° for {cols} columns)"
        )
    order = np.argsort(by_v[:, :, 0], axis=1, kind="stable")
    return np.take_along_axis(by_v, order[:, :, None], axis=1).reshape(-1, 2)


def find_circles(
    image,
    n_expected: int | None = None,
    *,
    grid_shape: tuple[int, int] | None = None,
    method: str = "edges",
    **blob_params,
) -> np.ndarray:
    """Sub-pixel centres of the circles in ``image``, in grid order.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3) RGB or (H, W), uint8
        The image of the board.
    n_expected : int, optional
        Number of circles that must be found (9 for seed 003's board); a different count is
        a :class:`~assemblykit.errors.DataError` (adjust the radius range or thresholds).
    grid_shape : (int, int), optional
        ``(rows, cols)`` of the board; the centres come back row-major (see
        :func:`sort_grid`). Defaults to a square grid when ``n_expected`` is a square
        number (3x3 for 9); otherwise the centres are sorted by ``v`` (top to bottom).
    method : {"edges", "edge_mean", "moments"}, default="edges"
        Centre estimator (see :mod:`assemblykit.vision._circles`).
    **blob_params
        Passed on to :func:`find_circular_blobs` (radius range, circularity, blur, thresholds).

    Returns
    -------
    ndarray of shape (n, 2), float64
        Centres ``(u, v)`` in px.
    """
    blobs = find_circular_blobs(image, method=method, **blob_params)
    if not blobs:
        raise DataError(
            "find_circles: no circle found (check contrast, radius range and thresholds)"
        )
    centres = np.array([b.centre for b in blobs])
    if n_expected is not None and len(centres) != int(n_expected):
        radii = ", ".join(f"{b.radius:.1f}" for b in blobs[:12])
        raise DataError(
            f"find_circles: expected {n_expected} circles, found {len(centres)} "
            f"(radii px: {radii}); adjust min_radius_px/max_radius_px/min_circularity"
        )
    if grid_shape is None and n_expected is not None:
        k = math.isqrt(int(n_expected))
        grid_shape = (k, k) if k * k == int(n_expected) else None
    if grid_shape is not None:
        return sort_grid(centres, grid_shape)
    return centres[np.argsort(centres[:, 1], kind="stable")]
