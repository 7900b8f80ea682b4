"""``method=bc``: a controller that acts on the *received* tokens only, cloned from the oracle.

Agent side: the pretrained encoder turns o_t into 32 codes, the configured selector picks a
subset within the budget (``selection.fit_budget``), the packet crosses the uplink. Server side:
the received codes become codebook vectors plus position embeddings (nothing else of o_t reaches
the server), a permutation-invariant set network maps them to [v_f, v_z, ω].

The network is fitted by supervised regression (behaviour cloning) on the oracle planner's
actions, at states visited by the oracle with added action noise (so that states off the
oracle's path are in the data), with the selector's own masks at the run's budget and
whole-packet drops at ``packet_loss`` (so an empty reception is in the data). With
``tokens.header=gps`` the packet's header is one more position N of the set (its
``semantics.header_embedding``), lost with the packet, and the tokens fill what it leaves of the
budget. It is stored as an artifact keyed by everything it depends on, like the encoder.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ..artifacts import artifact_dir, artifact_lock, write_identity
from ..progress import CountingEnv, counting_updates, work_bar
from ..selection import Selector, packet_bits, selector_from_dict
from ..semantics import (
    HeaderParams,
    SemanticEncoder,
    append_header,
    collect_exploration_data,
    confidence,
    header_features,
    header_params,
    nearest_codes,
    saliency,
)
from ..world import UAVWorldEnv
from .base import MethodContext, Packet, fixed_token_lengths
from .oracle import OracleAgent


@dataclass(frozen=True)
class BcParams:
    """Behaviour-cloning settings; the defaults fit a CPU in a few minutes."""

    demo_transitions: int = 20_000
    train_steps: int = 3_000
    batch_size: int = 128
    lr: float = 3e-4
    hidden: int = 128
    action_noise: float = 0.3  # std of the noise added to the oracle's actions in the demos
    packet_loss: float = 0.1  # training-time whole-packet drops
    confidence_temperature: float = 1.0

    def __post_init__(self):
        if self.demo_transitions < 2 or self.train_steps < 0 or self.batch_size < 1:
            raise ValueError("method bc needs demo_transitions >= 2, train_steps >= 0, "
                             "batch_size >= 1")
        if not 0 <= self.packet_loss < 1 or self.action_noise < 0 or self.lr <= 0:
            raise ValueError("method bc needs 0 <= packet_loss < 1, action_noise >= 0, lr > 0")


class BcNet(nn.Module):
    """Set network over received tokens: per-token MLP, masked mean and max pooling, MLP."""

    def __init__(self, token_dim: int, hidden: int):
        super().__init__()
        self.token = nn.Sequential(nn.Linear(token_dim, hidden), nn.ELU(),
                                   nn.Linear(hidden, hidden), nn.ELU())
        self.head = nn.Sequential(nn.Linear(2 * hidden + 1, hidden), nn.ELU(),
                                  nn.Linear(hidden, 3), nn.Tanh())

    def forward(self, tokens: torch.Tensor, received: torch.Tensor) -> torch.Tensor:
        """(B, N, D) server tokens, (B, N) 0/1 → (B, 3) actions in [-1, 1]; any subset, ∅ too."""
        weight = received.to(tokens.dtype).unsqueeze(-1)
        h = self.token(tokens) * weight
        count = weight.sum(dim=1)
        mean = h.sum(dim=1) / count.clamp(min=1.0)
        peak = torch.where(weight > 0, h, torch.full_like(h, -1e4)).amax(dim=1)
        peak = torch.where(count > 0, peak, torch.zeros_like(peak))
        return self.head(torch.cat([mean, peak, count / received.shape[1]], dim=-1))


class OracleDemoPolicy:
    """The oracle with Gaussian action noise; records the oracle's clean action as the label."""

    def __init__(self, world, noise: float):
        self.oracle, self.noise, self.labels = OracleAgent(world), noise, []

    def reset(self, info: dict, rng: np.random.Generator) -> None:
        self.state = self.oracle.reset(info, 0)

    def __call__(self, obs: dict, info: dict, rng: np.random.Generator) -> np.ndarray:
        self.state, action, _ = self.oracle.act(self.state, obs, info)
        self.labels.append(action)
        return np.clip(action + self.noise * rng.standard_normal(3), -1, 1).astype(np.float32)


