"""Does vision matter? One trained controller, evaluated with k random image tokens per slot.

    python benchmarks/vision_ladder.py --run runs/<experiment>/<method>-<selector>/budget=U/seed=s
        [--tokens 0,1,4,8,12,32] [--episodes 100] [--channel ideal] [--out FILE.json]
        [--references goal_seeker,oracle]

The run's stored ``config.yaml`` is loaded and only three settings change: the selector
(``random``, or ``all`` for 32), the budget (the header's bits plus 8 bits per token, so that
exactly k tokens fit) and the channel (``ideal`` by default, so that nothing is lost). The
actor flies: ``eval.plan.samples`` is set to 0, because a run directory evaluated before
``wmcdt eval`` stopped rewriting config.yaml holds that evaluation's settings, a planned one
included. Every k
plays the same evaluation episodes (the run's ``eval.seed_base`` onward), and so do the floor
(``goal_seeker``) and the ceiling (``oracle``) rows. Nothing is written into the run directory.
A controller that uses its eyes gains success as k grows; one that does not stays flat near
the floor (docs/tokens.md).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
import yaml
from omegaconf import OmegaConf

from wmcdt_cli.evaluate import agent_seed, build_components
from wmcdt_cli.loop import EpisodeSpec, run_episode
from wmcdt_cli.runlog import MemorySink, RunLog
from wmcdt_cli.semantics import header_params
from wmcdt_cli.world import UAVWorldEnv


def play(cfg, run_dir: Path, episodes: int) -> dict:
    world, agent, channel = build_components(cfg, run_dir)
    agent.prepare(log=lambda _: None)
    env = UAVWorldEnv(world, channel=channel)
    seeds = [int(cfg.eval.seed_base) + i for i in range(episodes)]
    rows = fly(cfg, env, agent, seeds)
    n = len(rows)
    return {"success": sum(r["success"] for r in rows) / n,
            "collision": sum(r["collision"] for r in rows) / n,
            "discounted_return": sum(r["discounted_return"] for r in rows) / n,
            "bits_per_slot": sum(r["bits"] for r in rows) / max(sum(r["length"] for r in rows), 1)}


def fly(cfg, env, agent, env_seeds: list[int], first: int = 0) -> list[dict]:
    """The ``/episode`` records of ``agent`` on ``env_seeds`` (episode indices from ``first``),
    logged to memory only, as ``wmcdt eval`` plays them."""
    rows = []
    with RunLog([MemorySink()]) as log:
        for i, env_seed in enumerate(env_seeds):
            spec = EpisodeSpec(episode=first + i, env_seed=env_seed,
                               agent_seed=agent_seed(cfg.seed, first + i), mode="eval",
                               method=agent.name, selector=agent.selector_name,
                               budget=int(cfg.budget), seed=int(cfg.seed), gamma=float(cfg.gamma),
                               n_tokens=int(cfg.tokens.n))
            rows.append(run_episode(env, agent, log, spec, 0))
    return rows


def variant(base: dict, **changes) -> OmegaConf:
    """``base`` with ``changes`` (dotted keys), flown by the actor unless ``changes`` plan."""
    cfg = OmegaConf.create(base)
    OmegaConf.update(cfg, "eval.plan.samples", 0, merge=False, force_add=True)
    for key, value in changes.items():
        OmegaConf.update(cfg, key, value, merge=False, force_add=True)
    return cfg


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, type=Path)
    parser.add_argument("--tokens", default="0,1,4,8,12,32")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--channel", default="ideal")
    parser.add_argument("--out", default=None)
    parser.add_argument("--references", default="goal_seeker,oracle",
                        help="floor and ceiling rows to play ('' for none: e.g. the second of "
                             "two processes that split --tokens between two cores)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    base = yaml.safe_load((args.run / "config.yaml").read_text())
    header = header_params(base.get("tokens", {}).get("header", "none")).bits
    channel = {"name": args.channel}
    results = {}
    for k in [int(x) for x in args.tokens.split(",")]:
        selector = "all" if k >= int(base["tokens"]["n"]) else "random"
        if k == 0 and not header:
            print("k=0 needs a header (tokens.header=gps): skipped")
            continue
        cfg = variant(base, **{"budget": header + 8 * k, "eval.selector": selector,
                               "channel": channel, "eval.episodes": args.episodes})
        results[f"{k} tokens"] = play(cfg, args.run, args.episodes)
        print(f"{k:>2} tokens: {results[f'{k} tokens']}", flush=True)
    for method in [m for m in args.references.split(",") if m]:
        cfg = variant(base, **{"method": {"name": method, "label": method}, "channel": channel})
        results[method] = play(cfg, args.run, args.episodes)
        print(f"{method}: {results[method]}", flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
