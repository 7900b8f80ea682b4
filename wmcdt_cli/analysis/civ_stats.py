"""Reliability statistics of the CIV measurement: split-half reliability, the attenuation
ceiling, the placebo calibration, the paired bootstrap of two rank correlations and the
within-slot rank correlation.

Pure functions of arrays; ``analysis.civ`` feeds them the ``/civ`` records.
"""

from __future__ import annotations

import math

import numpy as np

from .robust import pearson, spearman, stratified_bootstrap_ci


def spearman_brown(r_half: float) -> float:
    """Spearman-Brown prophecy for doubling the length: ρ = 2 r / (1 + r).

    The reliability of the full (two-half) mean from the correlation r of its two halves."""
    if not math.isfinite(r_half) or r_half <= -1.0:
        return math.nan
    return 2.0 * r_half / (1.0 + r_half)


def length_for(rho: float, k: int, target: float = 0.6) -> float:
    """The number of repeats a mean needs for reliability ``target``, from reliability ``rho``
    measured with ``k`` repeats (the Spearman-Brown prophecy solved for the length):
    k' = k · target (1 − ρ) / (ρ (1 − target)). NaN when ρ is undefined or ≤ 0."""
    if not math.isfinite(rho) or rho <= 0 or k < 1:
        return math.nan
    if rho >= 1:
        return float(k)
    return k * target * (1.0 - rho) / (rho * (1.0 - target))


def split_half(draws: np.ndarray) -> float:
    """Split-half reliability of per-item means, Spearman-Brown corrected (Pearson-based).

    ``draws`` (items, K): K repeated measurements of each item (replicates, imagination draws).
    The halves are the even and the odd columns (disjoint, K//2 each; an odd last column is
    left out); r = Pearson(mean of half A, mean of half B) over items; ρ = 2r / (1 + r).
    Under x_ik = s_i + e_ik with Var s = σ_s² and independent Var e = σ_e² this estimates
    σ_s² / (σ_s² + σ_e² / K'), K' = 2·(K//2): the reliability of the mean of K' columns.
    NaN with fewer than 2 columns or 3 items.
    """
    x = np.asarray(draws, np.float64)
    if x.ndim != 2 or x.shape[1] < 2 or x.shape[0] < 3:
        return math.nan
    k = 2 * (x.shape[1] // 2)
    a, b = x[:, 0:k:2].mean(1), x[:, 1:k:2].mean(1)
    return spearman_brown(pearson(a, b))


def attenuation_ceiling(rho_x: float, rho_y: float) -> float:
    """Spearman's (1904) ceiling on an observed correlation: |r_xy| ≤ √(ρ_xx' · ρ_yy').

    Two measures with reliabilities ρ_x, ρ_y cannot correlate more than this even when their
    true scores agree perfectly. A reliability ≤ 0 gives 0; NaN stays NaN."""
    if not (math.isfinite(rho_x) and math.isfinite(rho_y)):
        return math.nan
    return math.sqrt(max(rho_x, 0.0) * max(rho_y, 0.0))


def placebo_calibration(true_gains: np.ndarray, placebo_gains: np.ndarray,
                        level: float = 0.95) -> dict[str, float]:
    """The spread of the true gains and the placebo gains (standard deviations over pairs), the
    placebo's central ``level`` range [lo, hi], and the fraction of true gains outside it."""
    g = np.asarray(true_gains, np.float64)
    p = np.asarray(placebo_gains, np.float64)
    g, p = g[np.isfinite(g)], p[np.isfinite(p)]
    if g.size < 2 or p.size < 2:
        return {"gain_sd": math.nan, "placebo_sd": math.nan, "placebo_low": math.nan,
                "placebo_high": math.nan, "beyond_placebo": math.nan}
    tail = (1.0 - level) / 2.0
    lo, hi = np.quantile(p, [tail, 1.0 - tail])
    return {"gain_sd": float(g.std(ddof=1)), "placebo_sd": float(p.std(ddof=1)),
            "placebo_low": float(lo), "placebo_high": float(hi),
            "beyond_placebo": float(np.mean((g < lo) | (g > hi)))}


def spearman_difference_ci(a: np.ndarray, b: np.ndarray, gain: np.ndarray,
                           clusters: np.ndarray | None = None, reps: int = 2000,
                           level: float = 0.95, seed: int = 0) -> tuple[float, float, float]:
    """(point, low, high): Spearman(a, gain) − Spearman(b, gain) with a paired percentile
    bootstrap (Efron & Tibshirani 1993, ch. 13): each replicate resamples the same rows for
    both correlations. With ``clusters`` (e.g. the measured slot of each pair) whole clusters
    are resampled: the tokens of one slot share its fork and are not independent."""
    a, b, g = (np.asarray(v, np.float64) for v in (a, b, gain))
    ok = np.isfinite(a) & np.isfinite(b) & np.isfinite(g)
    a, b, g = a[ok], b[ok], g[ok]
    groups = np.arange(a.size) if clusters is None else np.asarray(clusters)[ok]
    point = spearman(a, g) - spearman(b, g)
    if a.size < 3:
        return point, math.nan, math.nan
    _, index = np.unique(groups, return_inverse=True)
    clusters_n = int(index.max()) + 1
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, clusters_n, size=(reps, clusters_n))
    # a replicate as each row's multiplicity (its cluster's draws): Spearman's ρ of the
    # resampled rows, without building them (``weighted_spearman_rows``)
    weights = _counts(draws, clusters_n)[:, index]
    stats = weighted_spearman_rows(a, g, weights) - weighted_spearman_rows(b, g, weights)
    stats = stats[np.isfinite(stats)]
    if stats.size == 0:
        return point, math.nan, math.nan
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(stats, [tail, 1.0 - tail])
    return point, float(low), float(high)


