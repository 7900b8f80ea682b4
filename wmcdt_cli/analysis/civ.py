"""The CIV correlation and reliability tables and the scatter (paper Sec. V-F, Fig. civ), from
``/civ`` logs only.

Each ``/civ`` record pairs one token's estimated values (``civ``, ``myopic_voi``, ``saliency``,
``confidence``) with its measured true gain under each protocol (``true_gain_<protocol>``,
with the per-replicate ``gains_<protocol>``; a log from before the protocols has only
``true_gain``, the closed loop's). Per protocol and metric: Pearson r, Spearman ρ and Kendall
τ_b against the true gain with pair-bootstrap 95 % intervals, the Spearman difference CIV̂ −
metric with a paired bootstrap interval (resampling whole slots), the attenuation ceiling
√(ρ_true · ρ_metric), and the least-squares line. The reliability table gives, per protocol,
the split-half reliabilities, the placebo's calibration and the outcome flips. The
within-slot ρ (mean over slots of the rank correlation among one slot's tokens, bootstrap
over slots) is what a selector needs: it ranks the tokens of a slot against each other.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import polars as pl

from wmcdt_cli.analysis.civ_stats import (
    attenuation_ceiling,
    length_for,
    placebo_calibration,
    spearman_difference_ci,
    split_half,
    within_slot_spearman,
)
from wmcdt_cli.analysis.episodes import load_logs
from wmcdt_cli.analysis.plots import pyplot, save
from wmcdt_cli.analysis.render import FORMATS, TextTable, markdown, write_table
from wmcdt_cli.analysis.robust import correlation_ci, fit_line, kendall_tau, pearson, spearman

METRICS = ("civ", "civ_closed_loop", "myopic_voi", "saliency", "confidence")
LABELS = {"civ": "CIV (twin, H slots)", "civ_closed_loop": "CIV (twin, closed loop)",
          "myopic_voi": "myopic VoI (H = 1)", "saliency": "saliency ‖∂Ω/∂z_n‖",
          "confidence": "confidence"}
PROTOCOL_NAMES = ("closed_loop", "withhold_h")
# in return units, so "estimate = true gain" is the ideal line; the others are scores
RETURN_UNITS = ("civ", "civ_closed_loop", "myopic_voi")


def load_civ(files: Iterable[Path]) -> tuple[pl.DataFrame, list[str]]:
    """Every ``/civ`` record of ``files`` (with a ``file`` column) and one line per damaged
    file; a damaged file's records are left out entirely, never mixed in (``load_logs``)."""
    logs = load_logs(files)
    return logs.civ, logs.problems


def protocols(pairs: pl.DataFrame) -> list[str]:
    """The protocols measured in ``pairs``; an old log's ``true_gain`` is the closed loop's."""
    found = [p for p in PROTOCOL_NAMES if f"true_gain_{p}" in pairs.columns]
    return found or (["closed_loop"] if "true_gain" in pairs.columns else [])


def _gain(pairs: pl.DataFrame, protocol: str) -> np.ndarray:
    column = f"true_gain_{protocol}" if f"true_gain_{protocol}" in pairs.columns else "true_gain"
    return _floats(pairs, column)


def _floats(pairs: pl.DataFrame, column: str) -> np.ndarray:
    return pairs[column].cast(pl.Float64).fill_null(math.nan).to_numpy()


def _matrix(pairs: pl.DataFrame, column: str) -> np.ndarray | None:
    """A list column (per-replicate gains, per-draw values) as (pairs, K), None if absent."""
    if column not in pairs.columns:
        return None
    rows = pairs[column].to_list()
    if not rows or any(r is None for r in rows) or len({len(r) for r in rows}) != 1:
        return None
    return np.array(rows, np.float64)


def reliability(pairs: pl.DataFrame, name: str) -> float:
    """Split-half reliability of a metric or a protocol's true gain (``gains_<protocol>``):
    NaN where the log holds no repeated measurements; 1 for the deterministic scores."""
    if name in ("saliency", "confidence"):
        return 1.0  # a function of the frame: measured again, the same number
    draws = _matrix(pairs, f"{name}_draws" if name in METRICS else f"gains_{name}")
    return math.nan if draws is None else split_half(draws)


