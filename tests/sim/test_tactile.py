"""Tactile processing: the tactile image, taxel noise and the gated Kalman filter."""

from __future__ import annotations

import numpy as np
import pytest

from assemblykit.errors import ConfigError, DataError
from assemblykit.sim.tactile import (
    TAXEL_SHAPE,
    TaxelKalman,
    TaxelNoise,
    plot_tactile,
    tactile_image,
    taxel_channel_names,
)


def _reading(x=0.0, y=0.0, z=0.0) -> np.ndarray:
    r = np.zeros(TAXEL_SHAPE)
    r[..., 0], r[..., 1], r[..., 2] = x, y, z
    return r


def test_channel_names_follow_the_reading_layout():
    names = taxel_channel_names()
    assert len(names) == 96 == np.prod(TAXEL_SHAPE)
    assert names[:4] == ["L/r0c0/x", "L/r0c0/y", "L/r0c0/z", "L/r0c1/x"]
    r = np.arange(96.0).reshape(TAXEL_SHAPE)
    assert names.index("R/r2c3/y") == r[1, 2, 3, 1]


def test_image_channels_are_forces_normalised_by_the_limits():
    img = tactile_image(_reading(x=0.75, y=-1.5, z=1.5), size=16)
    assert img.shape == (3, 16, 16) and img.dtype == np.uint8
    # x: (0.75 + 1.5) / 3 = 0.75; y at the low limit = 0; z: 1.5 / 3 = 0.5
    assert np.all(img[0] == 191) and np.all(img[1] == 0) and np.all(img[2] == 128)
    sat = tactile_image(_reading(z=10.0), size=8)
    assert np.all(sat[2] == 255)  # clipped at the limit


def test_finger_zero_is_the_top_half_and_batches_match_singles():
    r = _reading()
    r[0, ..., 2] = 3.0  # finger L pressed, finger R free
    img = tactile_image(r, size=64)
    assert img[2, :28].min() == 255 and img[2, 36:].max() == 0
    batch = np.stack([r, _reading(z=1.0)])
    out = tactile_image(batch, size=64)
    assert out.shape == (2, 3, 64, 64)
    assert np.array_equal(out[0], img) and np.array_equal(out[1], tactile_image(batch[1], size=64))


def test_image_refuses_bad_input():
    with pytest.raises(DataError, match="trailing shape"):
        tactile_image(np.zeros((4, 4, 3)))
    with pytest.raises(DataError, match="NaN"):
        tactile_image(_reading(z=np.nan))
    with pytest.raises(ConfigError, match="limits"):
        tactile_image(_reading(), limits=((1, 0), (0, 1), (0, 1)))


def test_noise_statistics_and_reproducibility():
    n = TaxelNoise(gaussian_std_n=0.05, impulse_prob=0.0, seed=3)
    base = _reading(z=1.5)
    draws = np.stack([n(base) for _ in range(400)])
    assert abs((draws - base).std() - 0.05) < 0.003
    assert np.array_equal(TaxelNoise(seed=7)(base), TaxelNoise(seed=7)(base))
    spiky = TaxelNoise(gaussian_std_n=0.0, impulse_prob=0.05, impulse_n=0.5, seed=1)
    d = np.stack([spiky(base) for _ in range(200)]) - base
    assert 0.04 < np.mean(np.abs(d) > 0.4) < 0.06  # spikes are >= impulse_n (some clipped)
    assert d[..., 2].max() <= 1.5 + 1e-12  # saturates at the 3 N normal limit


def test_kalman_reaches_the_analytic_steady_state_gain():
    q, r = 0.05, 0.02
    kf = TaxelKalman(shape=(1,), process_std_n=q, measurement_std_n=r, gate_sigma=0.0)
    kf.update(np.zeros(1))
    for _ in range(200):
        kf.update(np.zeros(1))
    p_pred = (q**2 + np.sqrt(q**4 + 4 * q**2 * r**2)) / 2  # P- = P- r^2/(P- + r^2) + q^2
    k_inf = p_pred / (p_pred + r**2)
    # one more update with z = 1 from x = 0 moves x by exactly the steady-state gain
    assert kf.update(np.ones(1))[0] == pytest.approx(k_inf, rel=1e-9)


def test_kalman_removes_gaussian_noise_and_rejects_impulses_but_follows_steps():
    rng = np.random.default_rng(0)
    truth = np.concatenate([np.full(150, 0.5), np.full(150, 1.5)])  # contact step at k = 150
    z = truth[:, None] + rng.normal(0, 0.05, (300, 96))
    spikes = rng.random((300, 96)) < 0.02
    spikes[148:153] = False
    z_sp = z + spikes * 2.0
    kf = TaxelKalman(shape=(96,), process_std_n=0.01, measurement_std_n=0.05)
    est = kf.filter_series(z_sp)
    err = est - truth[:, None]
    settled = np.r_[20:150, 170:300]
    assert np.sqrt(np.mean(err[settled] ** 2)) < 0.5 * 0.05  # under half the sensor noise
    assert np.abs(err[settled][spikes[settled]]).max() < 0.2  # a 2 N spike barely moves it
    assert np.abs(err[154:160]).max() < 0.25  # the real 1 N step is followed within 4 samples


def test_kalman_refuses_wrong_shapes_and_non_finite():
    kf = TaxelKalman()
    with pytest.raises(DataError, match="shape"):
        kf.update(np.zeros(96))
    with pytest.raises(DataError, match="NaN"):
        kf.update(_reading(z=np.inf))
    with pytest.raises(ConfigError):
        TaxelKalman(process_std_n=0, measurement_std_n=0)


def test_plot_tactile_writes_a_png(tmp_path):
    raw = TaxelNoise(seed=0)(_reading(z=1.0))
    filt = TaxelKalman().filter_series(np.stack([raw] * 3))[-1]
    p = plot_tactile(raw, filt, tmp_path / "t.png", title="grip")
    assert p.exists() and p.stat().st_size > 5000
