"""Convergence (paper Fig. conv): return per kbit against env steps, from the periodic
evaluations that `wmcdt train` logs (``/episode`` with ``mode=eval`` in ``train-part=*.mcap``).

Per seed and evaluation point: η = ratio of means over that point's episodes (paper eq. P1).
Across seeds: the mean, the interquartile mean and a 95 % bootstrap interval over seeds, and
the first env-step count at which the seed-mean curve reaches a given η level.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import polars as pl

from wmcdt_cli.analysis.plots import pyplot, save
from wmcdt_cli.analysis.render import FORMATS, TextTable, write_table
from wmcdt_cli.analysis.robust import iqm, stratified_bootstrap_ci

TRAINING_LOG = "train-part="  # also tables.TRAINING_LOG: the name of `wmcdt train` logs
KEYS = ("method", "selector", "budget")


def curve_points(episodes: pl.DataFrame) -> pl.DataFrame:
    """One row per (method, selector, budget, seed, evaluation): η, success, episodes, and
    ``point``, the evaluation's index within its seed (1, 2, …)."""
    periodic = episodes.filter(pl.col("file").str.contains(TRAINING_LOG, literal=True)
                               & (pl.col("mode") == "eval"))
    return (periodic.group_by([*KEYS, "seed", "env_steps"])
            .agg(eta=1000.0 * pl.col("discounted_return").mean()
                 / pl.col("discounted_bits").mean(),
                 success=pl.col("success").mean(), episodes=pl.len())
            .with_columns(pl.when(pl.col("eta").is_finite()).then(pl.col("eta")).otherwise(None),
                          # the k-th evaluation of every seed is one curve point: evaluations
                          # wait for an episode's end, so their env-step counts differ a little
                          point=pl.col("env_steps").rank("dense").over([*KEYS, "seed"]))
            .sort([*KEYS, "env_steps", "seed"]))


def curves(points: pl.DataFrame, reps: int = 2000) -> pl.DataFrame:
    """Across seeds per evaluation point (x: the seeds' mean env steps there): mean, IQM and
    a bootstrap 95 % interval of η."""
    rows = []
    for key, group in points.group_by([*KEYS, "point"], maintain_order=True):
        eta = group["eta"].drop_nulls().to_numpy()
        if len(eta) == 0:
            continue
        _, low, high = stratified_bootstrap_ci([eta], np.mean, reps=reps)
        rows.append(dict(zip(KEYS, key[:3], strict=True),
                         env_steps=int(round(group["env_steps"].mean())), seeds=len(eta),
                         eta_mean=float(eta.mean()), eta_iqm=iqm(eta), eta_low=low,
                         eta_high=high, success=float(group["success"].mean())))
    return pl.DataFrame(rows) if rows else pl.DataFrame()


def steps_to_level(curve: pl.DataFrame, level: float) -> pl.DataFrame:
    """The first env-step count at which each method's seed-mean η reaches ``level`` (null if
    it never does within its logged evaluations)."""
    rows = []
    for key, group in curve.group_by(list(KEYS), maintain_order=True):
        group = group.sort("env_steps")
        reached = group.filter(pl.col("eta_mean") >= level)
        rows.append(dict(zip(KEYS, key, strict=True), level=level,
                         env_steps=reached["env_steps"][0] if reached.height else None,
                         final_env_steps=int(group["env_steps"][-1]),
                         final_eta=float(group["eta_mean"][-1])))
    return pl.DataFrame(rows) if rows else pl.DataFrame()


def convergence_table(table: pl.DataFrame) -> TextTable:
    rows = [[str(r["method"]), str(r["selector"]), str(r["budget"]),
             "not reached" if r["env_steps"] is None else str(r["env_steps"]),
             f"{r['level']:g}", str(r["final_env_steps"]), f"{r['final_eta']:.2f}"]
            for r in table.iter_rows(named=True)]
    return TextTable(headers=["method", "selector", "budget", "first env steps with η ≥ level",
                              "level", "last evaluation", "η there"],
                     right=[False, False, True, True, True, True, True], rows=rows)


def convergence_figure(curve: pl.DataFrame, level: float, stem: Path) -> list[Path]:
    """η (seed mean, bootstrap band) against env steps, one line per method and budget."""
    plt = pyplot()

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for key, group in curve.group_by(list(KEYS), maintain_order=True):
        group = group.sort("env_steps")
        x = group["env_steps"].to_numpy()
        label = f"{key[0]} ({key[1]}, {key[2]} bit/slot)"
        line, = ax.plot(x, group["eta_mean"].to_numpy(), marker="o", ms=3, label=label)
        ax.fill_between(x, group["eta_low"].to_numpy(), group["eta_high"].to_numpy(),
                        color=line.get_color(), alpha=0.15)
    if math.isfinite(level):
        ax.axhline(level, color="k", ls=":", lw=1, label=f"level {level:g}")
    ax.set(xlabel="env steps", ylabel="return per kbit (periodic evaluation)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return save(fig, stem)


def write_convergence(episodes: pl.DataFrame, out_dir: Path, level: float,
                      formats: Iterable[str] = FORMATS) -> list[Path]:
    """conv.{formats} (first crossings), conv-curve.csv (the curve) and conv.{png,pdf} in
    ``out_dir``; nothing (and no files) without periodic evaluations."""
    points = curve_points(episodes)
    if points.height == 0:
        return []
    curve = curves(points)
    table = steps_to_level(curve, level)
    written = write_table(convergence_table(table), table, out_dir / "conv", formats)
    curve.write_csv(out_dir / "conv-curve.csv")
    return [*written, out_dir / "conv-curve.csv",
            *convergence_figure(curve, level, out_dir / "conv")]


def run_curve(run_dir: Path) -> pl.DataFrame:
    """One run's learning curve from its own training logs: per periodic evaluation, the env
    steps, episodes, success and collision rates and the mean discounted return. A damaged
    part (a killed run) is skipped, so the curve holds what could be read."""
    from wmcdt_cli.analysis.episodes import load_episodes

    episodes, _ = load_episodes(sorted(Path(run_dir).glob(f"{TRAINING_LOG}*.mcap")))
    periodic = episodes.filter(pl.col("mode") == "eval")
    return (periodic.group_by("env_steps")
            .agg(episodes=pl.len(), success=pl.col("success").mean(),
                 collision=pl.col("collision").mean(),
                 discounted_return=pl.col("discounted_return").mean())
            .sort("env_steps"))
