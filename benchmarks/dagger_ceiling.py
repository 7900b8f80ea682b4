"""The supervised ceiling of each view: DAgger of the oracle, evaluated on the default episodes.

    python benchmarks/dagger_ceiling.py [--views header,raw,codes] [--iterations 6]
        [--episodes 60] [--eval-episodes 100] [--seed 0] [--out docs/dagger/seed0.json]
    python benchmarks/dagger_ceiling.py --table docs/dagger/*.json   # the seeds' table

Rung 3 of the vision ladder asks how well a controller can fly from what reaches the server.
Reinforcement learning answers that only together with its own difficulties (credit
assignment, exploration, a twin). This benchmark removes them: the oracle planner, replanning
from wherever the learner flew, labels every visited state with its action, and a reactive
controller is fitted to those labels by regression (DAgger, Ross et al. 2011). Each view is
what the server could see of one slot, plus the command it sent the slot before (the server
knows it; the header carries no speed):

- ``header``: the 16-bit packet header only (goal distance and bearing, altitude);
- ``raw``: the 32 x 64 frame itself through a small CNN, plus the header: the camera's ceiling;
- ``codes``: all 32 image-only codes of the stage-1 artifact (``encoder.proprio_film=false``,
  or ``--encoder`` overrides) as the server's token vectors, plus the header: the tokeniser's
  ceiling; ``codesK``: K random tokens of the 32 per slot (``selector=random``), the rest zero;
  ``codesK@SELECTOR``: the K that a non-learned selector picks (``saliency_topk``, ...); a
  ``#set`` suffix reads the codes with a permutation-invariant set network (per-token MLP,
  masked mean and max pooling, as ``method=bc`` and the RL learners' set encoders do) instead
  of the flattened, position-ordered MLP; a ``+mem`` suffix (codes views) also gives the
  controller the previous slot's view of the same kind (zeros at the first slot): one slot of
  memory, which a reactive controller lacks and the RL learners' recurrent state has.

Iteration 0 flies the oracle with action noise (as ``method=bc`` does); iteration i ≥ 1 flies
the learner, handing each slot to the oracle with probability 0.5^i. After each iteration the
controller is refitted on all labels so far. Evaluation flies the learner alone on the
default evaluation episodes (env seeds ``eval.seed_base`` onward), with ``goal_seeker`` and
the oracle on the same episodes as floor and ceiling. A gap between ``raw`` and ``header``
says how much the camera can be worth; a gap between ``raw`` and ``codes``, what the tokeniser
loses.

``--seed`` seeds DAgger (its flights, the fits, the random selections); the code views read
the stage-1 encoder of the composed config, seed 0's unless ``--encoder`` says otherwise. To
compare with a training run of seed S, read the encoder that run trained on:
``--encoder encoder.proprio_film=false,seed=S`` (the stage-1 seed moves these ceilings by up
to 16 points: docs/results.md, "The twin's belief as a view").
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
from probe_tokens import compose_cfg, selector_masks
from torch import nn

from wmcdt_cli.methods.goal_seeker import GoalSeekerAgent
from wmcdt_cli.methods.oracle import OracleAgent, ReplanningOracle
from wmcdt_cli.pretrain import pretrained_encoder
from wmcdt_cli.semantics import header_features, header_params, nearest_codes
from wmcdt_cli.world import UAVWorldEnv, world_params_from_dict

DEFAULT_ENCODER = "encoder.proprio_film=false"
TRAIN_SEED_BASE = 7_000_000  # disjoint from stage 1's and the evaluation's env seeds


class Policy(nn.Module):
    """One slot's view (+ header + previous command) → action in [-1, 1]^3."""

    def __init__(self, view: str, token_dim: int):
        super().__init__()
        self.view = view
        if view == "raw":
            self.body = nn.Sequential(
                nn.Conv2d(3, 32, 4, 2, 1), nn.ReLU(), nn.Conv2d(32, 64, 4, 2, 1), nn.ReLU(),
                nn.Conv2d(64, 64, 3, 2, 1), nn.ReLU(), nn.Flatten(), nn.Linear(64 * 4 * 8, 256),
                nn.ReLU())
        elif view.endswith("#set"):  # per-token MLP, masked mean and max pooling, as BcNet
            self.body = nn.Sequential(nn.Linear(token_dim + 1, 128), nn.ReLU(),
                                      nn.Linear(128, 128), nn.ReLU())
        elif view.startswith("codes"):  # the token vectors, unsent ones zero, and the mask
            slots = 2 if view.endswith("+mem") else 1
            self.body = nn.Sequential(nn.Flatten(), nn.Linear(slots * 32 * (token_dim + 1), 256),
                                      nn.ReLU())
        width = 256 if view != "header" else 0
        self.head = nn.Sequential(nn.Linear(width + 7, 256), nn.ReLU(), nn.Linear(256, 256),
                                  nn.ReLU(), nn.Linear(256, 3), nn.Tanh())

    def forward(self, seen: torch.Tensor | None, side: torch.Tensor) -> torch.Tensor:
        if self.view == "header":
            return self.head(side)
        if self.view == "raw":
            seen = seen.permute(0, 3, 1, 2).float() / 255.0
        if self.view.endswith("#set"):
            return self.head(torch.cat([self._pool(seen), side], dim=1))
        return self.head(torch.cat([self.body(seen), side], dim=1))

    def _pool(self, seen: torch.Tensor) -> torch.Tensor:
        sent = seen[..., -1:]
        h = self.body(seen) * sent
        mean = h.sum(1) / sent.sum(1).clamp(min=1.0)
        return torch.cat([mean, torch.where(sent > 0, h, torch.full_like(h, -1e4)).amax(1)], 1)


