"""How fast stage-2 L_enc moves the codes the twin reads: the share of a run's replay frames
whose code changes after k encoder steps.

    python benchmarks/code_drift.py --run runs/EXP/wmcdt-civ/budget=96/seed=0 [--steps 100]
        [--lr 3e-5] [--codebook-only] [--frames 2000]

Starts from the encoder a run ended with (``probe_tokens.run_encoder``) and takes ``--steps``
L_enc steps (``semantics.encoder_loss``, batch 64, a fresh Adam at ``--lr``, as WM-CDT's stage 2
does every ``encoder_every`` updates) on transitions of the run's checkpointed replay whose
return is known. After steps 1, 2, 5, 10, 25, 50 and 100 it prints the share of the codes of
``--frames`` fixed replay frames that differ from the start and from the previous print.
``--codebook-only`` sets the learning rate to 0, so that only the codebook's EMA (and its
dead-code restarts) moves.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from probe_tokens import encode_codes, run_encoder

from wmcdt_cli.semantics import encoder_loss

PRINTS = (1, 2, 5, 10, 25, 50, 100, 200, 400)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, type=Path)
    parser.add_argument("--runs-root", default="runs")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--lr", type=float, default=3e-5)
    parser.add_argument("--codebook-only", action="store_true")
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    encoder = run_encoder(args.run, Path(args.runs_root))
    replay = torch.load(args.run / "checkpoint.pt", map_location="cpu",
                        weights_only=False)["learner"]["replay"]["data"]
    rng, generator = np.random.default_rng(args.seed), torch.Generator().manual_seed(args.seed)
    probe = rng.choice(len(replay["image"]) - 1, args.frames, replace=False)
    usable = np.flatnonzero(replay["ret_known"][:-1] & ~replay["first"][1:])

    def codes() -> np.ndarray:
        frames = replay["image"][probe], replay["proprio"][probe]
        return encode_codes(encoder.eval(), *frames).numpy()

    optimizer = torch.optim.Adam(encoder.parameters(), lr=0.0 if args.codebook_only else args.lr)
    start = previous = codes()
    for step in range(1, args.steps + 1):
        rows = rng.choice(usable, 64)
        batch = {key: torch.as_tensor(replay[key][rows])
                 for key in ("image", "proprio", "action", "ret")}
        batch["next_image"] = torch.as_tensor(replay["image"][rows + 1])
        batch["next_proprio"] = torch.as_tensor(replay["proprio"][rows + 1])
        loss, _ = encoder_loss(encoder.train(), batch, generator)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if step in PRINTS or step == args.steps:
            now = codes()
            print(f"after {step:>3} L_enc steps: {np.mean(now != start):.3f} of the codes differ "
                  f"from the start, {np.mean(now != previous):.3f} from the previous line",
                  flush=True)
            previous = now


if __name__ == "__main__":
    main()
