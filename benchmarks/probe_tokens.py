"""What the tokens carry: held-out AUC of "collision within 4 slots" from each view of a frame.

    python benchmarks/probe_tokens.py [--episodes-train 600] [--episodes-test 200] [--seed 0]
        [--encoder film=encoder.proprio_film=true] [--encoder image=encoder.proprio_film=false]
        [--run wmcdt=runs/EXP/wmcdt-civ/budget=96/seed=0] [--out docs/img/probe_tokens.json]

Frames come from the fixed exploration policy of stage 1 (AR(1)-smoothed random actions) on the
default world; train and test frames come from disjoint episodes. A frame is positive when the
episode ends in a collision within its next 4 slots. Each view gets the same probe (a two-layer
MLP, or a small CNN for the raw image, trained with class-balanced BCE) and is scored by the
rank AUC on the test episodes:

- (a) ``proprio``: the GPS/IMU vector alone;
- (b) ``raw image + proprio``: the 32 × 64 frame through a small CNN;
- (c) ``32 codes + header``: every codebook vector with its position embedding, as the server
  would receive them, plus the quantised packet header (``semantics.header``);
- (d) ``12 codes + header``: the same with only the 12 tokens that a non-learned selector sends.

Token statistics on the test frames: distinct codes per frame, codebook perplexity, and the
fraction of codes that change when only the goal bearing in the proprio vector is changed
(same image, same pose). Each ``--encoder NAME=OVERRIDES`` (comma-separated Hydra overrides)
builds or reuses the stage-1 artifact of that configuration under ``runs_root`` (default runs/).
Each ``--run NAME=RUN_DIR`` probes the encoder a training run ended with (stage 2 fine-tunes
it): the stage-1 artifact of the run's ``config.yaml``, with the weights of its ``model.pt``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf
from torch import nn

from wmcdt_cli.pretrain import pretrained_encoder
from wmcdt_cli.selection import selector_from_dict
from wmcdt_cli.semantics import header_features, header_params, nearest_codes
from wmcdt_cli.semantics.data import SmoothRandomPolicy
from wmcdt_cli.twin import rank_auc
from wmcdt_cli.world import UAVWorldEnv, world_params_from_dict

HORIZON = 4
SELECTORS = ("random", "fixed_topk", "saliency_topk", "confidence_topk")


def collect(world_cfg: dict, episodes: int, seed: int) -> dict[str, np.ndarray]:
    """Frames of ``episodes`` exploration episodes with their "collision within 4" labels."""
    env = UAVWorldEnv(world_params_from_dict(world_cfg))
    policy, rng = SmoothRandomPolicy(), np.random.default_rng(seed)
    images, proprio, labels, episode_ids = [], [], [], []
    for episode in range(episodes):
        obs, info = env.reset(seed=int(seed * 100_000 + episode))
        policy.reset(info, rng)
        frames, done = [], False
        while not done:
            frames.append(obs)
            obs, _, terminated, truncated, info = env.step(policy(obs, info, rng))
            done = terminated or truncated
        crashed = bool(info["collision"])
        for t, frame in enumerate(frames):
            images.append(frame["image"])
            proprio.append(frame["proprio"])
            labels.append(crashed and len(frames) - t <= HORIZON)
            episode_ids.append(episode)
    return {"image": np.stack(images), "proprio": np.stack(proprio).astype(np.float32),
            "label": np.array(labels), "episode": np.array(episode_ids)}


def mlp(n_in: int, hidden: int = 128) -> nn.Module:
    return nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                         nn.Linear(hidden, 1))


class FrameCnn(nn.Module):
    """A small CNN over the raw frame, the proprio vector joined before the head."""

    def __init__(self, proprio_dim: int):
        super().__init__()
        self.conv = nn.Sequential(nn.Conv2d(3, 16, 4, 2, 1), nn.ReLU(), nn.Conv2d(16, 32, 4, 2, 1),
                                  nn.ReLU(), nn.Conv2d(32, 32, 3, 2, 1), nn.ReLU(), nn.Flatten())
        self.head = mlp(32 * 4 * 8 + proprio_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        image, proprio = x[:, :-7], x[:, -7:]
        image = image.reshape(-1, 32, 64, 3).permute(0, 3, 1, 2)
        return self.head(torch.cat([self.conv(image), proprio], dim=1))


def fit_probe(model: nn.Module, x: np.ndarray, y: np.ndarray, seed: int, steps: int,
              batch: int) -> nn.Module:
    """Class-balanced BCE with Adam on minibatches drawn with replacement."""
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3, weight_decay=1e-5)
    pos_weight = torch.tensor((len(y) - y.sum()) / max(y.sum(), 1))
    xt, yt = torch.from_numpy(x), torch.from_numpy(y.astype(np.float32))
    for _ in range(steps):
        rows = torch.from_numpy(rng.integers(0, len(y), batch))
        loss = nn.functional.binary_cross_entropy_with_logits(
            model(xt[rows]).squeeze(-1), yt[rows], pos_weight=pos_weight)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    return model.eval()


def probe_auc(kind: str, train: np.ndarray, test: np.ndarray, y_train, y_test, seed: int) -> float:
    scale = train.std(0) + 1e-6
    mean = train.mean(0)
    # Seeded before the network is built: its initial weights must not depend on what the
    # process drew before (which encoders were built, in which order).
    torch.manual_seed(seed)
    model = FrameCnn(7) if kind == "cnn" else mlp(train.shape[1])
    if kind != "cnn":
        train, test = (train - mean) / scale, (test - mean) / scale
    steps, batch = (1000, 64) if kind == "cnn" else (1500, 128)
    model = fit_probe(model, train.astype(np.float32), y_train, seed, steps, batch)
    with torch.no_grad():
        scores = model(torch.from_numpy(test.astype(np.float32))).squeeze(-1).numpy()
    return rank_auc(scores, y_test)


@torch.no_grad()
def encode_codes(encoder, image: np.ndarray, proprio: np.ndarray, chunk: int = 2048):
    out = [nearest_codes(encoder.encode(torch.from_numpy(image[i:i + chunk]),
                                        torch.from_numpy(proprio[i:i + chunk])),
                         encoder.codebook) for i in range(0, len(image), chunk)]
    return torch.cat(out)


def selector_masks(encoder, data, codes, kind: str, tokens: int, seed: int) -> np.ndarray:
    """(F, N) 0/1 masks of the ``tokens`` tokens that selector ``kind`` sends per frame."""
    from wmcdt_cli.methods.bc import token_scores

    selector = selector_from_dict({"name": kind},
                                  (encoder.params.grid_rows, encoder.params.grid_cols))
    n, bits = codes.shape[1], encoder.params.code_bits
    lengths, rng = np.full(n, bits, np.int64), np.random.default_rng([seed, 0x5E1])
    scores = None
    if selector.needs:
        scores = np.concatenate([token_scores(encoder, torch.from_numpy(data["image"][i:i + 1024]),
                                              torch.from_numpy(data["proprio"][i:i + 1024]),
                                              selector.needs, 1.0)[1]
                                 for i in range(0, len(codes), 1024)])
    return np.stack([selector.select(lengths, tokens * bits, rng,
                                     None if scores is None else scores[f])
                     for f in range(len(codes))]).astype(np.float32)


def views(encoder, data: dict, header, tokens: int, seed: int) -> dict[str, np.ndarray]:
    codes = encode_codes(encoder, data["image"], data["proprio"])
    with torch.no_grad():
        vectors = encoder.tokens(encoder.codebook[codes]).numpy()
    hdr = header_features(data["proprio"], header)
    out = {"32 codes + header": np.concatenate([vectors.reshape(len(codes), -1), hdr], 1)}
    for kind in SELECTORS:
        mask = selector_masks(encoder, data, codes, kind, tokens, seed)
        sent = (vectors * mask[..., None]).reshape(len(codes), -1)
        out[f"{tokens} codes + header ({kind})"] = np.concatenate([sent, mask, hdr], 1)
    return out, codes.numpy()


def token_statistics(encoder, data: dict, codes: np.ndarray, frames: int = 500) -> dict:
    """Distinct codes per frame, codebook perplexity, and the bearing-only sweep."""
    distinct = np.mean([len(np.unique(row)) for row in codes])
    counts = np.bincount(codes.ravel(), minlength=encoder.params.codebook_size) / codes.size
    nz = counts[counts > 0]
    changed = []
    for angle in np.linspace(-np.pi, np.pi, 8, endpoint=False):
        proprio = data["proprio"][:frames].copy()
        proprio[:, 1], proprio[:, 2] = np.sin(angle), np.cos(angle)
        swept = encode_codes(encoder, data["image"][:frames], proprio).numpy()
        changed.append(np.mean(swept != codes[:frames]))
    return {"distinct codes per frame": float(distinct),
            "codebook perplexity": float(np.exp(-(nz * np.log(nz)).sum())),
            "codes changed by a bearing-only sweep": float(np.mean(changed))}


def compose_cfg(overrides: list[str]):
    from hydra.core.global_hydra import GlobalHydra

    from wmcdt_cli.schema import register

    register()
    GlobalHydra.instance().clear()
    with initialize_config_module("wmcdt_cli.conf", version_base="1.3"):
        cfg = compose(config_name="eval", overrides=overrides)
    return OmegaConf.to_container(cfg, resolve=True)


def run_encoder(run_dir: Path, runs_root: Path):
    """The encoder of a trained run: its stage-1 artifact with the run's final weights."""
    cfg = OmegaConf.to_container(OmegaConf.load(run_dir / "config.yaml"), resolve=True)
    encoder = pretrained_encoder(cfg["world"], cfg["encoder"], cfg["pretrain"], cfg["seed"],
                                 cfg["gamma"], runs_root, print).model
    state = torch.load(run_dir / "model.pt", map_location="cpu", weights_only=False)["model"]
    encoder.load_state_dict({k.removeprefix("encoder."): v for k, v in state.items()
                             if k.startswith("encoder.")})
    return encoder.eval()


