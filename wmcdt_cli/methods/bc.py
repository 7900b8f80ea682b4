"""``method=bc``: a controller that acts on the *received* tokens only, cloned from the oracle.

Agent side: the pretrained encoder turns o_t into 32 codes, the configured selector picks a
subset within the budget (``selection.fit_budget``), the packet crosses the uplink. Server side:
the received codes become codebook vectors plus position embeddings (nothing else of o_t reaches
the server), a permutation-invariant set network maps them to [v_f, v_z, ω].

The network is fitted by supervised regression (behaviour cloning) on the oracle planner's
actions, at states visited by the oracle with added action noise (so that states off the
oracle's path are in the data), with the selector's own masks at the run's budget and
whole-packet drops at ``packet_loss`` (so an empty reception is in the data). The set network
also reads the command it sent the slot before. With ``method.dagger_rounds=R`` it is then
refitted R times on the states it flies itself (DAgger), labelled by the oracle replanned from
there (``oracle.ReplanningOracle``); the flights cross a fixed-PER uplink at ``packet_loss``. With
``tokens.header=gps`` the packet's header is one more position N of the set (its
``semantics.header_embedding``), lost with the packet, and the tokens fill what it leaves of the
budget. It is stored as an artifact keyed by everything it depends on, like the encoder.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import nn

from ..artifacts import artifact_dir, artifact_lock, write_identity
from ..channel import make_channel
from ..loop import send_packet
from ..progress import CountingEnv, counting_updates, work_bar
from ..selection import packet_bits
from ..semantics import (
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
from .base import MethodContext, Packet, context_selector, fixed_token_lengths
from .oracle import OracleAgent, ReplanningOracle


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
    # DAgger (Ross et al. 2011): rounds that fly the clone, each slot handed to the oracle with
    # probability 0.5^round, label every visited state with the replanning oracle and refit
    dagger_rounds: int = 0
    dagger_episodes: int = 60  # flights per round
    dagger_steps: int = 1_500  # refit updates after each round

    def __post_init__(self):
        if self.demo_transitions < 2 or self.train_steps < 0 or self.batch_size < 1:
            raise ValueError("method bc needs demo_transitions >= 2, train_steps >= 0, "
                             "batch_size >= 1")
        if not 0 <= self.packet_loss < 1 or self.action_noise < 0 or self.lr <= 0:
            raise ValueError("method bc needs 0 <= packet_loss < 1, action_noise >= 0, lr > 0")
        if min(self.dagger_rounds, self.dagger_steps) < 0 or self.dagger_episodes < 1:
            raise ValueError("method bc needs dagger_rounds >= 0, dagger_episodes >= 1, "
                             "dagger_steps >= 0")


class BcNet(nn.Module):
    """Set network over received tokens: per-token MLP, masked mean and max pooling, MLP. The
    head also reads the command of the slot before, which the server sent: the header carries
    no speed, and the oracle's action depends on it."""

    def __init__(self, token_dim: int, hidden: int):
        super().__init__()
        self.token = nn.Sequential(nn.Linear(token_dim, hidden), nn.ELU(),
                                   nn.Linear(hidden, hidden), nn.ELU())
        self.head = nn.Sequential(nn.Linear(2 * hidden + 4, hidden), nn.ELU(),
                                  nn.Linear(hidden, 3), nn.Tanh())

    def forward(self, tokens: torch.Tensor, received: torch.Tensor,
                previous: torch.Tensor) -> torch.Tensor:
        """(B, N, D) server tokens, (B, N) 0/1, (B, 3) previous commands → (B, 3) actions in
        [-1, 1]; any subset of tokens, ∅ too."""
        weight = received.to(tokens.dtype).unsqueeze(-1)
        h = self.token(tokens) * weight
        count = weight.sum(dim=1)
        mean = h.sum(dim=1) / count.clamp(min=1.0)
        peak = torch.where(weight > 0, h, torch.full_like(h, -1e4)).amax(dim=1)
        peak = torch.where(count > 0, peak, torch.zeros_like(peak))
        return self.head(torch.cat([mean, peak, count / received.shape[1], previous], dim=-1))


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
        self.selector = context_selector(context)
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
        self.encoder = artifact.model.eval()
        self.code_lengths = artifact.code_lengths if c.coding == "entropy" else None
        self.net, _ = bc_artifact(self, artifact, identity, c.seed, c.gamma, c.runs_root, log)

    def reset(self, info: dict[str, Any], seed: int) -> BcState:
        return BcState(np.random.default_rng([seed, 0xB0]), np.zeros(3, np.float32))

    def packet(self, state: BcState, obs: dict):
        image = torch.from_numpy(np.ascontiguousarray(obs["image"]))[None]
        proprio = torch.from_numpy(np.asarray(obs["proprio"], np.float32))[None]
        codes, scores = token_scores(self.encoder, image, proprio, self.selector.needs,
                                     self.params.confidence_temperature)
        codes = codes[0]
        lengths = self.fixed if self.code_lengths is None else self.code_lengths[codes]
        mask = self.selector.select(lengths, self.budget, state.rng,
                                    None if scores is None else scores[0])
        if not self.header.bits:
            return state, Packet(mask, codes, packet_bits(mask, lengths))
        header = header_features(np.asarray(obs["proprio"])[None], self.header)[0]
        return state, Packet(mask, codes, packet_bits(mask, lengths) + self.header.bits, None,
                             header)

    def act(self, state: BcState, obs: dict, info: dict[str, Any], reception=None):
        row = reception_row(reception, self.fixed.shape[0])
        with torch.inference_mode():
            tokens, mask = server_view(self.encoder, *(x[None] for x in row),
                                       with_header=bool(self.header.bits))
            action = self.net(tokens, mask, torch.from_numpy(state.previous)[None])[0].numpy()
        action = action.astype(np.float32)
        return state._replace(previous=action), action, {}