class View:
    """What the server sees of a frame, for one view: (seen, side) arrays."""

    def __init__(self, name: str, encoder, header, seed: int):
        self.memory = name.endswith("+mem")
        if self.memory and (not name.startswith("codes") or "#set" in name):
            raise ValueError(f"view {name}: +mem applies to the flattened codes views")
        name = name.removesuffix("+mem")
        self.name, self.encoder, self.header = name, encoder, header
        count, _, self.selector = name.removeprefix("codes").removesuffix("#set").partition("@")
        self.sent = int(count or 32) if name.startswith("codes") else 0
        self.rng = np.random.default_rng([seed, 0x5E1])

    def __call__(self, images: np.ndarray, proprio: np.ndarray, previous: np.ndarray,
                 before: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None):
        """``before``: the previous slot's (images, proprio, present 0/1) for a ``+mem`` view."""
        side = np.concatenate([header_features(proprio, self.header), previous], -1)
        if self.name == "header":
            return None, side.astype(np.float32)
        if self.name == "raw":
            return images, side.astype(np.float32)
        seen = self._codes(images, proprio)
        if self.memory:
            past = self._codes(before[0], before[1]) * before[2][:, None, None]
            seen = np.concatenate([seen, past.astype(np.float32)], 1)
        return seen, side.astype(np.float32)

    def _codes(self, images: np.ndarray, proprio: np.ndarray) -> np.ndarray:
        """(F, N, D + 1): the sent tokens' vectors (unsent ones zero) and the 0/1 mask."""
        with torch.no_grad():
            image = torch.from_numpy(np.ascontiguousarray(images))
            codes = nearest_codes(self.encoder.encode(image, torch.from_numpy(proprio)),
                                  self.encoder.codebook)
            vectors = self.encoder.tokens(self.encoder.codebook[codes]).numpy()
        n = vectors.shape[1]
        mask = np.zeros((len(vectors), n, 1), np.float32)
        if self.selector:
            frames = {"image": images, "proprio": proprio}
            mask[..., 0] = selector_masks(self.encoder, frames, codes, self.selector, self.sent,
                                          int(self.rng.integers(1 << 30)))
        else:  # a random ``sent`` of the N tokens, as selector=random sends them
            for row in mask:
                row[self.rng.choice(n, self.sent, replace=False)] = 1.0
        return np.concatenate([vectors * mask, mask], -1)


def act(policy: Policy, view: View, obs: dict, previous: np.ndarray, before: dict) -> np.ndarray:
    past = (before["image"][None], before["proprio"][None].astype(np.float32),
            np.array([before["present"]], np.float32))
    seen, side = view(obs["image"][None], obs["proprio"][None].astype(np.float32),
                      previous[None], past)
    with torch.no_grad():
        seen = None if seen is None else torch.from_numpy(np.ascontiguousarray(seen))
        return policy(seen, torch.from_numpy(side))[0].numpy()


