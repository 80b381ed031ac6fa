"""Each augmentation's invariant, and augment() keeping groups for group-aware splits."""

import numpy as np
import pytest

from assemblykit.data import Dataset
from assemblykit.teach.augment import (
    AUGMENTATIONS,
    add_position_noise,
    augment,
    centroid_xy,
    offset_xy,
    resample_time,
    rotate_about_z,
    scale_about_centroid,
)


def _circle(n=400):
    s = np.linspace(0, 2 * np.pi, n)
    x = np.zeros((6, n))
    x[0], x[1], x[2] = 0.30 + 0.015 * np.cos(s), 0.01 + 0.015 * np.sin(s), 0.10
    x[5] = 1.5
    return x


def _path_length(x):
    return np.linalg.norm(np.diff(x[:3], axis=1), axis=0).sum()


def test_rotation_keeps_path_length_and_centroid_and_turns_yaw():
    x = _circle()
    r = rotate_about_z(x, np.deg2rad(12))
    assert _path_length(r) == pytest.approx(_path_length(x), rel=1e-12)
    assert centroid_xy(r) == pytest.approx(centroid_xy(x), abs=1e-12)
    assert r[5] == pytest.approx(x[5] + np.deg2rad(12))
    assert r[2] == pytest.approx(x[2]) and r[3] == pytest.approx(x[3])


def test_scaling_keeps_centroid_and_scales_path_length():
    x = _circle()
    s = scale_about_centroid(x, 1.08)
    assert centroid_xy(s) == pytest.approx(centroid_xy(x), abs=1e-12)
    assert _path_length(s) == pytest.approx(1.08 * _path_length(x), rel=1e-9)
    assert np.array_equal(s[2:], x[2:])


def test_offset_moves_centroid_only():
    x = _circle()
    o = offset_xy(x, 0.03, -0.02)
    assert centroid_xy(o) - centroid_xy(x) == pytest.approx([0.03, -0.02])
    assert _path_length(o) == pytest.approx(_path_length(x), rel=1e-12)


def test_noise_is_one_millimetre_on_positions_only():
    x = _circle(20000)
    n = add_position_noise(x, np.random.default_rng(0), 0.001)
    d = n - x
    assert d[:3].std() == pytest.approx(0.001, rel=0.02)
    assert np.array_equal(d[3:], np.zeros_like(d[3:]))


def test_resampling_stretches_time_and_keeps_the_path():
    x = _circle(400)
    r = resample_time(x, 1.2)
    assert r.shape == (6, 480)
    assert r[:, 0] == pytest.approx(x[:, 0]) and r[:, -1] == pytest.approx(x[:, -1])
    assert _path_length(r) == pytest.approx(_path_length(x), rel=1e-3)


def test_augment_appends_copies_that_keep_their_source_group():
    rng = np.random.default_rng(1)
    X = np.stack([_circle(100) + rng.normal(0, 1e-4, (6, 100)) for _ in range(4)])
    ds = Dataset(X=X, y=[0, 0, 1, 1], class_names=["a", "b"], groups=np.array(["d0", "d1", "d2", "d3"]),
                 lengths=[100, 80, 100, 60])  # fmt: skip
    aug = augment(ds, 5, rng=0)
    assert len(aug) == 4 * 6 and aug.meta["n_originals"] == 4
    assert np.array_equal(aug.X[:4], ds.X)  # originals first, untouched
    assert aug.groups[4:].tolist() == [g for g in ds.groups for _ in range(5)]
    assert aug.y[4:].tolist() == [c for c in ds.y for _ in range(5)]
    # mode "each": copy k of a demonstration applies technique k (resample changes the length)
    copies = aug.X[4:9]
    assert not np.array_equal(copies[0], X[0])
    assert aug.lengths[4:8].tolist() == [100] * 4  # noise, scale, rotate, offset keep time
    assert 80 <= aug.lengths[8] <= 120 and aug.lengths[8] != 100  # resample by 0.8-1.2
    # a series shorter than L is padded again from its new last value
    short = aug.X[4 + 5 * 3 + 3]  # demonstration d3 (length 60), offset copy
    assert (short[:, 60:] == short[:, 59:60]).all()
    assert aug.X[4 + 5 * 3 + 3, 0, 0] - X[3, 0, 0] == pytest.approx(
        aug.X[4 + 5 * 3 + 3, 0, 30] - X[3, 0, 30], abs=1e-6
    )


def test_augment_is_reproducible_and_chain_mode_applies_all():
    X = np.stack([_circle(50)] * 2)
    ds = Dataset(X=X, y=[0, 1], class_names=["a", "b"])
    a, b = augment(ds, 3, rng=7), augment(ds, 3, rng=7)
    assert np.array_equal(a.X, b.X)
    assert a.groups.tolist() == [0, 1, 0, 0, 0, 1, 1, 1]
    c = augment(ds, 2, rng=7, mode="chain")
    assert len(c) == 6 and len(AUGMENTATIONS) == 5
    for k in range(2, 6):  # every technique at once: moved, and stretched in time
        assert np.abs(centroid_xy(c.X[k]) - centroid_xy(X[0])).max() > 1e-4
        assert 40 <= c.lengths[k] <= 60
