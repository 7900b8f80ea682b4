"""The CIV correlation table and scatter (paper Sec. V-F, Fig. civ), from ``/civ`` logs only.

Each ``/civ`` record pairs one token's estimated values (``civ``, ``myopic_voi``, ``saliency``,
``confidence``) with its measured true counterfactual gain. Per metric: Pearson r, Spearman ρ
and Kendall τ_b against the true gain, each with a pair-bootstrap 95 % interval, and the
least-squares line metric ≈ slope · gain + intercept.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
import polars as pl

from wmcdt_cli.analysis.episodes import load_logs
from wmcdt_cli.analysis.plots import pyplot, save
from wmcdt_cli.analysis.render import FORMATS, TextTable, markdown, write_table
from wmcdt_cli.analysis.robust import correlation_ci, fit_line, kendall_tau, pearson, spearman

METRICS = ("civ", "myopic_voi", "saliency", "confidence")
LABELS = {"civ": "CIV (twin, H slots)", "myopic_voi": "myopic VoI (H = 1)",
          "saliency": "saliency ‖∂Ω/∂z_n‖", "confidence": "confidence"}
# in return units, so "estimate = true gain" is the ideal line; the others are scores
RETURN_UNITS = ("civ", "myopic_voi")


def load_civ(files: Iterable[Path]) -> tuple[pl.DataFrame, list[str]]:
    """Every ``/civ`` record of ``files`` (with a ``file`` column) and one line per damaged
    file; a damaged file's records are left out entirely, never mixed in (``load_logs``)."""
    logs = load_logs(files)
    return logs.civ, logs.problems


def civ_table(pairs: pl.DataFrame, reps: int = 2000, level: float = 0.95,
              seed: int = 0) -> pl.DataFrame:
    """One row per metric: the correlations with their intervals and the fitted line."""
    gain = pairs["true_gain"].to_numpy().astype(np.float64)
    rows = []
    for metric in METRICS:
        if metric not in pairs.columns:
            continue
        values = pairs[metric].to_numpy().astype(np.float64)
        row: dict[str, float | str | int] = {"metric": metric, "pairs": len(values)}
        for name, statistic in (("pearson", pearson), ("spearman", spearman),
                                ("kendall", kendall_tau)):
            point, low, high = correlation_ci(values, gain, statistic, reps, level, seed)
            row.update({name: point, f"{name}_low": low, f"{name}_high": high})
        row["slope"], row["intercept"] = fit_line(gain, values)
        rows.append(row)
    return pl.DataFrame(rows)


def _cell(row: dict, name: str) -> str:
    return f"{row[name]:.3f} [{row[name + '_low']:.3f}, {row[name + '_high']:.3f}]"


def civ_text(table: pl.DataFrame) -> TextTable:
    rows = [[LABELS[r["metric"]], str(r["pairs"]), _cell(r, "pearson"), _cell(r, "spearman"),
             _cell(r, "kendall"), f"{r['slope']:.3g}", f"{r['intercept']:.3g}"]
            for r in table.iter_rows(named=True)]
    return TextTable(headers=["metric", "pairs", "Pearson r [95 % CI]", "Spearman ρ [95 % CI]",
                              "Kendall τ [95 % CI]", "slope", "intercept"],
                     right=[False, True, False, False, False, True, True], rows=rows)


def civ_markdown(table: pl.DataFrame) -> str:
    return markdown(civ_text(table))


def civ_figure(pairs: pl.DataFrame, table: pl.DataFrame, stem: Path) -> list[Path]:
    """A scatter of each metric against the true gain, with the fitted line and, for the
    metrics in return units, the ideal line; written as ``stem``.png and ``stem``.pdf."""
    plt = pyplot()

    rows = {r["metric"]: r for r in table.iter_rows(named=True)}
    fig, axes = plt.subplots(1, len(rows), figsize=(4.2 * len(rows), 3.8), squeeze=False)
    gain = pairs["true_gain"].to_numpy()
    span = np.linspace(gain.min(), gain.max(), 2) if len(gain) else np.zeros(2)
    for ax, (metric, row) in zip(axes[0], rows.items(), strict=True):
        ax.scatter(gain, pairs[metric].to_numpy(), s=10, alpha=0.6)
        if np.isfinite(row["slope"]):
            ax.plot(span, row["slope"] * span + row["intercept"], color="C1",
                    label=f"fit (r = {row['pearson']:.2f})")
        if metric in RETURN_UNITS:
            ax.plot(span, span, color="k", ls="--", lw=1, label="ideal (estimate = gain)")
        ax.set(xlabel="true counterfactual gain (return)", ylabel=LABELS[metric])
        ax.legend(fontsize=8)
    fig.tight_layout()
    return save(fig, stem)


def write_civ_report(pairs: pl.DataFrame, out_stem: Path, reps: int = 2000,
                     formats: Iterable[str] = FORMATS) -> tuple[pl.DataFrame, list[Path]]:
    """Table (``formats``) and figure (png, pdf) at ``out_stem``; the table and the paths."""
    table = civ_table(pairs, reps)
    written = write_table(civ_text(table), table, out_stem, formats)
    return table, written + civ_figure(pairs, table, out_stem)
