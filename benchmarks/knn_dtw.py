"""Speed of assemblykit's kNN-DTW against aeon's, with identical predictions asserted.

Runs every univariate, equal-length classification problem shipped in aeon's ``datasets/data``
folder (read from the shipped ``.ts`` files, no download) at each window, timing fit + predict
of :class:`assemblykit.models.KNeighborsDTWClassifier` and of
``aeon.classification.distance_based.KNeighborsTimeSeriesClassifier(distance="dtw")``.
Both are warmed on a tiny problem first so that numba compilation is excluded (and reported).
"matrix s" times aeon's parallel ``dtw_pairwise_distance`` alone (the brute-force kernel without
the classifier's per-query overhead), "ratio" is that time over ours.

    .venv/bin/python benchmarks/knn_dtw.py                       # all threads
    .venv/bin/python benchmarks/knn_dtw.py --n-jobs 1            # single thread, both
    .venv/bin/python benchmarks/knn_dtw.py --datasets OSULeaf --windows 1.0
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np


def shipped_univariate() -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Univariate equal-length classification problems shipped with aeon, by name."""
    import aeon.datasets
    from aeon.datasets import load_from_ts_file

    root = Path(aeon.datasets.__file__).parent / "data"
    out = {}
    for train_file in sorted(root.glob("*/*_TRAIN.ts")):
        name = train_file.name[: -len("_TRAIN.ts")]
        test_file = train_file.with_name(f"{name}_TEST.ts")
        if not test_file.exists():
            continue
        try:
            X_tr, y_tr = load_from_ts_file(str(train_file))
            X_te, y_te = load_from_ts_file(str(test_file))
        except Exception:  # noqa: BLE001 - regression/forecasting files have no class labels
            continue
        if not isinstance(X_tr, np.ndarray) or not isinstance(X_te, np.ndarray):
            continue  # unequal length: kept as lists by aeon
        if X_tr.shape[1] != 1 or y_tr.dtype.kind not in "OUS":
            continue
        out[name] = (X_tr, y_tr, X_te, y_te)
    return out


def _ours(X_tr, y_tr, X_te, k, window, n_jobs):
    from assemblykit.models import KNeighborsDTWClassifier

    clf = KNeighborsDTWClassifier(k=k, window=window, n_jobs=n_jobs)
    return clf.fit(X_tr, y_tr).predict(X_te)


def _aeon(X_tr, y_tr, X_te, k, window, n_jobs):
    from aeon.classification.distance_based import KNeighborsTimeSeriesClassifier

    clf = KNeighborsTimeSeriesClassifier(
        distance="dtw", distance_params={"window": window}, n_neighbors=k, n_jobs=n_jobs
    )
    return clf.fit(X_tr, y_tr).predict(X_te)


def _brute(X_tr, y_tr, X_te, k, window, n_jobs):
    """aeon's parallel distance matrix alone: the brute-force cost without per-query overhead."""
    from aeon.distances import dtw_pairwise_distance

    d = dtw_pairwise_distance(X_te, X_tr, window=window, n_jobs=n_jobs)
    return np.argsort(d, axis=1, kind="stable")[:, :k]


def _timed(fn, *args, repeat: int):
    best, pred = np.inf, None
    for _ in range(repeat):
        start = time.perf_counter()
        pred = fn(*args)
        best = min(best, time.perf_counter() - start)
    return best, pred


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datasets", nargs="*", help="names (default: all shipped univariate)")
    parser.add_argument("--windows", nargs="*", type=float, default=[0.1, 1.0])
    parser.add_argument("--k", type=int, default=1)
    parser.add_argument("--n-jobs", type=int, default=-1, help="threads for both (default all)")
    parser.add_argument("--repeat", type=int, default=1, help="best of this many runs")
    parser.add_argument("--max-test", type=int, help="use only the first N test series")
    parser.add_argument("--no-matrix", action="store_true", help="skip aeon's distance matrix")
    args = parser.parse_args()
    warnings.simplefilter("ignore", FutureWarning)

    data = shipped_univariate()
    names = args.datasets or sorted(data, key=lambda n: data[n][0].shape[2])
    rng = np.random.default_rng(0)
    X_w, y_w = rng.normal(size=(6, 1, 16)), np.array(["a", "b"] * 3)
    start = time.perf_counter()
    for window in (0.1, 1.0):
        _ours(X_w, y_w, X_w, 1, window, args.n_jobs)
    compile_ours = time.perf_counter() - start
    start = time.perf_counter()
    for window in (0.1, 1.0):
        _aeon(X_w, y_w, X_w, 1, window, args.n_jobs)
    compile_aeon = time.perf_counter() - start
    print(
        f"warm-up (numba compile or cache load): ours {compile_ours:.2f} s, "
        f"aeon {compile_aeon:.2f} s; k={args.k}, n_jobs={args.n_jobs}"
    )
    header = f"{'dataset':<26}{'train':>6}{'test':>6}{'length':>7}{'window':>7}"
    header += f"{'ours s':>10}{'aeon s':>10}{'speed-up':>10}{'matrix s':>10}{'ratio':>8}{'acc':>7}"
    print(header)
    for name in names:
        X_tr, y_tr, X_te, y_te = data[name]
        X_te, y_te = X_te[: args.max_test], y_te[: args.max_test]
        for window in args.windows:
            call = (X_tr, y_tr, X_te, args.k, window, args.n_jobs)
            t_ours, p_ours = _timed(_ours, *call, repeat=args.repeat)
            t_aeon, p_aeon = _timed(_aeon, *call, repeat=args.repeat)
            t_brute = np.nan
            if not args.no_matrix:
                t_brute, _ = _timed(_brute, *call, repeat=args.repeat)
            if not np.array_equal(p_ours, p_aeon):
                raise AssertionError(f"{name} window={window}: predictions differ from aeon")
            acc = float(np.mean(p_ours == y_te))
            print(
                f"{name:<26}{len(X_tr):>6}{len(X_te):>6}{X_tr.shape[2]:>7}{window:>7.2f}"
                f"{t_ours:>10.3f}{t_aeon:>10.3f}{t_aeon / t_ours:>9.1f}x"
                f"{t_brute:>10.3f}{t_brute / t_ours:>7.1f}x{acc:>7.3f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