def fly(env, seed: int, view: View, policy: Policy | None, labeller: ReplanningOracle | None,
        beta: float, noise: float, rng: np.random.Generator) -> tuple[dict, dict]:
    """One episode; with a labeller, the oracle's label of every visited slot."""
    obs, info = env.reset(seed=seed)
    if labeller is not None:
        labeller.reset(info)
    previous, rows, done, ret, t = np.zeros(3, np.float32), [], False, 0.0, 0
    before = {**obs, "present": 0.0}  # the slot before the first: nothing (its view is zeroed)
    while not done:
        label = labeller.label(info) if labeller is not None else None
        if policy is None or (label is not None and rng.random() < beta):
            action = np.clip(label + noise * rng.standard_normal(3), -1, 1)
        else:
            action = act(policy, view, obs, previous, before)
        if label is not None:
            rows.append((obs["image"], obs["proprio"], previous.copy(), label, before["image"],
                         before["proprio"], before["present"]))
        before = {**obs, "present": 1.0}
        obs, reward, terminated, truncated, info = env.step(action.astype(np.float32))
        ret, t = ret + 0.99**t * reward, t + 1
        previous, done = action.astype(np.float32), terminated or truncated
    return ({"success": bool(info.get("success")), "collision": bool(info.get("collision")),
             "discounted_return": ret, "length": t}, rows)


def fit(policy: Policy, data: dict, steps: int, seed: int) -> float:
    """Adam on the squared error to the oracle's labels; returns the last 100 steps' loss."""
    rng = np.random.default_rng(seed)
    optimizer = torch.optim.Adam(policy.parameters(), lr=3e-4)
    losses = []
    for _ in range(steps):
        rows = rng.integers(0, len(data["label"]), 128)
        seen = None if data["seen"] is None else torch.from_numpy(data["seen"][rows])
        loss = torch.mean((policy(seen, torch.from_numpy(data["side"][rows]))
                           - torch.from_numpy(data["label"][rows])) ** 2)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        losses.append(float(loss.detach()))
    return float(np.mean(losses[-100:]))


def extend(data: dict, view: View, rows: list) -> dict:
    images, proprio, previous, labels, past_images, past_proprio, present = (
        np.stack(c) for c in zip(*rows, strict=True))
    seen, side = view(images, proprio.astype(np.float32), previous,
                      (past_images, past_proprio.astype(np.float32), present.astype(np.float32)))

    def join(old, new):
        return new if old is None else np.concatenate([old, new])

    return {"seen": None if seen is None else join(data.get("seen"), seen),
            "side": join(data.get("side"), side),
            "label": join(data.get("label"), labels.astype(np.float32))}


def summarise(rows: list[dict]) -> dict:
    n = len(rows)
    success = sum(r["success"] for r in rows) / n
    return {"success": success, "success_ci95": 1.96 * math.sqrt(success * (1 - success) / n),
            "collision": sum(r["collision"] for r in rows) / n,
            "discounted_return": float(np.mean([r["discounted_return"] for r in rows])),
            "episodes": n}


def fly_agent(env, seed: int, agent) -> dict:
    """One episode of a non-transmitting agent (the floor and ceiling rows)."""
    obs, info = env.reset(seed=seed)
    state, done, ret, t = agent.reset(info, 0), False, 0.0, 0
    while not done:
        state, action, _ = agent.act(state, obs, info)
        obs, reward, terminated, truncated, info = env.step(action)
        ret, t, done = ret + 0.99**t * reward, t + 1, terminated or truncated
    return {"success": bool(info.get("success")), "collision": bool(info.get("collision")),
            "discounted_return": ret, "length": t}


def dagger(name: str, world, encoder, header, args, eval_seeds: list[int]) -> dict:
    torch.manual_seed(args.seed)
    env, rng = UAVWorldEnv(world), np.random.default_rng([args.seed, 0xDA])
    view, labeller = View(name, encoder, header, args.seed), ReplanningOracle(world)
    policy = Policy(name, encoder.params.token_dim)
    data, curve, episode = {}, [], TRAIN_SEED_BASE + 100_000 * args.seed
    for it in range(args.iterations + 1):
        start, flown = time.perf_counter(), []
        for _ in range(args.episodes):
            result, rows = fly(env, episode, view, policy if it else None,
                               labeller, 0.5**it, 0.3 if it == 0 else 0.0, rng)
            data, episode = extend(data, view, rows), episode + 1
            flown.append(result)
        loss = fit(policy.train(), data, args.fit_steps, args.seed + it)
        policy.eval()
        curve.append({"iteration": it, "labels": int(len(data["label"])), "fit_mse": loss,
                      "rollout_success": summarise(flown)["success"],
                      "seconds": round(time.perf_counter() - start, 1)})
        print(name, curve[-1], flush=True)
    rows = [fly(env, s, view, policy, None, 0.0, 0.0, rng)[0] for s in eval_seeds]
    return {"eval": summarise(rows), "curve": curve}


