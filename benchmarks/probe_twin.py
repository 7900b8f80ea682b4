"""Rung 2 without the policy in the loop: train fresh twins on one run's replay, score them on
held-out episodes of it.

    python benchmarks/probe_twin.py --run runs/EXP/wmcdt-civ/budget=96/seed=0 [--updates 1500]
        [--twin mse=] [--twin twohot=reward_head=twohot] [--twin code=decoder=code]
        [--seed 0] [--received logged|all] [--out FILE.json]

A twin's diagnostics during training (``twin/collision_auc_k`` and the rest) are measured on
the replay of its own agent, so two runs whose agents fly differently cannot be compared by
them: an agent that hovers fills its replay with few, easy crashes. Here every twin variant
(``--twin NAME=key=value,...``, ``TwinParams`` fields) trains from scratch on the same frames
of the run's checkpointed replay, encoded once by the run's final encoder (frozen), with the
learner's ELBO, batch shape (16 × 32) and optimiser, and is scored on windows of held-out
episodes (the replay's last fifth, in arrival order):

- ``reward at collision`` / ``reward at success``: the mean r̂ of the posterior at the event
  slots (the true means are printed beside them), and the event and plain-slot squared errors;
- ``collision AUC k=0`` and ``k=4``: rank AUC of −r̂ for "this slot is a collision" against
  every other held-out slot, from the twin's filtered state at the slot (k = 0) and from 4
  prior steps after the state filtered 4 slots earlier (k = 4);
- ``event head AUC k=0`` and ``k=4``: the same ranking by the event head's calibrated
  P(collision | s) (``event_head=true`` only). The reward head's r̂ mixes the progress reward
  with the crash risk, so a twin that knows the risk can still rank crashes below chance by r̂;
- ``code accuracy k=1`` and ``k=4``: the fraction of a slot's image codes that the decoder
  gets right from k prior steps after the state filtered k slots earlier
  (``TwinParams.decoder``: the most probable code, or the entry nearest the regressed vector).

- ``state probe AUC filtered_4`` / ``imagined_4``: a class-balanced MLP probe of "slot t is a
  collision" from the twin's features filtered at t − 4, and imagined from there to t, trained
  on the twin's training slots and scored on the held-out ones: what the twin's state carries,
  whatever its reward head makes of it. The same probe from ``blind_4`` (the proprio vector at
  t − 4 and the actions t − 4 … t − 1) and ``tokens_4`` (that and the tokens received at
  t − 4) is the floor and the ceiling of that figure on the same slots.

``--received all`` trains and scores every twin with all N tokens received (rung 2's ceiling:
the twin given everything), instead of the run's logged masks.

An event is the ``reward_in`` of an episode's final replay entry, whose observation is never
sent (the episode has ended), so its received mask is empty: k = 0 is already foresight, one
slot ahead of the last tokens received.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
import yaml
from omegaconf import OmegaConf
from probe_tokens import probe_auc

from wmcdt_cli.evaluate import build_components
from wmcdt_cli.semantics import header_rows, nearest_codes
from wmcdt_cli.twin import (
    RSSM,
    TwinParams,
    TwinState,
    observe,
    rank_auc,
    training_masks,
    twin_loss,
)
from wmcdt_cli.twin.events import event_classes

LENGTH, BATCH = 32, 16


def load(run: Path) -> tuple[dict, torch.Tensor, int]:
    """The replay's arrays (with ``codes``, every row's N image codes), all N (+ header)
    server tokens of every row, and the twin's number of positions."""
    cfg = OmegaConf.create(yaml.safe_load((run / "config.yaml").read_text()))
    _, agent, _ = build_components(cfg, run)
    agent.prepare(log=lambda _: None)
    checkpoint = torch.load(run / "checkpoint.pt", map_location="cpu", weights_only=False)
    data = checkpoint["learner"]["replay"]["data"]
    encoder = agent.model.encoder.eval()
    with torch.no_grad():
        chunks = [slice(i, i + 2048) for i in range(0, len(data["image"]), 2048)]
        codes = torch.cat([nearest_codes(encoder.encode(torch.as_tensor(data["image"][c]),
                                                        torch.as_tensor(data["proprio"][c])),
                                         encoder.codebook) for c in chunks])
        tokens = encoder.tokens(encoder.codebook[codes])
    data = {**data, "codes": codes, "codebook_size": encoder.params.codebook_size,
            "dictionary": (encoder.codebook.clone(), encoder.position_embedding.detach().clone())}
    if agent.model.twin.num_tokens > encoder.params.num_tokens:
        header = header_rows(data["proprio"], agent.header, tokens.shape[-1])
        tokens = torch.cat([tokens, header.unsqueeze(1).to(tokens.dtype)], dim=1)
    return data, tokens, agent.model.twin.num_tokens


