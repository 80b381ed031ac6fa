"""Numba kernels for exact nearest-neighbour search under dynamic time warping (DTW).

Distances are *squared*: the cost of a cell is the squared Euclidean distance across channels
(dependent multivariate DTW, one warping path for all channels) and no square root is taken,
which is aeon's ``dtw_distance``. Series are stored time-major, ``(length, channels)``, so the
cost of a cell reads contiguous memory.

The search follows the UCR Suite (Rakthanmanon et al., KDD 2012) with the pruning of
EAPrunedDTW (Herrmann & Webb, Pattern Recognition 2021):

1. lower bounds for every candidate: LB_Kim (the first and last cells lie on every warping
   path) folded into LB_Keogh of the query against the candidate's envelope; candidates are
   visited in order of that bound so that a tight k-th best distance is found early;
2. a second, reversed LB_Keogh (candidate against the query's envelope), early abandoned;
3. DTW that skips every cell whose cost plus the LB_Keogh of the rows still ahead exceeds the
   current k-th best, and abandons once a whole row is skipped.

Pruning never changes a distance that is kept: every cell on an optimal path is below the
threshold, so its value is computed with exactly the same floating-point operations as the full
dynamic programme (aeon's recurrence ``cost + min(diagonal, top, left)``). A tiny relative slack
(:data:`_SLACK`) on thresholds absorbs the rounding of the lower bounds themselves.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

# Relative slack added to the k-th best distance before comparing lower bounds with it. Lower
# bounds and DTW sum the same non-negative terms in different orders, so their rounding differs
# by at most ~2 * length * 1.1e-16 relative; 1e-9 is far above that and prunes almost nothing less.
_SLACK = 1e-9

# Same floating-point contraction as aeon's kernels (``fastmath=True`` there) so that cell values
# agree bit for bit, but without the ``nnan``/``ninf`` flags: this code compares against inf.
_FASTMATH = {"contract", "reassoc", "nsz", "arcp", "afn"}


def sakoe_chiba_radius(length: int, window: float) -> int:
    """Half-width in cells of a Sakoe–Chiba band given as a fraction of the series length.

    Matches aeon (``_dtw_distance_direct``): ``int(window * length)`` in float64, so the product
    is truncated (``0.1 * 150 -> 15``, ``0.29 * 100 = 28.999... -> 28``); ``window == 1`` is the
    full matrix. Cell ``(i, j)`` is in the band when ``|i - j| <= radius``.
    """
    if window == 1.0:
        return int(length)
    return int(float(window) * int(length))


@njit(cache=True)
def _envelope_1d(a, radius, upper, lower):
    """Running max / min of ``a`` over ``[i - radius, i + radius]`` (Lemire's deques, O(n))."""
    n = a.shape[0]
    if radius >= n - 1:
        hi = a[0]
        lo = a[0]
        for i in range(1, n):
            hi = max(hi, a[i])
            lo = min(lo, a[i])
        for i in range(n):
            upper[i] = hi
            lower[i] = lo
        return
    dq_hi = np.empty(n, dtype=np.int64)
    dq_lo = np.empty(n, dtype=np.int64)
    h_hi = 0
    t_hi = 0
    h_lo = 0
    t_lo = 0
    for j in range(n + radius):
        if j < n:
            while t_hi > h_hi and a[dq_hi[t_hi - 1]] <= a[j]:
                t_hi -= 1
            dq_hi[t_hi] = j
            t_hi += 1
            while t_lo > h_lo and a[dq_lo[t_lo - 1]] >= a[j]:
                t_lo -= 1
            dq_lo[t_lo] = j
            t_lo += 1
        i = j - radius
        if i >= 0:
            while dq_hi[h_hi] < i - radius:
                h_hi += 1
            while dq_lo[h_lo] < i - radius:
                h_lo += 1
            upper[i] = a[dq_hi[h_hi]]
            lower[i] = a[dq_lo[h_lo]]


@njit(cache=True)
def _envelope_series(x, radius, upper, lower):
    """Per-channel envelope of one time-major series ``x`` (length, channels)."""
    for ch in range(x.shape[1]):
        _envelope_1d(x[:, ch], radius, upper[:, ch], lower[:, ch])


@njit(cache=True, parallel=True)
def envelopes(X, radius):
    """Upper and lower LB_Keogh envelopes of a time-major collection ``X`` (n, length, channels)."""
    upper = np.empty_like(X)
    lower = np.empty_like(X)
    for t in prange(X.shape[0]):
        _envelope_series(X[t], radius, upper[t], lower[t])
    return upper, lower


@njit(cache=True, fastmath=_FASTMATH)
def _cell_cost(x, i, y, j):
    """Squared Euclidean distance between time point ``i`` of ``x`` and ``j`` of ``y``."""
    d = 0.0
    for ch in range(x.shape[1]):
        diff = x[i, ch] - y[j, ch]
        d += diff * diff
    return d


@njit(cache=True, fastmath=True)
def _cell(x, i, y, j, m):
    """DTW cell value: cost of ``(i, j)`` plus ``m``, the smallest predecessor.

    Written exactly as aeon's kernels are (``fastmath=True``, univariate ``diff * diff + m`` that
    LLVM fuses into one FMA, multivariate channel sum then ``+ m``) so that values agree bit for
    bit; no infinities or NaNs are compared here.
    """
    if x.shape[1] == 1:
        diff = x[i, 0] - y[j, 0]
        return diff * diff + m
    d = 0.0
    for ch in range(x.shape[1]):
        diff = x[i, ch] - y[j, ch]
        d += diff * diff
    return d + m


@njit(cache=True, fastmath=_FASTMATH)
def _keogh_row(x, i, upper, lower):
    """Squared distance from point ``i`` of ``x`` to the band ``[lower[i], upper[i]]``, summed."""
    d = 0.0
    for ch in range(x.shape[1]):
        v = x[i, ch]
        if v > upper[i, ch]:
            diff = v - upper[i, ch]
            d += diff * diff
        elif v < lower[i, ch]:
            diff = v - lower[i, ch]
            d += diff * diff
    return d


@njit(cache=True, fastmath=_FASTMATH)
def lb_kim(x, y):
    """LB_Kim for equal lengths: the first and last cells are on every warping path."""
    n = x.shape[0]
    d = _cell_cost(x, 0, y, 0)
    if n > 1:
        d += _cell_cost(x, n - 1, y, n - 1)
    return d


@njit(cache=True, fastmath=_FASTMATH)
def lb_keogh(x, y, upper, lower, cutoff=np.inf):
    """LB_Keogh of ``x`` against the envelope of ``y``, with LB_Kim at both ends.

    Rows 0 and ``n - 1`` contribute the exact cost of the corner cells (LB_Kim), every other row
    the distance of ``x[i]`` to ``y``'s envelope; summed per channel for multivariate series.
    Stops (returning the partial sum, already ``> cutoff``) once the sum exceeds ``cutoff``.
    """
    n = x.shape[0]
    d = lb_kim(x, y)
    for i in range(1, n - 1):
        d += _keogh_row(x, i, upper, lower)
        if d > cutoff:
            return d
    return d


@njit(cache=True, fastmath=_FASTMATH)
def _row_bounds(x, y, upper, lower, cb):
    """``cb[i]`` = lower bound on the cost a warping path pays in rows ``i ..`` (``cb[n] = 0``)."""
    n = x.shape[0]
    cb[n] = 0.0
    if n == 1:
        cb[0] = _cell_cost(x, 0, y, 0)
        return
    cb[n - 1] = _cell_cost(x, n - 1, y, n - 1)
    for i in range(n - 2, 0, -1):
        cb[i] = cb[i + 1] + _keogh_row(x, i, upper, lower)
    cb[0] = cb[1] + _cell_cost(x, 0, y, 0)


@njit(cache=True, fastmath=_FASTMATH)
def _dtw_pruned(x, y, radius, cutoff, cb, prev, curr):
    """Squared DTW of equal-length time-major ``x``, ``y`` in a Sakoe–Chiba band, pruned.

    Returns the exact DTW distance when it is ``<= cutoff`` and ``inf`` otherwise. A cell
    ``(i, j)`` whose value ``D`` satisfies ``D + cb[i + 1] > cutoff`` cannot lie on a path that
    ends within ``cutoff``; such cells are skipped (read as inf) — with ``cb = 0`` this is
    PrunedDTW, with LB_Keogh tails the UCR Suite's cumulative bound. ``prev``/``curr`` are
    work buffers of length ``n + 1``; buffer index ``j + 1`` holds column ``j``.
    """
    n = x.shape[0]
    inf = np.inf
    for j in range(n + 1):
        prev[j] = inf
        curr[j] = inf
    prev[0] = 0.0
    start = 0  # first column of the previous row whose value is within its threshold
    last_ok = -1  # last such column; the virtual row -1 holds only the origin at column -1
    for i in range(n):
        thr = cutoff - cb[i + 1]
        lo = max(start, i - radius)
        hi = min(n - 1, i + radius)
        if lo > hi:
            return inf
        curr[lo] = inf  # column lo - 1: outside the band or pruned
        new_start = -1
        new_last = -1
        # The left neighbour is carried in a register: the recurrence along a row is a serial
        # dependency chain, and a store-to-load round trip through ``curr`` would lengthen it.
        left = inf
        # Columns reachable from the previous row (diagonal / top neighbours in play).
        stop = min(hi, last_ok + 1)
        j = lo
        while j <= stop:
            d = _cell(x, i, y, j, min(min(prev[j], prev[j + 1]), left))
            curr[j + 1] = d
            left = d
            if d <= thr:
                new_last = j
                if new_start < 0:
                    new_start = j
            j += 1
        # Beyond the previous row's last live column only the left neighbour can be live.
        while j <= hi and left <= thr:
            d = _cell(x, i, y, j, left)
            curr[j + 1] = d
            left = d
            if d <= thr:
                new_last = j
            j += 1
        if new_start < 0:
            return inf  # the whole row is pruned: early abandon
        # Column j (the first not written) may hold a value from two rows ago; the next row
        # reads at most up to column new_last + 1 <= j, so clearing this one cell suffices.
        if j < n:
            curr[j + 1] = inf
        start = new_start
        last_ok = new_last
        prev, curr = curr, prev
    if last_ok != n - 1:
        return inf
    return prev[n]


@njit(cache=True)
def dtw_distance_tm(x, y, radius, cutoff=np.inf):
    """Squared DTW of time-major ``x``, ``y`` (length, channels) with Sakoe–Chiba ``radius``.

    ``inf`` when the distance exceeds ``cutoff`` (early abandoned); exact otherwise.
    """
    n = x.shape[0]
    cb = np.zeros(n + 1)
    prev = np.empty(n + 1)
    curr = np.empty(n + 1)
    return _dtw_pruned(x, y, radius, cutoff, cb, prev, curr)


@njit(cache=True)
def _insert(best_d, best_i, d, t):
    """Insert ``(d, t)`` into the k best pairs, kept sorted by (distance, index)."""
    k = best_d.shape[0]
    if d > best_d[k - 1] or (d == best_d[k - 1] and t > best_i[k - 1]):
        return
    p = k - 1
    while p > 0 and (best_d[p - 1] > d or (best_d[p - 1] == d and best_i[p - 1] > t)):
        best_d[p] = best_d[p - 1]
        best_i[p] = best_i[p - 1]
        p -= 1
    best_d[p] = d
    best_i[p] = t


@njit(cache=True, fastmath=_FASTMATH)
def _query(q, X, upper, lower, radius, k, prune, best_d, best_i):
    """The k nearest training series of one query ``q`` (length, channels).

    Fills ``best_d``/``best_i`` and returns whether another training series lies at exactly
    the k-th distance (a tie at the boundary). Every series at that distance is computed in
    full: a bound or an abandoned DTW only ever discards distances above the k-th best.
    """
    n_train, n = X.shape[0], X.shape[1]
    for m in range(k):
        best_d[m] = np.inf
        best_i[m] = n_train
    prev = np.empty(n + 1)
    curr = np.empty(n + 1)
    cb = np.zeros(n + 1)
    seen = np.full(n_train, np.inf)
    if not prune:
        for t in range(n_train):
            seen[t] = _dtw_pruned(q, X[t], radius, np.inf, cb, prev, curr)
            _insert(best_d, best_i, seen[t], t)
    else:
        lb = np.empty(n_train)
        for t in range(n_train):
            lb[t] = lb_keogh(q, X[t], upper[t], lower[t])
        order = np.argsort(lb, kind="mergesort")
        reverse = radius < n - 1  # at full window the query's envelope is its min/max: useless
        q_upper = np.empty_like(q)
        q_lower = np.empty_like(q)
        if reverse:
            _envelope_series(q, radius, q_upper, q_lower)
        for o in range(n_train):
            t = order[o]
            kth = best_d[k - 1]
            cutoff = kth + kth * _SLACK
            if lb[t] > cutoff:
                break  # visited in increasing bound: no later candidate can enter
            if reverse and lb_keogh(X[t], q, q_upper, q_lower, cutoff) > cutoff:
                continue
            if kth < np.inf:
                _row_bounds(q, X[t], upper[t], lower[t], cb)
            d = _dtw_pruned(q, X[t], radius, cutoff, cb, prev, curr)
            if d < np.inf:
                seen[t] = d
                _insert(best_d, best_i, d, t)
    at_or_below = 0
    for t in range(n_train):
        if seen[t] <= best_d[k - 1]:
            at_or_below += 1
    return at_or_below > k


@njit(cache=True, parallel=True)
def knn_dtw(Q, X, upper, lower, radius, k, prune=True):
    """Exact k nearest neighbours under squared DTW, parallel over the queries.

    Parameters
    ----------
    Q : ndarray of shape (n_queries, length, channels), float64, time-major
    X : ndarray of shape (n_train, length, channels), float64, time-major
    upper, lower : ndarray like ``X``
        LB_Keogh envelopes of ``X`` for ``radius`` (:func:`envelopes`).
    radius : int
        Sakoe–Chiba half-width in cells.
    k : int
        Number of neighbours, ``1 <= k <= n_train``.
    prune : bool
        ``False`` computes every DTW in full (reference for tests).

    Returns
    -------
    index : ndarray of shape (n_queries, k), int64
        Neighbours sorted by (distance, training index): ties go to the lower index.
    distance : ndarray of shape (n_queries, k), float64
    tied : ndarray of shape (n_queries,), bool
        Whether a training series left out lies at exactly the k-th distance.
    """
    n_q = Q.shape[0]
    index = np.empty((n_q, k), dtype=np.int64)
    distance = np.empty((n_q, k))
    tied = np.zeros(n_q, dtype=np.bool_)
    for s in prange(n_q):
        tied[s] = _query(Q[s], X, upper, lower, radius, k, prune, distance[s], index[s])
    return index, distance, tied


@njit(cache=True, parallel=True)
def dtw_matrix(Q, X, radius):
    """All squared DTW distances between time-major collections ``Q`` and ``X``."""
    n = Q.shape[1]
    out = np.empty((Q.shape[0], X.shape[0]))
    for s in prange(Q.shape[0]):
        cb = np.zeros(n + 1)
        prev = np.empty(n + 1)
        curr = np.empty(n + 1)
        for t in range(X.shape[0]):
            out[s, t] = _dtw_pruned(Q[s], X[t], radius, np.inf, cb, prev, curr)
    return out


def _time_major(x: np.ndarray) -> np.ndarray:
    """One series ``(length,)`` or ``(channels, length)`` as float64 ``(length, channels)``."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[None, :]
    if x.ndim != 2:
        raise ValueError(f"a series must be 1D (length,) or 2D (channels, length), got {x.shape}")
    return np.ascontiguousarray(x.T)


def dtw_distance(x: np.ndarray, y: np.ndarray, window: float = 1.0) -> float:
    """Squared dependent DTW between two equal-length series in a Sakoe–Chiba band.

    Parameters
    ----------
    x, y : ndarray of shape (length,) or (channels, length)
    window : float, default=1.0
        Band half-width as a fraction of the length (see :func:`sakoe_chiba_radius`).

    Returns
    -------
    float
        Sum of squared differences along the optimal warping path (aeon's ``dtw_distance``).
    """
    a, b = _time_major(x), _time_major(y)
    if a.shape != b.shape:
        raise ValueError(f"series must have equal shape, got {x.shape} and {y.shape}")
    return float(dtw_distance_tm(a, b, sakoe_chiba_radius(a.shape[0], window)))
