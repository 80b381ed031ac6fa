"""Figure panel of the vision pipeline (issue 6: raw image, ROI, mask, reference vs deviation)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from assemblykit._io import atomic_path
from assemblykit.errors import DataError


def _as_displayable(img, name: str) -> np.ndarray:
    a = np.asarray(img)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] not in (3, 4)) or a.size == 0:
        raise DataError(f"{name}: expected an image (H, W), (H, W, 1) or (H, W, 3), got {a.shape}")
    if a.dtype == bool:
        a = a.astype(np.uint8) * 255
    if a.dtype != np.uint8:
        a = a.astype(np.float64)
        if not np.all(np.isfinite(a)):
            raise DataError(f"{name}: contains NaN or infinite values")
        lo, hi = a.min(), a.max()
        a = np.zeros_like(a) if hi <= lo else (a - lo) / (hi - lo)
    return a


def plot_vision_panel(
    raw,
    roi,
    mask,
    reference,
    deviation,
    path: str | Path,
    *,
    title: str = "",
    centre=None,
    dpi: int = 110,
) -> Path:
    """Save a 2 x 3 PNG panel: raw, ROI, mask / reference, deviation, |reference - deviation|.

    Parameters
    ----------
    raw, roi : ndarray (H, W, 3) uint8 RGB or (H, W)
        Camera image and the crop fed to the model.
    mask : ndarray (H, W), bool or uint8
        Segmentation / colour mask.
    reference, deviation : ndarray, same shape
        Standard image at the aligned pose and image at the deviated pose (seed 003 §3.2.1).
    path : str or Path
        PNG file, written atomically.
    title : str, default=""
        Figure title (say which config produced it).
    centre : (float, float), optional
        A point ``(u, v)`` px to mark on the raw image (e.g. the located connector).
    dpi : int, default=110
        Resolution.

    Returns
    -------
    Path
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    imgs = {
        "raw": _as_displayable(raw, "raw"),
        "ROI": _as_displayable(roi, "roi"),
        "mask": _as_displayable(mask, "mask"),
        "reference": _as_displayable(reference, "reference"),
        "deviation": _as_displayable(deviation, "deviation"),
    }
    ref = np.asarray(reference, dtype=np.float64)
    dev = np.asarray(deviation, dtype=np.float64)
    if ref.shape != dev.shape:
        raise DataError(
            f"reference and deviation: expected the same shape, got {ref.shape} and {dev.shape}"
        )
    diff = np.abs(ref - dev)
    if diff.ndim == 3:
        diff = diff.mean(axis=2)
    fig, axes = plt.subplots(2, 3, figsize=(10.5, 7.0))
    for ax, (name, im) in zip(axes.ravel(), imgs.items(), strict=False):
        ax.imshow(im, cmap="gray" if im.ndim == 2 else None)
        ax.set_title(name)
    if centre is not None:
        c = np.asarray(centre, dtype=np.float64).ravel()
        axes[0, 0].plot(c[0], c[1], "r+", ms=14, mew=2)
    ax = axes[1, 2]
    shown = ax.imshow(diff, cmap="magma")
    fig.colorbar(shown, ax=ax, fraction=0.046, pad=0.04)
    ax.set_title("|reference - deviation|")
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=int(dpi), format="png")
    finally:
        plt.close(fig)
    return path