def table(paths: list[Path]) -> str:
    """Markdown: success per view and seed, the seed mean with its 95 % t-interval, and the
    floor and ceiling rows (the same in every file: the same evaluation episodes)."""
    runs = [json.loads(p.read_text()) for p in paths]
    per_view: dict[str, dict[int, float]] = {}
    for run in runs:
        words = run["command"].split()  # files written before --encoder had the default
        encoder = words[words.index("--encoder") + 1] if "--encoder" in words else DEFAULT_ENCODER
        extra = encoder.removeprefix(DEFAULT_ENCODER + ",")
        tag = "" if encoder == DEFAULT_ENCODER else f" [{extra}]"
        seed = int(words[words.index("--seed") + 1])
        for name, view in run["views"].items():
            per_view.setdefault(name + tag, {})[seed] = view["eval"]["success"]
    seeds = sorted({s for v in per_view.values() for s in v})
    lines = ["| view | " + " | ".join(f"seed {s}" for s in seeds) + " | mean ± 95 % CI |",
             "|---|" + "---:|" * (len(seeds) + 1)]
    t95 = {2: 12.71, 3: 4.30, 4: 3.18, 5: 2.78}
    for name, by_seed in per_view.items():
        values = np.array(list(by_seed.values()))
        half = t95.get(len(values), 2.0) * values.std(ddof=1) / math.sqrt(len(values)) \
            if len(values) > 1 else 0.0
        cells = [f"{100 * by_seed[s]:.0f} %" if s in by_seed else "–" for s in seeds]
        spread = f" ± {100 * half:.1f} %" if len(values) > 1 else " % (one seed)"
        lines.append(f"| {name} | " + " | ".join(cells)
                     + f" | {100 * values.mean():.1f}{spread} |")
    for row in ("floor", "ceiling"):
        lines.append(f"| {row} | {100 * runs[0][row]['success']:.0f} % (every seed) |"
                     + " |" * len(seeds))
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", default="header,raw,codes")
    parser.add_argument("--iterations", type=int, default=6)
    parser.add_argument("--episodes", type=int, default=60, help="training episodes per iteration")
    parser.add_argument("--fit-steps", type=int, default=1500)
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--encoder", default=DEFAULT_ENCODER,
                        help="comma-separated overrides of the stage-1 encoder of the code views")
    parser.add_argument("--runs-root", type=Path, default=Path("runs"))
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--table", type=Path, nargs="+", default=None,
                        help="print the markdown table of these output files and exit")
    args = parser.parse_args()
    if args.table:
        print(table(args.table))
        return
    torch.set_num_threads(1)
    cfg = compose_cfg([*args.encoder.split(","), "tokens.header=gps"])
    world = world_params_from_dict(cfg["world"])
    encoder = pretrained_encoder(cfg["world"], cfg["encoder"], cfg["pretrain"], cfg["seed"],
                                 cfg["gamma"], args.runs_root, print).model.eval()
    header = header_params(cfg["tokens"]["header"])
    eval_seeds = [int(cfg["eval"]["seed_base"]) + i for i in range(args.eval_episodes)]
    measure({"command": "python benchmarks/dagger_ceiling.py " + " ".join(
        f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if v is not None)},
        world, encoder, header, args, eval_seeds)


def measure(out: dict, world, encoder, header, args, eval_seeds: list[int]) -> dict:
    """``out`` with the floor, the ceiling and DAgger of every ``args.views`` on ``encoder``,
    written to ``args.out`` (if given) after each view."""
    env = UAVWorldEnv(world)
    out["floor"] = summarise([fly_agent(env, s, GoalSeekerAgent()) for s in eval_seeds])
    out["ceiling"] = summarise([fly_agent(env, s, OracleAgent(world)) for s in eval_seeds])
    out["views"] = {}
    print("floor", out["floor"], "ceiling", out["ceiling"], flush=True)
    for name in args.views.split(","):
        out["views"][name] = dagger(name, world, encoder, header, args, eval_seeds)
        print(name, out["views"][name]["eval"], flush=True)
        if args.out:
            args.out.write_text(json.dumps(out, indent=1, default=float))
    return out


if __name__ == "__main__":
    main()
