"""Tactile sensing: taxel noise, a Kalman filter for taxel streams, and the tactile image.

Two XELA-like 3-axis taxel arrays of 4 x 4 sit on the inner faces of the gripper's fingers
(seed 002 §3.1.2). A reading is an array of :data:`TAXEL_SHAPE` ``(2, 4, 4, 3)``: finger
(0 = "L", 1 = "R"), taxel row, taxel column, axis (x, y shear along the pad; z the normal
force into the pad), in newtons. The scene that produces readings is
:mod:`assemblykit.sim.caec`; this module only processes them, so a real sensor's frames
(converted to newtons) go through the same code.

- :class:`TaxelNoise` adds what a real taxel array adds: white Gaussian noise and
  impulsive outliers (single-sample spikes, e.g. from electrical interference), then
  saturates at the sensor limits.
- :class:`TaxelKalman` filters a taxel stream online, one filter per channel (96 of them,
  vectorised): a random-walk state model ``x_k = x_{k-1} + w``, ``w ~ N(0, q^2)``, measured
  as ``z_k = x_k + v``, ``v ~ N(0, r^2)``. Against impulses the update is gated: a
  measurement whose innovation exceeds ``gate_sigma`` standard deviations of the
  innovation is treated as an outlier and skipped; if a channel is rejected on
  ``max_rejections`` (3) consecutive samples the change is real (contact began; a spike
  lasts one sample, and two spikes in a row on one channel are already rare), so the filter
  re-initialises that channel at the measurement. We wrote this
  small filter instead of using filterpy because filterpy's ``KalmanFilter`` is one Python
  object per filter (96 objects updated at 125 Hz), has no innovation gating, and has had no
  release since 2018; the scalar random-walk filter is ten lines of numpy.
- :func:`tactile_image` is seed 002's tactile image: the two fingers' 4 x 4 maps are
  concatenated vertically into one 8 x 4 map, each channel is normalised by the sensor's
  limits to [0, 1], and the map is interpolated bilinearly to a ``size x size`` RGB image
  with R, G, B = X, Y, Z force.

Limits (:data:`DEFAULT_LIMITS_N`): ±1.5 N shear and 0..3 N normal per taxel. The paper
does not list its sensor's limits; these bound what the twin's taxels see at a 5-10 N grip
(about 0.3-0.6 N per taxel at rest) with room for contact loads.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from assemblykit.errors import ConfigError, DataError

__all__ = [
    "DEFAULT_LIMITS_N",
    "FINGER_NAMES",
    "N_FINGERS",
    "TAXEL_AXES",
    "TAXEL_COLS",
    "TAXEL_ROWS",
    "TAXEL_SHAPE",
    "TaxelKalman",
    "TaxelNoise",
    "plot_tactile",
    "tactile_image",
    "taxel_channel_names",
]

TAXEL_ROWS = 4
TAXEL_COLS = 4
N_FINGERS = 2
TAXEL_AXES = ("x", "y", "z")
FINGER_NAMES = ("L", "R")
#: One reading: finger, row, column, axis (x, y shear; z normal) [N].
TAXEL_SHAPE = (N_FINGERS, TAXEL_ROWS, TAXEL_COLS, len(TAXEL_AXES))
#: Per-taxel sensor limits (low, high) [N] for x, y (shear) and z (normal).
DEFAULT_LIMITS_N = ((-1.5, 1.5), (-1.5, 1.5), (0.0, 3.0))


def taxel_channel_names() -> list[str]:
    """The 96 channel names of a flattened reading, in :data:`TAXEL_SHAPE` order."""
    return [
        f"{f}/r{r}c{c}/{a}"
        for f in FINGER_NAMES
        for r in range(TAXEL_ROWS)
        for c in range(TAXEL_COLS)
        for a in TAXEL_AXES
    ]


def _check_limits(limits: Any) -> np.ndarray:
    try:
        lim = np.asarray(limits, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"tactile limits must be 3 (low, high) pairs, got {limits!r}") from exc
    if lim.shape != (3, 2) or not np.all(np.isfinite(lim)) or np.any(lim[:, 1] <= lim[:, 0]):
        raise ConfigError(
            f"tactile limits must be 3 finite (low, high) pairs with high > low, got {limits!r}"
        )
    return lim


def _check_taxels(taxels: Any, name: str = "taxels") -> np.ndarray:
    a = np.asarray(taxels, dtype=np.float64)
    if a.ndim < 4 or a.shape[-4:] != TAXEL_SHAPE:
        raise DataError(f"{name} must have trailing shape {TAXEL_SHAPE}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise DataError(f"{name} contain NaN or inf")
    return a


def tactile_image(taxels: Any, *, limits: Any = DEFAULT_LIMITS_N, size: int = 256) -> np.ndarray:
    """Seed 002's tactile RGB image of one reading ``(2, 4, 4, 3)`` or a batch ``(n, ...)``.

    Returns ``(3, size, size)`` (or ``(n, 3, size, size)``) uint8; finger 0 fills the top
    half, R, G, B = X, Y, Z force normalised by ``limits`` (see the module docstring).
    """
    import cv2

    a = _check_taxels(taxels)
    lim = _check_limits(limits)
    if not isinstance(size, int | np.integer) or size < 1:
        raise ConfigError(f"tactile image size must be a positive int, got {size!r}")
    single = a.ndim == 4
    a = a.reshape(-1, *TAXEL_SHAPE)
    maps = a.reshape(len(a), N_FINGERS * TAXEL_ROWS, TAXEL_COLS, 3)  # fingers stacked vertically
    unit = np.clip((maps - lim[:, 0]) / (lim[:, 1] - lim[:, 0]), 0.0, 1.0).astype(np.float32)
    out = np.empty((len(a), 3, size, size), np.uint8)
    for i, m in enumerate(unit):
        img = cv2.resize(m, (size, size), interpolation=cv2.INTER_LINEAR)
        out[i] = np.rint(np.clip(img, 0.0, 1.0) * 255).astype(np.uint8).transpose(2, 0, 1)
    return out[0] if single else out


def _non_negative(owner: str, name: str, v: Any) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{owner}.{name} must be a number, got {v!r}") from exc
    if not np.isfinite(f) or f < 0:
        raise ConfigError(f"{owner}.{name} must be finite and >= 0, got {v!r}")
    return f


class TaxelNoise:
    """Gaussian and impulsive taxel noise, then saturation at the sensor limits.

    Parameters
    ----------
    gaussian_std_n : float, default 0.02
        White noise per channel and sample [N].
    impulse_prob : float, default 0.01
        Probability that a channel's sample is a spike.
    impulse_n : float, default 1.0
        Spike amplitude scale [N] (a spike adds ``±impulse_n * (1 + |N(0, 1)|)``).
    limits : array-like (3, 2), default DEFAULT_LIMITS_N
        Saturation per axis [N].
    seed : int or numpy.random.SeedSequence or None
        Seed of the noise stream (reproducible per trial).
    """

    def __init__(
        self,
        *,
        gaussian_std_n: float = 0.02,
        impulse_prob: float = 0.01,
        impulse_n: float = 1.0,
        limits: Any = DEFAULT_LIMITS_N,
        seed: Any = None,
    ):
        o = "TaxelNoise"
        self.gaussian_std_n = _non_negative(o, "gaussian_std_n", gaussian_std_n)
        self.impulse_prob = _non_negative(o, "impulse_prob", impulse_prob)
        if self.impulse_prob > 1:
            raise ConfigError(f"{o}.impulse_prob must be in [0, 1], got {impulse_prob!r}")
        self.impulse_n = _non_negative(o, "impulse_n", impulse_n)
        self.limits = _check_limits(limits)
        self.rng = np.random.default_rng(seed)

    def __call__(self, taxels: Any) -> np.ndarray:
        """A noisy copy of ``taxels`` (any leading shape, trailing :data:`TAXEL_SHAPE`)."""
        a = _check_taxels(taxels)
        out = a + self.rng.normal(0.0, self.gaussian_std_n, a.shape) if self.gaussian_std_n else a
        if self.impulse_prob:
            hit = self.rng.random(a.shape) < self.impulse_prob
            sign = self.rng.choice((-1.0, 1.0), a.shape)
            amp = self.impulse_n * (1.0 + np.abs(self.rng.normal(size=a.shape)))
            out = out + hit * sign * amp
        return np.clip(out, self.limits[:, 0], self.limits[:, 1])


class TaxelKalman:
    """Online random-walk Kalman filter per taxel channel, gated against impulses.

    Parameters
    ----------
    shape : tuple of int, default TAXEL_SHAPE
        Shape of one reading.
    process_std_n : float, default 0.05
        Random-walk step per sample, ``q`` [N].
    measurement_std_n : float, default 0.02
        Measurement noise, ``r`` [N] (match :class:`TaxelNoise`'s Gaussian part).
    gate_sigma : float, default 4.0
        Innovations beyond ``gate_sigma * sqrt(S)`` are outliers (0 disables the gate).
    max_rejections : int, default 3
        Consecutive outliers after which a channel re-initialises at the measurement.
    """

    def __init__(
        self,
        *,
        shape: tuple[int, ...] = TAXEL_SHAPE,
        process_std_n: float = 0.05,
        measurement_std_n: float = 0.02,
        gate_sigma: float = 4.0,
        max_rejections: int = 3,
    ):
        o = "TaxelKalman"
        self.shape = tuple(int(s) for s in shape)
        self.q2 = _non_negative(o, "process_std_n", process_std_n) ** 2
        self.r2 = _non_negative(o, "measurement_std_n", measurement_std_n) ** 2
        if self.q2 + self.r2 == 0:
            raise ConfigError(f"{o}: process_std_n and measurement_std_n cannot both be 0")
        self.gate_sigma = _non_negative(o, "gate_sigma", gate_sigma)
        if not isinstance(max_rejections, int | np.integer) or max_rejections < 1:
            raise ConfigError(f"{o}.max_rejections must be an int >= 1, got {max_rejections!r}")
        self.max_rejections = int(max_rejections)
        self.reset()

    def reset(self, x0: Any = None) -> None:
        """Forget the state; start at ``x0`` if given, else at the first measurement."""
        self._x = None if x0 is None else np.array(x0, dtype=np.float64).reshape(self.shape)
        self._p = np.full(self.shape, self.r2)
        self._rejected = np.zeros(self.shape, np.int64)

    @property
    def state(self) -> np.ndarray | None:
        """The current estimate (a copy), or None before the first measurement."""
        return None if self._x is None else self._x.copy()

    def update(self, z: Any) -> np.ndarray:
        """Filter one measurement of :attr:`shape`; returns the estimate (a copy)."""
        z = np.asarray(z, dtype=np.float64)
        if z.shape != self.shape:
            raise DataError(f"TaxelKalman measurement must have shape {self.shape}, got {z.shape}")
        if not np.all(np.isfinite(z)):
            raise DataError("TaxelKalman measurement contains NaN or inf")
        if self._x is None:
            self._x = z.copy()
            self._p = np.full(self.shape, self.r2)
            return self._x.copy()
        p = self._p + self.q2
        s = p + self.r2
        innov = z - self._x
        outlier = (
            np.abs(innov) > self.gate_sigma * np.sqrt(s)
            if self.gate_sigma
            else np.zeros(self.shape, bool)
        )
        self._rejected = np.where(outlier, self._rejected + 1, 0)
        restart = self._rejected >= self.max_rejections
        k = np.where(outlier, 0.0, p / s)
        self._x = np.where(restart, z, self._x + k * innov)
        self._p = np.where(restart, self.r2, (1.0 - k) * p)
        self._rejected[restart] = 0
        return self._x.copy()

    def filter_series(self, z: Any) -> np.ndarray:
        """Filter a series ``(T, *shape)`` from the current state; returns ``(T, *shape)``."""
        z = np.asarray(z, dtype=np.float64)
        if z.ndim != len(self.shape) + 1 or z.shape[1:] != self.shape:
            raise DataError(f"series must have shape (T, {self.shape}), got {z.shape}")
        return np.stack([self.update(zk) for zk in z]) if len(z) else z.copy()


def plot_tactile(
    raw: Any,
    filtered: Any,
    path: str | Path,
    *,
    limits: Any = DEFAULT_LIMITS_N,
    title: str = "",
) -> Path:
    """Save a PNG: the tactile images of a raw and a Kalman-filtered reading, side by side.

    Each panel shows the RGB tactile image and, below it, the normal (z) force of every
    taxel of both fingers as numbers.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    raw, filtered = _check_taxels(raw, "raw"), _check_taxels(filtered, "filtered")
    if raw.shape != TAXEL_SHAPE or filtered.shape != TAXEL_SHAPE:
        raise DataError(f"plot_tactile takes single readings of shape {TAXEL_SHAPE}")
    fig, axes = plt.subplots(2, 2, figsize=(6.4, 7.2), height_ratios=(3, 2))
    for col, (name, r) in enumerate((("raw", raw), ("Kalman-filtered", filtered))):
        axes[0, col].imshow(tactile_image(r, limits=limits, size=128).transpose(1, 2, 0))
        axes[0, col].set_title(f"{name}\nR, G, B = Fx, Fy, Fz")
        axes[0, col].axis("off")
        z = r[..., 2].reshape(N_FINGERS * TAXEL_ROWS, TAXEL_COLS)
        ax = axes[1, col]
        ax.imshow(z, cmap="inferno", vmin=limits[2][0], vmax=limits[2][1])
        for (i, j), v in np.ndenumerate(z):
            ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=7, color="cyan")
        ax.axhline(TAXEL_ROWS - 0.5, color="white", lw=1)
        ax.set_title("normal force per taxel [N]\n(top: finger L, bottom: finger R)", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