def window(data: dict, tokens: torch.Tensor, rows: np.ndarray, masks: np.ndarray) -> dict:
    first = data["first"][rows].copy()
    first[:, 0] = True
    action = torch.as_tensor(data["action"][rows])
    received = torch.as_tensor(masks.astype(np.float32))
    full = tokens[torch.as_tensor(rows)]
    return {"tokens": full * received.unsqueeze(-1), "received": received, "full": full,
            "codes": data["codes"][torch.as_tensor(rows)],
            "prev_action": torch.cat([torch.zeros_like(action[:, :1]), action[:, :-1]], 1),
            "reward_in": torch.as_tensor(data["reward_in"][rows]),
            "cont": torch.as_tensor(data["cont"][rows]), "first": torch.as_tensor(first)}


def train_twin(params: TwinParams, data, tokens, positions: int, end: int, updates: int,
               seed: int, received: str = "logged") -> RSSM:
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    twin = RSSM(params, positions, tokens.shape[-1], data["action"].shape[1],
                codebook_size=data["codebook_size"], image_tokens=data["codes"].shape[-1])
    optimizer = torch.optim.Adam(twin.parameters(), lr=3e-4)
    for _ in range(updates):
        rows = rng.integers(0, end - LENGTH, BATCH)[:, None] + np.arange(LENGTH)
        logged = data["received"][rows]
        masks = training_masks(logged if received == "logged" else np.ones_like(logged), rng,
                               params.submask_fraction)
        loss, _, _ = twin_loss(twin, window(data, tokens, rows, masks))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(twin.parameters(), 100.0)
        optimizer.step()
    return twin.eval()


