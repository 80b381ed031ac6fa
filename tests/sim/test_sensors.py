import numpy as np
import pytest

from assemblykit.errors import ConfigError, DataError
from assemblykit.ingest.dynpick import DYNPICK_SENSITIVITY
from assemblykit.sim.sensors import SENSOR_PRESETS, SensorModel, dynpick, preset, tare


def _t(n=20000, dt=1e-3):
    return np.arange(n) * dt


def test_white_noise_has_the_configured_std_and_zero_mean():
    m = SensorModel(noise_std=(0.5, 2.0))
    y = m.apply(np.zeros((20000, 2)), _t(), np.random.default_rng(1))
    np.testing.assert_allclose(y.std(axis=0), [0.5, 2.0], rtol=0.03)
    assert np.all(np.abs(y.mean(axis=0)) < 4 * np.array([0.5, 2.0]) / np.sqrt(20000))


def test_quantisation_puts_every_reading_on_the_resolution_grid():
    m = SensorModel(noise_std=0.3, resolution=0.25)
    y = m.apply(np.full((1000, 1), 1.1), _t(1000), np.random.default_rng(2))
    steps = y / 0.25
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    assert np.unique(np.diff(np.unique(y))).min() == pytest.approx(0.25)


def test_bias_drift_and_saturation():
    t = _t(1001)
    m = SensorModel(bias=1.0, drift_rate=2.0, range_min=-5.0, range_max=2.5)
    y = m.apply(np.zeros((1001, 1)), t, np.random.default_rng(0))[:, 0]
    assert y[0] == pytest.approx(1.0)
    assert y[500] == pytest.approx(2.0)
    assert y.max() == pytest.approx(2.5)


def test_random_walk_variance_grows_linearly_in_time():
    m = SensorModel(random_walk_std=1.0)
    rng = np.random.default_rng(3)
    t = _t(1001)
    ends = np.array([m.apply(np.zeros((1001, 1)), t, rng)[-1, 0] for _ in range(400)])
    assert ends.var() == pytest.approx(1.0, rel=0.2)  # sigma^2 * 1 s


def test_decimation_holds_the_latest_sensor_sample():
    m = SensorModel(sample_rate=100.0)
    t = _t(100, 1e-3)  # 1 kHz simulator, 0.1 s
    sig = t[:, None] * 10
    ts, ys = m.sample(sig, t, np.random.default_rng(0))
    np.testing.assert_allclose(ts, np.arange(10) / 100.0)
    np.testing.assert_allclose(ys[:, 0], ts * 10)
    held = m.apply(sig, t, np.random.default_rng(0))
    assert held.shape == (100, 1)
    np.testing.assert_allclose(held[:10, 0], 0.0)
    np.testing.assert_allclose(held[15, 0], 0.1)


def test_same_seed_same_readings():
    m = dynpick()
    sig = np.ones((300, 6))
    a = m.apply(sig, _t(300), np.random.default_rng(7))
    b = m.apply(sig, _t(300), np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)


def test_dynpick_is_quantised_to_one_lsb_and_tare_reads_zero():
    m = dynpick()
    sens = np.asarray(DYNPICK_SENSITIVITY)
    true = np.tile([0.0, 0.0, 0.0, 0.0, 0.0, 0.0], (2000, 1))
    y = m.apply(true, _t(2000), np.random.default_rng(5))
    lsb = y * sens
    np.testing.assert_allclose(lsb, np.round(lsb), atol=1e-6)
    # zero-point spread gives an offset of up to ~655 LSB; tare removes it
    tared, offset = tare(y, n=500)
    assert np.all(np.abs(tared[500:].mean(axis=0)) < 3 * (12 / sens) / np.sqrt(1500) + 0.5 / sens)
    assert np.abs(offset * sens).max() < 3 * 655


def test_dynpick_saturates_at_14_bits():
    m = dynpick(bias_std=0.0, noise_std=0.0)
    y = m.apply(np.full((5, 6), 1e4), _t(5), np.random.default_rng(0))
    np.testing.assert_allclose(y[0] * np.asarray(DYNPICK_SENSITIVITY) + 8192, 0x3FFF)


@pytest.mark.parametrize("name", sorted(SENSOR_PRESETS))
def test_presets_apply_to_their_channel_count(name):
    m = preset(name)
    y = m.apply(np.zeros((50, m.n_channels)), _t(50), np.random.default_rng(0))
    assert y.shape == (50, m.n_channels)
    assert np.isfinite(y).all()


def test_bad_settings_and_shapes_are_rejected():
    with pytest.raises(ConfigError, match="noise_std"):
        SensorModel(noise_std=-1.0)
    with pytest.raises(ConfigError, match="one per channel"):
        SensorModel(channel_names=("a", "b"), bias=(1.0, 2.0, 3.0))
    with pytest.raises(ConfigError, match="unknown sensor preset"):
        preset("nope")
    with pytest.raises(DataError, match="channels"):
        dynpick().apply(np.zeros((10, 3)), _t(10), np.random.default_rng(0))
    with pytest.raises(DataError, match="increasing"):
        SensorModel().apply(np.zeros((3, 1)), np.array([0.0, 0.0, 1.0]), np.random.default_rng(0))
