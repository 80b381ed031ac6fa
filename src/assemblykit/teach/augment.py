"""Trajectory augmentation of seed 004 §2.4.1, applied to training demonstrations only.

Five techniques on pose series ``(n, 6, L)`` with channels ``x, y, z, roll, pitch, yaw``:

``noise``     Gaussian noise of sigma = 1 mm on ``x, y, z``.
``scale``     ``x, y`` scaled by 0.90-1.10 about the pattern's centroid (the height is not
              scaled: the approach from above is part of the series).
``rotate``    rotation by -15..15 degrees about the vertical axis through the centroid;
              ``yaw`` turns by the same angle (``Rz(a) R`` keeps roll and pitch).
``offset``    ``x, y`` shifted by up to +-5 cm each.
``resample``  time stretched by 0.8-1.2 (linear interpolation), then cut or padded back to
              ``L`` with the last value.

Only the valid part of each series (``Dataset.lengths``, capped at ``L``) is transformed;
padding is redone from the new last value.

:func:`augment` returns the originals followed by ``factor`` copies of each, every copy
keeping its source's group (the demonstration id), so a group-aware split keeps a
demonstration and its copies on one side. ``mode="each"`` is the seed's reading — five
techniques, five versions per trajectory: copy ``k`` applies technique ``k mod 5``;
``mode="chain"`` applies all five, with fresh draws, to every copy.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from assemblykit.data import Dataset
from assemblykit.errors import ConfigError, DataError

AUGMENTATIONS = ("noise", "scale", "rotate", "offset", "resample")
MODES = ("each", "chain")
_X, _Y, _Z, _YAW = 0, 1, 2, 5


@dataclasses.dataclass(frozen=True)
class AugmentRanges:
    """Parameters of the five augmentations (seed 004 §2.4.1 values)."""

    noise_sigma: float = 0.001  # m
    scale: tuple[float, float] = (0.90, 1.10)
    rotate_deg: tuple[float, float] = (-15.0, 15.0)
    offset: float = 0.05  # m, per axis
    resample: tuple[float, float] = (0.8, 1.2)


def _valid(x: np.ndarray, length: int) -> np.ndarray:
    return x[:, : max(1, min(int(length), x.shape[1]))]


def _refit(valid: np.ndarray, L: int) -> np.ndarray:
    if valid.shape[1] >= L:
        return valid[:, :L]
    return np.concatenate([valid, np.repeat(valid[:, -1:], L - valid.shape[1], axis=1)], axis=1)


def centroid_xy(series: np.ndarray) -> np.ndarray:
    """Mean ``(x, y)`` of one ``(6, L)`` series."""
    return series[[_X, _Y]].mean(axis=1)


def add_position_noise(series: np.ndarray, rng: np.random.Generator, sigma: float) -> np.ndarray:
    out = series.copy()
    out[: _Z + 1] += rng.normal(0.0, sigma, size=out[: _Z + 1].shape)
    return out


def scale_about_centroid(series: np.ndarray, factor: float) -> np.ndarray:
    out = series.copy()
    c = centroid_xy(series)
    out[[_X, _Y]] = c[:, None] + factor * (series[[_X, _Y]] - c[:, None])
    return out


def rotate_about_z(series: np.ndarray, angle: float) -> np.ndarray:
    """Rotate the path by ``angle`` rad about the vertical through its centroid."""
    out = series.copy()
    c = centroid_xy(series)
    ca, sa = np.cos(angle), np.sin(angle)
    dx, dy = series[_X] - c[0], series[_Y] - c[1]
    out[_X] = c[0] + ca * dx - sa * dy
    out[_Y] = c[1] + sa * dx + ca * dy
    out[_YAW] = series[_YAW] + angle
    return out


def offset_xy(series: np.ndarray, dx: float, dy: float) -> np.ndarray:
    out = series.copy()
    out[_X] += dx
    out[_Y] += dy
    return out


def resample_time(series: np.ndarray, factor: float) -> np.ndarray:
    """Stretch ``(c, L)`` in time by ``factor`` (> 1 slower, longer): ``round(L * factor)``
    samples by linear interpolation."""
    L = series.shape[1]
    new = max(2, int(round(L * factor)))
    src = np.linspace(0.0, L - 1, new)
    return np.stack([np.interp(src, np.arange(L), ch) for ch in series])


def _apply(
    technique: str, valid: np.ndarray, rng: np.random.Generator, r: AugmentRanges
) -> np.ndarray:
    if technique == "noise":
        return add_position_noise(valid, rng, r.noise_sigma)
    if technique == "scale":
        return scale_about_centroid(valid, rng.uniform(*r.scale))
    if technique == "rotate":
        return rotate_about_z(valid, np.deg2rad(rng.uniform(*r.rotate_deg)))
    if technique == "offset":
        return offset_xy(valid, *rng.uniform(-r.offset, r.offset, 2))
    return resample_time(valid, rng.uniform(*r.resample))


def augment(
    ds: Dataset,
    factor: int = 5,
    rng: np.random.Generator | int | None = None,
    *,
    mode: str = "each",
    techniques: tuple[str, ...] = AUGMENTATIONS,
    ranges: AugmentRanges = AugmentRanges(),
) -> Dataset:
    """The originals of ``ds`` followed by ``factor`` augmented copies of each.

    Parameters
    ----------
    ds : Dataset
        Pose series ``(n, 6, L)`` (channels x, y, z, roll, pitch, yaw).
    factor : int, default=5
        Copies per original (seed 004: 5, so 45 demonstrations give 270 samples).
    rng : Generator or int, optional
    mode : {"each", "chain"}, default="each"
        One technique per copy (cycling through ``techniques``), or all of them.
    techniques : tuple of str
        Subset and order of :data:`AUGMENTATIONS`.
    ranges : AugmentRanges

    Returns
    -------
    Dataset
        ``n * (factor + 1)`` samples; ``groups`` the source groups (``ds.groups``, or the
        source index when ``ds`` has none); ``meta["augmented"]`` the number of copies and
        ``meta["n_originals"]`` the first ``n`` rows being the originals.
    """
    if not (isinstance(factor, int | np.integer) and factor >= 0):
        raise ConfigError(f"factor must be a non-negative integer, got {factor!r}")
    if mode not in MODES:
        raise ConfigError(f"mode must be one of {MODES}, got {mode!r}")
    bad = [t for t in techniques if t not in AUGMENTATIONS]
    if bad or not techniques:
        raise ConfigError(
            f"techniques must be a non-empty subset of {AUGMENTATIONS}, got {techniques}"
        )
    if ds.n_channels != 6:
        raise DataError(
            f"augment expects pose series with 6 channels (x..yaw), got {ds.n_channels}"
        )
    rng = np.random.default_rng(rng)
    n, _, L = ds.X.shape
    lengths = ds.lengths if ds.lengths is not None else np.full(n, L)
    groups = ds.groups if ds.groups is not None else np.arange(n)
    X64 = ds.X.astype(np.float64)
    new_X, new_len, src = [], [], []
    for i in range(n):
        for k in range(factor):
            valid = _valid(X64[i], lengths[i])
            chosen = (techniques[k % len(techniques)],) if mode == "each" else techniques
            for t in chosen:
                valid = _apply(t, valid, rng, ranges)
            new_X.append(_refit(valid, L))
            new_len.append(valid.shape[1])
            src.append(i)
    src = np.asarray(src, dtype=np.int64)
    kwargs: dict[str, Any] = {f.name: getattr(ds, f.name) for f in dataclasses.fields(ds)}
    if factor:
        kwargs["X"] = np.concatenate([ds.X, np.asarray(new_X, dtype=np.float32)])
        kwargs["lengths"] = np.concatenate([lengths, np.asarray(new_len)])
    else:
        kwargs["lengths"] = lengths
    index = np.concatenate([np.arange(n), src])
    for name in ("y", "targets", "images", "split"):
        v = getattr(ds, name)
        kwargs[name] = None if v is None else v[index]
    kwargs["groups"] = np.asarray(groups)[index]
    kwargs["meta"] = {**ds.meta, "augmented": int(factor), "augment_mode": mode, "n_originals": n}
    return Dataset(**kwargs)


__all__ = [
    "AUGMENTATIONS",
    "AugmentRanges",
    "add_position_noise",
    "augment",
    "centroid_xy",
    "offset_xy",
    "resample_time",
    "rotate_about_z",
    "scale_about_centroid",
]
