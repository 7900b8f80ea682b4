"""WM-CDT's training-loss curves (paper Fig. conv2), from the ``/train`` records of its
training logs; the method is read from each log's stored config."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from wmcdt_cli.analysis.plots import pyplot, save

LOSSES = ("twin/decoder", "twin/reward", "twin/kl", "control/critic", "control/actor",
          "selector/bce", "encoder/td")
SMOOTH = 25  # records in the moving average (one record per update stage)


def wmcdt_training(train: dict[Path, list[dict]],
                   configs: dict[Path, dict]) -> dict[Path, list[dict]]:
    """Run directory → its ``/train`` update records (all parts, in order), WM-CDT runs only."""
    runs: dict[Path, list[dict]] = defaultdict(list)
    for file in sorted(f for f in train if f.name.startswith("train-part=")):
        method = configs.get(file, {}).get("method", {})
        if isinstance(method, dict) and method.get("name") == "wmcdt":
            runs[file.parent] += [r for r in train[file] if "cost/parameters" not in r]
    return dict(runs)


def _smooth(values: np.ndarray) -> np.ndarray:
    width = min(SMOOTH, len(values))
    return np.convolve(values, np.ones(width) / width, mode="valid")


def loss_figure(runs: dict[Path, list[dict]], stem: Path) -> list[Path]:
    """One panel per loss term, one line per run, moving averages over ``SMOOTH`` records."""
    plt = pyplot()

    keys = [k for k in LOSSES if any(k in r for records in runs.values() for r in records)]
    if not keys:
        return []
    fig, axes = plt.subplots(1, len(keys), figsize=(3.0 * len(keys), 2.8), squeeze=False)
    for ax, key in zip(axes[0], keys, strict=True):
        for run, records in runs.items():
            rows = np.array([(r["env_steps"], r[key]) for r in records if key in r])
            if len(rows):
                smooth = _smooth(rows[:, 1])
                ax.plot(rows[len(rows) - len(smooth):, 0] / 1000, smooth, lw=1,
                        label=f"{run.parent.name}/{run.name}")
        ax.set_title(key, fontsize=9)
        ax.set_xlabel("env steps (k)", fontsize=8)
    axes[0][0].legend(fontsize=6)
    fig.tight_layout()
    return save(fig, stem, dpi=130)