class BcAgent:
    """Encoder + selector on the agent, ``BcNet`` on the server; see the module docstring.

    Construction only validates the configuration; ``prepare()`` loads or builds the encoder
    and controller artifacts (minutes the first time), so bad input fails before any work.
    """

    name = "bc"
    transmits = True

    def __init__(self, world, context: MethodContext | None = None, **params):
        if context is None:
            raise ValueError("method bc needs the run context (encoder, selector, budget)")
        self.params = BcParams(**{k: tuple(v) if isinstance(v, list) else v
                                  for k, v in params.items()})
        self.world, self.context = world, context
        self.selector = selector_from_dict(context.selector)
        self.selector_name = self.selector.kind
        if self.selector.learned:
            raise ValueError(f"selector {self.selector.kind} is a learned gate; use it with "
                             "method=wmcdt, or pick a non-learned selector for method=bc")
        self.fixed = fixed_token_lengths(context, self.selector)
        self.header = header_params(context.header)
        self.budget = context.budget - self.header.bits  # what the header leaves to the tokens
        self.encoder = self.net = self.code_lengths = None

    def prepare(self, log=lambda _: None) -> None:
        """Load (or build) the pretrained encoder and the cloned controller."""
        from ..pretrain import pretrained_encoder

        c = self.context
        artifact = pretrained_encoder(c.world, c.encoder, c.pretrain, c.seed, c.gamma,
                                      c.runs_root, log)
        identity = {"encoder": artifact.directory.name, "world": c.world}
        if self.header.bits:  # without one, the key of the artifacts built before headers
            identity["header"] = c.header
        self.net, _ = bc_artifact(artifact, self.world, identity, self.selector, self.budget,
                                  self.params, c.seed, c.gamma, c.runs_root, log,
                                  self.header)
        self.encoder = artifact.model.eval()
        self.code_lengths = artifact.code_lengths if c.coding == "entropy" else None

    def reset(self, info: dict[str, Any], seed: int) -> np.random.Generator:
        return np.random.default_rng([seed, 0xB0])

    def packet(self, state: np.random.Generator, obs: dict):
        image = torch.from_numpy(np.ascontiguousarray(obs["image"]))[None]
        proprio = torch.from_numpy(np.asarray(obs["proprio"], np.float32))[None]
        codes, scores = token_scores(self.encoder, image, proprio, self.selector.needs,
                                     self.params.confidence_temperature)
        codes = codes[0]
        lengths = self.fixed if self.code_lengths is None else self.code_lengths[codes]
        mask = self.selector.select(lengths, self.budget, state,
                                    None if scores is None else scores[0])
        if not self.header.bits:
            return state, Packet(mask, codes, packet_bits(mask, lengths))
        header = header_features(np.asarray(obs["proprio"])[None], self.header)[0]
        return state, Packet(mask, codes, packet_bits(mask, lengths) + self.header.bits, None,
                             header)

    def act(self, state, obs: dict, info: dict[str, Any], reception=None):
        received = np.zeros(self.fixed.shape[0], np.int8) if reception is None \
            else reception.received
        codes = np.zeros(self.fixed.shape[0], np.int64) if reception is None else reception.codes
        arrived = reception is not None and reception.header is not None
        with torch.inference_mode():
            tokens = self.encoder.server_tokens(torch.from_numpy(codes)[None],
                                                torch.from_numpy(received)[None].bool())
            mask = torch.from_numpy(received)[None].float()
            if self.header.bits:
                header = np.zeros((1, 4), np.float32) if not arrived else reception.header[None]
                tokens, mask = append_header(tokens, mask, header, np.array([arrived]))
            action = self.net(tokens, mask)[0].numpy()
        return state, action.astype(np.float32), {}


def token_scores(encoder: SemanticEncoder, image, proprio, needs: str | None,
                 temperature: float) -> tuple[np.ndarray, np.ndarray | None]:
    """Codes (B, N) and, if a selector needs them, saliency or confidence scores (B, N)."""
    with torch.no_grad():
        z_e = encoder.encode(image, proprio)
        codes = nearest_codes(z_e, encoder.codebook)
        if needs == "confidence":
            return codes.numpy(), confidence(z_e, encoder.codebook, temperature).numpy()
    if needs == "saliency":  # at z_q = e_{k_n}, the tokens the server would get
        return codes.numpy(), saliency(encoder, encoder.codebook[codes]).detach().numpy()
    return codes.numpy(), None