def civ_table(pairs: pl.DataFrame, reps: int = 2000, level: float = 0.95,
              seed: int = 0) -> pl.DataFrame:
    """One row per (protocol, metric): correlations with intervals, the Spearman difference
    CIV̂ − metric, the reliabilities and their ceiling, and the fitted line."""
    clusters = _slots(pairs)
    rows = []
    for protocol in protocols(pairs):
        gain, rho_true = _gain(pairs, protocol), reliability(pairs, protocol)
        for metric in (m for m in METRICS if m in pairs.columns):
            values = _floats(pairs, metric)
            row: dict = {"protocol": protocol, "metric": metric, "pairs": len(values)}
            for name, statistic in (("pearson", pearson), ("spearman", spearman),
                                    ("kendall", kendall_tau)):
                point, low, high = correlation_ci(values, gain, statistic, reps, level, seed)
                row.update({name: point, f"{name}_low": low, f"{name}_high": high})
            diff = (math.nan,) * 3 if metric == "civ" or "civ" not in pairs.columns else \
                spearman_difference_ci(_floats(pairs, "civ"), values, gain, clusters, reps,
                                       level, seed)
            row.update(dict(zip(("civ_minus", "civ_minus_low", "civ_minus_high"), diff,
                                strict=True)))
            within = (math.nan,) * 3 if clusters is None else \
                within_slot_spearman(values, gain, clusters, reps, level, seed)
            row.update(dict(zip(("within_slot", "within_slot_low", "within_slot_high"), within,
                                strict=True)))
            rho_metric = reliability(pairs, metric)
            row.update({"reliability_true": rho_true, "reliability_metric": rho_metric,
                        "ceiling": attenuation_ceiling(rho_true, rho_metric)})
            row["slope"], row["intercept"] = fit_line(gain, values)
            rows.append(row)
    return pl.DataFrame(rows)


def _slots(pairs: pl.DataFrame) -> np.ndarray | None:
    """The measured slot of each pair: its ``sample`` index within its log file (the indices
    restart in every file, so the logs of two seeds never share a slot)."""
    if "sample" not in pairs.columns:
        return None
    sample = pairs["sample"].cast(pl.Int64).to_numpy()
    if "file" not in pairs.columns:
        return sample
    _, file_index = np.unique(pairs["file"].to_numpy(), return_inverse=True)
    return file_index * (int(sample.max()) + 1) + sample


def reliability_table(pairs: pl.DataFrame) -> pl.DataFrame:
    """One row per protocol: split-half reliabilities of the true gain, CIV̂ and myopic VoI;
    the placebo's calibration; the outcome flips per replicate."""
    rows = []
    for protocol in protocols(pairs):
        gain = _gain(pairs, protocol)
        row = {"protocol": protocol, "pairs": pairs.height,
               "replicates": _width(pairs, f"gains_{protocol}"),
               "rho_true": reliability(pairs, protocol), "rho_civ": reliability(pairs, "civ"),
               "rho_civ_closed_loop": reliability(pairs, "civ_closed_loop"),
               "rho_myopic_voi": reliability(pairs, "myopic_voi")}
        draws = _width(pairs, "civ_draws")
        row["k_for_0.6"] = length_for(row["rho_true"], row["replicates"])
        row["m_for_0.6"] = length_for(row["rho_civ"], draws)
        placebo = f"placebo_gain_{protocol}"
        row |= placebo_calibration(gain, _floats(pairs, placebo) if placebo in pairs.columns
                                   else np.array([]))
        for name in ("flips", "placebo_flips"):
            column = f"{name}_{protocol}"
            row[f"{name}_rate"] = float(_floats(pairs, column).sum()) / max(
                1, row["replicates"] * pairs.height) if column in pairs.columns else math.nan
        rows.append(row)
    return pl.DataFrame(rows)


def _width(pairs: pl.DataFrame, column: str) -> int:
    matrix = _matrix(pairs, column)
    return 0 if matrix is None else matrix.shape[1]


def _cell(row: dict, name: str) -> str:
    if not math.isfinite(row[name]):
        return "—"
    return f"{row[name]:.3f} [{row[name + '_low']:.3f}, {row[name + '_high']:.3f}]"


def _number(value: float, digits: int = 3) -> str:
    return f"{value:.{digits}f}" if math.isfinite(value) else "—"


CEILING_NOTE = ("ceiling = √(ρ_true · ρ_metric), the largest correlation the two measurements' "
                "split-half reliabilities (Spearman-Brown corrected) allow; CIV̂ − metric: the "
                "Spearman difference, paired bootstrap over measured slots; within-slot ρ: the "
                "mean over slots of the Spearman ρ among one slot's tokens, bootstrap over "
                "slots.")


