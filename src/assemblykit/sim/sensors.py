"""Sensor models for the digital twin: what a real sensor does to the true signal.

A :class:`SensorModel` turns a true signal sampled by the simulator, shape ``(T, channels)``
at times ``t`` (s), into what the sensor reports. The stages, in the order a real
instrument applies them:

1. **Sampling** at the sensor's own ``sample_rate`` (Hz): the true signal is read at
   ``t[0] + k / sample_rate`` (linear interpolation between simulator steps). ``None``
   keeps the simulator's times.
2. **Offset**: constant ``bias`` plus a per-call random offset ``bias_std`` (a zero point
   that differs from sensor to sensor or after every power-up), linear ``drift_rate``
   (units/s) and a random walk ``random_walk_std`` (units/sqrt(s)).
3. **Noise**: white Gaussian ``noise_std`` per sample.
4. **Saturation** to ``[range_min, range_max]`` (the ADC or the rated range).
5. **Quantisation** to multiples of ``resolution`` (0 = none).

:meth:`SensorModel.apply` returns the readings held (zero-order hold) at the simulator's
times, shape ``(T, channels)``, so a controller that polls the sensor every step sees the
latest sensor sample; :meth:`SensorModel.sample` returns only the sensor's own samples
``(t_s, readings)``. Every random draw comes from the ``numpy.random.Generator`` passed in,
never from global state, so a seeded episode is reproducible in any process.

Per-channel settings are a float (all channels) or a tuple with one value per channel.

Presets (:data:`SENSOR_PRESETS`, :func:`preset`):

- ``"dynpick"``: Wacoh DynPick WEF-6A200-like 6-axis F/T sensor (seed 000 §3.6, Eq. 1):
  14-bit outputs 0..0x3FFF, zero point 8192 ± 655 LSB, main-axis sensitivities
  32.800, 32.815, 32.835 LSB/N and 1653.801, 1634.816, 1636.136 LSB/(N·m). Resolution is
  one LSB (1/sensitivity), the range is what 14 bits hold around the nominal zero. Noise
  (7.5, 6, 12, 3, 3, 3) LSB is estimated from the raw values listed in the seed's Fig. 13;
  the zero-point spread ±655 LSB is taken as 3 sigma. The sample rate (1 kHz) is an
  assumption: the seed does not state it.
- ``"wrist_ft"``: a generic small wrist F/T sensor (ATI Mini45-like: ±290 N, ±10 N·m,
  0.05 N / 0.0025 N·m noise, 1/16 N and 1/752 N·m resolution, 500 Hz as in seed 001).
- ``"joint_torque"``: link-side joint-torque sensors of a 7-DoF arm (iiwa 7-like rated
  torques 176, 176, 110, 110, 110, 40, 40 N·m, 0.1 N·m noise, 0.01 N·m resolution,
  0.2 N·m/min drift bound as a random walk, 1 kHz).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from assemblykit.errors import ConfigError, DataError
from assemblykit.ingest.dynpick import DYNPICK_SENSITIVITY, DYNPICK_ZERO, LSB_MAX

__all__ = [
    "SENSOR_PRESETS",
    "SensorModel",
    "dynpick",
    "joint_torque",
    "preset",
    "tare",
    "wrist_ft",
]

PerChannel = float | tuple[float, ...]
WRENCH_NAMES = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
WRENCH_UNITS = ("N", "N", "N", "N·m", "N·m", "N·m")


@dataclass(frozen=True)
class SensorModel:
    """A sensor's error model (see the module docstring for the order of the stages).

    Parameters
    ----------
    name : str
        What the sensor is (goes into dataset metadata).
    channel_names, channel_units : tuple of str
        One per channel, e.g. ``("Fx", ..., "Mz")`` and ``("N", ..., "N·m")``.
    noise_std : float or tuple, default 0
        White Gaussian noise per sample [channel unit].
    bias : float or tuple, default 0
        Constant offset [channel unit].
    bias_std : float or tuple, default 0
        Standard deviation of a random constant offset drawn once per call [channel unit].
    drift_rate : float or tuple, default 0
        Linear drift [channel unit / s], counted from ``t[0]``.
    random_walk_std : float or tuple, default 0
        Random-walk drift density [channel unit / sqrt(s)].
    resolution : float or tuple, default 0
        Quantisation step [channel unit]; 0 disables quantisation.
    range_min, range_max : float or tuple, default -inf, +inf
        Saturation limits [channel unit].
    sample_rate : float or None, default None
        Sensor output rate [Hz]; ``None`` keeps the simulator's sample times.
    """

    name: str = "sensor"
    channel_names: tuple[str, ...] = ()
    channel_units: tuple[str, ...] = ()
    noise_std: PerChannel = 0.0
    bias: PerChannel = 0.0
    bias_std: PerChannel = 0.0
    drift_rate: PerChannel = 0.0
    random_walk_std: PerChannel = 0.0
    resolution: PerChannel = 0.0
    range_min: PerChannel = -np.inf
    range_max: PerChannel = np.inf
    sample_rate: float | None = None
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    _PER_CHANNEL = (
        "noise_std",
        "bias",
        "bias_std",
        "drift_rate",
        "random_walk_std",
        "resolution",
        "range_min",
        "range_max",
    )
    _NON_NEGATIVE = ("noise_std", "bias_std", "random_walk_std", "resolution")

    def __post_init__(self) -> None:
        object.__setattr__(self, "channel_names", tuple(self.channel_names))
        object.__setattr__(self, "channel_units", tuple(self.channel_units))
        if self.channel_units and len(self.channel_units) != len(self.channel_names):
            raise ConfigError(
                f"sensor {self.name!r}: {len(self.channel_names)} channel_names but "
                f"{len(self.channel_units)} channel_units"
            )
        for name in self._PER_CHANNEL:
            v = getattr(self, name)
            if isinstance(v, Sequence) and not isinstance(v, str):
                v = tuple(float(x) for x in v)
                if self.channel_names and len(v) != len(self.channel_names):
                    raise ConfigError(
                        f"sensor {self.name!r}: {name} has {len(v)} values, expected one per "
                        f"channel ({len(self.channel_names)}) or a single float"
                    )
            else:
                v = float(v)
            object.__setattr__(self, name, v)
            arr = np.atleast_1d(np.asarray(v, dtype=float))
            if name in self._NON_NEGATIVE and (np.isnan(arr).any() or (arr < 0).any()):
                raise ConfigError(f"sensor {self.name!r}: {name} must be >= 0, got {v}")
        lo = np.atleast_1d(np.asarray(self.range_min, dtype=float))
        hi = np.atleast_1d(np.asarray(self.range_max, dtype=float))
        if (lo >= hi).any():
            raise ConfigError(f"sensor {self.name!r}: range_min must be < range_max")
        if self.sample_rate is not None:
            object.__setattr__(self, "sample_rate", float(self.sample_rate))
            if not self.sample_rate > 0:
                raise ConfigError(f"sensor {self.name!r}: sample_rate must be > 0 Hz or None")

    @property
    def n_channels(self) -> int | None:
        """Number of channels, if the model names them."""
        return len(self.channel_names) or None

    def replace(self, **changes: Any) -> SensorModel:
        """A copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    def _vec(self, name: str, c: int) -> np.ndarray:
        v = np.asarray(getattr(self, name), dtype=float)
        if v.ndim == 0:
            return np.full(c, float(v))
        if v.shape != (c,):
            raise DataError(
                f"sensor {self.name!r}: {name} has {v.size} values, signal has {c} channels"
            )
        return v

    def _check(self, signal: Any, t: Any) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(signal, dtype=float)
        if x.ndim == 1:
            x = x[:, None]
        tt = np.asarray(t, dtype=float)
        if x.ndim != 2 or tt.shape != (x.shape[0],):
            raise DataError(
                f"sensor {self.name!r}: signal must be (T, channels) with t of shape (T,), got "
                f"{np.shape(signal)} and {np.shape(t)}"
            )
        if self.n_channels is not None and x.shape[1] != self.n_channels:
            raise DataError(
                f"sensor {self.name!r} has {self.n_channels} channels {self.channel_names}, "
                f"signal has {x.shape[1]}"
            )
        if len(tt) > 1 and (np.diff(tt) <= 0).any():
            raise DataError(f"sensor {self.name!r}: t must be strictly increasing")
        return x, tt

    def sample_times(self, t: np.ndarray) -> np.ndarray:
        """The sensor's own sample times within ``[t[0], t[-1]]``."""
        t = np.asarray(t, dtype=float)
        if self.sample_rate is None or len(t) == 0:
            return t.copy()
        n = int(np.floor((t[-1] - t[0]) * self.sample_rate + 1e-9)) + 1
        return t[0] + np.arange(n) / self.sample_rate

    def sample(
        self, signal: Any, t: Any, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """Readings at the sensor's own sample times.

        Parameters
        ----------
        signal : array of shape (T, channels)
            True values at the simulator's times.
        t : array of shape (T,)
            Simulator times [s], strictly increasing.
        rng : numpy.random.Generator
            Source of every random draw.

        Returns
        -------
        t_s : ndarray of shape (S,)
            Sensor sample times [s].
        readings : ndarray of shape (S, channels)
        """
        x, tt = self._check(signal, t)
        ts = self.sample_times(tt)
        if ts is not tt and self.sample_rate is not None and len(tt) > 1:
            xs = np.stack([np.interp(ts, tt, x[:, j]) for j in range(x.shape[1])], axis=1)
        else:
            xs = x.copy()
        return ts, self._corrupt(xs, ts, rng)

    def apply(self, signal: Any, t: Any, rng: np.random.Generator) -> np.ndarray:
        """Readings held at the simulator's times: ``(T, channels)``.

        Each output row is the latest sensor sample at or before that time (zero-order
        hold); without a ``sample_rate`` every row is its own sample.
        """
        x, tt = self._check(signal, t)
        ts, ys = self.sample(x, tt, rng)
        if self.sample_rate is None:
            return ys
        idx = np.searchsorted(ts, tt + 1e-12, side="right") - 1
        return ys[np.clip(idx, 0, len(ts) - 1)]

    def additive_errors(self, t_s: Any, n_channels: int, rng: np.random.Generator) -> np.ndarray:
        """Bias, drift, random walk and noise at sensor times ``t_s``: ``(S, n_channels)``.

        With :meth:`digitise` this lets a controller read the sensor online, one sample at a
        time, and get exactly what :meth:`sample` gives offline for the same ``rng`` state:
        ``reading[k] = digitise(true[k] + errors[k])``.
        """
        t = np.asarray(t_s, dtype=float)
        S, c = len(t), int(n_channels)
        e = np.zeros((S, c)) + self._vec("bias", c)
        bias_std = self._vec("bias_std", c)
        if bias_std.any():
            e = e + rng.normal(0.0, 1.0, c) * bias_std
        e = e + np.outer(t - (t[0] if S else 0.0), self._vec("drift_rate", c))
        rw = self._vec("random_walk_std", c)
        if rw.any() and S > 1:
            steps = rng.normal(0.0, 1.0, (S - 1, c)) * rw * np.sqrt(np.diff(t)[:, None])
            e[1:] += np.cumsum(steps, axis=0)
        noise = self._vec("noise_std", c)
        if noise.any():
            e = e + rng.normal(0.0, 1.0, (S, c)) * noise
        return e

    def digitise(self, y: Any) -> np.ndarray:
        """Saturate and quantise values ``(..., channels)`` as the sensor's ADC does."""
        y = np.asarray(y, dtype=float)
        c = y.shape[-1]
        y = np.clip(y, self._vec("range_min", c), self._vec("range_max", c))
        res = self._vec("resolution", c)
        if res.any():
            q = np.where(res > 0, res, 1.0)
            y = np.where(res > 0, np.round(y / q) * q, y)
        return y

    def _corrupt(self, x: np.ndarray, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return self.digitise(x + self.additive_errors(t, x.shape[1], rng))


def tare(readings: Any, n: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Zero a sensor on readings taken while nothing touches it.

    Parameters
    ----------
    readings : array of shape (T, channels)
    n : int, optional
        Use the first ``n`` rows as the unloaded reference (default: all rows).

    Returns
    -------
    tared : ndarray of shape (T, channels)
        ``readings - offset``.
    offset : ndarray of shape (channels,)
        Mean of the reference rows; subtract it from later readings too.
    """
    r = np.asarray(readings, dtype=float)
    if r.ndim == 1:
        r = r[:, None]
    if r.ndim != 2 or r.shape[0] == 0:
        raise DataError(f"tare needs readings of shape (T, channels) with T >= 1, got {r.shape}")
    if n is not None and not 1 <= n <= r.shape[0]:
        raise DataError(f"tare: n must be in [1, {r.shape[0]}], got {n}")
    offset = r[: n or r.shape[0]].mean(axis=0)
    return r - offset, offset


# ---- presets ---------------------------------------------------------------------------------


def dynpick(**overrides: Any) -> SensorModel:
    """Wacoh DynPick WEF-6A200-like 6-axis F/T sensor in SI units (see module docstring)."""
    sens = np.asarray(DYNPICK_SENSITIVITY, dtype=float)
    zero = np.asarray(DYNPICK_ZERO, dtype=float)
    noise_lsb = np.array([7.5, 6.0, 12.0, 3.0, 3.0, 3.0])
    kw: dict[str, Any] = dict(
        name="dynpick",
        channel_names=WRENCH_NAMES,
        channel_units=WRENCH_UNITS,
        noise_std=tuple(noise_lsb / sens),
        bias_std=tuple((655.0 / 3.0) / sens),
        resolution=tuple(1.0 / sens),
        range_min=tuple((0.0 - zero) / sens),
        range_max=tuple((LSB_MAX - zero) / sens),
        sample_rate=1000.0,
        meta={"model": "WEF-6A200-like", "sensitivity_lsb_per_unit": list(map(float, sens))},
    )
    kw.update(overrides)
    return SensorModel(**kw)


def wrist_ft(**overrides: Any) -> SensorModel:
    """Generic small wrist F/T sensor (ATI Mini45-like), 500 Hz."""
    kw: dict[str, Any] = dict(
        name="wrist_ft",
        channel_names=WRENCH_NAMES,
        channel_units=WRENCH_UNITS,
        noise_std=(0.05, 0.05, 0.05, 0.0025, 0.0025, 0.0025),
        bias_std=(0.2, 0.2, 0.2, 0.005, 0.005, 0.005),
        random_walk_std=(0.005, 0.005, 0.005, 0.0001, 0.0001, 0.0001),
        resolution=(1 / 16, 1 / 16, 1 / 16, 1 / 752, 1 / 752, 1 / 752),
        range_min=(-290.0, -290.0, -580.0, -10.0, -10.0, -10.0),
        range_max=(290.0, 290.0, 580.0, 10.0, 10.0, 10.0),
        sample_rate=500.0,
    )
    kw.update(overrides)
    return SensorModel(**kw)


def joint_torque(n_joints: int = 7, **overrides: Any) -> SensorModel:
    """Link-side joint-torque sensors of an iiwa 7-like arm, 1 kHz."""
    rated = np.array([176.0, 176.0, 110.0, 110.0, 110.0, 40.0, 40.0])
    if not 1 <= n_joints <= len(rated):
        raise ConfigError(f"joint_torque: n_joints must be in [1, {len(rated)}], got {n_joints}")
    rated = rated[:n_joints]
    kw: dict[str, Any] = dict(
        name="joint_torque",
        channel_names=tuple(f"tau{i + 1}" for i in range(n_joints)),
        channel_units=("N·m",) * n_joints,
        noise_std=0.1,
        bias_std=0.2,
        random_walk_std=0.2 / np.sqrt(60.0),  # sigma ~0.2 N·m after one minute
        resolution=0.01,
        range_min=tuple(-rated),
        range_max=tuple(rated),
        sample_rate=1000.0,
    )
    kw.update(overrides)
    return SensorModel(**kw)


SENSOR_PRESETS: dict[str, Callable[..., SensorModel]] = {
    "dynpick": dynpick,
    "wrist_ft": wrist_ft,
    "joint_torque": joint_torque,
}


def preset(name: str, **overrides: Any) -> SensorModel:
    """A preset sensor model by name, with field overrides (e.g. ``sample_rate=500``)."""
    try:
        factory = SENSOR_PRESETS[name]
    except KeyError:
        raise ConfigError(
            f"unknown sensor preset {name!r}; known: {', '.join(sorted(SENSOR_PRESETS))}"
        ) from None
    return factory(**overrides)