# ---------------------------------------------------------------- training and the artifact
def bc_artifact(encoder_artifact, world, identity: dict, selector: Selector, budget: int,
                params: BcParams, seed: int, gamma: float, runs_root: Path, log=lambda _: None,
                header: HeaderParams | None = None):
    """(net, directory): the cloned controller for this encoder, selector and token budget
    (the run's budget less the header's bits)."""
    identity = {"kind": "bc/1", **identity, "selector": asdict(selector), "budget": budget,
                "bc": asdict(params)}
    directory = artifact_dir(runs_root, "bc", identity)
    net = BcNet(encoder_artifact.model.params.token_dim, params.hidden)
    with artifact_lock(directory):  # parallel jobs of a sweep build it once
        if not (directory / "bc.pt").is_file():
            _build_bc(net, directory, identity, encoder_artifact, world, selector, budget,
                      params, seed, gamma, log, header)
    net.load_state_dict(torch.load(directory / "bc.pt", weights_only=True))
    return net.eval(), directory


def _build_bc(net, directory, identity, encoder_artifact, world, selector, budget, params,
              seed, gamma, log, header: HeaderParams | None) -> None:
    log(f"collecting {params.demo_transitions} oracle demonstrations for behaviour cloning")
    policy = OracleDemoPolicy(world, params.action_noise)
    with work_bar("bc: oracle demonstrations", params.demo_transitions) as advance:
        data = collect_exploration_data(CountingEnv(UAVWorldEnv(world), advance),
                                        params.demo_transitions, seed, gamma, policy=policy)
    rows = np.flatnonzero(data["next_index"] >= 0)
    codes, masks, arrived = _demo_packets(encoder_artifact, data["image"][rows],
                                          data["proprio"][rows], selector, budget, params, seed)
    headers = None
    if header is not None and header.bits:  # lost exactly when the packet is
        headers = (header_features(data["proprio"][rows], header), arrived)
    log(f"fitting the controller for {params.train_steps} updates")
    with work_bar("bc: controller updates", params.train_steps) as advance, \
            counting_updates(advance):
        fit_bc(net, encoder_artifact.model, codes, masks, np.stack(policy.labels), params, seed,
               headers)
    write_identity(directory, identity)
    torch.save(net.state_dict(), directory / "bc.pt.tmp")
    os.replace(directory / "bc.pt.tmp", directory / "bc.pt")


def _demo_packets(artifact, images, proprios, selector, budget, params, seed):
    """Codes, received masks and packet arrivals of every demo frame, as the agent and the
    channel would make them."""
    rng = np.random.default_rng([seed, 0xB1])
    encoder = artifact.model
    fixed = np.full(encoder.params.num_tokens, encoder.params.code_bits, np.int64)
    all_codes, masks, arrived = [], [], []
    for start in range(0, len(images), 512):
        codes, scores = token_scores(encoder, torch.from_numpy(images[start:start + 512]),
                                     torch.from_numpy(proprios[start:start + 512]),
                                     selector.needs, params.confidence_temperature)
        for i in range(len(codes)):
            lengths = fixed if artifact.code_lengths is None else artifact.code_lengths[codes[i]]
            mask = selector.select(lengths, budget, rng, None if scores is None else scores[i])
            arrived.append(rng.random() >= params.packet_loss)
            masks.append(mask * arrived[-1])
        all_codes.append(codes)
    return np.concatenate(all_codes), np.stack(masks).astype(np.int8), np.array(arrived)


def fit_bc(net: BcNet, encoder: SemanticEncoder, codes, masks, labels, params: BcParams,
           seed: int, headers: tuple[np.ndarray, np.ndarray] | None = None) -> list[float]:
    """Adam on the mean squared error to the oracle's actions; returns the loss per update.
    ``headers``: (features (M, 4), arrived (M,)) of the packets, when they carry one."""
    torch.manual_seed(seed)
    rng = np.random.default_rng([seed, 0xB2])
    optimizer = torch.optim.Adam(net.parameters(), lr=params.lr)
    net.train()
    losses = []
    for _ in range(params.train_steps):
        rows = rng.integers(0, len(codes), params.batch_size)
        received = torch.from_numpy(masks[rows])
        with torch.no_grad():
            tokens = encoder.server_tokens(torch.from_numpy(codes[rows]), received.bool())
            if headers is not None:
                tokens, received = append_header(tokens, received, headers[0][rows],
                                               headers[1][rows])
        loss = torch.mean((net(tokens, received) - torch.from_numpy(labels[rows])) ** 2)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        losses.append(float(loss.detach()))
    return losses
