"""Robust aggregate statistics over per-seed scores: pure numpy functions, no I/O.

The aggregates follow rliable (Agarwal et al., "Deep Reinforcement Learning at the Edge of
the Statistical Precipice", NeurIPS 2021): interquartile mean, stratified bootstrap intervals
and probability of improvement. The rank correlations follow the textbook definitions
(Spearman 1904; Kendall 1945 tau-b) so that they agree with ``scipy.stats`` without needing it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt
from scipy import stats

ArrayLike = npt.ArrayLike
Interval = tuple[float, float, float]


def _vector(values: ArrayLike) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).ravel()


def _check_bootstrap(reps: int, level: float) -> None:
    if reps < 1:
        raise ValueError(f"reps must be at least 1, got {reps}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must lie in (0, 1), got {level}")


def _percentile_interval(replicates: np.ndarray, level: float) -> tuple[float, float]:
    alpha = (1.0 - level) / 2.0
    low, high = np.quantile(replicates, [alpha, 1.0 - alpha])
    return float(low), float(high)


def _is_constant(x: np.ndarray) -> bool:
    # Exact comparison, not a variance threshold: the mean of equal floats need not equal
    # them, so a computed spread can be a tiny non-zero number for constant input.
    return bool(np.all(x == x[0]))


def iqm(values: ArrayLike) -> float:
    """Interquartile mean (IQM): the mean of the middle 50 % of the sorted values.

    Reference: Agarwal et al. (2021), rliable's ``aggregate_iqm``, which is
    ``scipy.stats.trim_mean(x, 0.25)``: ``k = int(0.25 · n)`` values are dropped from each
    end and the rest averaged. NaN for empty input.
    """
    x = np.sort(_vector(values))
    n = x.size
    if n == 0:
        return math.nan
    k = int(0.25 * n)
    return float(x[k : n - k].mean())


def stratified_bootstrap_ci(
    scores_by_task: Sequence[ArrayLike],
    statistic: Callable[[np.ndarray], float],
    reps: int = 2000,
    level: float = 0.95,
    seed: int = 0,
) -> Interval:
    """Stratified percentile bootstrap interval of ``statistic`` over pooled per-seed scores.

    Reference: Agarwal et al. (2021), rliable's ``StratifiedBootstrap``; Efron & Tibshirani,
    "An Introduction to the Bootstrap" (1993), ch. 13 (percentile interval). Each replicate
    resamples seeds with replacement within every stratum independently, so each stratum keeps
    its size and no scores move between strata; the strata are then concatenated and
    ``statistic`` applied. Returns ``(point, low, high)`` where ``point`` is the statistic on
    the original data and ``low, high`` are the ``(1 ± level)/2`` quantiles of the replicates.
    """
    _check_bootstrap(reps, level)
    strata = [_vector(s) for s in scores_by_task]
    if not strata or any(s.size == 0 for s in strata):
        raise ValueError("every stratum needs at least one score")
    rng = np.random.default_rng(seed)
    # One (reps, n_s) index matrix per stratum: column blocks stay aligned with their stratum.
    samples = np.concatenate([s[rng.integers(0, s.size, size=(reps, s.size))] for s in strata], 1)
    point = float(statistic(np.concatenate(strata)))
    replicates = np.fromiter((statistic(row) for row in samples), dtype=np.float64, count=reps)
    return (point, *_percentile_interval(replicates, level))


def _improvement_rows(xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    # xs: (r, n), ys: (r, m); the pairwise comparison is (r, n, m), fine for per-seed sizes.
    diff = xs[:, :, None] - ys[:, None, :]
    return (diff > 0).mean(axis=(1, 2)) + 0.5 * (diff == 0).mean(axis=(1, 2))


def probability_of_improvement(x: ArrayLike, y: ArrayLike) -> float:
    """Probability of improvement ``P(X > Y)``, the normalised Mann–Whitney U statistic.

    Reference: Agarwal et al. (2021), rliable's ``probability_of_improvement``; Mann & Whitney
    (1947). ``P = (1 / (n·m)) Σ_i Σ_j (1[x_i > y_j] + ½ · 1[x_i = y_j])``. NaN when either
    sample is empty.
    """
    a, b = _vector(x), _vector(y)
    if a.size == 0 or b.size == 0:
        return math.nan
    return float(_improvement_rows(a[None, :], b[None, :])[0])


def probability_of_improvement_ci(
    x: ArrayLike, y: ArrayLike, reps: int = 2000, level: float = 0.95, seed: int = 0
) -> Interval:
    """Percentile bootstrap interval of the probability of improvement ``P(X > Y)``.

    Reference: Agarwal et al. (2021). ``x`` and ``y`` are resampled independently with
    replacement (they are different runs, not paired seeds). Returns ``(point, low, high)``;
    all NaN when either sample is empty.
    """
    _check_bootstrap(reps, level)
    a, b = _vector(x), _vector(y)
    if a.size == 0 or b.size == 0:
        return math.nan, math.nan, math.nan
    rng = np.random.default_rng(seed)
    xs = a[rng.integers(0, a.size, size=(reps, a.size))]
    ys = b[rng.integers(0, b.size, size=(reps, b.size))]
    replicates = _improvement_rows(xs, ys)
    return (probability_of_improvement(a, b), *_percentile_interval(replicates, level))


def _paired(x: ArrayLike, y: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    a, b = _vector(x), _vector(y)
    if a.size != b.size:
        raise ValueError(f"x and y differ in length: {a.size} != {b.size}")
    return a, b


def _average_ranks(x: np.ndarray) -> np.ndarray:
    order = np.argsort(x, kind="stable")
    s = x[order]
    starts = np.r_[0, np.flatnonzero(s[1:] != s[:-1]) + 1]
    ends = np.r_[starts[1:], s.size]
    # Ranks are 1-based; a tie group spanning positions start..end-1 shares their mean rank.
    group_rank = (starts + ends - 1) / 2.0 + 1.0
    ranks = np.empty(s.size, dtype=np.float64)
    ranks[order] = np.repeat(group_rank, ends - starts)
    return ranks


def pearson(x: ArrayLike, y: ArrayLike) -> float:
    """Pearson product-moment correlation coefficient ``r``.

    Reference: Pearson (1895). ``r = Σ (x_i - x̄)(y_i - ȳ) / √(Σ (x_i - x̄)² · Σ (y_i - ȳ)²)``.
    NaN for fewer than 2 points or when either input is constant.
    """
    a, b = _paired(x, y)
    if a.size < 2 or _is_constant(a) or _is_constant(b):
        return math.nan
    da, db = a - a.mean(), b - b.mean()
    r = float(np.dot(da, db) / math.sqrt(float(np.dot(da, da)) * float(np.dot(db, db))))
    return min(1.0, max(-1.0, r))


def spearman(x: ArrayLike, y: ArrayLike) -> float:
    """Spearman rank correlation ``ρ``: Pearson's ``r`` on average ranks (ties share ranks).

    Reference: Spearman (1904); the tie handling is that of ``scipy.stats.spearmanr``.
    NaN for fewer than 2 points or when either input is constant.
    """
    a, b = _paired(x, y)
    if a.size < 2:
        return math.nan
    return pearson(_average_ranks(a), _average_ranks(b))


def kendall_tau(x: ArrayLike, y: ArrayLike) -> float:
    """Kendall rank correlation tau-b, which corrects for ties.

    Reference: Kendall (1945), "The treatment of ties in ranking problems".
    ``τ_b = (n_c - n_d) / √((n_0 - n_1)(n_0 - n_2))`` with ``n_c, n_d`` the concordant and
    discordant pairs, ``n_0 = n(n-1)/2``, and ``n_1, n_2`` the pairs tied in ``x`` and in ``y``.
    NaN for fewer than 2 points or when either input is constant.
    """
    a, b = _paired(x, y)
    if a.size < 2 or _is_constant(a) or _is_constant(b):
        return math.nan
    # Knight's O(n log n) algorithm (scipy), not the O(n²) pair count: the bootstrap of a
    # civ-corr table evaluates it 2,000 times on thousands of pairs.
    return min(1.0, max(-1.0, float(stats.kendalltau(a, b, variant="b").statistic)))


def correlation_ci(
    x: ArrayLike,
    y: ArrayLike,
    statistic: Callable[[np.ndarray, np.ndarray], float],
    reps: int = 2000,
    level: float = 0.95,
    seed: int = 0,
) -> Interval:
    """Pair (case-resampling) percentile bootstrap interval of a correlation ``statistic``.

    Reference: Efron & Tibshirani (1993), ch. 6 and 13. Each replicate resamples the indices
    of the ``(x_i, y_i)`` pairs with replacement, keeping pairs together. Replicates whose
    statistic is NaN (e.g. a resample of one repeated pair) are dropped; when none is finite
    the bounds are NaN. ``point`` is the statistic on the original pairs, NaN where undefined.
    """
    _check_bootstrap(reps, level)
    a, b = _paired(x, y)
    if a.size == 0:
        return math.nan, math.nan, math.nan
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, a.size, size=(reps, a.size))
    rows = ROWWISE.get(statistic)
    if rows is not None:  # every replicate in one call (the same values, to rounding)
        replicates = rows(a[idx], b[idx])
    else:
        replicates = np.fromiter((statistic(a[k], b[k]) for k in idx), np.float64, count=reps)
    finite = replicates[np.isfinite(replicates)]
    point = float(statistic(a, b))
    if finite.size == 0:
        return point, math.nan, math.nan
    return (point, *_percentile_interval(finite, level))


def pearson_rows(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``pearson`` of each row of two (R, n) arrays: (R,), NaN where a row is constant or
    n < 2."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if x.shape[-1] < 2:
        return np.full(x.shape[:-1], math.nan)
    dx, dy = x - x.mean(-1, keepdims=True), y - y.mean(-1, keepdims=True)
    constant = (x == x[..., :1]).all(-1) | (y == y[..., :1]).all(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.einsum("rn,rn->r", dx, dy) / np.sqrt(np.einsum("rn,rn->r", dx, dx) *
                                                     np.einsum("rn,rn->r", dy, dy))
    return np.where(constant, math.nan, np.clip(r, -1.0, 1.0))


def spearman_rows(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``spearman`` of each row of two (R, n) arrays: Pearson's r on each row's average
    ranks."""
    return pearson_rows(stats.rankdata(x, axis=-1), stats.rankdata(y, axis=-1))