class BcState(NamedTuple):
    rng: np.random.Generator  # the selector's draws
    previous: np.ndarray  # the command sent the slot before (the server knows it)


def reception_row(reception, n: int) -> tuple:
    """(codes (N,), received (N,), header features (4,), arrived ()) of a reception; ``None``
    (nothing sent or nothing received) is an empty one, a missing header zeros, not arrived."""
    received = np.zeros(n, np.int8) if reception is None else reception.received
    codes = np.zeros(n, np.int64) if reception is None else reception.codes
    arrived = reception is not None and reception.header is not None
    header = reception.header if arrived else np.zeros(4, np.float32)
    return codes, received, np.asarray(header, np.float32), np.array(arrived)


def server_view(encoder: SemanticEncoder, codes, received, header, arrived, with_header: bool):
    """The server's token set and 0/1 mask for (B, N) codes and masks, with the header as
    position N when the packets carry one; arrays in, tensors out."""
    received = torch.as_tensor(np.asarray(received))
    tokens = encoder.server_tokens(torch.as_tensor(np.asarray(codes)), received.bool())
    mask = received.float()
    if with_header:
        tokens, mask = append_header(tokens, mask, np.asarray(header), np.asarray(arrived))
    return tokens, mask


def token_scores(encoder: SemanticEncoder, image, proprio, needs: str | None,
                 temperature: float) -> tuple[np.ndarray, np.ndarray | None]:
    """Codes (B, N) and, if a selector needs them, saliency, confidence or event scores (B, N)."""
    with torch.no_grad():
        z_e = encoder.encode(image, proprio)
        codes = nearest_codes(z_e, encoder.codebook)
        if needs == "confidence":
            return codes.numpy(), confidence(z_e, encoder.codebook, temperature).numpy()
        if needs == "event":  # at z_q = e_{k_n}, as saliency
            return codes.numpy(), encoder.event_scores(encoder.codebook[codes]).numpy()
    if needs == "saliency":  # at z_q = e_{k_n}, the tokens the server would get
        return codes.numpy(), saliency(encoder, encoder.codebook[codes]).detach().numpy()
    return codes.numpy(), None


# ---------------------------------------------------------------- training and the artifact
DAGGER_SEED_BASE = 7_000_000  # env seeds of DAgger flights: apart from stage 1's and eval's


def bc_artifact(agent: BcAgent, encoder_artifact, identity: dict, seed: int, gamma: float,
                runs_root: Path, log=lambda _: None):
    """(net, directory): the cloned controller for this encoder, selector and token budget
    (the run's budget less the header's bits)."""
    identity = {"kind": "bc/2", **identity, "selector": asdict(agent.selector),
                "budget": agent.budget, "bc": asdict(agent.params)}
    directory = artifact_dir(runs_root, "bc", identity)
    net = BcNet(encoder_artifact.model.params.token_dim, agent.params.hidden)
    with artifact_lock(directory):  # parallel jobs of a sweep build it once
        if not (directory / "bc.pt").is_file():
            _build_bc(agent, net, directory, identity, encoder_artifact, seed, gamma, log)
    net.load_state_dict(torch.load(directory / "bc.pt", weights_only=True))
    return net.eval(), directory


