"""Statistics over repeated runs: confidence intervals and paired tests."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats

# Below this many pairs the Wilcoxon signed-rank test cannot reach p < 0.05 (its smallest
# two-sided exact p-value with n = 5 is 0.0625), so a paired t-test is used instead.
WILCOXON_MIN_PAIRS = 6


def mean_ci(
    values: Sequence[float],
    confidence: float = 0.95,
    bounds: tuple[float, float] | None = None,
) -> tuple[float, list[float] | None]:
    """Mean and Student-t confidence interval ``[low, high]`` of ``values``.

    With fewer than two values there is no spread estimate and the interval is ``None``.
    ``bounds`` clips the interval to the range the quantity can take (e.g. ``(0, 1)`` for
    an accuracy), since the t-interval knows nothing of it.
    """
    v = np.asarray([x for x in values if x is not None and not math.isnan(x)], dtype=float)
    if v.size == 0:
        return float("nan"), None
    m = float(v.mean())
    if v.size < 2:
        return m, None
    half = float(stats.t.ppf(0.5 + confidence / 2, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size))
    lo, hi = m - half, m + half
    if bounds is not None:
        lo, hi = max(lo, bounds[0]), min(hi, bounds[1])
    return m, [lo, hi]


def paired_test(a: Sequence[float], b: Sequence[float]) -> dict[str, Any]:
    """Compare two models' per-seed scores (same seeds, same splits).

    Wilcoxon signed-rank (two-sided) from :data:`WILCOXON_MIN_PAIRS` pairs on, a paired
    t-test below that. Identical scores give ``p_value = 1``.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"paired_test needs equal-length score lists, got {a.shape} and {b.shape}")
    n = int(a.size)
    d = a - b
    out: dict[str, Any] = {"n": n, "mean_difference": float(d.mean()) if n else float("nan")}
    if n < 2 or np.allclose(d, 0):
        out.update(
            test="none" if n < 2 else "identical", statistic=None, p_value=None if n < 2 else 1.0
        )
        return out
    if n >= WILCOXON_MIN_PAIRS:
        res = stats.wilcoxon(a, b, zero_method="zsplit")
        out.update(test="wilcoxon", statistic=float(res.statistic), p_value=float(res.pvalue))
    elif np.allclose(d, d[0]):
        # Constant non-zero difference: t is infinite, the difference is certain.
        out.update(test="paired-t", statistic=math.copysign(math.inf, d[0]), p_value=0.0)
    else:
        res = stats.ttest_rel(a, b)
        out.update(test="paired-t", statistic=float(res.statistic), p_value=float(res.pvalue))
    return out


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> list[float] | None:
    """Wilson score interval ``[low, high]`` of a proportion ``successes / n``."""
    if n <= 0:
        return None
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return [max(0.0, centre - half), min(1.0, centre + half)]