def kendall_rows(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``kendall_tau`` (tau-b) of each row of two (R, n) arrays, by Knight's O(n log n)
    algorithm (``analysis._kendall``, compiled): the formula of ``scipy.stats.kendalltau``."""
    from ._kendall import tau_b_of_sorted  # numba: compiled (or loaded) on first use

    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if x.shape[-1] < 2:
        return np.full(x.shape[:-1], math.nan)
    order = np.lexsort((y, x), axis=-1)
    xs, ys = np.take_along_axis(x, order, -1), np.take_along_axis(y, order, -1)
    return np.clip(tau_b_of_sorted(xs, ys, np.sort(y, axis=-1)), -1.0, 1.0)


def fit_line(x: ArrayLike, y: ArrayLike) -> tuple[float, float]:
    """Ordinary least squares line ``y ≈ slope · x + intercept``.

    Reference: Legendre (1805) / Gauss (1809). ``slope = Σ (x_i - x̄)(y_i - ȳ) / Σ (x_i - x̄)²``
    and ``intercept = ȳ - slope · x̄``. NaN, NaN for fewer than 2 points or constant ``x``.
    """
    a, b = _paired(x, y)
    if a.size < 2 or _is_constant(a):
        return math.nan, math.nan
    da = a - a.mean()
    slope = float(np.dot(da, b - b.mean()) / np.dot(da, da))
    return slope, float(b.mean() - slope * a.mean())


# the statistics ``correlation_ci`` evaluates on every replicate at once
ROWWISE: dict[Callable, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    pearson: pearson_rows, spearman: spearman_rows, kendall_tau: kendall_rows}
