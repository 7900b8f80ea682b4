"""Statistics of the report: pure functions over arrays, and the per-seed summary table."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import polars as pl
from scipy import stats

from wmcdt_cli.analysis.metrics import return_per_kbit
from wmcdt_cli.analysis.robust import iqm, stratified_bootstrap_ci

ArrayLike = npt.ArrayLike


GROUP_COLUMNS = ("method", "selector", "budget", "mode")
# per metric: mean over seeds, its bootstrap interval, and (where it is a headline) the IQM
SUMMARY_SCHEMA: dict[str, pl.DataType] = {
    "method": pl.String(), "selector": pl.String(), "budget": pl.Int64(), "mode": pl.String(),
    "episodes": pl.Int64(), "seeds": pl.Int64(),
    "success_rate": pl.Float64(), "success_low": pl.Float64(), "success_high": pl.Float64(),
    "success_iqm": pl.Float64(), "collision_rate": pl.Float64(),
    "discounted_return": pl.Float64(), "discounted_return_low": pl.Float64(),
    "discounted_return_high": pl.Float64(), "kbit_per_episode": pl.Float64(),
    "return_per_kbit": pl.Float64(), "return_per_kbit_low": pl.Float64(),
    "return_per_kbit_high": pl.Float64(), "return_per_kbit_iqm": pl.Float64(),
}  # fmt: skip


def seed_interval(values: ArrayLike, level: float = 0.95, reps: int = 2000,
                  seed: int = 0) -> tuple[float, float, float, float]:
    """(mean, low, high, IQM) of per-seed values: the percentile bootstrap over seeds
    (rliable's stratified bootstrap with one stratum, a table row being one task) at
    ``level``. The interval is NaN below two seeds, everything NaN for none."""
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.size == 0:
        return math.nan, math.nan, math.nan, math.nan
    if x.size < 2:
        return float(x[0]), math.nan, math.nan, float(x[0])
    mean, low, high = stratified_bootstrap_ci([x], np.mean, reps, level, seed)
    return mean, low, high, iqm(x)


def t_interval(values: ArrayLike, level: float = 0.95) -> tuple[float, float]:
    """(mean, half-width) of Student's t interval over per-seed values: x̄ ± t_{(1+level)/2,
    n−1} · s / √n, with s the sample standard deviation (ddof = 1).

    With 3 seeds t₀.₉₇₅,₂ = 4.303, so the half-width is 2.48 s: the interval docs/results.md
    writes as "mean ± h". The half-width is NaN below two seeds, both NaN for none.
    """
    x = np.asarray(values, dtype=np.float64).ravel()
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must lie in (0, 1), got {level}")
    if x.size == 0:
        return math.nan, math.nan
    if x.size < 2:
        return float(x[0]), math.nan
    quantile = float(stats.t.ppf((1.0 + level) / 2.0, x.size - 1))
    return float(x.mean()), quantile * float(x.std(ddof=1)) / math.sqrt(x.size)


def summarise(episodes: pl.DataFrame, level: float = 0.95,
              settings: Sequence[str] = ()) -> pl.DataFrame:
    """One row per (method, selector, budget, mode, *settings*): each metric per seed, then
    across seeds. ``settings`` are string columns of ``episodes`` that tell experiments apart
    (:func:`~wmcdt_cli.analysis.settings.differing_settings`); each splits the rows and is a
    column of the summary, after ``mode``.

    The seed is the unit of replication, so a seed with many episodes weighs no more than
    one with few. Per seed: success and collision rates, mean discounted return, mean
    discounted kbit and :func:`return_per_kbit` (a ratio of means); across seeds: the mean
    with a percentile-bootstrap interval at ``level`` (:func:`seed_interval`) and, for success
    and return per kbit, the interquartile mean. Seeds that sent no bits have no return per
    kbit and are left out of its statistics; they are NaN when no seed sent any. Rows are
    sorted by mode, method, selector, the settings, budget.
    """
    settings = list(settings)
    rows = [
        _summary_row(key, group, level)
        for key, group in episodes.with_columns(pl.col("selector").fill_null("none"))
        .group_by([*GROUP_COLUMNS, *settings], maintain_order=True)
    ]
    keys = list(SUMMARY_SCHEMA)[:len(GROUP_COLUMNS)]
    schema = {**{k: SUMMARY_SCHEMA[k] for k in keys}, **dict.fromkeys(settings, pl.String()),
              **{k: v for k, v in SUMMARY_SCHEMA.items() if k not in keys}}
    summary = pl.DataFrame(rows, schema=schema, orient="row")
    return summary.sort(["mode", "method", "selector", *settings, "budget"], nulls_last=True)


def _summary_row(key: tuple, group: pl.DataFrame, level: float) -> tuple:
    # Fixed seed order keeps float sums, and so report.csv, identical from run to run.
    seeds = group.sort("seed", maintain_order=True).group_by("seed", maintain_order=True)
    per_seed = [_seed_metrics(seed_group) for _, seed_group in seeds]
    column = {name: np.array([seed[name] for seed in per_seed]) for name in per_seed[0]}
    efficiency = column["return_per_kbit"]
    success = seed_interval(column["success"], level)
    discounted_return = seed_interval(column["discounted_return"], level)[:3]
    per_kbit = seed_interval(efficiency[np.isfinite(efficiency)], level)
    return (*key, group.height, len(per_seed), *success, float(column["collision"].mean()),
            *discounted_return, float(column["kbit"].mean()), *per_kbit)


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