def _counts(values: np.ndarray, size: int) -> np.ndarray:
    """(R, size): how often each of 0 … size−1 occurs in each row of ``values`` (R, m)."""
    offset = np.arange(values.shape[0])[:, None] * size
    return np.bincount((values + offset).ravel(), minlength=values.shape[0] * size).reshape(
        values.shape[0], size).astype(np.float64)


def _weighted_ranks(x: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, n): the average rank (1-based, ties sharing the mean rank) that x_i has in the
    sample repeating each x_i ``weights[r, i]`` times; (R,): whether that sample holds one
    value only."""
    _, group = np.unique(x, return_inverse=True)
    size = int(group.max()) + 1
    rows = weights.shape[0]
    counts = np.bincount((group[None, :] + np.arange(rows)[:, None] * size).ravel(),
                         weights=weights.ravel(), minlength=rows * size).reshape(rows, size)
    below = np.cumsum(counts, axis=1) - counts
    return (below + (counts + 1.0) / 2.0)[:, group], (counts > 0).sum(1) < 2


def weighted_spearman_rows(x: np.ndarray, y: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(R,): Spearman's ρ of the sample that repeats pair i ``weights[r, i]`` times, for each
    row r: Pearson's r of the average ranks, each pair weighted by its multiplicity. The same
    value as ``spearman`` on the repeated pairs; NaN where x or y takes one value."""
    (rx, x_constant), (ry, y_constant) = _weighted_ranks(x, weights), _weighted_ranks(y, weights)
    total = weights.sum(1, keepdims=True)
    dx = rx - (weights * rx).sum(1, keepdims=True) / total
    dy = ry - (weights * ry).sum(1, keepdims=True) / total
    sxy, sxx, syy = ((weights * u * v).sum(1) for u, v in ((dx, dy), (dx, dx), (dy, dy)))
    constant = x_constant | y_constant
    with np.errstate(invalid="ignore", divide="ignore"):
        r = sxy / np.sqrt(sxx * syy)
    return np.where(constant, np.nan, np.clip(r, -1.0, 1.0))


def within_slot_spearman(values: np.ndarray, gain: np.ndarray, clusters: np.ndarray,
                         reps: int = 2000, level: float = 0.95,
                         seed: int = 0) -> tuple[float, float, float]:
    """(point, low, high): the mean over measured slots of the Spearman ρ between a metric and
    the true gain among that slot's tokens, with a percentile bootstrap over slots.

    A selector ranks the tokens of one slot against each other, so this is the correlation
    selection needs; the pooled ρ also rewards a metric for telling slots apart (a slot whose
    every token matters more). Slots with fewer than three finite pairs, or a constant metric
    or gain, have no ρ and are left out.
    """
    v, g = np.asarray(values, np.float64), np.asarray(gain, np.float64)
    ok = np.isfinite(v) & np.isfinite(g)
    groups, v, g = np.asarray(clusters)[ok], v[ok], g[ok]
    rhos = np.array([spearman(v[rows], g[rows]) for rows in
                     (groups == name for name in np.unique(groups)) if rows.sum() >= 3])
    rhos = rhos[np.isfinite(rhos)]  # spearman is NaN where the metric or the gain is constant
    if rhos.size < 2:  # one slot has a ρ but no spread to bootstrap
        return (float(rhos[0]) if rhos.size else math.nan), math.nan, math.nan
    return stratified_bootstrap_ci([rhos], np.mean, reps, level, seed)
