"""WM-CDT's training-loss curves (paper Fig. conv2), from the ``/train`` records of its
training logs; the method is read from each log's stored config."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import yaml

from wmcdt_cli.analysis.plots import pyplot, save
from wmcdt_cli.runlog import read_topics

LOSSES = ("twin/decoder", "twin/reward", "twin/kl", "control/critic", "control/actor",
          "selector/bce", "encoder/td")
SMOOTH = 25  # records in the moving average (one record per update stage)


def _method(metadata: dict) -> str | None:
    text = metadata.get("config", {}).get("yaml")
    try:
        return (yaml.safe_load(text) or {}).get("method", {}).get("name") if text else None
    except yaml.YAMLError:
        return None


def wmcdt_training(files: list[Path]) -> dict[Path, list[dict]]:
    """Run directory → its ``/train`` records (all parts, in order), WM-CDT runs only;
    damaged parts are left out."""
    runs: dict[Path, list[dict]] = defaultdict(list)
    for file in sorted(f for f in files if f.name.startswith("train-part=")):
        log = read_topics(file, ["/train"])
        if log.complete and _method(log.metadata) == "wmcdt":
            runs[file.parent] += log.records["/train"]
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
