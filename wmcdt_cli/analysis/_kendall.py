"""Kendall's tau-b of many rows at once, compiled (``robust.kendall_rows``).

Knight (1966): with each row sorted by (x, y), the discordant pairs are the swaps a merge
sort of y makes; Kendall (1945)'s tau-b then corrects for the pairs tied in x, in y and in
both: ``τ_b = (n_0 − n_1 − n_2 + n_3 − 2 n_d) / √((n_0 − n_1)(n_0 − n_2))``, the formula of
``scipy.stats.kendalltau``. Its own module so that numba is imported only by the reductions
that bootstrap a Kendall interval.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _tied_pairs(xs: np.ndarray, ys: np.ndarray) -> int:
    """Pairs tied in both sorted rows at once (pass the same row twice for one row's ties)."""
    total, run = 0, 1
    for i in range(1, xs.size):
        if xs[i] == xs[i - 1] and ys[i] == ys[i - 1]:
            run += 1
        else:
            total += run * (run - 1) // 2
            run = 1
    return total + run * (run - 1) // 2


@njit(cache=True)
def _swaps(values: np.ndarray) -> int:
    """Inversions of ``values`` (pairs i < j with v_i > v_j), by a bottom-up merge sort."""
    n, count, width = values.size, 0, 1
    src, dst = values.copy(), np.empty_like(values)
    while width < n:
        for lo in range(0, n, 2 * width):
            mid, hi = min(lo + width, n), min(lo + 2 * width, n)
            i, j = lo, mid
            for k in range(lo, hi):
                if j < hi and (i >= mid or src[j] < src[i]):
                    dst[k] = src[j]
                    count += mid - i
                    j += 1
                else:
                    dst[k] = src[i]
                    i += 1
        src, dst = dst, src
        width *= 2
    return count


@njit(cache=True)
def tau_b_of_sorted(xs: np.ndarray, ys: np.ndarray, y_sorted: np.ndarray) -> np.ndarray:
    """(R,) tau-b of rows (R, n): ``xs, ys`` each row ordered by (x, y), ``y_sorted`` each
    row's y in order; NaN where x or y is constant."""
    rows, n = xs.shape
    total = n * (n - 1) // 2
    out = np.empty(rows)
    for r in range(rows):
        x_ties, y_ties = _tied_pairs(xs[r], xs[r]), _tied_pairs(y_sorted[r], y_sorted[r])
        if x_ties == total or y_ties == total:
            out[r] = np.nan
            continue
        both = _tied_pairs(xs[r], ys[r])
        numerator = total - x_ties - y_ties + both - 2 * _swaps(ys[r])
        out[r] = numerator / np.sqrt(float(total - x_ties)) / np.sqrt(float(total - y_ties))
    return out
