"""The `wmcdt civ-corr` table's bootstrap: seconds of ``analysis.civ.civ_table`` on synthetic
pairs of the command's sizes (both protocols, every metric, 2,000 replicates).

    python benchmarks/bench_civ_table.py [--pairs 20,253,2043] [--repeats 3]

Run it with another checkout first on ``PYTHONPATH`` for the before/after of a change
(docs/performance.md, "`wmcdt civ-corr`"). The pairs: slots of 5 tokens whose true gain is
a noisy function of CIV̂, ties in the confidence score, as a measured table has.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import polars as pl

from wmcdt_cli.analysis.civ import civ_table


def synthetic_pairs(n: int, seed: int = 0) -> pl.DataFrame:
    rng = np.random.default_rng(seed)
    civ = rng.normal(size=n)
    columns = {"sample": np.arange(n) // 5, "episode": np.arange(n) // 50,
               "token": np.arange(n) % 5, "civ": civ, "myopic_voi": civ + rng.normal(size=n),
               "saliency": rng.gamma(2.0, size=n),
               "confidence": rng.integers(0, 8, n) / 8.0}
    for protocol in ("closed_loop", "withhold_h"):
        columns[f"true_gain_{protocol}"] = 0.5 * civ + rng.normal(size=n)
    return pl.DataFrame(columns)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", default="20,253,2043")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print("| token pairs | civ_table, s (median of repeats) |\n|---:|---:|")
    for n in (int(v) for v in args.pairs.split(",")):
        pairs = synthetic_pairs(n)
        civ_table(pairs, reps=20)  # imports and compiled kernels, not timed
        times = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            civ_table(pairs)
            times.append(time.perf_counter() - start)
        print(f"| {n} | {np.median(times):.2f} |")


if __name__ == "__main__":
    main()
