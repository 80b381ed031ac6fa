"""Splits: official, stratified, group-aware, train/val/test."""

from __future__ import annotations

import numpy as np
import pytest

from assemblykit.data import (
    Dataset,
    group_splits,
    official_split,
    stratified_splits,
    train_val_test_split,
)
from assemblykit.errors import DataError

# 4 classes of unequal size (seed 000's alignment regions are unbalanced too)
Y = np.repeat(np.arange(4), [40, 30, 20, 10])
# 25 grid positions of 4 samples each (seed 001 records several tries per position)
GROUPS = np.repeat(np.arange(25), 4)
Y_BY_GROUP = GROUPS % 4  # every sample of a position shares its class


def _check_partition(parts, n):
    joined = np.concatenate(parts)
    assert len(joined) == n and np.array_equal(np.sort(joined), np.arange(n))
    for p in parts:
        assert np.array_equal(p, np.sort(p))


def test_official_split_follows_dataset_split():
    ds = Dataset(X=np.zeros((5, 1, 3)), split=["train", "test", "train", "test", "test"])
    tr, te = official_split(ds)
    assert tr.tolist() == [0, 2] and te.tolist() == [1, 3, 4]
    with pytest.raises(DataError, match="no official split"):
        official_split(Dataset(X=np.zeros((2, 1, 3))))


def test_stratified_splits_keep_class_proportions_and_partition():
    splits = list(stratified_splits(Y, n_splits=5, test_size=0.25, random_state=0))
    assert len(splits) == 5
    for tr, te in splits:
        _check_partition([tr, te], len(Y))
        assert len(te) == 25
        np.testing.assert_allclose(np.bincount(Y[te]), [10, 7.5, 5, 2.5], atol=1)
    assert len({tuple(te) for _, te in splits}) == 5  # the splits differ


def test_stratified_splits_are_reproducible_by_seed():
    a = [te for _, te in stratified_splits(Y, n_splits=3, random_state=7)]
    b = [te for _, te in stratified_splits(Y, n_splits=3, random_state=7)]
    c = [te for _, te in stratified_splits(Y, n_splits=3, random_state=8)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def test_stratified_single_sample_class_goes_to_train_with_warning():
    y = np.array([0] * 10 + [1] * 10 + [2])
    with pytest.warns(UserWarning, match="single sample"):
        splits = list(stratified_splits(y, n_splits=4, test_size=0.3, random_state=0))
    for tr, te in splits:
        _check_partition([tr, te], len(y))
        assert 20 in tr and len(te) == 7


def test_stratified_splits_reject_impossible_sizes():
    with pytest.raises(DataError, match="at least one sample per class"):
        stratified_splits(Y, n_splits=1, test_size=0.02)
    with pytest.raises(DataError, match="fraction"):
        stratified_splits(Y, n_splits=1, test_size=1.5)


@pytest.mark.parametrize("y", [None, Y_BY_GROUP])
def test_group_splits_never_straddle_groups(y):
    for tr, te in group_splits(GROUPS, y, n_splits=10, test_size=0.2, random_state=1):
        _check_partition([tr, te], len(GROUPS))
        assert not set(GROUPS[tr]) & set(GROUPS[te])
        assert abs(len(te) - 20) <= 4  # whole groups of 4


def test_group_splits_with_labels_stratify():
    for _, te in group_splits(GROUPS, Y_BY_GROUP, n_splits=10, test_size=0.25, random_state=2):
        counts = np.bincount(Y_BY_GROUP[te], minlength=4)
        expected = 0.25 * np.bincount(Y_BY_GROUP)
        assert (np.abs(counts - expected) <= 4).all(), counts  # within one group per class


def test_group_splits_reproducible_and_varied():
    a = [te for _, te in group_splits(GROUPS, n_splits=4, random_state=3)]
    b = [te for _, te in group_splits(GROUPS, n_splits=4, random_state=3)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert len({tuple(t) for t in a}) > 1
    with pytest.raises(DataError, match="2 groups"):
        group_splits(np.zeros(5), n_splits=1)


def test_train_val_test_sizes_from_fractions():
    tr, va, te = train_val_test_split(100, random_state=0)  # seed 001: 60/20/20
    _check_partition([tr, va, te], 100)
    assert (len(tr), len(va), len(te)) == (60, 20, 20)
    tr, va, te = train_val_test_split(50, (7, 2, 1), random_state=0)  # seed 003: 7:2:1
    assert (len(tr), len(va), len(te)) == (35, 10, 5)
    tr, va, te = train_val_test_split(10, (0.8, 0.0, 0.2), random_state=0)
    assert len(va) == 0 and len(te) == 2


def test_train_val_test_stratified_and_reproducible():
    tr, va, te = train_val_test_split(Y, random_state=4)
    _check_partition([tr, va, te], len(Y))
    for part, share in ((tr, 0.6), (va, 0.2), (te, 0.2)):
        np.testing.assert_allclose(
            np.bincount(Y[part], minlength=4), share * np.bincount(Y), atol=1
        )
    again = train_val_test_split(Y, random_state=4)
    assert all(np.array_equal(a, b) for a, b in zip((tr, va, te), again, strict=True))


def test_train_val_test_groups_stay_in_one_part():
    parts = train_val_test_split(Y_BY_GROUP, groups=GROUPS, random_state=5)
    _check_partition(list(parts), len(GROUPS))
    seen = [set(GROUPS[p]) for p in parts]
    assert not (seen[0] & seen[1] or seen[0] & seen[2] or seen[1] & seen[2])
    assert all(abs(len(p) - s * 100) <= 8 for p, s in zip(parts, (0.6, 0.2, 0.2), strict=True))


def test_train_val_test_rejects_bad_fractions():
    with pytest.raises(DataError, match="fractions"):
        train_val_test_split(10, (0.5, 0.5))
    with pytest.raises(DataError, match="fractions"):
        train_val_test_split(10, (0.0, 0.5, 0.5))