@torch.no_grad()
def collect(twin: RSSM, data, tokens, start: int, end: int, masks=None) -> dict:
    """Every slot t ≥ start + L − 1 of [start, end) as the last slot of its own window of L:
    r̂ filtered (k = 0) and 4 prior steps ahead, the code hits k = 1 and 4 slots ahead, and the
    twin's features filtered at t − 4 and imagined from there to t (for the state probes)."""
    masks = data["received"] if masks is None else masks
    last = np.arange(start + LENGTH - 1, end)
    last = last[~data["first"][last]]
    out = {key: [] for key in ("r_hat", "ahead", "hits_1", "hits_4", "filtered_4", "imagined_4",
                               "p_crash", "p_crash_ahead")}
    for chunk in np.array_split(last, max(1, len(last) // 256)):
        rows = chunk[:, None] + np.arange(-LENGTH + 1, 1)
        batch = window(data, tokens, rows, masks[rows])
        states, *_ = observe(twin, batch["tokens"], batch["received"], batch["prev_action"],
                             batch["first"], with_prior=False)
        out["r_hat"].append(twin.reward(states[-1].features()))
        out["p_crash"].append(crash_probability(twin, states[-1].features()))
        for k in (1, 4):  # filtered to t − k, k prior steps on: slot t
            state = TwinState(states[-1 - k].h, states[-1 - k].u)
            for j in range(k, 0, -1):
                state = twin.imagine_step(state, batch["prev_action"][:, -j])
            predicted = twin.predicted_codes(state.features(), *data["dictionary"])
            out[f"hits_{k}"].append((predicted == batch["codes"][:, -1]).float().mean(-1))
        out["ahead"].append(twin.reward(state.features()))
        out["p_crash_ahead"].append(crash_probability(twin, state.features()))
        out["filtered_4"].append(states[-5].features())
        out["imagined_4"].append(state.features())
    arrays = {key: torch.cat(v).numpy() for key, v in out.items()}
    r = data["reward_in"][last]
    arrays["classes"] = event_classes(torch.as_tensor(r)).numpy()
    arrays["reward"] = r
    arrays["inside"] = np.array([not data["first"][t - 3:t + 1].any() for t in last])
    # the same question without the twin: what a blind predictor knows at t − 4 (proprio and
    # the next 4 actions), and that plus the tokens received at t − 4 (rung 1 on these slots)
    steps = last[:, None] + np.arange(-4, 0)
    arrays["blind_4"] = np.concatenate([data["proprio"][last - 4],
                                        data["action"][steps].reshape(len(last), -1)], 1)
    sent = tokens[torch.as_tensor(last - 4)] * torch.as_tensor(masks[last - 4],
                                                               dtype=tokens.dtype)[..., None]
    arrays["tokens_4"] = np.concatenate([arrays["blind_4"], sent.flatten(1).numpy()], 1)
    return arrays


def crash_probability(twin: RSSM, features: torch.Tensor) -> torch.Tensor:
    """The event head's calibrated P(collision | s), or NaN for a twin without one."""
    if twin.event_head is None:
        return torch.full(features.shape[:-1], float("nan"))
    return twin.event_head.probabilities(features)[..., 1]


def state_probe(train: dict, test: dict, key: str, seed: int) -> float:
    """Held-out AUC of a class-balanced MLP probe of "slot t is a collision" from the twin's
    features ``key`` (trained on the twin's own training slots): what its state carries,
    whatever its reward head makes of it."""
    keep_train, keep_test = train["inside"], test["inside"]
    return probe_auc("mlp", train[key][keep_train], test[key][keep_test],
                     train["classes"][keep_train] == 1, test["classes"][keep_test] == 1, seed)


def score(test: dict, train: dict | None = None, seed: int = 0) -> dict:
    r, r_hat, classes, inside = test["reward"], test["r_hat"], test["classes"], test["inside"]
    crash, success = classes == 1, classes == 2
    event = crash | success
    out = {"slots": int(len(r)), "collisions": int(crash.sum()),
           "successes": int(success.sum()),
           "true reward at collision": float(r[crash].mean()) if crash.any() else None,
           "reward at collision": float(r_hat[crash].mean()) if crash.any() else None,
           "true reward at success": float(r[success].mean()) if success.any() else None,
           "reward at success": float(r_hat[success].mean()) if success.any() else None,
           "event MSE": float(((r_hat - r) ** 2)[event].mean()),
           "plain MSE": float(((r_hat - r) ** 2)[~event].mean()),
           "collision AUC k=0": rank_auc(-r_hat, crash),
           "collision AUC k=4": rank_auc(-test["ahead"][inside], crash[inside]),
           "code accuracy k=1": float(test["hits_1"].mean()),
           "event head AUC k=0": rank_auc(test["p_crash"], crash)
           if np.isfinite(test["p_crash"]).all() else None,
           "event head AUC k=4": rank_auc(test["p_crash_ahead"][inside], crash[inside])
           if np.isfinite(test["p_crash_ahead"]).all() else None,
           "code accuracy k=4": float(test["hits_4"][inside].mean())}
    if train is not None:
        for key in ("blind_4", "tokens_4", "filtered_4", "imagined_4"):
            out[f"state probe AUC {key}"] = state_probe(train, test, key, seed)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, type=Path)
    parser.add_argument("--twin", action="append", default=None, metavar="NAME=k=v,...")
    parser.add_argument("--updates", type=int, default=1500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--received", choices=("logged", "all"), default="logged",
                        help="the masks the twin trains and is scored on: the run's received "
                             "tokens, or all N (the twin given every token: rung 2's ceiling)")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    data, tokens, positions = load(args.run)
    size = len(data["reward_in"])
    split = int(size * 0.8)
    results = {"run": str(args.run), "updates": args.updates, "train slots": split,
               "held-out slots": size - split}
    for spec in args.twin or ["mse=", "twohot=reward_head=twohot"]:
        name, _, overrides = spec.partition("=")
        fields = dict(item.split("=", 1) for item in overrides.split(",") if item)
        params = TwinParams(**{k: yaml.safe_load(v) for k, v in fields.items()})
        twin = train_twin(params, data, tokens, positions, split, args.updates, args.seed,
                          args.received)
        masks = None if args.received == "logged" else np.ones_like(data["received"])
        results[name] = score(collect(twin, data, tokens, split, size, masks),
                              collect(twin, data, tokens, 0, split, masks), args.seed)
        print(name, json.dumps(results[name]), flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
