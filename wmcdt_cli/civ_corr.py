"""`wmcdt civ-corr`: CIV̂ and the other token values against the *true* counterfactual gain.

At N decision slots of evaluation episodes of a trained WM-CDT run, for every token n of the
sent subset B_t (paper Sec. V-F, Fig. civ):

- the twin's CIV̂_{t,n}(B_t) = Q̂_t(B_t) − Q̂_t(B_t ∖ {n}) (H = method.horizon slots, plus the
  critic's bootstrap when the run uses it), averaged over ``civ.draws`` imagination draws;
  myopic VoI (the same with H = 1, no bootstrap); the encoder's saliency and confidence;
- the true gain under each protocol of ``civ.protocols`` (``civ_truth``): the real world and
  channel are forked before the uplink and the trained closed loop plays ``civ.horizon_slots``
  slots once with B_t and once with B_t ∖ {n}, in each of ``civ.replicates`` replicates that
  share every random future between the arms (channel, wind, the ``civ.policy``'s noise);
- a placebo arm per token: B_t sent, slot t's action nudged in a random direction by as much
  as removing n moves it, which calibrates what a gain of "no information" looks like.

Every pair is a ``/civ`` record of ``civ-corr.mcap`` in the run directory; the reduction
(``analysis.civ``) reads only that log. docs/civ.md defines every field.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from .channel import make_channel
from .civ_truth import (
    POLICIES,
    PROTOCOLS,
    Lane,
    action_changes,
    closed_loop_return,
    closed_loop_returns,
    fork_rollouts,
    gain_summary,
    outcome_flips,
    random_directions,
    true_gains,
)
from .errors import UserError
from .evaluate import agent_seed, build_components, package_versions
from .loop import send_packet
from .runlog import McapSink, RunLog
from .runs import set_aside_numbered
from .selection import twin_returns
from .semantics import confidence, header_rows, saliency
from .twin import TwinState
from .world import UAVWorldEnv

__all__ = ["CivCorrParams", "civ_corr", "civ_preflight", "closed_loop_return",
           "closed_loop_returns", "token_values", "true_gains"]

LOG_NAME = "civ-corr.mcap"


@dataclass(frozen=True)
class CivCorrParams:
    """``civ`` config block: slots, replicates, rollout slots, protocols, policy and draws."""

    states: int = 30  # ~8 s of one core per slot (easy world; docs/civ.md, "Cost")
    replicates: int = 128  # split-half ρ ≥ 0.6 for the closed-loop gain (docs/civ.md)
    horizon_slots: int = 40
    sample_prob: float = 0.1
    max_episodes: int = 200
    batch: int = 64  # rollouts played in lockstep (one env each), the agent batched across them
    protocols: tuple[str, ...] = PROTOCOLS
    policy: str = "stochastic"
    draws: int = 16  # M imagination draws of CIV̂ (and myopic VoI)
    placebo: bool = True

    def __post_init__(self):
        if min(self.states, self.replicates, self.horizon_slots, self.max_episodes,
               self.batch, self.draws) < 1:
            raise ValueError("civ.states, civ.replicates, civ.horizon_slots, civ.max_episodes, "
                             "civ.batch and civ.draws must be >= 1")
        if not 0.0 < self.sample_prob <= 1.0:
            raise ValueError(f"civ.sample_prob must be in (0, 1], got {self.sample_prob}")
        protocols = tuple(self.protocols)
        object.__setattr__(self, "protocols", protocols)
        if not protocols or len(set(protocols)) != len(protocols) or \
                not set(protocols) <= set(PROTOCOLS):
            raise ValueError(f"civ.protocols={list(protocols)}; give a non-empty list of "
                             f"distinct names from {list(PROTOCOLS)}")
        if self.policy not in POLICIES:
            raise ValueError(f"civ.policy={self.policy}; use one of {list(POLICIES)}")
        if not isinstance(self.placebo, bool):
            raise ValueError(f"civ.placebo={self.placebo}; use true or false")


# ---- the estimates ------------------------------------------------------------------------------
@torch.no_grad()
def token_values(agent, state, obs: dict, mask: np.ndarray, members: np.ndarray,
                 gamma: float, generator: torch.Generator, draws: int = 1) -> dict:
    """CIV̂, its closed-loop variant (the twin filtering its own predicted packets after t),
    myopic VoI (each the mean of ``draws`` imagination draws, the draws as ``<name>_draws``
    (M, |members|)), saliency and confidence of each token of ``members``.

    The M draws are M rows of one ``twin_returns`` batch: each row draws its own noise (rows
    are independent), while the subsets of one row share it (common random numbers)."""
    model, p = agent.model, agent.params
    image = torch.from_numpy(np.ascontiguousarray(obs["image"]))[None]
    proprio = torch.from_numpy(np.asarray(obs["proprio"], np.float32))[None]
    encoder = model.encoder
    z_e = encoder.encode(image, proprio)
    codes, z_q = encoder.agent_tokens(image, proprio)
    full = encoder.tokens(z_q)
    subsets = np.repeat(mask[None], 1 + len(members), axis=0)
    subsets[1 + np.arange(len(members)), members] = 0
    if agent.header.bits:  # the header rides in both arms, at position N as the twin reads it
        row = header_rows(proprio.numpy(), agent.header, full.shape[-1]).to(full.dtype)
        full = torch.cat([full, row[:, None]], dim=1)
        subsets = np.concatenate([subsets, np.ones((len(subsets), 1), subsets.dtype)], axis=1)
    masks = torch.from_numpy(np.repeat(subsets[None], draws, 0).astype(np.float32))
    h, u = state["twin"].h, state["twin"].u
    before = TwinState(h.expand(draws, *h.shape[1:]), u.expand(draws, *u.shape[1:]))
    action = state["action"].expand(draws, -1)
    tokens = full.expand(draws, *full.shape[1:])
    critic = model.civ_critic(p)  # the bootstrap the run's gate uses (task or shaped V)

    def q(horizon: int, bootstrap, feedback=None) -> np.ndarray:
        out = twin_returns(model.twin, model.ac.actor, before, action, tokens, masks,
                           horizon, gamma, generator, bootstrap, feedback=feedback).numpy()
        return out[:, :1] - out[:, 1:]

    civ, myopic = q(p.horizon, critic), q(1, None)
    fed = q(p.horizon, critic, predicted_packet(model))
    return {"civ": civ.mean(0), "civ_draws": civ, "myopic_voi": myopic.mean(0),
            "myopic_voi_draws": myopic, "civ_closed_loop": fed.mean(0),
            "civ_closed_loop_draws": fed,
            "saliency": saliency(encoder, z_q)[0].numpy()[members],
            "confidence": confidence(z_e, encoder.codebook, 1.0)[0].numpy()[members]}


def predicted_packet(model):
    """features → (…, N, D): the packet the twin predicts for a slot (``RSSM.predicted_packet``
    with the encoder's codebook and positions)."""
    twin, encoder = model.twin, model.encoder
    return lambda features: twin.predicted_packet(features, encoder.codebook,
                                                  encoder.position_embedding)


# ---- the command's job --------------------------------------------------------------------------
@dataclass
class CivCorrResult:
    log_path: Path
    states: int
    pairs: int
    wall_s: float


def civ_preflight(cfg: DictConfig, run_dir: Path):
    """Every check before anything is written; returns (world, agent, channel, params)."""
    if cfg.method.name != "wmcdt":
        raise UserError(f"civ-corr measures WM-CDT's CIV; got method={cfg.method.name}, "
                        "use method=wmcdt")
    try:
        params = CivCorrParams(**OmegaConf.to_container(cfg.civ, resolve=True))
    except (TypeError, ValueError) as exc:
        raise UserError(f"invalid configuration: {exc}") from exc
    world, agent, channel = build_components(cfg, run_dir)
    if not agent.selector.counterfactual:
        raise UserError(f"civ-corr needs a CIV gate; got selector={agent.selector.kind}, "
                        "use selector=civ or a variant")
    try:
        agent.check_trained()
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    if (run_dir / LOG_NAME).exists() and not bool(cfg.force):
        raise UserError(f"{run_dir / LOG_NAME} exists; pass --force to measure again")
    return world, agent, channel, params


def civ_corr(cfg: DictConfig, run_dir: Path, progress=None, log=print) -> CivCorrResult:
    """Sample slots of eval episodes, measure every token, write ``/civ`` records (the log
    appears under its name only once complete)."""
    world, agent, channel, params = civ_preflight(cfg, run_dir)
    channel_cfg = OmegaConf.to_container(cfg.channel, resolve=True)
    agent.prepare(log)
    lanes = [UAVWorldEnv(world, channel=make_channel(channel_cfg, world))
             for _ in range(params.batch)]
    sampler = _Sampler(UAVWorldEnv(world, channel=channel), agent, params, cfg, progress, lanes)
    metadata = {"config": {"yaml": OmegaConf.to_yaml(cfg, resolve=True)},
                "versions": package_versions()}
    tmp = run_dir / (LOG_NAME + ".tmp")
    if tmp.exists():  # a killed measurement's partial log: kept, and measured again
        log(f"an unfinished civ-corr log was moved to {set_aside_numbered(tmp, 'stale')}")
    out = RunLog([McapSink(tmp, metadata)])
    start = time.perf_counter()
    try:
        for episode in range(params.max_episodes):
            if sampler.sampled >= params.states:
                break
            sampler.episode(episode, out)
    finally:
        out.close()
    tmp.replace(run_dir / LOG_NAME)
    return CivCorrResult(run_dir / LOG_NAME, sampler.sampled, sampler.pairs,
                         time.perf_counter() - start)


class _Sampler:
    """Plays eval episodes and measures the tokens of randomly chosen slots on the way; the
    played trajectory is the one ``wmcdt eval`` plays (every fork is restored)."""

    def __init__(self, env, agent, params: CivCorrParams, cfg: DictConfig, progress,
                 lanes: list):
        self.env, self.agent, self.params, self.progress = env, agent, params, progress
        self.lanes = lanes
        self.gamma, self.seed = float(cfg.gamma), int(cfg.seed)
        self.seed_base = int(cfg.eval.seed_base)
        self.rng = np.random.default_rng([self.seed, 0xC1F])
        # its own stream, so that the placebo changes neither the sampled slots nor the seeds
        self.placebo_rng = np.random.default_rng([self.seed, 0x91AC])
        self.hold = int(agent.params.horizon)  # withhold_h: the twin's H slots
        self.wind_mps = float(env.params.wind.gust_mps)
        self.generator = torch.Generator().manual_seed(self.seed)
        self.sampled = self.pairs = 0

    def episode(self, episode: int, out: RunLog) -> None:
        env, agent = self.env, self.agent
        obs, info = env.reset(seed=self.seed_base + episode)
        state = agent.reset(info, agent_seed(self.seed, episode))
        done, t = False, 0
        while not done:
            state, packet = agent.packet(state, obs)
            members = np.flatnonzero(packet.mask)
            if self.sampled < self.params.states and len(members) and \
                    self.rng.random() < self.params.sample_prob:
                self._measure(out, episode, t, state, obs, info, packet, members)
            reception = send_packet(env, packet, info, len(packet.mask))
            state, action, _ = agent.act(state, obs, info, reception)
            obs, _, terminated, truncated, info = env.step(action)
            done, t = terminated or truncated, t + 1

    def _measure(self, out, episode, t, state, obs, info, packet, members) -> None:
        p = self.params
        values = token_values(self.agent, state, obs, packet.mask, members, self.gamma,
                              self.generator, p.draws)
        nudges = action_changes(self.agent, state, obs, info, packet.mask, packet.codes, members)
        directions = random_directions(self.placebo_rng, len(members))
        truth = self._truth(state, obs, info, packet, members, nudges[:, None] * directions)
        for i, n in enumerate(members):
            record = {"sample": self.sampled, "episode": episode, "t": t, "token": int(n),
                      "set_size": len(members),
                      **{k: float(v[i]) for k, v in values.items() if v.ndim == 1},
                      **{k: v[:, i].tolist() for k, v in values.items() if v.ndim == 2},
                      "nudge_norm": float(nudges[i]),
                      **{k: v[i] if np.ndim(v) == 1 else v[:, i].tolist()
                         for k, v in truth.items()},
                      "replicates": p.replicates, "horizon_slots": p.horizon_slots,
                      "draws": p.draws, "policy": p.policy, "protocols": list(p.protocols),
                      "withhold_slots": self.hold, "wind_gust_mps": self.wind_mps}
            first = p.protocols[0]
            record["true_gain"] = record[f"true_gain_{first}"]
            record["true_gain_se"] = record[f"true_gain_se_{first}"]
            out.write("/civ", _plain(record))
        self.sampled, self.pairs = self.sampled + 1, self.pairs + len(members)
        if self.progress is not None:
            self.progress(self.sampled, self.pairs)

    def _truth(self, state, obs, info, packet, members, nudges) -> dict[str, np.ndarray]:
        """Every protocol's gains, flips and placebo gains, all lanes of the slot in one fork:
        per protocol the base arm B_t, then B_t ∖ {n} and the placebos of each n."""
        p, mask, m = self.params, packet.mask, len(members)
        lanes, where = [], {}
        for protocol in p.protocols:
            hold = self.hold if protocol == "withhold_h" else 0
            where[protocol] = len(lanes)
            lanes.append(Lane(mask, hold))
            lanes += [Lane(np.where(np.arange(len(mask)) == n, 0, mask), hold) for n in members]
            if p.placebo:
                lanes += [Lane(mask, hold, nudge, int(n)) for n, nudge in zip(members, nudges,
                                                                            strict=True)]
        returns, outcomes = fork_rollouts(self.env, self.agent, state, obs, info, lanes,
                                          packet.codes, p.horizon_slots, self.gamma,
                                          p.replicates, int(self.rng.integers(2**31)),
                                          self.lanes, p.policy)
        truth: dict[str, np.ndarray] = {}
        for protocol, base in where.items():
            arms = list(range(base + 1, base + 1 + m))
            gain = gain_summary(returns, base, arms)
            truth |= {f"true_gain_{protocol}": gain["mean"], f"true_gain_se_{protocol}":
                      gain["se"], f"gains_{protocol}": gain["gains"],
                      f"flips_{protocol}": outcome_flips(outcomes, base, arms)}
            if p.placebo:
                arms = list(range(base + 1 + m, base + 1 + 2 * m))
                placebo = gain_summary(returns, base, arms)
                truth |= {f"placebo_gain_{protocol}": placebo["mean"],
                          f"placebo_gains_{protocol}": placebo["gains"],
                          f"placebo_flips_{protocol}": outcome_flips(outcomes, base, arms)}
        return truth


def _plain(record: dict) -> dict:
    """numpy scalars to Python numbers (the JSON log's types)."""
    return {k: v.item() if isinstance(v, np.generic) else v for k, v in record.items()}