def _build_bc(agent: BcAgent, net: BcNet, directory, identity, encoder_artifact, seed, gamma,
              log) -> None:
    params, encoder = agent.params, encoder_artifact.model
    log(f"collecting {params.demo_transitions} oracle demonstrations for behaviour cloning")
    policy = OracleDemoPolicy(agent.world, params.action_noise)
    with work_bar("bc: oracle demonstrations", params.demo_transitions) as advance:
        demos = collect_exploration_data(CountingEnv(UAVWorldEnv(agent.world), advance),
                                         params.demo_transitions, seed, gamma, policy=policy)
    data = _demo_rows(agent, encoder_artifact, demos, np.stack(policy.labels), seed)
    log(f"fitting the controller for {params.train_steps} updates")
    with work_bar("bc: controller updates", params.train_steps) as advance, \
            counting_updates(advance):
        fit_bc(net, encoder, data, params.train_steps, params, seed, bool(agent.header.bits))
    for rnd in range(1, params.dagger_rounds + 1):
        log(f"DAgger round {rnd}: {params.dagger_episodes} flights of the clone, "
            f"{params.dagger_steps} updates")
        agent.net = net.eval()
        data = {k: np.concatenate([v, new]) for (k, v), new in zip(
            data.items(), dagger_round(agent, rnd, seed).values(), strict=True)}
        fit_bc(net.train(), encoder, data, params.dagger_steps, params, seed + rnd,
               bool(agent.header.bits))
    write_identity(directory, identity)
    torch.save(net.state_dict(), directory / "bc.pt.tmp")
    os.replace(directory / "bc.pt.tmp", directory / "bc.pt")


def _demo_rows(agent: BcAgent, artifact, demos: dict, labels: np.ndarray, seed: int) -> dict:
    """The training rows of the demo frames: the packets as the agent and the channel would
    make them (``_demo_packets``), the command of the slot before, and the oracle's label."""
    rows = np.flatnonzero(demos["next_index"] >= 0)
    codes, masks, arrived = _demo_packets(artifact, demos["image"][rows],
                                          demos["proprio"][rows], agent.selector, agent.budget,
                                          agent.params, seed)
    previous = np.zeros((len(demos["action"]), 3), np.float32)
    follows = demos["next_index"][:-1] == np.arange(1, len(previous))
    previous[1:][follows] = demos["action"][:-1][follows]
    header = header_features(demos["proprio"][rows], agent.header) if agent.header.bits \
        else np.zeros((len(rows), 4), np.float32)
    return {"codes": codes, "received": masks, "header": header, "arrived": arrived,
            "previous": previous[rows], "label": labels.astype(np.float32)}


def dagger_round(agent: BcAgent, rnd: int, seed: int) -> dict[str, np.ndarray]:
    """Fly the clone ``dagger_episodes`` times, each slot handed to the oracle with probability
    0.5^rnd, over an uplink that drops ``packet_loss`` of the packets; every visited slot's
    reception, previous command and the replanning oracle's label (``ReplanningOracle``)."""
    p, n = agent.params, agent.fixed.shape[0]
    env = UAVWorldEnv(agent.world, channel=make_channel({"name": "fixed_per",
                                                         "per": p.packet_loss}))
    teacher, rng = ReplanningOracle(agent.world), np.random.default_rng([seed, 0xDA, rnd])
    rows = []
    for i in range(p.dagger_episodes):
        obs, info = env.reset(seed=DAGGER_SEED_BASE + 100_000 * seed + 1_000 * rnd + i)
        teacher.reset(info)
        state, done = agent.reset(info, int(rng.integers(1 << 31))), False
        while not done:
            label = teacher.label(info)
            state, packet = agent.packet(state, obs)
            reception = send_packet(env, packet, info, n)
            rows.append((*reception_row(reception, n), state.previous, label))
            state, action, _ = agent.act(state, obs, info, reception)
            if rng.random() < 0.5**rnd:
                action = label
                state = state._replace(previous=label)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
    keys = ("codes", "received", "header", "arrived", "previous", "label")
    return {k: np.stack(column) for k, column in zip(keys, zip(*rows, strict=True), strict=True)}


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


def fit_bc(net: BcNet, encoder: SemanticEncoder, data: dict[str, np.ndarray], steps: int,
           params: BcParams, seed: int, with_header: bool) -> list[float]:
    """Adam on the mean squared error to the oracle's actions; returns the loss per update.
    ``data``: the rows of ``_demo_rows``; their headers are read only ``with_header`` (the
    packets carry one), as the agent reads them."""
    torch.manual_seed(seed)
    rng = np.random.default_rng([seed, 0xB2])
    optimizer = torch.optim.Adam(net.parameters(), lr=params.lr)
    net.train()
    losses = []
    for _ in range(steps):
        rows = rng.integers(0, len(data["label"]), params.batch_size)
        with torch.no_grad():
            tokens, mask = server_view(encoder, data["codes"][rows], data["received"][rows],
                                       data["header"][rows], data["arrived"][rows], with_header)
        action = net(tokens, mask, torch.from_numpy(data["previous"][rows]))
        loss = torch.mean((action - torch.from_numpy(data["label"][rows])) ** 2)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        losses.append(float(loss.detach()))
    return losses