def probe_encoder(name: str, overrides: list[str], train: dict, test: dict, args,
                  run_dir: Path | None = None) -> dict:
    start = time.perf_counter()
    if run_dir is None:
        cfg = compose_cfg(overrides)
        encoder = pretrained_encoder(cfg["world"], cfg["encoder"], cfg["pretrain"], cfg["seed"],
                                     cfg["gamma"], Path(args.runs_root), print).model.eval()
    else:
        encoder = run_encoder(run_dir, Path(args.runs_root))
    header = header_params(args.header)
    train_views, _ = views(encoder, train, header, args.tokens, args.seed)
    test_views, codes = views(encoder, test, header, args.tokens, args.seed)
    result = {"overrides": overrides if run_dir is None else f"--run {run_dir}",
              "stage1_s": time.perf_counter() - start,
              **token_statistics(encoder, test, codes)}
    for view, x in train_views.items():
        result[f"AUC {view}"] = probe_auc("mlp", x, test_views[view], train["label"],
                                          test["label"], args.seed)
        print(f"  {name}: AUC {view} = {result[f'AUC {view}']:.3f}", flush=True)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes-train", type=int, default=600)
    parser.add_argument("--episodes-test", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tokens", type=int, default=12)
    parser.add_argument("--header", default="gps")
    parser.add_argument("--runs-root", default="runs")
    parser.add_argument("--encoder", action="append", default=None,
                        help="NAME=comma,separated,overrides (repeatable)")
    parser.add_argument("--run", action="append", default=[],
                        help="NAME=RUN_DIR: the encoder a training run ended with")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    encoders = args.encoder if args.encoder is not None else [] if args.run else [
        "film=encoder.proprio_film=true", "image=encoder.proprio_film=false"]
    world = compose_cfg([])["world"]
    train = collect(world, args.episodes_train, 1 + 2 * args.seed)
    test = collect(world, args.episodes_test, 2 + 2 * args.seed)
    print(f"frames: {len(train['label'])} train, {len(test['label'])} test; positives "
          f"{train['label'].mean():.3f} / {test['label'].mean():.3f}", flush=True)
    raw = {k: np.concatenate([d["image"].reshape(len(d["image"]), -1) / 255.0, d["proprio"]], 1)
           for k, d in (("train", train), ("test", test))}
    results = {"frames": {"train": len(train["label"]), "test": len(test["label"])},
               "AUC proprio": probe_auc("mlp", train["proprio"], test["proprio"],
                                        train["label"], test["label"], args.seed)}
    print(f"AUC proprio = {results['AUC proprio']:.3f}", flush=True)
    results["AUC raw image + proprio"] = probe_auc("cnn", raw["train"], raw["test"],
                                                   train["label"], test["label"], args.seed)
    print(f"AUC raw image + proprio = {results['AUC raw image + proprio']:.3f}", flush=True)
    del raw
    for spec in encoders:
        name, _, overrides = spec.partition("=")
        results[name] = probe_encoder(name, [o for o in overrides.split(",") if o], train, test,
                                      args)
    for spec in args.run:
        name, _, run_dir = spec.partition("=")
        results[name] = probe_encoder(name, [], train, test, args, Path(run_dir))
    print(json.dumps(results, indent=1))
    if args.out:
        Path(args.out).write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
