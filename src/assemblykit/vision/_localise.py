"""Connector localisation and yaw without training (seed 001 §4.4, seed 003 §3.1.2).

Yaw convention. Angles are in degrees in ``[-180, 180)``, measured in the image from the
``+u`` axis towards ``+v`` (clockwise as the image is displayed, since ``v`` runs down). Three
markers ``T1, T2, T3`` (seed 003 Fig. 4c) define the connector's orientation: ``T1 T2`` is the
base and ``T3`` the apex. Yaw 0 is the pose with the base parallel to ``+u`` and the apex on the
``-v`` side of it (above it on screen); rotating the connector by ``+a`` adds ``a``.

The 180° disambiguation (seed 003 Eq. 4). The base line alone gives the angle only modulo
180°: ``alpha = arctan(dv / du)`` in ``[-90, 90)``. With ``d = (cos alpha, sin alpha)`` the sign
of the cross product ``phi = d x (T3 - T1)`` says on which side of the directed base the apex
lies; at yaw 0 it is negative (apex at smaller ``v``), so ``theta = alpha`` if ``phi < 0`` and
``alpha + 180`` otherwise. This is Eq. 4 with its sign of ``phi`` fixed for image axes
(``v`` down) and for a base direction chosen by the angle rather than by marker labels.

Which marker is which. With three markers of one colour the base is the pair farthest apart,
so the pattern must have a unique longest side (an isosceles triangle with apex angle > 60°,
as three pins on a circle with one gap). With one HSV range per marker the colours label them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from assemblykit.errors import ConfigError, DataError
from assemblykit.vision._checks import check_image, check_points
from assemblykit.vision._circles import Blob, find_circular_blobs


def locate_connector(
    image,
    *,
    min_radius_px: float = 5.0,
    max_radius_px: float | None = None,
    min_circularity: float = 0.85,
    method: str = "edges",
    **blob_params,
) -> Blob:
    """Centre of the largest circular blob: a round connector face seen from above.

    Edges/contours as in :func:`~assemblykit.vision.find_circular_blobs`; among the closed
    contours that pass the radius range and the circularity filter ``4 pi A / P² >=
    min_circularity``, the one enclosing the largest area wins. Training-free, as seed 001's
    block-wise edge detection.

    Returns
    -------
    Blob
        ``centre`` ``(u, v)`` px (sub-pixel), ``radius`` px, ``area`` px², ``circularity``.
    """
    blobs = find_circular_blobs(
        image,
        method=method,
        min_radius_px=min_radius_px,
        max_radius_px=max_radius_px,
        min_circularity=min_circularity,
        **blob_params,
    )
    if not blobs:
        raise DataError(
            "locate_connector: no circular blob found (check radius range and min_circularity)"
        )
    return blobs[0]


@dataclass(frozen=True)
class HSVRange:
    """Inclusive HSV box on OpenCV's scale: H in [0, 180), S and V in [0, 255].

    ``lower[0] > upper[0]`` wraps the hue through 0 (reds: e.g. H from 170 to 10).
    """

    lower: tuple[int, int, int]
    upper: tuple[int, int, int]

    def __post_init__(self):
        lo, hi = (tuple(int(x) for x in np.ravel(b)) for b in (self.lower, self.upper))
        if len(lo) != 3 or len(hi) != 3:
            raise ConfigError(
                f"HSVRange: expected (h, s, v) bounds, got {self.lower}, {self.upper}"
            )
        if not (0 <= lo[0] < 180 and 0 <= hi[0] < 180):
            raise ConfigError(f"HSVRange: hue bounds must lie in [0, 180), got {lo[0]}, {hi[0]}")
        for k in (1, 2):
            if not (0 <= lo[k] <= hi[k] <= 255):
                raise ConfigError(
                    f"HSVRange: {'SV'[k - 1]} bounds must satisfy 0 <= lower <= upper <= 255, "
                    f"got {lo[k]}, {hi[k]}"
                )
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)

    @classmethod
    def coerce(cls, value) -> HSVRange:
        """An ``HSVRange`` or a pair ``((h, s, v), (h, s, v))``."""
        if isinstance(value, cls):
            return value
        try:
            lo, hi = value
        except (TypeError, ValueError):
            raise ConfigError(
                f"HSV range: expected HSVRange or ((h, s, v), (h, s, v)), got {value!r}"
            ) from None
        return cls(lo, hi)


def hsv_mask(image, hsv_range, *, open_ksize: int = 3) -> np.ndarray:
    """Binary mask (uint8 0/255, ``(H, W)``) of the pixels inside ``hsv_range``.

    RGB -> HSV, threshold, then a morphological opening with an ``open_ksize`` square
    (seed 003 §3.1.2) to drop isolated pixels; 0 or 1 disables the opening.
    """
    import cv2

    img = check_image(image, allow_gray=False)
    rng = HSVRange.coerce(hsv_range)
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)
    lo, hi = np.array(rng.lower, np.uint8), np.array(rng.upper, np.uint8)
    if rng.lower[0] <= rng.upper[0]:
        mask = cv2.inRange(hsv, lo, hi)
    else:
        mask = cv2.inRange(hsv, lo, np.array([179, hi[1], hi[2]], np.uint8)) | cv2.inRange(
            hsv, np.array([0, lo[1], lo[2]], np.uint8), hi
        )
    if open_ksize and open_ksize > 1:
        kernel = np.ones((int(open_ksize), int(open_ksize)), np.uint8)
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
    return mask


def marker_centroids(
    image, hsv_range, n_markers: int, *, open_ksize: int = 3, min_area_px: float = 4.0
) -> np.ndarray:
    """Centroids of the ``n_markers`` largest regions of one colour (seed 003 Eq. 3).

    The regions are the outer contours of :func:`hsv_mask`; each centroid is
    ``(M10 / M00, M01 / M00)`` of the region's pixels, px.

    Returns
    -------
    ndarray of shape (n_markers, 2)
        Largest region first.
    """
    import cv2

    mask = hsv_mask(image, hsv_range, open_ksize=open_ksize)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    found = []
    for c in contours:
        x, y, w, h = cv2.boundingRect(c)
        region = np.zeros((h, w), np.uint8)
        cv2.drawContours(region, [c - [x, y]], -1, 1, thickness=cv2.FILLED)
        region &= (mask[y : y + h, x : x + w] > 0).astype(np.uint8)
        m = cv2.moments(region, binaryImage=True)
        if m["m00"] >= min_area_px:
            found.append((m["m00"], m["m10"] / m["m00"] + x, m["m01"] / m["m00"] + y))
    if len(found) < n_markers:
        raise DataError(
            f"marker_centroids: expected {n_markers} marker regions in HSV range "
            f"{HSVRange.coerce(hsv_range)}, found {len(found)}"
        )
    found.sort(key=lambda t: -t[0])
    return np.array([[u, v] for _, u, v in found[:n_markers]])


def order_markers(centroids) -> np.ndarray:
    """``(T1, T2, T3)`` from three unlabelled markers: the farthest pair is the base."""
    pts = check_points(centroids, "centroids")
    if len(pts) != 3:
        raise DataError(f"order_markers: expected 3 markers, got {len(pts)}")
    pairs = [(0, 1, 2), (0, 2, 1), (1, 2, 0)]
    lengths = [np.hypot(*(pts[i] - pts[j])) for i, j, _ in pairs]
    i, j, k = pairs[int(np.argmax(lengths))]
    return pts[[i, j, k]]


def yaw_from_markers(t1, t2, t3=None) -> float:
    """Yaw in degrees from the base ``T1 T2`` and apex ``T3`` (seed 003 Eq. 4).

    Without ``T3`` the base is taken as directed from ``T1`` to ``T2`` (labelled markers).
    See the module docstring for the convention and the 180° disambiguation.
    """
    p1, p2 = (check_points(t, "marker")[0] for t in (t1, t2))
    du, dv = p2 - p1
    if math.hypot(du, dv) < 1e-9:
        raise DataError("yaw_from_markers: T1 and T2 coincide")
    if t3 is None:
        theta = math.degrees(math.atan2(dv, du))
    else:
        p3 = check_points(t3, "marker")[0]
        # Base angle modulo 180 (the arctan of Eq. 4), folded into [-90, 90).
        alpha = (math.degrees(math.atan2(dv, du)) + 90.0) % 180.0 - 90.0
        a = math.radians(alpha)
        phi = math.cos(a) * (p3[1] - p1[1]) - math.sin(a) * (p3[0] - p1[0])
        if abs(phi) < 1e-9 * math.hypot(du, dv) ** 2:
            raise DataError("yaw_from_markers: T3 lies on the line T1 T2; the side is undefined")
        theta = alpha if phi < 0 else alpha + 180.0
    return (theta + 180.0) % 360.0 - 180.0


def estimate_yaw(
    image,
    marker_hsv_ranges,
    *,
    n_markers: int = 3,
    open_ksize: int = 3,
    min_area_px: float = 4.0,
) -> float:
    """Connector yaw in degrees, ``[-180, 180)``, from coloured markers (seed 003 §3.1.2).

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8 RGB
        The connector, ideally cropped to it (:func:`~assemblykit.vision.crop_roi`), so that
        no other region of the marker colour is larger than a marker.
    marker_hsv_ranges : HSVRange or ((h, s, v), (h, s, v)), or a sequence of them
        One range: ``n_markers`` markers of that colour (unlabelled; for 3 the farthest pair
        is the base). One range per marker: the ``i``-th range finds ``T(i+1)``, largest
        region of that colour. With two labelled markers yaw is the direction ``T1 -> T2``.
    n_markers : {2, 3}, default=3
        Markers on the connector.
    open_ksize : int, default=3
        Morphological opening of each mask.
    min_area_px : float, default=4.0
        Smaller regions are ignored.

    Returns
    -------
    float
        Yaw in degrees (module docstring: convention and 180° disambiguation).
    """
    if n_markers not in (2, 3):
        raise ConfigError(f"n_markers: expected 2 or 3, got {n_markers!r}")
    ranges: Sequence
    if isinstance(marker_hsv_ranges, HSVRange) or (
        len(marker_hsv_ranges) == 2 and np.ndim(marker_hsv_ranges[0]) == 1
    ):
        ranges = [marker_hsv_ranges]
    else:
        ranges = list(marker_hsv_ranges)
    if len(ranges) == 1:
        if n_markers == 2:
            raise ConfigError("estimate_yaw: two markers need two colours (their order is the yaw)")
        pts = order_markers(
            marker_centroids(image, ranges[0], 3, open_ksize=open_ksize, min_area_px=min_area_px)
        )
    elif len(ranges) == n_markers:
        pts = np.vstack(
            [
                marker_centroids(image, r, 1, open_ksize=open_ksize, min_area_px=min_area_px)
                for r in ranges
            ]
        )
    else:
        raise ConfigError(
            f"marker_hsv_ranges: expected 1 range or {n_markers} (one per marker), got {len(ranges)}"
        )
    return yaw_from_markers(*pts)
