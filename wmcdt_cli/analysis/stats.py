"""Statistics of the report: pure functions over arrays, and the per-seed summary table."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import polars as pl
from scipy import stats

ArrayLike = npt.ArrayLike


def mean_ci(values: ArrayLike, level: float = 0.95) -> tuple[float, float]:
    """Sample mean and Student-t confidence half-width of ``values``.

    ``mean = (1/n) Σ x_i``, ``half_width = t_{(1+level)/2, n-1} · s / √n`` with the sample
    standard deviation ``s = √(Σ (x_i - mean)² / (n-1))``. The half-width is NaN for
    ``n < 2`` and the mean is NaN for ``n = 0``. Values must be finite; filter NaN first.
    """
    x = np.asarray(values, dtype=np.float64).ravel()
    n = x.size
    if n == 0:
        return math.nan, math.nan
    mean = float(x.mean())
    if n < 2:
        return mean, math.nan
    quantile = float(stats.t.ppf((1.0 + level) / 2.0, df=n - 1))
    return mean, quantile * float(x.std(ddof=1)) / math.sqrt(n)


def return_per_kbit(discounted_return: ArrayLike, discounted_bits: ArrayLike) -> float:
    """Return per kbit, the ratio of means (paper eq. P1, η = R / C).

    ``η = mean(R) / (mean(C) / 1000)`` with ``R`` the discounted return and ``C`` the
    discounted bits of each episode. NaN when ``mean(C) = 0`` (nothing was sent, so η is
    undefined rather than infinite) or when there are no episodes.
    """
    r = np.asarray(discounted_return, dtype=np.float64).ravel()
    c = np.asarray(discounted_bits, dtype=np.float64).ravel()
    if r.size != c.size:
        raise ValueError(f"discounted_return has {r.size} values, discounted_bits {c.size}")
    if r.size == 0:
        return math.nan
    mean_kbit = float(c.mean()) / 1000.0
    if mean_kbit == 0.0:
        return math.nan
    return float(r.mean()) / mean_kbit


GROUP_COLUMNS = ("method", "selector", "budget", "mode")
SUMMARY_SCHEMA: dict[str, pl.DataType] = {
    "method": pl.String(),
    "selector": pl.String(),
    "budget": pl.Int64(),
    "mode": pl.String(),
    "episodes": pl.Int64(),
    "seeds": pl.Int64(),
    "success_rate": pl.Float64(),
    "success_ci": pl.Float64(),
    "collision_rate": pl.Float64(),
    "discounted_return": pl.Float64(),
    "discounted_return_ci": pl.Float64(),
    "kbit_per_episode": pl.Float64(),
    "return_per_kbit": pl.Float64(),
    "return_per_kbit_ci": pl.Float64(),
}


def summarise(episodes: pl.DataFrame, level: float = 0.95) -> pl.DataFrame:
    """One row per (method, budget, mode): each metric per seed, then mean ± CI over seeds.

    The seed is the unit of replication, so a seed with many episodes weighs no more than
    one with few. Per seed: success and collision rates, mean discounted return, mean
    discounted kbit and :func:`return_per_kbit`; across seeds: :func:`mean_ci` at ``level``
    (CI NaN with one seed). Seeds that sent no bits have no return per kbit and are left
    out of its mean; it is NaN when no seed sent any. Rows are sorted by mode, method, budget.
    """
    rows = [
        _summary_row(key, group, level)
        for key, group in episodes.with_columns(pl.col("selector").fill_null("none"))
        .group_by(list(GROUP_COLUMNS), maintain_order=True)
    ]
    summary = pl.DataFrame(rows, schema=SUMMARY_SCHEMA, orient="row")
    return summary.sort(["mode", "method", "selector", "budget"])


def _summary_row(key: tuple, group: pl.DataFrame, level: float) -> tuple:
    # Fixed seed order keeps float sums, and so report.csv, identical from run to run.
    seeds = group.sort("seed", maintain_order=True).group_by("seed", maintain_order=True)
    per_seed = [_seed_metrics(seed_group) for _, seed_group in seeds]
    column = {name: np.array([seed[name] for seed in per_seed]) for name in per_seed[0]}
    efficiency = column["return_per_kbit"]
    success, success_ci = mean_ci(column["success"], level)
    discounted_return, return_ci = mean_ci(column["discounted_return"], level)
    per_kbit, per_kbit_ci = mean_ci(efficiency[np.isfinite(efficiency)], level)
    return (
        *key,
        group.height,
        len(per_seed),
        success,
        success_ci,
        float(column["collision"].mean()),
        discounted_return,
        return_ci,
        float(column["kbit"].mean()),
        per_kbit,
        per_kbit_ci,
    )


def _seed_metrics(episodes: pl.DataFrame) -> dict[str, float]:
    # Nulls (a NaN logged as JSON null) become NaN here, so they show up instead of vanishing.
    def values(name: str) -> np.ndarray:
        return episodes[name].cast(pl.Float64).to_numpy()

    discounted_return, discounted_bits = values("discounted_return"), values("discounted_bits")
    return {
        "success": float(values("success").mean()),
        "collision": float(values("collision").mean()),
        "discounted_return": float(discounted_return.mean()),
        "kbit": float(discounted_bits.mean()) / 1000.0,
        "return_per_kbit": return_per_kbit(discounted_return, discounted_bits),
    }
