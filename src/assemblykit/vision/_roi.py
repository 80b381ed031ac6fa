"""Region-of-interest crop and resize (seed 003 §3.1.1 Eq. 1 and §3.2.1: crop, 224 x 224)."""

from __future__ import annotations

import numpy as np

from assemblykit.errors import ConfigError, DataError
from assemblykit.vision._checks import check_points, check_size

_BORDERS = ("pad", "shift")
_INTERPOLATION = {"nearest": 0, "linear": 1, "cubic": 2, "area": 3}


def bbox_centre(bbox) -> np.ndarray:
    """Centre ``(u, v)`` of a box ``(x_min, y_min, x_max, y_max)`` (seed 003 Eq. 1)."""
    b = np.asarray(bbox, dtype=np.float64).ravel()
    if b.size != 4 or not np.all(np.isfinite(b)) or b[2] < b[0] or b[3] < b[1]:
        raise DataError(
            f"bbox: expected (x_min, y_min, x_max, y_max) with min <= max, got {bbox!r}"
        )
    return np.array([(b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0])


def roi_box(
    centre, size, image_shape: tuple[int, ...], *, border: str = "pad"
) -> tuple[int, int, int, int]:
    """Integer window ``(x0, y0, x1, y1)`` (half-open) of ``size = (h, w)`` px around ``centre``.

    The window's centre is the pixel nearest to ``centre``, so an odd size centres exactly.
    ``border="pad"`` lets the window run past the image (the crop pads it);
    ``border="shift"`` moves it inside the image (the window must fit in it).
    """
    if border not in _BORDERS:
        raise ConfigError(f"border: expected one of {_BORDERS}, got {border!r}")
    c = check_points(centre, "centre")[0]
    h, w = check_size(size, "size")
    ih, iw = int(image_shape[0]), int(image_shape[1])
    x0 = int(np.floor(c[0] + 0.5)) - w // 2
    y0 = int(np.floor(c[1] + 0.5)) - h // 2
    if border == "shift":
        if h > ih or w > iw:
            raise DataError(f"roi_box: window {h}x{w} px does not fit in the {ih}x{iw} px image")
        x0 = min(max(x0, 0), iw - w)
        y0 = min(max(y0, 0), ih - h)
    return x0, y0, x0 + w, y0 + h


def crop_roi(
    image,
    centre,
    size,
    *,
    output_size=None,
    border: str = "pad",
    pad_value: float = 0,
    interpolation: str = "area",
) -> np.ndarray:
    """Crop a ``size`` window around ``centre`` and optionally resize it.

    Parameters
    ----------
    image : ndarray of shape (H, W) or (H, W, C)
        Image or mask (any dtype; bool is resized as uint8 and returned as bool).
    centre : (float, float)
        ``(u, v)`` px.
    size : int or (int, int)
        Window ``(height, width)`` px.
    output_size : int or (int, int), optional
        Resize the window to ``(height, width)`` (seed 003: 224 x 224); default keeps it.
    border : {"pad", "shift"}, default="pad"
        Outside the image: fill with ``pad_value``, or keep the window inside the image.
    pad_value : float, default=0
        Fill value for ``border="pad"``.
    interpolation : {"area", "linear", "cubic", "nearest"}, default="area"
        Resampling (``"area"`` averages when shrinking; masks should use ``"nearest"``).

    Returns
    -------
    ndarray of shape (out_h, out_w) or (out_h, out_w, C), same dtype as ``image``
    """
    import cv2

    img = np.asarray(image)
    if img.ndim not in (2, 3) or img.shape[0] < 1 or img.shape[1] < 1:
        raise DataError(f"image: expected shape (H, W) or (H, W, C), got {img.shape}")
    if interpolation not in _INTERPOLATION:
        raise ConfigError(
            f"interpolation: expected one of {sorted(_INTERPOLATION)}, got {interpolation!r}"
        )
    x0, y0, x1, y1 = roi_box(centre, size, img.shape, border=border)
    ih, iw = img.shape[:2]
    out = np.full((y1 - y0, x1 - x0, *img.shape[2:]), pad_value, dtype=img.dtype)
    sx0, sy0, sx1, sy1 = max(x0, 0), max(y0, 0), min(x1, iw), min(y1, ih)
    if sx1 > sx0 and sy1 > sy0:
        out[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0] = img[sy0:sy1, sx0:sx1]
    if output_size is None:
        return out
    oh, ow = check_size(output_size, "output_size")
    if (oh, ow) == out.shape[:2]:
        return out
    is_bool = out.dtype == bool
    src = out.astype(np.uint8) if is_bool else out
    res = cv2.resize(src, (ow, oh), interpolation=_INTERPOLATION[interpolation])
    if res.ndim == 2 and out.ndim == 3:
        res = res[:, :, None]
    return res.astype(bool) if is_bool else res


def crop_bbox(
    image,
    bbox,
    *,
    output_size=(224, 224),
    margin: float = 0.0,
    square: bool = True,
    **crop_params,
) -> np.ndarray:
    """Crop a detection box (seed 003: RT-DETR's box) and resize it, ``224 x 224`` by default.

    The window is centred at the box centre (Eq. 1), enlarged by ``margin`` (a fraction of
    each side) and, if ``square``, made square on the longer side so the resize keeps the
    aspect ratio.
    """
    b = np.asarray(bbox, dtype=np.float64).ravel()
    c = bbox_centre(b)
    if not (np.isfinite(margin) and margin > -1.0):
        raise ConfigError(f"margin: expected a fraction > -1, got {margin!r}")
    w = (b[2] - b[0]) * (1.0 + margin)
    h = (b[3] - b[1]) * (1.0 + margin)
    if square:
        w = h = max(w, h)
    size = (max(int(round(h)), 1), max(int(round(w)), 1))
    return crop_roi(image, c, size, output_size=output_size, **crop_params)
