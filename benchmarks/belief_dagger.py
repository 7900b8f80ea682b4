"""Rung 2 read by a supervised controller: DAgger of the oracle from a trained twin's belief.

    python benchmarks/belief_dagger.py --run runs/EXP/wmcdt-civ/budget=96/seed=S
        [--iterations 18] [--episodes 60] [--eval-episodes 100] [--channel ideal]
        [--seed S] [--set KEY=VALUE ...] [--fresh-twin "k=v,..." [--twin-updates 3000]]
        [--out docs/dagger/belief_EXP_seedS.json]

The question it answers: when WM-CDT's actor flies worse than imitation of the oracle from the
same tokens (``dagger_ceiling.py``), is the information lost in the twin's filtered belief
b_t = (h_t, u_t), or in what the actor learns from imagination? Here the run's trained model
does everything the server does at evaluation: its encoder and gate choose the packet within
the run's budget, the channel carries it (``ideal`` by default), and its RSSM filters the
belief from the received tokens and the command actually flown. Only the actor is replaced: a
reactive MLP reads the belief's features, the same input as WM-CDT's actor, and is fitted by
DAgger (Ross et al. 2011) to the replanning oracle's labels of the states it visits, as
``dagger_ceiling.py`` fits its views (iteration 0 flies the oracle with action noise;
iteration i hands each slot to the oracle with probability 0.5^i; a refit on all labels after
each iteration). The twin, encoder and gate stay frozen. ``--set`` changes the run's stored
configuration for every row (dotted keys, YAML values): ``--set budget=272 --set
eval.selector=all`` sends all 32 tokens and the header, the belief's ceiling.

``--fresh-twin`` asks whether another twin would filter a better belief from the same data: a
twin with the run's ``twin`` settings changed by the given ``TwinParams`` fields ("" for none:
the control) is trained from scratch on the first 80 % of the run's checkpointed replay
(``probe_twin.train_twin``: the learner's ELBO, batch and optimiser, ``--twin-updates``
updates) and replaces the run's twin for the belief rows; the ``actor`` row stays the run's.

Evaluation flies the fitted controller alone on the run's evaluation episodes (``eval.seed_base``
onward), next to the run's own actor, ``goal_seeker`` (floor) and the oracle (ceiling) on the
same episodes and channel. Reading it against the DAgger view of the same budget:
- belief DAgger ≈ token DAgger > actor: the belief carries what the tokens do, and the actor's
  learning (rung 3) is what falls short;
- belief DAgger ≈ actor < token DAgger: the filtered belief loses it (rung 2).
"""

from __future__ import annotations

import argparse
import json
import shlex
import time
from pathlib import Path

import numpy as np
import torch
import yaml
from dagger_ceiling import TRAIN_SEED_BASE, fit, summarise
from probe_twin import load, train_twin
from torch import nn
from vision_ladder import fly, play, variant

from wmcdt_cli.evaluate import build_components
from wmcdt_cli.methods.oracle import ReplanningOracle
from wmcdt_cli.twin import twin_params_from_dict
from wmcdt_cli.world import UAVWorldEnv


class BeliefPolicy(nn.Module):
    """b_t's features → action in [-1, 1]^3, the width of ``dagger_ceiling.Policy``'s head."""

    def __init__(self, feature_dim: int):
        super().__init__()
        self.head = nn.Sequential(nn.Linear(feature_dim, 256), nn.ReLU(), nn.Linear(256, 256),
                                  nn.ReLU(), nn.Linear(256, 3), nn.Tanh())

    def forward(self, seen, side: torch.Tensor) -> torch.Tensor:  # ``fit``'s calling convention
        return self.head(side)


class BeliefDaggerAgent:
    """The run's WM-CDT agent with its actor replaced: each slot the twin filters b_t as at
    evaluation, then the action is the oracle's label (probability ``beta``, plus ``noise``) or
    the fitted policy's; the belief's next step reads the action actually flown. With a
    labeller every visited slot's (features, label) is kept in ``rows``."""

    def __init__(self, base, policy: BeliefPolicy | None, labeller: ReplanningOracle | None,
                 beta: float, noise: float, rng: np.random.Generator):
        self.base, self.policy, self.labeller = base, policy, labeller
        self.beta, self.noise, self.rng, self.rows = beta, noise, rng, []

    def __getattr__(self, name):  # name, selector, packet, ...: the run's agent
        return getattr(self.base, name)

    def reset(self, info: dict, seed: int) -> dict:
        if self.labeller is not None:
            self.labeller.reset(info)
        return self.base.reset(info, seed)

    def act(self, state: dict, obs: dict, info: dict, reception=None):
        state, _, extra = self.base.act(state, obs, info, reception)
        feat = state["twin"].features().float()
        label = self.labeller.label(info) if self.labeller is not None else None
        if self.policy is None or (label is not None and self.rng.random() < self.beta):
            action = np.clip(label + self.noise * self.rng.standard_normal(3), -1, 1)
        else:
            with torch.no_grad():
                action = self.policy(None, feat)[0].numpy()
        if label is not None:
            self.rows.append((feat[0].numpy().copy(), np.asarray(label, np.float32)))
        action = action.astype(np.float32)
        return {**state, "action": torch.from_numpy(action)[None]}, action, extra


