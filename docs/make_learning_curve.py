"""The learning curves of docs/results.md, from the training logs only.

    python docs/make_learning_curve.py RUN_DIR [RUN_DIR ...]

Each RUN_DIR holds the ``train-part=*.mcap`` of one ``wmcdt train`` run. The periodic
evaluations (``mode="eval"``, ``env_steps`` = training steps so far) give success rate and
return-per-kbit vs env steps per seed; the figure goes to docs/img/wmcdt_learning.png and a
markdown table is printed. Loss curves (``/train``) go to docs/img/wmcdt_losses.png.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from wmcdt_cli.analysis.stats import return_per_kbit  # noqa: E402
from wmcdt_cli.runlog import read_topics  # noqa: E402

OUT = Path(__file__).parent / "img"
LOSSES = ("twin/decoder", "twin/reward", "twin/kl", "control/critic", "encoder/td",
          "selector/bce")


def read_run(run: Path) -> tuple[list[dict], list[dict]]:
    episodes, train = [], []
    for part in sorted(run.glob("train-part=*.mcap")):
        log = read_topics(part, ["/episode", "/train"])
        episodes += log.records["/episode"]
        train += log.records["/train"]
    return episodes, train


def curve(episodes: list[dict]) -> list[tuple[int, float, float, float, int]]:
    """(env steps, success rate, return per kbit, bits per slot, episodes) per evaluation."""
    evals = [e for e in episodes if e["mode"] == "eval"]
    out = []
    for steps in sorted({e["env_steps"] for e in evals}):
        group = [e for e in evals if e["env_steps"] == steps]
        rpk = return_per_kbit([e["discounted_return"] for e in group],
                              [e["discounted_bits"] for e in group])
        bits = sum(e["bits"] for e in group) / max(1, sum(e["length"] for e in group))
        out.append((steps, float(np.mean([e["success"] for e in group])), rpk, bits,
                    len(group)))
    return out


def main() -> None:
    runs = [Path(arg) for arg in sys.argv[1:]]
    fig, (ax_s, ax_r) = plt.subplots(1, 2, figsize=(10, 3.6))
    lfig, laxes = plt.subplots(1, len(LOSSES), figsize=(3 * len(LOSSES), 2.8))
    print("| run | env steps | success | return/kbit | bits/slot | episodes |")
    print("|---|---|---|---|---|---|")
    for run in runs:
        episodes, train = read_run(run)
        label = f"{run.parent.parent.name} {run.name}"
        points = curve(episodes)
        for steps, success, rpk, bits, n in points:
            print(f"| {label} | {steps} | {100 * success:.0f} % | {rpk:.2f} | {bits:.1f} | {n} |")
        x = [p[0] / 1000 for p in points]
        ax_s.plot(x, [100 * p[1] for p in points], marker="o", label=label)
        ax_r.plot(x, [p[2] for p in points], marker="o", label=label)
        for ax, key in zip(laxes, LOSSES, strict=True):
            rows = [(r["env_steps"] / 1000, r[key]) for r in train if key in r]
            if rows:
                xs, ys = zip(*rows, strict=True)
                ax.plot(xs, np.convolve(ys, np.ones(25) / 25, mode="same"), lw=1, label=label)
            ax.set_title(key, fontsize=9)
            ax.set_xlabel("env steps (k)", fontsize=8)
    ax_s.set(xlabel="env steps (k)", ylabel="eval success (%)", ylim=(-5, 105))
    ax_r.set(xlabel="env steps (k)", ylabel="eval return per kbit")
    ax_s.legend(fontsize=8)
    fig.suptitle("WM-CDT at 96 bits/slot on the default world (periodic evaluations)")
    fig.tight_layout()
    fig.savefig(OUT / "wmcdt_learning.png", dpi=120)
    lfig.tight_layout()
    lfig.savefig(OUT / "wmcdt_losses.png", dpi=100)


if __name__ == "__main__":
    main()
