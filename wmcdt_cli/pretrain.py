"""Stage 1 of Algorithm 1: pretrain the semantic encoder once, share it as an artifact.

The artifact lives in ``<runs_root>/artifacts/encoder/<key>/`` with the key a hash of everything
that determines it (world and encoder configs, pretraining settings, seed, γ): every method that
asks for the same encoder finds it again, a different config builds its own.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from . import __version__
from .artifacts import artifact_dir, artifact_lock, write_identity
from .progress import CountingEnv, counting_updates, work_bar
from .semantics import (
    SemanticEncoder,
    collect_exploration_data,
    encoder_params_from_dict,
    entropy_code_lengths,
    evaluate_encoder,
    load_encoder,
    save_encoder,
    split_by_episode,
    train_encoder,
)
from .world import UAVWorldEnv, world_params_from_dict


@dataclass(frozen=True)
class PretrainParams:
    """Stage-1 settings (paper Table II: 5×10⁴ pretraining samples, batch 128, lr 3×10⁻⁴)."""

    transitions: int = 50_000
    steps: int = 2_000
    batch_size: int = 128
    lr: float = 3e-4
    held_out_fraction: float = 0.1

    def __post_init__(self):
        if self.transitions < 2 or self.steps < 0 or self.batch_size < 1 or self.lr <= 0:
            raise ValueError("pretrain needs transitions >= 2, steps >= 0, batch_size >= 1, lr > 0")
        if not 0 < self.held_out_fraction < 1:
            raise ValueError("pretrain.held_out_fraction must lie in (0, 1)")


@dataclass(frozen=True)
class EncoderArtifact:
    model: SemanticEncoder
    directory: Path
    code_lengths: np.ndarray  # entropy-coded bits per code (256,), from the training codes
    built: bool  # False when an existing artifact was loaded


# Encoder fields added after artifacts existed, at the value that builds the older network:
# left out of the identity there, so that an artifact of the same network keeps its key.
NEUTRAL_ENCODER_FIELDS = {"context_rows": 0, "context_cols": 0, "geometry_weight": 0.0,
                          "geometry_scale_m": [90.0, 40.0], "value_gamma": None,
                          "event_weight": 0.0, "event_horizon_slots": 4}


def encoder_identity(world_cfg: dict, encoder_cfg: dict, pretrain_cfg: dict, seed: int,
                     gamma: float) -> dict:
    # ``kind`` is bumped whenever the encoder's architecture or training changes, so that an
    # artifact built by older code is never picked up by newer code with the same config.
    def plain(v):
        return list(v) if isinstance(v, (list, tuple)) else v

    encoder = {k: v for k, v in dict(encoder_cfg).items()
               if k not in NEUTRAL_ENCODER_FIELDS or plain(v) != NEUTRAL_ENCODER_FIELDS[k]}
    return {"kind": "encoder/2", "version": __version__, "world": world_cfg,
            "encoder": encoder, "pretrain": pretrain_cfg, "seed": seed, "gamma": gamma}


def pretrained_encoder(world_cfg: dict, encoder_cfg: dict, pretrain_cfg: dict, seed: int,
                       gamma: float, runs_root: Path,
                       log: Callable[[str], None] = lambda _: None) -> EncoderArtifact:
    """The stage-1 encoder for these configs: loaded if built before, else built and saved."""
    identity = encoder_identity(world_cfg, encoder_cfg, pretrain_cfg, seed, gamma)
    directory = artifact_dir(runs_root, "encoder", identity)
    with artifact_lock(directory):  # a parallel job building the same artifact finishes first
        if (directory / "encoder.pt").is_file():
            model, _ = load_encoder(directory / "encoder.pt")
            return EncoderArtifact(model.eval(), directory,
                                   np.load(directory / "code_lengths.npy"), built=False)
        return _build(directory, identity, world_cfg, encoder_cfg, pretrain_cfg, seed, gamma,
                      log)


def _build(directory: Path, identity: dict, world_cfg: dict, encoder_cfg: dict,
           pretrain_cfg: dict, seed: int, gamma: float, log) -> EncoderArtifact:
    model, lengths, report = train_stage1(world_cfg, encoder_cfg, pretrain_cfg, seed, gamma, log)
    _save(directory, identity, model, lengths, report)
    return EncoderArtifact(model, directory, lengths, built=True)


def train_stage1(world_cfg: dict, encoder_cfg: dict, pretrain_cfg: dict, seed: int,
                 gamma: float, log=lambda _: None, data_seed: int | None = None):
    """Stage 1 without an artifact: (encoder in eval mode, code lengths, report). ``data_seed``
    (default ``seed``) seeds the exploration data and its split apart from the network's
    initialisation and batches, so that a benchmark can tell which of the two an encoder's
    quality comes from; the artifacts always use one seed for both."""
    params = encoder_params_from_dict(encoder_cfg)
    settings = PretrainParams(**pretrain_cfg)
    env = UAVWorldEnv(world_params_from_dict(world_cfg))
    data_seed = seed if data_seed is None else data_seed
    log(f"collecting {settings.transitions} exploration transitions")
    with work_bar("stage 1: exploration transitions", settings.transitions) as advance:
        data = collect_exploration_data(CountingEnv(env, advance), settings.transitions,
                                        data_seed, value_gamma(params, gamma),
                                        geometry=params.geometry_weight > 0)
    train, held_out = split_by_episode(data, settings.held_out_fraction, data_seed)
    torch.manual_seed(seed)
    model = SemanticEncoder(params)
    log(f"training the {params.variant} encoder for {settings.steps} updates")
    with work_bar(f"stage 1: {params.variant} encoder updates", settings.steps) as advance, \
            counting_updates(advance):
        history = train_encoder(model, train, settings.steps, settings.batch_size, settings.lr,
                                seed)
    # The last update's gradients would otherwise ride along into stage 2, where a loaded
    # artifact has none: the in-process and the loaded encoder must be the same object state.
    model.zero_grad(set_to_none=True)
    model.eval()
    evaluation = evaluate_encoder(model, held_out)
    lengths = entropy_code_lengths(_code_counts(model, train, params.codebook_size))
    return model, lengths, {"history": history, "held_out": evaluation,
                            "pretrain": asdict(settings)}


def value_gamma(params, gamma: float) -> float:
    """The discount of stage 1's value target G_t: ``encoder.value_gamma``, else the task's γ."""
    return gamma if params.value_gamma is None else float(params.value_gamma)


@torch.no_grad()
def _code_counts(model: SemanticEncoder, data: dict, codebook_size: int) -> np.ndarray:
    counts = np.zeros(codebook_size, np.int64)
    for start in range(0, len(data["image"]), 1024):
        codes, _ = model.agent_tokens(torch.from_numpy(data["image"][start:start + 1024]),
                                      torch.from_numpy(data["proprio"][start:start + 1024]))
        counts += np.bincount(codes.numpy().ravel(), minlength=codebook_size)
    return counts


def _save(directory: Path, identity: dict, model, lengths, report: dict) -> None:
    write_identity(directory, identity)
    np.save(directory / "code_lengths.npy", lengths)
    (directory / "pretrain.json").write_text(json.dumps(report, indent=1, default=float))
    tmp = directory / "encoder.pt.tmp"
    save_encoder(model, tmp, {"identity": identity})
    os.replace(tmp, directory / "encoder.pt")  # last: its presence marks a complete artifact