def fresh_twin(run_dir: Path, cfg, overrides: str, updates: int, seed: int):
    """A twin of the run's settings with ``overrides`` (k=v,...), trained on the first 80 % of
    the run's replay as encoded by the run's frozen encoder (``--fresh-twin``)."""
    fields = dict(item.split("=", 1) for item in overrides.split(",") if item)
    settings = {**dict(cfg.twin), **{k: yaml.safe_load(v) for k, v in fields.items()}}
    data, tokens, positions = load(run_dir)
    split = int(len(data["reward_in"]) * 0.8)
    start = time.perf_counter()
    twin = train_twin(twin_params_from_dict(settings), data, tokens, positions, split, updates,
                      seed)
    print(f"fresh twin ({overrides or 'the run settings'}): {updates} updates on {split} slots "
          f"in {time.perf_counter() - start:.0f} s", flush=True)
    return twin


def dagger(cfg, run_dir: Path, args, eval_seeds: list[int]) -> dict:
    torch.manual_seed(args.seed)
    world, base, channel = build_components(cfg, run_dir)
    base.prepare(log=lambda _: None)
    if args.fresh_twin is not None:
        base.model.twin = fresh_twin(run_dir, cfg, args.fresh_twin, args.twin_updates, args.seed)
    env, rng = UAVWorldEnv(world, channel=channel), np.random.default_rng([args.seed, 0xBD])
    policy = BeliefPolicy(base.model.twin.initial(1).features().shape[-1])
    labeller, data, curve = ReplanningOracle(world), {}, []
    episode = TRAIN_SEED_BASE + 100_000 * args.seed
    for it in range(args.iterations + 1):
        start = time.perf_counter()
        agent = BeliefDaggerAgent(base, policy if it else None, labeller, 0.5**it,
                                  0.3 if it == 0 else 0.0, rng)
        flown = fly(cfg, env, agent, list(range(episode, episode + args.episodes)), episode)
        episode += args.episodes
        feats, labels = (np.stack(c) for c in zip(*agent.rows, strict=True))
        data = {"seen": None,
                "side": feats if not data else np.concatenate([data["side"], feats]),
                "label": labels if not data else np.concatenate([data["label"], labels])}
        loss = fit(policy.train(), data, args.fit_steps, args.seed + it)
        policy.eval()
        curve.append({"iteration": it, "labels": int(len(data["label"])), "fit_mse": loss,
                      "rollout_success": summarise(flown)["success"],
                      "seconds": round(time.perf_counter() - start, 1)})
        print("belief", curve[-1], flush=True)
    agent = BeliefDaggerAgent(base, policy, None, 0.0, 0.0, rng)
    return {"eval": summarise(fly(cfg, env, agent, eval_seeds, 0)), "curve": curve}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, type=Path)
    parser.add_argument("--iterations", type=int, default=18)
    parser.add_argument("--episodes", type=int, default=60, help="training episodes per iteration")
    parser.add_argument("--fit-steps", type=int, default=1500)
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--channel", default="ideal")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a change to the run's stored config, e.g. eval.selector=all")
    parser.add_argument("--fresh-twin", default=None, metavar="k=v,...",
                        help="a freshly trained twin with these TwinParams changes ('' none)")
    parser.add_argument("--twin-updates", type=int, default=3000)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    base = yaml.safe_load((args.run / "config.yaml").read_text())
    changes = dict(pair.split("=", 1) for pair in args.set)
    changes = {k: yaml.safe_load(v) for k, v in changes.items()}
    cfg = variant(base, channel={"name": args.channel}, **{"eval.episodes": args.eval_episodes},
                  **changes)
    eval_seeds = [int(cfg.eval.seed_base) + i for i in range(args.eval_episodes)]
    flags = {k: v for k, v in vars(args).items() if v is not None and k != "set"}
    out = {"command": "python benchmarks/belief_dagger.py " + " ".join(
        f"--{k.replace('_', '-')} {shlex.quote(str(v))}" for k, v in flags.items())
        + "".join(f" --set {pair}" for pair in args.set)}
    out["actor"] = play(cfg, args.run, args.eval_episodes)
    print("actor", out["actor"], flush=True)
    for method, key in (("goal_seeker", "floor"), ("oracle", "ceiling")):
        out[key] = play(variant(base, channel={"name": args.channel},
                                method={"name": method, "label": method}), args.run,
                        args.eval_episodes)
        print(key, out[key], flush=True)
    out["belief"] = dagger(cfg, args.run, args, eval_seeds)
    print("belief", out["belief"]["eval"], flush=True)
    if args.out:
        args.out.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
