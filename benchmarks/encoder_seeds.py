"""Where a stage-1 encoder's quality comes from: its exploration data or its initialisation.

    python benchmarks/encoder_seeds.py --data-seed 1 --init-seed 0
        [--views codes10@saliency_topk,codes] [--iterations 18] [--episodes 60]
        [--eval-episodes 100] [--seed INIT] [--encoder OVERRIDES] [--out FILE.json]

The stage-1 artifact of seed s draws its exploration data, their train/held-out split, the
network's initialisation and its batches all from s, so two artifacts that differ in quality
(docs/results.md, "The twin's belief as a view") cannot say which of these made the
difference. Here ``pretrain.train_stage1`` builds an encoder in memory (no artifact is
written) with the data of ``--data-seed`` and everything else of ``--init-seed``. Then
``dagger_ceiling.py``'s supervised ceiling is measured on each view of it: DAgger of the
oracle, ``--seed`` (default: the init seed) seeding DAgger's own flights and fits. The floor
(``goal_seeker``) and the ceiling (``oracle``) fly the same evaluation episodes. Comparing
the result with the encoders of the two seeds themselves (``dagger_ceiling.py --encoder
encoder.proprio_film=false,seed=S``) tells the data from the initialisation.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from dagger_ceiling import DEFAULT_ENCODER, measure
from probe_tokens import compose_cfg

from wmcdt_cli.pretrain import train_stage1
from wmcdt_cli.semantics import header_params
from wmcdt_cli.world import world_params_from_dict


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-seed", type=int, required=True)
    parser.add_argument("--init-seed", type=int, required=True)
    parser.add_argument("--views", default="codes10@saliency_topk,codes")
    parser.add_argument("--iterations", type=int, default=18)
    parser.add_argument("--episodes", type=int, default=60, help="training episodes per iteration")
    parser.add_argument("--fit-steps", type=int, default=1500)
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=None, help="DAgger's seed (default: init)")
    parser.add_argument("--encoder", default=DEFAULT_ENCODER,
                        help="comma-separated overrides of the encoder and pretrain settings")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    args.seed = args.init_seed if args.seed is None else args.seed
    torch.set_num_threads(1)
    cfg = compose_cfg([*args.encoder.split(","), "tokens.header=gps"])
    world = world_params_from_dict(cfg["world"])
    start = time.perf_counter()
    encoder, _, report = train_stage1(cfg["world"], cfg["encoder"], cfg["pretrain"],
                                      args.init_seed, cfg["gamma"], print,
                                      data_seed=args.data_seed)
    held_out = {k: v for k, v in report["held_out"].items() if not isinstance(v, (list, dict))}
    print(f"stage 1 in {time.perf_counter() - start:.0f} s; held out: {held_out}", flush=True)
    eval_seeds = [int(cfg["eval"]["seed_base"]) + i for i in range(args.eval_episodes)]
    measure({"command": "python benchmarks/encoder_seeds.py " + " ".join(
        f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if v is not None),
        "stage1_held_out": held_out}, world, encoder, header_params("gps"), args, eval_seeds)

if __name__ == "__main__":
    main()
