"""Complexity (paper Table III): parameters, training ms per env step and online latency ms per
slot per method, from the ``cost/*`` records that ``wmcdt train`` logs to ``/train`` after
every periodic evaluation.

``cost/train_step_ms`` is the wall time of the training episodes since the previous record
(acting with exploration, the world, logging and every update) over their env steps;
``cost/latency_slot_ms`` is the deterministic policy's ``packet`` + ``act`` time per slot in
the evaluation episodes (the uplink itself untimed). Per run, each is the mean of its records;
per method, the mean over runs with the min–max range. Wall times depend on the machine and
its load: compare methods measured on one machine (``benchmarks/bench_methods.py`` measures
all of them in one process).
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import polars as pl

from wmcdt_cli.analysis.render import MISSING, TextTable

# method → (parameters in M, online latency ms/slot) in paper Table III
PAPER = {"wmcdt": (8.6, 6.4), "ac_rrl": (5.9, 5.8), "mbpo": (7.3, 6.2), "ac": (5.4, 5.1),
         "ppo": (6.6, 5.3)}
KEYS = ("cost/parameters", "cost/train_step_ms", "cost/latency_slot_ms")


def _mean(records: list[dict], key: str) -> float:
    values = [r[key] for r in records if isinstance(r.get(key), int | float)]
    return float(np.mean(values)) if values else math.nan


def run_costs(train: dict[Path, list[dict]], configs: dict[Path, dict]) -> pl.DataFrame:
    """One row per run directory with cost records: method and the mean of each cost."""
    by_run: dict[Path, list[dict]] = defaultdict(list)
    method: dict[Path, str] = {}
    for file, records in sorted(train.items()):
        costs = [r for r in records if KEYS[0] in r]
        if costs:
            by_run[file.parent] += costs
            name = configs.get(file, {}).get("method", {})
            method[file.parent] = str(name.get("name")) if isinstance(name, dict) else "?"
    rows = [{"run": str(run), "method": method[run], "records": len(costs),
             "parameters": _mean(costs, KEYS[0]), "train_step_ms": _mean(costs, KEYS[1]),
             "latency_slot_ms": _mean(costs, KEYS[2])} for run, costs in by_run.items()]
    return pl.DataFrame(rows) if rows else pl.DataFrame()


def complexity_frame(runs: pl.DataFrame) -> pl.DataFrame:
    """Per method: runs, parameters, and each time's mean, min and max over runs; paper's."""
    agg = [pl.len().alias("runs"), pl.col("parameters").max()]
    for name in ("train_step_ms", "latency_slot_ms"):
        agg += [pl.col(name).fill_nan(None).mean(), pl.col(name).fill_nan(None).min()
                .alias(f"{name}_min"), pl.col(name).fill_nan(None).max().alias(f"{name}_max")]
    frame = runs.group_by("method", maintain_order=True).agg(agg).sort("method")
    return frame.with_columns(
        paper_parameters_m=pl.col("method").replace_strict(
            {k: v[0] for k, v in PAPER.items()}, default=None, return_dtype=pl.Float64),
        paper_latency_slot_ms=pl.col("method").replace_strict(
            {k: v[1] for k, v in PAPER.items()}, default=None, return_dtype=pl.Float64))


def _range(row: dict, name: str) -> str:
    value, low, high = row[name], row[f"{name}_min"], row[f"{name}_max"]
    if value is None:
        return MISSING
    if row["runs"] < 2:
        return f"{value:.2f}"
    return f"{value:.2f} [{low:.2f}, {high:.2f}]"


def _paper(value) -> str:
    return MISSING if value is None else f"{value:g}"


def complexity_table(frame: pl.DataFrame) -> TextTable:
    rows = [[r["method"], str(r["runs"]), f"{r['parameters'] / 1e6:.2f}",
             _range(r, "train_step_ms"), _range(r, "latency_slot_ms"),
             _paper(r["paper_parameters_m"]), _paper(r["paper_latency_slot_ms"])]
            for r in frame.iter_rows(named=True)]
    return TextTable(
        headers=["method", "runs", "parameters (M)", "training ms / env step",
                 "online latency ms / slot", "paper: parameters (M)", "paper: ms / slot"],
        right=[False, True, True, True, True, True, True], rows=rows,
        note="Mean over runs [min, max]; wall times from `wmcdt train`'s cost records, "
             "machine-dependent.")
