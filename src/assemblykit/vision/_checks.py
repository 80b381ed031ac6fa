"""Input validation shared by the vision modules (one clear error per bad input)."""

from __future__ import annotations

import numpy as np

from assemblykit.errors import ConfigError, DataError


def check_image(image, name: str = "image", *, allow_gray: bool = True) -> np.ndarray:
    """Return ``image`` as a C-contiguous uint8 array ``(H, W, 3)`` RGB or ``(H, W)`` gray."""
    arr = np.asarray(image)
    if arr.dtype != np.uint8:
        raise DataError(f"{name}: expected dtype uint8 (0..255), got {arr.dtype}")
    ok_rgb = arr.ndim == 3 and arr.shape[2] == 3
    ok_gray = allow_gray and arr.ndim == 2
    if not (ok_rgb or ok_gray):
        form = "(H, W, 3) RGB or (H, W) gray" if allow_gray else "(H, W, 3) RGB"
        raise DataError(f"{name}: expected shape {form}, got {arr.shape}")
    if arr.shape[0] < 2 or arr.shape[1] < 2:
        raise DataError(f"{name}: image is too small ({arr.shape[0]}x{arr.shape[1]} px)")
    return np.ascontiguousarray(arr)


def to_gray(image: np.ndarray) -> np.ndarray:
    """RGB uint8 -> gray uint8 (ITU-R 601 weights, as ``cv2.COLOR_RGB2GRAY``)."""
    import cv2

    if image.ndim == 2:
        return image
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)


def check_points(points, name: str, *, dims: tuple[int, ...] = (2,)) -> np.ndarray:
    """Return ``points`` as float64 ``(n, d)`` with ``d`` in ``dims``; a single point may be 1-D."""
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] in dims:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] not in dims:
        want = " or ".join(f"(n, {d})" for d in dims)
        raise DataError(f"{name}: expected an array shaped {want}, got {np.shape(points)}")
    if not np.all(np.isfinite(arr)):
        raise DataError(f"{name}: contains NaN or infinite values")
    return arr


def check_positive(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a positive number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise ConfigError(f"{name}: expected a positive number, got {value!r}")
    return v


def check_size(size, name: str) -> tuple[int, int]:
    """``size`` as ``(height, width)`` of positive ints; an int means a square."""
    if isinstance(size, int | np.integer):
        size = (int(size), int(size))
    try:
        h, w = (int(s) for s in size)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected (height, width) in px, got {size!r}") from None
    if h <= 0 or w <= 0 or (h, w) != tuple(size):
        raise ConfigError(f"{name}: expected positive integer (height, width) in px, got {size!r}")
    return h, w
