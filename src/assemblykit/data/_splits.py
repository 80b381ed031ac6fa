"""Train/test splits: official, stratified, group-aware, and train/validation/test.

Every function returns integer index arrays (sorted, disjoint) into the samples and is
reproducible: the same ``random_state`` gives the same splits.

Decisions
---------
- Stratified splits need two samples of a class to put one on each side. A class with a
  single sample goes to the training side of every split (a test sample of a class the
  model never saw cannot be classified) and a :class:`UserWarning` says so; the other
  samples are split by :class:`sklearn.model_selection.StratifiedShuffleSplit` with the
  test count taken from the whole data.
- Group splits count ``test_size`` in *samples*, as the stratified splits do (sklearn's
  ``GroupShuffleSplit`` counts groups, which differs when groups differ in size). Groups
  are visited in a random order and each joins the test side when that brings the test
  side's per-class counts (one class when ``y`` is None) closer to
  ``test_size`` times the totals: a greedy stratified-group shuffle split.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from assemblykit.data._dataset import Dataset
from assemblykit.errors import DataError

IndexPair = tuple[np.ndarray, np.ndarray]


def official_split(ds: Dataset) -> IndexPair:
    """Indices of the official train and test samples (``ds.split``).

    Raises
    ------
    DataError
        ``ds`` has no official split.
    """
    if ds.split is None:
        raise DataError("this dataset has no official split; use stratified_splits or group_splits")
    return np.flatnonzero(ds.split == "train"), np.flatnonzero(ds.split == "test")


def _check_size(test_size: float, name: str = "test_size") -> float:
    if not isinstance(test_size, int | float) or not 0.0 < float(test_size) < 1.0:
        raise DataError(f"{name} must be a fraction in (0, 1), got {test_size!r}")
    return float(test_size)


def _check_n_splits(n_splits: Any) -> int:
    if not isinstance(n_splits, int | np.integer) or n_splits < 1:
        raise DataError(f"n_splits must be a positive integer, got {n_splits!r}")
    return int(n_splits)


def _labels(y: Any) -> np.ndarray:
    y = np.asarray(y)
    if y.ndim != 1 or len(y) < 2:
        raise DataError(f"y must be a 1-D array of at least 2 labels, got shape {y.shape}")
    return y


def stratified_splits(
    y: Any,
    *,
    n_splits: int,
    test_size: float = 0.25,
    random_state: int | np.random.Generator | None = None,
) -> Iterator[IndexPair]:
    """Random splits that keep the class proportions of ``y`` on both sides.

    Parameters
    ----------
    y : array-like of shape (n,)
        Class labels (ids or names).
    n_splits : int
        Number of (train, test) pairs to yield.
    test_size : float, default=0.25
        Fraction of all samples in the test side (rounded up, as sklearn does).
    random_state : int, optional
        Seed; the same seed gives the same splits.

    Yields
    ------
    train_idx, test_idx : ndarray of int
        Sorted, disjoint indices covering all samples.
    """
    from sklearn.model_selection import StratifiedShuffleSplit

    y = _labels(y)
    n_splits, test_size = _check_n_splits(n_splits), _check_size(test_size)
    classes, inverse, counts = np.unique(y, return_inverse=True, return_counts=True)
    lonely = np.isin(inverse, np.flatnonzero(counts < 2))
    if lonely.any():
        warnings.warn(
            f"classes {classes[counts < 2].tolist()} have a single sample; it is always put "
            "in the training side",
            UserWarning,
            stacklevel=2,
        )
    rest = np.flatnonzero(~lonely)
    # ceil as sklearn does; the epsilon keeps 0.1 * 30 = 3.0000000000000004 at 3
    n_test = int(np.ceil(test_size * len(y) - 1e-9))
    n_classes = int((counts >= 2).sum())
    if n_test < n_classes or len(rest) - n_test < n_classes:
        raise DataError(
            f"cannot stratify {len(rest)} samples of {n_classes} classes into a test side of "
            f"{n_test}: each side needs at least one sample per class"
        )
    sss = StratifiedShuffleSplit(
        n_splits=n_splits, test_size=n_test, random_state=_seed(random_state)
    )
    lonely_idx = np.flatnonzero(lonely)

    def generate() -> Iterator[IndexPair]:
        for train, test in sss.split(np.zeros(len(rest)), y[rest]):
            yield np.sort(np.concatenate([rest[train], lonely_idx])), np.sort(rest[test])

    return generate()


def _seed(random_state: Any) -> int | None:
    if isinstance(random_state, np.random.Generator):
        return int(random_state.integers(2**31 - 1))
    return random_state


def _greedy_group_test(
    counts: np.ndarray, target: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """Groups chosen for the test side; ``counts`` is (n_groups, n_classes)."""
    order = rng.permutation(len(counts))
    chosen = np.zeros(len(counts), dtype=bool)
    have = np.zeros(counts.shape[1])
    for g in order:
        new = have + counts[g]
        if ((new - target) ** 2).sum() < ((have - target) ** 2).sum():
            chosen[g] = True
            have = new
    if not chosen.any():
        chosen[order[0]] = True
    if chosen.all():
        chosen[order[-1]] = False
    return chosen


def group_splits(
    groups: Any,
    y: Any = None,
    *,
    n_splits: int,
    test_size: float = 0.25,
    random_state: int | np.random.Generator | None = None,
) -> Iterator[IndexPair]:
    """Random splits in which the samples of a group never straddle train and test.

    Parameters
    ----------
    groups : array-like of shape (n,)
        Group of each sample (grid position, demonstration, recording session).
    y : array-like of shape (n,), optional
        Class labels; when given, the test side's class proportions follow the totals as
        closely as whole groups allow.
    n_splits : int
    test_size : float, default=0.25
        Target fraction of samples on the test side (approximate: groups are indivisible).
    random_state : int, optional

    Yields
    ------
    train_idx, test_idx : ndarray of int
    """
    groups = np.asarray(groups)
    if groups.ndim != 1:
        raise DataError(f"groups must be 1-D, got shape {groups.shape}")
    n_splits, test_size = _check_n_splits(n_splits), _check_size(test_size)
    uniq, codes = np.unique(groups, return_inverse=True)
    if len(uniq) < 2:
        raise DataError(f"group splits need at least 2 groups, got {len(uniq)}")
    if y is None:
        cls = np.zeros(len(groups), dtype=np.int64)
    else:
        y = _labels(y)
        if y.shape != groups.shape:
            raise DataError(f"y has shape {y.shape} but groups has shape {groups.shape}")
        cls = np.unique(y, return_inverse=True)[1]
    counts = np.zeros((len(uniq), cls.max() + 1))
    np.add.at(counts, (codes, cls), 1)
    target = test_size * counts.sum(axis=0)
    rng = np.random.default_rng(random_state)

    def generate() -> Iterator[IndexPair]:
        for _ in range(n_splits):
            is_test = _greedy_group_test(counts, target, rng)[codes]
            yield np.flatnonzero(~is_test), np.flatnonzero(is_test)

    return generate()


def _fractions(fractions: Sequence[float]) -> np.ndarray:
    f = np.asarray(fractions, dtype=np.float64)
    if f.shape != (3,) or (f < 0).any() or f[0] <= 0 or f.sum() <= 0:
        raise DataError(
            f"fractions must be 3 non-negative numbers (train > 0), e.g. (0.6, 0.2, 0.2) or "
            f"(7, 2, 1), got {fractions!r}"
        )
    return f / f.sum()


def train_val_test_split(
    n_or_y: int | Any,
    fractions: Sequence[float] = (0.6, 0.2, 0.2),
    *,
    groups: Any = None,
    random_state: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split samples into train, validation and test indices.

    Parameters
    ----------
    n_or_y : int or array-like of shape (n,)
        A number of samples (plain shuffle) or class labels (stratified).
    fractions : 3 numbers, default=(0.6, 0.2, 0.2)
        Train, validation and test shares; normalised, so ``(7, 2, 1)`` means 70/20/10.
        A zero share gives an empty part.
    groups : array-like of shape (n,), optional
        Samples sharing a group stay in one part (shares are then approximate).
    random_state : int, optional

    Returns
    -------
    train_idx, val_idx, test_idx : ndarray of int
        Sorted, disjoint, covering ``range(n)``.
    """
    f = _fractions(fractions)
    if np.ndim(n_or_y) == 0:
        n = int(n_or_y)
        if n < 1:
            raise DataError(f"n must be positive, got {n_or_y!r}")
        y = None
    else:
        y = _labels(n_or_y)
        n = len(y)
    rng = np.random.default_rng(random_state)
    all_idx = np.arange(n)
    empty = np.array([], dtype=np.int64)

    def cut(idx: np.ndarray, share: float) -> tuple[np.ndarray, np.ndarray]:
        """Split ``idx`` into (kept, taken) with about ``share`` of it taken."""
        if share <= 0:
            return idx, empty
        seed = int(rng.integers(2**31 - 1))
        if groups is not None:
            g = np.asarray(groups)
            if g.shape != (n,):
                raise DataError(f"groups must have shape ({n},), got {g.shape}")
            sub_y = None if y is None else y[idx]
            keep, take = next(
                group_splits(g[idx], sub_y, n_splits=1, test_size=share, random_state=seed)
            )
        elif y is not None:
            keep, take = next(
                stratified_splits(y[idx], n_splits=1, test_size=share, random_state=seed)
            )
        else:
            perm = np.random.default_rng(seed).permutation(len(idx))
            k = round(share * len(idx))
            take, keep = np.sort(perm[:k]), np.sort(perm[k:])
        return idx[keep], idx[take]

    rest, test = cut(all_idx, f[2])
    train, val = cut(rest, f[1] / (f[0] + f[1]))
    return np.sort(train), np.sort(val), np.sort(test)
