"""Seed 004 §2.4.1 preprocessing: trimming, fixed length, training-only z-score."""

import numpy as np
import pytest

from assemblykit.errors import DataError
from assemblykit.teach.preprocess import TrajectoryScaler, fix_length, trim_index, trim_table


def test_trim_keeps_ten_frames_before_first_z_below_threshold():
    z = np.concatenate(
        [np.linspace(0.30, 0.21, 40), np.linspace(0.199, 0.10, 20), np.full(30, 0.1)]
    )
    assert trim_index(z) == 40 - 10
    t = np.arange(len(z)) * 0.01 + 5.0
    out = trim_table({"timestamp": t, "z": z})
    assert len(out["z"]) == len(z) - 30
    assert out["timestamp"][0] == 0.0  # reset to zero
    assert out["timestamp"][10] == pytest.approx(0.10)
    assert (out["z"][:10] >= 0.20).all() and out["z"][10] < 0.20


def test_trim_buffer_is_clipped_at_the_start_and_trimming_twice_is_a_no_op():
    z = np.array([0.25, 0.22, 0.19, 0.15, 0.10])
    assert trim_index(z) == 0
    once = trim_table(
        {"timestamp": np.arange(60) * 0.01, "z": np.r_[np.full(30, 0.3), np.full(30, 0.1)]}
    )
    twice = trim_table(once)
    assert np.array_equal(once["z"], twice["z"])


def test_trajectory_that_never_enters_the_workspace_is_an_error():
    with pytest.raises(DataError, match="never goes below z = 0.2"):
        trim_index(np.full(50, 0.3))


def test_fix_length_truncates_or_pads_with_the_last_value():
    x = np.arange(12, dtype=float).reshape(2, 6)
    assert fix_length(x, 4).tolist() == [[0, 1, 2, 3], [6, 7, 8, 9]]
    padded = fix_length(x, 9)
    assert padded.shape == (2, 9)
    assert padded[:, :6].tolist() == x.tolist()
    assert (padded[0, 6:] == 5).all() and (padded[1, 6:] == 11).all()


def test_scaler_uses_training_statistics_only():
    rng = np.random.default_rng(0)
    train = rng.normal(3.0, 2.0, size=(20, 6, 50))
    test = rng.normal(-10.0, 5.0, size=(5, 6, 50))
    sc = TrajectoryScaler().fit(train)
    z_train = sc.transform(train)
    assert z_train.mean(axis=(0, 2)) == pytest.approx(np.zeros(6), abs=1e-5)
    assert z_train.std(axis=(0, 2)) == pytest.approx(np.ones(6), abs=1e-5)
    # the test part is mapped with the training mean/std, so it is far from zero mean
    assert (sc.transform(test).mean(axis=(0, 2)) < -5).all()
    assert sc.inverse_transform(z_train) == pytest.approx(train, abs=1e-4)