def civ_text(table: pl.DataFrame) -> TextTable:
    rows = [[r["protocol"], LABELS[r["metric"]], str(r["pairs"]), _cell(r, "pearson"),
             _cell(r, "spearman"), _cell(r, "kendall"), _cell(r, "civ_minus"),
             _cell(r, "within_slot"), _number(r["ceiling"]), f"{r['slope']:.3g}",
             f"{r['intercept']:.3g}"]
            for r in table.iter_rows(named=True)]
    return TextTable(headers=["true gain", "metric", "pairs", "Pearson r [95 % CI]",
                              "Spearman ρ [95 % CI]", "Kendall τ [95 % CI]",
                              "CIV̂ − metric, Spearman [95 % CI]",
                              "within-slot ρ [95 % CI]", "ceiling", "slope", "intercept"],
                     right=[False, False, True, False, False, False, False, False, True, True,
                            True],
                     rows=rows, note=CEILING_NOTE)


def reliability_text(table: pl.DataFrame) -> TextTable:
    rows = [[r["protocol"], str(r["pairs"]), str(r["replicates"]), _number(r["rho_true"]),
             _number(r["rho_civ"]), _number(r["rho_civ_closed_loop"]),
             _number(r["rho_myopic_voi"]), _number(r["gain_sd"], 2),
             _number(r["placebo_sd"], 2),
             f"[{_number(r['placebo_low'], 2)}, {_number(r['placebo_high'], 2)}]",
             _number(r["beyond_placebo"]), _number(r["flips_rate"]),
             _number(r["placebo_flips_rate"]), _number(r["k_for_0.6"], 0),
             _number(r["m_for_0.6"], 0)] for r in table.iter_rows(named=True)]
    return TextTable(headers=["true gain", "pairs", "K", "ρ true gain", "ρ CIV̂",
                              "ρ CIV̂ closed loop", "ρ myopic VoI",
                              "gain sd", "placebo sd", "placebo 95 % range",
                              "beyond placebo", "flips / replicate", "placebo flips",
                              "K for ρ = 0.6", "M for ρ = 0.6"],
                     right=[False] + [True] * 14, rows=rows,
                     note="ρ: split-half reliability (even vs odd replicates or draws, Pearson, "
                          "Spearman-Brown corrected). beyond placebo: fraction of true gains "
                          "outside the placebo gains' central 95 % range. K (M) for ρ = 0.6: "
                          "the replicates (draws) the Spearman-Brown prophecy asks for a "
                          "reliability of 0.6.")


def civ_markdown(table: pl.DataFrame, reliability_rows: pl.DataFrame | None = None) -> str:
    text = markdown(civ_text(table))
    if reliability_rows is not None and reliability_rows.height:
        text = markdown(reliability_text(reliability_rows)) + "\n" + text
    return text


def civ_figure(pairs: pl.DataFrame, table: pl.DataFrame, stem: Path) -> list[Path]:
    """Each metric against each protocol's true gain (a row per protocol), with the fitted
    line and, for the metrics in return units, the ideal line; ``stem``.png and .pdf."""
    plt = pyplot()
    found = protocols(pairs)
    metrics = [m for m in METRICS if m in pairs.columns]
    fig, axes = plt.subplots(len(found), len(metrics), figsize=(4.2 * len(metrics),
                                                                3.8 * len(found)), squeeze=False)
    rows = {(r["protocol"], r["metric"]): r for r in table.iter_rows(named=True)}
    for axes_row, protocol in zip(axes, found, strict=True):
        gain = _gain(pairs, protocol)
        span = np.linspace(np.nanmin(gain), np.nanmax(gain), 2) if len(gain) else np.zeros(2)
        for ax, metric in zip(axes_row, metrics, strict=True):
            row = rows[(protocol, metric)]
            ax.scatter(gain, _floats(pairs, metric), s=10, alpha=0.6)
            if np.isfinite(row["slope"]):
                ax.plot(span, row["slope"] * span + row["intercept"], color="C1",
                        label=f"fit (r = {row['pearson']:.2f})")
            if metric in RETURN_UNITS:
                ax.plot(span, span, color="k", ls="--", lw=1, label="ideal (estimate = gain)")
            ax.set(xlabel=f"true gain, {protocol} (return)", ylabel=LABELS[metric])
            ax.legend(fontsize=8)
    fig.tight_layout()
    return save(fig, stem)


def write_civ_report(pairs: pl.DataFrame, out_stem: Path, reps: int = 2000,
                     formats: Iterable[str] = FORMATS) -> tuple[pl.DataFrame, list[Path]]:
    """The correlation table at ``out_stem``, the reliability table at ``out_stem``-reliability
    (``formats``) and the figure (png, pdf) at ``out_stem``; the correlation table and paths."""
    table = civ_table(pairs, reps)
    written = write_table(civ_text(table), table, out_stem, formats)
    rel = reliability_table(pairs)
    if rel.height:
        written += write_table(reliability_text(rel), rel,
                               out_stem.with_name(out_stem.name + "-reliability"), formats)
    return table, written + civ_figure(pairs, table, out_stem)
