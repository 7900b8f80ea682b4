"""One method trained and evaluated with different token selectors, paired on the same episodes.

A run's selector is part of what it learns from (``wmcdt train selector=random``), so comparing
WM-CDT's CIV gate against random or saliency selection means comparing runs of the same method,
budget and settings that differ only in ``selector``. Their final evaluations play episode i of
training seed s on the same env seed (``eval.seed_base + i``), so each episode of one run has a
partner in the other: the difference is taken pair by pair.

The interval is a two-level (hierarchical) percentile bootstrap: resample the training seeds,
then the paired episodes within each resampled seed. Resampling episodes alone would treat
three trained controllers as if they were 300, and hide the seeds' own variance, which is the
larger part here. With one seed only the episodes are resampled (the table says so).
Return per kbit is the ratio of means (paper eq. P1) of each resampled set of episodes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import polars as pl

from wmcdt_cli.analysis.comparisons import OWN_SELECTOR
from wmcdt_cli.analysis.render import TextTable
from wmcdt_cli.analysis.stats import return_per_kbit

PAIR_KEY = ["seed", "env_seed"]


def _arrays(ref: pl.DataFrame, other: pl.DataFrame) -> list[np.ndarray]:
    """Per training seed, the paired episodes as a (6, n) array: success, discounted return and
    discounted bits of the reference, then of the other selector."""
    cols = ["success", "discounted_return", "discounted_bits"]
    joined = ref.select(*PAIR_KEY, *cols).join(other.select(*PAIR_KEY, *cols), on=PAIR_KEY,
                                                suffix="_o")
    out = []
    for _, group in joined.sort(PAIR_KEY).group_by("seed", maintain_order=True):
        out.append(np.stack([group[c].cast(pl.Float64).to_numpy()
                             for c in [*cols, *[f"{c}_o" for c in cols]]]))
    return out


def _deltas(sample: np.ndarray) -> tuple[float, float]:
    """(success difference in points, return-per-kbit difference) of one set of pairs."""
    success = 100.0 * (sample[0].mean() - sample[3].mean())
    return success, return_per_kbit(sample[1], sample[2]) - return_per_kbit(sample[4], sample[5])


def paired_difference(per_seed: Sequence[np.ndarray], reps: int = 2000, level: float = 0.95,
                      seed: int = 0) -> dict[str, float]:
    """Point estimates and hierarchical bootstrap intervals of reference − other, from
    :func:`_arrays`' per-seed pairs; ``p_better``: the share of replicates above 0 (success)."""
    rng = np.random.default_rng(seed)
    point = _deltas(np.concatenate(per_seed, axis=1))
    draws = np.empty((reps, 2))
    many = len(per_seed) > 1
    for r in range(reps):
        seeds = rng.integers(0, len(per_seed), len(per_seed)) if many else [0]
        parts = [per_seed[s][:, rng.integers(0, per_seed[s].shape[1], per_seed[s].shape[1])]
                 for s in seeds]
        draws[r] = _deltas(np.concatenate(parts, axis=1))
    tail = 100.0 * (1.0 - level) / 2.0
    low, high = np.nanpercentile(draws, [tail, 100.0 - tail], axis=0)
    return {"d_success": point[0], "d_success_low": low[0], "d_success_high": high[0],
            "d_eta": point[1], "d_eta_low": low[1], "d_eta_high": high[1],
            "p_better": float(np.mean(draws[:, 0] > 0))}


def selector_frame(final: pl.DataFrame, settings: Sequence[str], reps: int = 2000,
                   level: float = 0.95) -> pl.DataFrame:
    """One row per (method, budget, *settings*, selector ≠ the method's own) that has a partner
    run with the method's own selector: seeds and pairs compared, and the differences."""
    keys = ["method", "budget", *settings]
    rows = []
    for key, group in final.group_by(keys, maintain_order=True):
        own = OWN_SELECTOR.get(str(key[0]), "policy")
        ref = group.filter(pl.col("selector") == own)
        if ref.height == 0:
            continue
        for other in sorted(set(group["selector"].to_list()) - {own}):
            per_seed = _arrays(ref, group.filter(pl.col("selector") == other))
            if not per_seed:
                continue
            rows.append({**dict(zip(keys, key, strict=True)), "reference": own,
                         "selector": other, "seeds": len(per_seed),
                         "pairs": int(sum(a.shape[1] for a in per_seed)),
                         **paired_difference(per_seed, reps, level)})
    return pl.DataFrame(rows) if rows else pl.DataFrame()


def _interval(point: float, low: float, high: float, digits: int) -> str:
    if not math.isfinite(point):
        return "—"
    return f"{point:+.{digits}f} [{low:+.{digits}f}, {high:+.{digits}f}]"


def selector_table(frame: pl.DataFrame, settings: Sequence[str]) -> TextTable:
    """Display cells of :func:`selector_frame`."""
    headers = ["method", "budget", *settings, "reference", "against", "seeds", "pairs",
               "Δ success (pts)", "Δ return / kbit", "P(Δ success > 0)"]
    rows = [[str(r["method"]), str(r["budget"]), *[str(r[s]) for s in settings],
             str(r["reference"]), str(r["selector"]), str(r["seeds"]), str(r["pairs"]),
             _interval(r["d_success"], r["d_success_low"], r["d_success_high"], 1),
             _interval(r["d_eta"], r["d_eta_low"], r["d_eta_high"], 2), f"{r['p_better']:.2f}"]
            for r in frame.to_dicts()]
    return TextTable(headers=headers, rows=rows,
                     right=[False, True, *[False] * len(settings), False, False,
                            *[True] * 5],
                     note="Δ = reference − against, paired on (seed, env seed); [95 % "
                          "bootstrap over seeds, then episodes within each seed]; one seed: "
                          "episodes only")
