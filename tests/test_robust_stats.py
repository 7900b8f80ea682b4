"""Robust statistics: hand-computed tiny examples, bootstrap invariants, scipy cross-checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmcdt_cli.analysis.robust import (
    correlation_ci,
    fit_line,
    iqm,
    kendall_rows,
    kendall_tau,
    pearson,
    pearson_rows,
    probability_of_improvement,
    probability_of_improvement_ci,
    spearman,
    spearman_rows,
    stratified_bootstrap_ci,
)

# x has a tie at 2, y a tie at 2; used for the tied rank-correlation examples below.
TIED_X = [1.0, 2.0, 2.0, 3.0]
TIED_Y = [1.0, 3.0, 2.0, 2.0]


# --- iqm --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("values", "expected"),
    [
        ([1, 2, 3, 4, 5, 6, 7, 100], 4.5),  # n=8, k=2: mean(3, 4, 5, 6)
        ([1, 2, 3, 4, 5], 3.0),  # n=5, k=1: mean(2, 3, 4)
        ([1, 2, 3, 4, 100, 200, 300], 61.8),  # n=7, k=1: (2+3+4+100+200)/5
        ([10, 1, 9, 2, 8, 3, 7, 4, 6, 5], 5.5),  # unsorted, n=10, k=2: mean(3..8)
        ([1, 2, 30], 11.0),  # n=3, k=0: plain mean
        ([5], 5.0),
    ],
)
def test_iqm_hand_examples(values, expected):
    assert iqm(values) == pytest.approx(expected)


def test_iqm_empty_is_nan():
    assert math.isnan(iqm([]))


# --- stratified bootstrap ---------------------------------------------------------------------


def test_stratified_bootstrap_never_mixes_strata():
    # Strata {0, 0} and {10, 10, 10}: every replicate is the same multiset, mean 30/5 = 6.
    seen = []

    def mean(sample):
        seen.append(sample.copy())
        return float(np.mean(sample))

    point, low, high = stratified_bootstrap_ci([[0, 0], [10, 10, 10]], mean, reps=500)
    assert (point, low, high) == (6.0, 6.0, 6.0)
    assert len(seen) == 501  # 500 replicates + the point estimate
    for sample in seen:
        assert sorted(sample.tolist()) == [0, 0, 10, 10, 10]


def test_stratified_bootstrap_resamples_within_each_stratum():
    # Strata [1, 3] and [5]: replicates are [1,1,5], [1,3,5] / [3,1,5], [3,3,5], so the mean is
    # 7/3, 3 or 11/3, and the 95 % percentile interval spans the two extremes.
    seen = []

    def mean(sample):
        seen.append(sample.copy())
        return float(np.mean(sample))

    point, low, high = stratified_bootstrap_ci([[1, 3], [5]], mean, reps=1000, seed=3)
    assert point == pytest.approx(3.0)
    assert low == pytest.approx(7 / 3)
    assert high == pytest.approx(11 / 3)
    for sample in seen:  # the point estimate [1, 3, 5] obeys the same layout
        assert sample.shape == (3,)
        assert set(sample[:2].tolist()) <= {1.0, 3.0}
        assert sample[2] == 5.0


def test_stratified_bootstrap_contains_point_and_is_deterministic():
    rng = np.random.default_rng(11)
    strata = [rng.normal(size=5), rng.normal(2.0, size=7), rng.normal(-1.0, size=4)]
    first = stratified_bootstrap_ci(strata, iqm, reps=400, seed=7)
    again = stratified_bootstrap_ci(strata, iqm, reps=400, seed=7)
    other = stratified_bootstrap_ci(strata, iqm, reps=400, seed=8)
    assert first == again
    assert first[1:] != other[1:]
    point, low, high = first
    assert point == pytest.approx(iqm(np.concatenate(strata)))
    assert low <= point <= high
    assert low < high


def test_stratified_bootstrap_rejects_bad_input():
    with pytest.raises(ValueError):
        stratified_bootstrap_ci([[1.0], []], np.mean)
    with pytest.raises(ValueError):
        stratified_bootstrap_ci([], np.mean)
    with pytest.raises(ValueError):
        stratified_bootstrap_ci([[1.0]], np.mean, reps=0)
    with pytest.raises(ValueError):
        stratified_bootstrap_ci([[1.0]], np.mean, level=1.0)


# --- probability of improvement ---------------------------------------------------------------


def test_probability_of_improvement_hand_examples():
    # 3>1, 3<4, 4>1, 4=4: (1 + 0 + 1 + 0.5) / 4
    assert probability_of_improvement([3, 4], [1, 4]) == pytest.approx(0.625)
    # 3=3, 3<4, 4>3, 4=4: (0.5 + 0 + 1 + 0.5) / 4
    assert probability_of_improvement([3, 4], [3, 4]) == pytest.approx(0.5)
    assert probability_of_improvement([5, 6], [1, 2, 3]) == 1.0
    assert probability_of_improvement([1, 2, 3], [5, 6]) == 0.0


def test_probability_of_improvement_is_complementary():
    rng = np.random.default_rng(2)
    x, y = rng.integers(0, 5, size=6), rng.integers(0, 5, size=9)
    total = probability_of_improvement(x, y) + probability_of_improvement(y, x)
    assert total == pytest.approx(1.0)


def test_probability_of_improvement_empty_is_nan():
    assert math.isnan(probability_of_improvement([], [1.0]))
    assert all(math.isnan(v) for v in probability_of_improvement_ci([1.0], []))


def test_probability_of_improvement_ci():
    # Every resample of x lies above every resample of y: the interval is degenerate at 1.
    assert probability_of_improvement_ci([5, 6], [1, 2], reps=200) == (1.0, 1.0, 1.0)
    rng = np.random.default_rng(5)
    x, y = rng.normal(0.3, size=8), rng.normal(size=8)
    first = probability_of_improvement_ci(x, y, reps=500, seed=1)
    assert first == probability_of_improvement_ci(x, y, reps=500, seed=1)
    point, low, high = first
    assert point == pytest.approx(probability_of_improvement(x, y))
    assert 0.0 <= low <= point <= high <= 1.0
    assert low < high


# --- correlations -----------------------------------------------------------------------------


def test_pearson_hand_examples():
    # dx = (-1, 0, 1), dy = (-1, 1, 0): Σ dx·dy = 1, Σ dx² = Σ dy² = 2, r = 1/2
    assert pearson([1, 2, 3], [1, 3, 2]) == pytest.approx(0.5)
    assert pearson([1, 2, 3], [2, 4, 6]) == pytest.approx(1.0)
    assert pearson([1, 2, 3], [3, 2, 1]) == pytest.approx(-1.0)


def test_spearman_with_ties():
    # ranks x = (1, 2.5, 2.5, 4), ranks y = (1, 4, 2.5, 2.5); both means 2.5,
    # Σ dx·dy = 2.25, Σ dx² = Σ dy² = 4.5, ρ = 0.5
    assert spearman(TIED_X, TIED_Y) == pytest.approx(0.5)
    # Monotone but not linear: ρ = 1 while Pearson's r < 1.
    assert spearman([1, 2, 3, 4], [1, 8, 27, 64]) == pytest.approx(1.0)
    assert pearson([1, 2, 3, 4], [1, 8, 27, 64]) < 1.0


def test_kendall_tau_hand_examples():
    # Pairs of TIED: (0,1) C, (0,2) C, (0,3) C, (1,2) tie in x, (1,3) D, (2,3) tie in y.
    # n_c - n_d = 2, n_0 = 6, n_1 = n_2 = 1: τ_b = 2 / √(5·5) = 0.4
    assert kendall_tau(TIED_X, TIED_Y) == pytest.approx(0.4)
    # No ties: only pair (1,2) is discordant, τ = (5 - 1) / 6
    assert kendall_tau([1, 2, 3, 4], [1, 3, 2, 4]) == pytest.approx(2 / 3)
    assert kendall_tau([1, 2, 3], [3, 2, 1]) == pytest.approx(-1.0)


@pytest.mark.parametrize("corr", [pearson, spearman, kendall_tau])
def test_correlations_undefined_give_nan(corr):
    assert math.isnan(corr([1, 1, 1], [1, 2, 3]))
    assert math.isnan(corr([1, 2, 3], [0.1, 0.1, 0.1]))
    assert math.isnan(corr([1.0], [2.0]))
    assert math.isnan(corr([], []))


@pytest.mark.parametrize("corr", [pearson, spearman, kendall_tau])
def test_correlations_reject_unequal_lengths(corr):
    with pytest.raises(ValueError):
        corr([1, 2, 3], [1, 2])


def test_correlations_match_scipy():
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(0)
    for n in (2, 3, 5, 12, 40):
        x = rng.normal(size=n)
        # Integer y guarantees ties, which is where rank correlations differ most.
        y = rng.integers(0, 4, size=n).astype(float) + 0.5 * x
        t = rng.integers(0, 3, size=n).astype(float)
        for a, b in ((x, y), (t, y), (x, t)):
            if np.all(a == a[0]) or np.all(b == b[0]):
                continue
            assert pearson(a, b) == pytest.approx(stats.pearsonr(a, b)[0], abs=1e-12)
            assert spearman(a, b) == pytest.approx(stats.spearmanr(a, b)[0], abs=1e-12)
            assert kendall_tau(a, b) == pytest.approx(stats.kendalltau(a, b)[0], abs=1e-12)


def test_iqm_matches_scipy_trim_mean():
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(1)
    for n in range(1, 30):
        x = rng.normal(size=n)
        assert iqm(x) == pytest.approx(stats.trim_mean(x, 0.25), abs=1e-12)


# --- correlation bootstrap --------------------------------------------------------------------


def test_correlation_ci_drops_nan_replicates():
    # Resamples of two pairs are either one repeated pair (constant, NaN) or both pairs (r = 1).
    assert correlation_ci([1, 2], [1, 2], pearson, reps=300) == (1.0, 1.0, 1.0)


def test_correlation_ci_all_nan():
    assert all(math.isnan(v) for v in correlation_ci([1, 1, 1], [1, 2, 3], spearman))
    assert all(math.isnan(v) for v in correlation_ci([1.0], [2.0], pearson))
    assert all(math.isnan(v) for v in correlation_ci([], [], kendall_tau))


@pytest.mark.parametrize("corr", [pearson, spearman, kendall_tau])
def test_correlation_ci_contains_point_and_is_deterministic(corr):
    rng = np.random.default_rng(4)
    x = rng.normal(size=15)
    y = x + rng.normal(size=15)
    first = correlation_ci(x, y, corr, reps=300, seed=9)
    assert first == correlation_ci(x, y, corr, reps=300, seed=9)
    point, low, high = first
    assert point == pytest.approx(corr(x, y))
    assert -1.0 <= low <= point <= high <= 1.0
    assert low < high


# --- fit_line ---------------------------------------------------------------------------------


def test_fit_line_recovers_exact_line():
    x = np.array([0.0, 1.0, 2.0, 3.0, 7.5])
    slope, intercept = fit_line(x, 2.0 * x + 1.0)
    assert slope == pytest.approx(2.0)
    assert intercept == pytest.approx(1.0)


def test_fit_line_hand_example():
    # x̄ = ȳ = 1, Σ dx·dy = (-1)(-1) + 0·1 + 1·0 = 1, Σ dx² = 2: slope 1/2, intercept 1/2
    assert fit_line([0, 1, 2], [0, 2, 1]) == pytest.approx((0.5, 0.5))


def test_fit_line_constant_x_is_nan():
    assert all(math.isnan(v) for v in fit_line([2, 2, 2], [1, 2, 3]))
    assert all(math.isnan(v) for v in fit_line([1.0], [1.0]))


# --- many rows at once (the bootstrap's replicates) -------------------------------------------


@pytest.mark.parametrize("scalar, rows", [(pearson, pearson_rows), (spearman, spearman_rows),
                                          (kendall_tau, kendall_rows)])
@pytest.mark.parametrize("n", [2, 3, 17, 400])
def test_rowwise_correlations_equal_the_scalar_ones_row_by_row(scalar, rows, n):
    """Continuous rows, heavily tied rows, constant rows and resampled rows with repeats:
    each row's value is the scalar function's (NaN where it is NaN)."""
    rng = np.random.default_rng(n)
    x = np.concatenate([rng.normal(size=(6, n)), rng.integers(0, 3, (6, n)).astype(float),
                        np.ones((1, n))])
    y = np.concatenate([rng.normal(size=(6, n)), rng.integers(0, 2, (6, n)).astype(float),
                        rng.normal(size=(1, n))])
    pick = rng.integers(0, n, (4, n))
    x, y = np.concatenate([x, x[0][pick]]), np.concatenate([y, y[0][pick]])
    want = np.array([scalar(a, b) for a, b in zip(x, y, strict=True)])
    np.testing.assert_allclose(rows(x, y), want, rtol=0, atol=1e-12)
    assert np.isnan(rows(x, y)[12])  # the constant row


def test_correlation_ci_of_a_rowwise_statistic_equals_the_replicate_loop():
    rng = np.random.default_rng(5)
    x, y = rng.normal(size=40), rng.normal(size=40)
    y[:20] += x[:20]
    for statistic in (pearson, spearman, kendall_tau):
        fast = correlation_ci(x, y, statistic, reps=300, seed=3)
        slow = correlation_ci(x, y, lambda a, b, f=statistic: f(a, b), reps=300, seed=3)
        assert fast == pytest.approx(slow, abs=1e-12)
