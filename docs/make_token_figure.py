"""The picture of docs/tokens.md: one frame, its 32 patch tokens, and which were selected and
received at two budgets.

    python docs/make_token_figure.py [RUNS_ROOT]

Uses (or builds, which takes minutes) the default pretrained encoder under RUNS_ROOT (default
``runs``) and the saliency selector; the packet crosses the default fading uplink at that pose.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.patches as mpatches  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

from wmcdt_cli.channel import make_channel  # noqa: E402
from wmcdt_cli.launch import compose_checked  # noqa: E402
from wmcdt_cli.methods.bc import token_scores  # noqa: E402
from wmcdt_cli.pretrain import pretrained_encoder  # noqa: E402
from wmcdt_cli.selection import Selector  # noqa: E402
from wmcdt_cli.world import UAVWorldEnv, WorldParams  # noqa: E402

OUT = Path(__file__).parent / "img" / "tokens.png"
BUDGETS = (64, 160)


def main() -> None:
    root = Path(sys.argv[1] if len(sys.argv) > 1 else "runs")
    cfg = compose_checked("eval", [f"runs_root={root}"])[0]
    plain = OmegaConf.to_container(cfg, resolve=True)
    artifact = pretrained_encoder(plain["world"], plain["encoder"], plain["pretrain"], 0, 0.99,
                                  root, print)
    env = UAVWorldEnv(WorldParams(), channel=make_channel({"name": "uav_fading"}, WorldParams()))
    obs, _ = env.reset(seed=1_000_003)
    for _ in range(3):
        obs, *_ = env.step(np.array([0.2, 0.6, 0.1], np.float32))
    image = torch.from_numpy(obs["image"])[None]
    proprio = torch.from_numpy(obs["proprio"])[None]
    codes, scores = token_scores(artifact.model, image, proprio, "saliency", 1.0)
    big = env.first_person(128, 256)
    fig, axes = plt.subplots(1, 1 + len(BUDGETS), figsize=(15, 2.8), constrained_layout=True)
    show(axes[0], big, codes[0], None, None, "frame, 4 × 8 patch tokens and their codes")
    for ax, budget in zip(axes[1:], BUDGETS, strict=True):
        mask = Selector("saliency_topk").select(np.full(32, 8), budget, None, scores[0])
        reception = env.transmit(mask, codes[0], int(mask.sum()) * 8)
        snr = reception.snr_db
        show(ax, big, codes[0], mask, reception.received,
             f"{budget} bits/slot: {mask.sum()} selected (saliency), "
             f"{reception.received.sum()} received (SNR {snr:.0f} dB)")
    handles = [mpatches.Patch(facecolor="none", edgecolor="yellow", label="selected"),
               mpatches.Patch(facecolor="lime", alpha=0.35, label="received")]
    axes[-1].legend(handles=handles, loc="lower right", fontsize=8)
    OUT.parent.mkdir(exist_ok=True)
    fig.savefig(OUT, dpi=80)
    print(f"wrote {OUT}")


def show(ax, image, codes, mask, received, title):
    ax.imshow(image)
    h, w = image.shape[0] / 4, image.shape[1] / 8
    for n in range(32):
        r, c = divmod(n, 8)
        ax.add_patch(mpatches.Rectangle((c * w, r * h), w, h, fill=False, color="white", lw=0.4))
        if mask is None:
            ax.text(c * w + w / 2, r * h + h / 2, str(codes[n]), color="white", fontsize=7,
                    ha="center", va="center")
            continue
        if received[n]:
            ax.add_patch(mpatches.Rectangle((c * w, r * h), w, h, color="lime", alpha=0.35))
        if mask[n]:
            ax.add_patch(mpatches.Rectangle((c * w + 1, r * h + 1), w - 2, h - 2, fill=False,
                                            color="yellow", lw=1.5))
    ax.set_title(title, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])


if __name__ == "__main__":
    main()
