"""Stage-1 encoder pretraining (paper Algorithm 1), held-out evaluation, and checkpoints."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .encoder import SemanticEncoder
from .losses import code_usage, encoder_loss
from .params import encoder_params_from_dict

DATA_KEYS = ("image", "proprio", "action", "next_index", "ret")
CHECKPOINT_FORMAT = "wmcdt.semantic_encoder/1"


def transition_rows(data: dict[str, np.ndarray]) -> np.ndarray:
    """Rows that start a transition (``next_index`` >= 0), after checking the dataset's shape."""
    missing = [k for k in DATA_KEYS if k not in data]
    if missing:
        raise ValueError(f"encoder data is missing key(s): {', '.join(missing)}")
    if data["image"].dtype != np.uint8 or data["image"].ndim != 4:
        raise ValueError("encoder data 'image' must be a (T, H, W, 3) uint8 array")
    lengths = {k: len(data[k]) for k in DATA_KEYS}
    if len(set(lengths.values())) != 1:
        raise ValueError(f"encoder data arrays differ in length: {lengths}")
    rows = np.flatnonzero(data["next_index"] >= 0)
    if len(rows) == 0:
        raise ValueError("encoder data holds no transition (every next_index is -1)")
    return rows


def make_batch(data: dict[str, np.ndarray], rows: np.ndarray) -> dict[str, torch.Tensor]:
    """The ``encoder_loss`` batch for transition rows t (o_{t+1} looked up via next_index)."""
    nxt = data["next_index"][rows]
    optional = {k: torch.from_numpy(data[k][rows]) for k in ("geometry", "collision_slots")
                if k in data}
    return optional | {
        "image": torch.from_numpy(data["image"][rows]),
        "proprio": torch.from_numpy(data["proprio"][rows].astype(np.float32)),
        "action": torch.from_numpy(data["action"][rows].astype(np.float32)),
        "next_image": torch.from_numpy(data["image"][nxt]),
        "next_proprio": torch.from_numpy(data["proprio"][nxt].astype(np.float32)),
        "ret": torch.from_numpy(data["ret"][rows].astype(np.float32)),
    }


def train_encoder(
    model: SemanticEncoder,
    data: dict[str, np.ndarray],
    steps: int,
    batch_size: int = 128,
    lr: float = 3e-4,
    seed: int = 0,
    log_every: int = 10,
) -> list[dict[str, float]]:
    """Minimise ``encoder_loss`` with Adam for ``steps`` updates; returns the metric history.

    Minibatches: uniform with replacement over transition rows, ``np.random.default_rng(seed)``;
    codebook restarts: a ``torch.Generator`` seeded with ``seed``. With the caller's
    ``torch.manual_seed`` before building the model, the history is a function of the seed.
    Entries hold ``step`` and that update's metrics, every ``log_every``-th update and the last.
    A fresh Adam (paper: lr 3e-4, batch 128) per call. On a fresh model the value head's output
    affine is first set to the returns' mean and std (``set_return_statistics``).
    ``frozen`` is not trained: its codebook is seeded from one batch's encoder outputs (so
    that its codes spread over the data) and the history is empty.
    """
    if steps < 0 or batch_size < 1 or log_every < 1:
        raise ValueError("train_encoder needs steps >= 0, batch_size >= 1 and log_every >= 1")
    rows = transition_rows(data)
    if not bool(model.return_statistics_set):
        model.set_return_statistics(*_return_statistics(data, rows))
    rng = np.random.default_rng(seed)
    generator = torch.Generator().manual_seed(seed)
    if not model.trainable:
        _seed_frozen_codebook(model, make_batch(data, rng.choice(rows, batch_size)), generator)
        return []
    model.train()
    optimizer = torch.optim.Adam([t for t in model.parameters() if t.requires_grad], lr=lr)
    history = []
    for step in range(steps):
        batch = make_batch(data, rng.choice(rows, batch_size))
        loss, metrics = encoder_loss(model, batch, generator)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if step % log_every == 0 or step == steps - 1:
            history.append({"step": float(step), **metrics})
    return history


def _return_statistics(data: dict[str, np.ndarray], rows: np.ndarray) -> tuple[float, float]:
    returns = data["ret"][rows].astype(np.float64)
    return float(returns.mean()), float(returns.std())


@torch.no_grad()
def _seed_frozen_codebook(model: SemanticEncoder, batch, generator: torch.Generator) -> None:
    z_e = model.encode(batch["image"], batch["proprio"])
    model.quantizer.seed_codebook(z_e.reshape(-1, model.params.token_dim), generator)


@torch.no_grad()
def evaluate_encoder(
    model: SemanticEncoder, data: dict[str, np.ndarray], batch_size: int = 512
) -> dict[str, float]:
    """Mean of ``encoder_loss`` metrics over every transition row of ``data`` (eval mode).

    Eval mode leaves the codebook untouched; the model's mode is restored afterwards. Means are
    weighted by batch size, except ``encoder/perplexity`` and ``encoder/codes_used``, which are
    recomputed over all rows' codes at once.
    """
    rows = transition_rows(data)
    was_training = model.training
    model.eval()
    totals: dict[str, float] = {}
    codes = []
    for start in range(0, len(rows), batch_size):
        chunk = rows[start : start + batch_size]
        batch = make_batch(data, chunk)
        _, metrics = encoder_loss(model, batch)
        for key, value in metrics.items():
            totals[key] = totals.get(key, 0.0) + value * len(chunk)
        codes.append(model(batch["image"], batch["proprio"]).codes)
    model.train(was_training)
    result = {key: value / len(rows) for key, value in totals.items()}
    perplexity, used = code_usage(torch.cat(codes), model.params.codebook_size)
    result["encoder/perplexity"], result["encoder/codes_used"] = perplexity, float(used)
    return result


def save_encoder(model: SemanticEncoder, path: str | Path, meta: dict[str, Any] | None = None):
    """Write params, state_dict and ``meta`` (plain str/number/bool/list/dict values) to path."""
    blob = {
        "format": CHECKPOINT_FORMAT,
        "params": dataclasses.asdict(model.params),
        "state_dict": model.state_dict(),
        "meta": dict(meta or {}),
    }
    torch.save(blob, Path(path))


def load_encoder(path: str | Path) -> tuple[SemanticEncoder, dict[str, Any]]:
    """Read a ``save_encoder`` checkpoint with ``weights_only=True``; the model is in eval mode."""
    blob = torch.load(Path(path), map_location="cpu", weights_only=True)
    if not isinstance(blob, dict) or blob.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a semantic encoder checkpoint ({CHECKPOINT_FORMAT})")
    model = SemanticEncoder(encoder_params_from_dict(blob["params"]))
    model.load_state_dict(blob["state_dict"])
    model.eval()
    return model, blob["meta"]
