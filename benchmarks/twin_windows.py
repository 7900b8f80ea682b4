"""The twin's rung-2 diagnostics of training runs, as means over windows of env steps.

    python benchmarks/twin_windows.py RUN_DIR [RUN_DIR ...] [--window 4000] [--markdown]

Reads only the runs' ``train-part=*.mcap`` logs (the ``/train`` records WM-CDT writes every 50
updates: docs/logs.md, ``twin/*`` of ``twin.diagnostics``) and prints one row per run and
window: event-slot reward error, collision AUC k slots ahead, the posterior's and the
1-slot-ahead code accuracy against the persistence forecast, and the image tokens the gate
keeps. A window without a figure shows "–".
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from wmcdt_cli.runlog import read_topics

COLUMNS = {"reward MSE, events": "twin/reward_event_mse",
           "reward MSE, other": "twin/reward_plain_mse",
           "r̂ at collision": "twin/reward_at_collision", "r̂ at success": "twin/reward_at_success",
           "collision AUC k=1": "twin/collision_auc_1", "k=4": "twin/collision_auc_4",
           "code acc. k=0": "twin/code_accuracy_0", "code acc. k=1": "twin/code_accuracy_1",
           "persistence k=1": "twin/code_persistence_1", "gate keeps": "selector/kept_tokens"}


def train_records(run: Path) -> list[dict]:
    records = []
    for part in sorted(run.glob("train-part=*.mcap")):
        records += read_topics(part, ["/train"]).records.get("/train", [])
    return records


def windows(records: list[dict], width: int) -> list[tuple[int, dict[str, float]]]:
    """(window start, column → mean) for every window of ``width`` env steps with records."""
    rows = []
    last = max((r["env_steps"] for r in records), default=0)
    for start in range(0, last + 1, width):
        inside = [r for r in records if start <= r["env_steps"] < start + width]
        means = {}
        for name, key in COLUMNS.items():
            values = [r[key] for r in inside if key in r and math.isfinite(r[key])]
            means[name] = float(np.mean(values)) if values else math.nan
        if inside:
            rows.append((start, means))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--window", type=int, default=4000)
    args = parser.parse_args()
    print("| run | env steps | " + " | ".join(COLUMNS) + " |")
    print("|---|---|" + "---:|" * len(COLUMNS))
    for run in args.runs:
        for start, means in windows(train_records(run), args.window):
            cells = ["–" if math.isnan(v) else f"{v:.2f}" for v in means.values()]
            span = f"{start // 1000}–{(start + args.window) // 1000}k"
            print(f"| {run.parts[-4]} | {span} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
