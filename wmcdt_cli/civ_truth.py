"""The true counterfactual gain of a token: forks of the real world played by the closed loop.

A *lane* is one rollout from the fork at slot t (before its uplink): the subset slot t sends,
how many slots after t send nothing at all (protocol ``withhold_h``), and an optional nudge of
slot t's action (the placebo arm). Replicate k gives every lane of the fork the same random
future (common random numbers): the channel, the wind (where the world has it) and, with the
stochastic policy, the actor's and the posterior's noise. So two lanes of one replicate differ
only by their intervention.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
import torch

from .channel import Reception
from .loop import send_packet
from .methods.base import Packet, act_many, packet_many
from .selection import packet_bits
from .twin import TwinState

PROTOCOLS = ("closed_loop", "withhold_h")
POLICIES = ("deterministic", "stochastic")
NEITHER, SUCCESS, COLLISION = 0, 1, 2  # how a lane ends within the horizon


@dataclass(frozen=True)
class Lane:
    """One rollout's intervention: slot t sends ``mask``; the ``withhold_slots`` slots after t
    send no packet; ``nudge`` (3,) is added to slot t's action (then clipped to [-1, 1]).

    ``nudge_token``: the placebo of token n nudges only where slot t's packet delivers token n.
    Where the channel erases it, removing n changes nothing (its gain is exactly 0), so an
    ungated placebo would calibrate "no information" with perturbations the token never had."""

    mask: np.ndarray
    withhold_slots: int = 0
    nudge: np.ndarray | None = None
    nudge_token: int | None = None

    def nudges(self, reception) -> bool:
        """Whether slot t's action is nudged, given slot t's ``reception`` of this lane."""
        if self.nudge is None:
            return False
        return self.nudge_token is None or bool(reception.received[self.nudge_token])


def _header(agent, obs: dict) -> tuple[np.ndarray | None, int]:
    """The header the agent would send with ``obs`` and its bits ((None, 0) without one)."""
    from .semantics import header_features

    header = getattr(agent, "header", None)
    if header is None or not header.bits:
        return None, 0
    return header_features(np.asarray(obs["proprio"])[None], header)[0], header.bits


def _send(env, mask: np.ndarray, codes: np.ndarray, lengths: np.ndarray, info: dict,
          header: np.ndarray | None = None, header_bits: int = 0):
    """Send an intervened packet: ``mask``'s tokens and, where given, the header."""
    bits = packet_bits(mask, lengths) + (header_bits if header is not None else 0)
    return send_packet(env, Packet(mask, codes, bits, None, header), info, len(mask))


@torch.inference_mode()
def act_with_noise(agent, states: list[dict], observations: list[dict], infos: list[dict],
                   receptions: list, generators: list[torch.Generator]):
    """WM-CDT's stochastic ``act_many`` (the sampling of training) with one generator per lane,
    so that lanes with equally seeded generators draw the same noise whichever lanes are still
    flying. Each lane draws as ``act_many`` does for one loop: posterior noise, then the
    actor's, so one lane gives exactly ``act_many``'s action with ``explore`` on."""
    served = [agent.server_tokens(r) for r in receptions]
    tokens, mask = torch.cat([t for t, _ in served]), torch.cat([m for _, m in served])
    twin = agent.model.twin
    before = TwinState(torch.cat([s["twin"].h for s in states]),
                       torch.cat([s["twin"].u for s in states]))
    previous = torch.cat([s["action"] for s in states])
    posterior, action_noise = [], []
    for g in generators:
        posterior.append(torch.randn(1, twin.stoch, generator=g))
        action_noise.append(torch.randn(1, previous.shape[-1], generator=g))
    belief, _, _ = twin.filter_embedded(before, previous, twin.embed(tokens, mask),
                                        torch.cat(posterior), with_prior=False)
    action, _ = agent.model.ac.actor.action(belief.features(), torch.cat(action_noise))
    out = [{**s, "twin": TwinState(belief.h[i:i + 1], belief.u[i:i + 1]),
            "action": action[i:i + 1]} for i, s in enumerate(states)]
    return out, [a.numpy().astype(np.float32) for a in action]


def _act(agent, states, observations, infos, receptions, generators):
    if generators is None:
        return act_many(agent, states, observations, infos, receptions)
    return act_with_noise(agent, states, observations, infos, receptions, generators)


def _nudged(state, action: np.ndarray, nudge: np.ndarray):
    """Slot t's action plus the placebo's nudge; the agent remembers the action it flew."""
    moved = np.clip(action + nudge, -1.0, 1.0).astype(np.float32)
    if isinstance(state, dict) and isinstance(state.get("action"), torch.Tensor):
        state = {**state, "action": torch.from_numpy(moved[None]).to(state["action"].dtype)}
    return state, moved


def _outcome(info: dict, terminated: bool) -> int:
    if not terminated:
        return NEITHER
    return COLLISION if info.get("collision") else SUCCESS if info.get("success") else NEITHER


def lane_rollouts(envs: list, agent, state, obs: dict, info: dict, lanes: list[Lane],
                  codes: np.ndarray, lengths: np.ndarray, horizon: int, gamma: float,
                  generators: list | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(Σ_{τ<horizon} γ^τ r_{t+τ}, outcome) of each lane i played on ``envs[i]`` (at the fork,
    before slot t's uplink), in lockstep so that the agent's per-slot work is one batch.
    ``generators`` (one per lane): the stochastic policy; None: the agent's own acting."""
    n = len(envs)
    states = [copy.deepcopy(state) for _ in range(n)]
    header = _header(agent, obs)
    receptions = [_send(env, lane.mask, codes, lengths, info, *header)
                  for env, lane in zip(envs, lanes, strict=True)]
    observations, infos = [obs] * n, [info] * n
    totals, outcomes = np.zeros(n), np.zeros(n, np.int64)
    live, discount = list(range(n)), 1.0
    for tau in range(horizon):
        stepped, actions = _act(agent, [states[i] for i in live], [observations[i] for i in live],
                                [infos[i] for i in live], [receptions[i] for i in live],
                                None if generators is None else [generators[i] for i in live])
        still = []
        for i, new, action in zip(live, stepped, actions, strict=True):
            if tau == 0 and lanes[i].nudges(receptions[i]):
                new, action = _nudged(new, action, lanes[i].nudge)
            states[i] = new
            observations[i], reward, terminated, truncated, infos[i] = envs[i].step(action)
            totals[i] += discount * reward
            outcomes[i] = _outcome(infos[i], terminated)
            if not (terminated or truncated):
                still.append(i)
        discount *= gamma
        live = still
        if not live or tau == horizon - 1:
            break
        _uplink(agent, envs, states, observations, infos, receptions, lanes, live, tau + 1)
    return totals, outcomes


def _uplink(agent, envs, states, observations, infos, receptions, lanes, live, tau) -> None:
    """Slot t + τ's packets of the ``live`` lanes; a withholding lane sends none (and the
    agent then selects nothing: the server simply hears nothing)."""
    sending = [i for i in live if tau > lanes[i].withhold_slots]
    for i in live:
        if i not in sending:
            receptions[i] = None
    if not sending:
        return
    selected, packets = packet_many(agent, [states[i] for i in sending],
                                    [observations[i] for i in sending])
    for i, new, packet in zip(sending, selected, packets, strict=True):
        states[i] = new
        receptions[i] = send_packet(envs[i], packet, infos[i], len(packet.mask))


def closed_loop_returns(envs: list, agent, state, obs: dict, info: dict, masks: list[np.ndarray],
                        codes: np.ndarray, lengths: np.ndarray, horizon: int,
                        gamma: float) -> np.ndarray:
    """The returns of :func:`lane_rollouts` for plain lanes (slot t sends ``masks[i]``)."""
    lanes = [Lane(m) for m in masks]
    return lane_rollouts(envs, agent, state, obs, info, lanes, codes, lengths, horizon,
                         gamma)[0]


def closed_loop_return(env, agent, state, obs: dict, info: dict, mask: np.ndarray,
                       codes: np.ndarray, lengths: np.ndarray, horizon: int,
                       gamma: float) -> float:
    """One lane of :func:`closed_loop_returns`."""
    return float(closed_loop_returns([env], agent, state, obs, info, [mask], codes, lengths,
                                     horizon, gamma)[0])


def replicate_seeds(seed: int, k: int) -> tuple[int, int, int]:
    """Replicate k's seeds of the channel, the wind and the policy's noise (every lane of the
    replicate gets the same three)."""
    a, b, c = np.random.SeedSequence([seed, k]).generate_state(3)
    return int(a), int(b), int(c)


def fork_rollouts(env, agent, state, obs: dict, info: dict, lanes: list[Lane],
                  codes: np.ndarray, horizon: int, gamma: float, replicates: int, seed: int,
                  pool: list | None = None,
                  policy: str = "deterministic") -> tuple[np.ndarray, np.ndarray]:
    """(returns, outcomes), each (replicates, len(lanes)), of every lane in every replicate.

    Each rollout starts from a fork of ``env``'s current state; ``pool`` are envs of the same
    world and channel, played ``len(pool)`` rollouts at a time in lockstep (without them one
    by one on ``env``); ``env`` is restored afterwards either way."""
    if policy not in POLICIES:
        raise ValueError(f"civ.policy must be one of {list(POLICIES)}, got {policy!r}")
    snap, lengths = env.snapshot(), agent.lengths(codes)
    jobs = [(k, a) for k in range(replicates) for a in range(len(lanes))]
    pool = pool or [env]
    returns = np.zeros((replicates, len(lanes)))
    outcomes = np.zeros((replicates, len(lanes)), np.int64)
    for start in range(0, len(jobs), len(pool)):
        batch = jobs[start:start + len(pool)]
        generators = [] if policy == "stochastic" else None
        for lane, (k, _) in zip(pool, batch, strict=False):
            channel_seed, wind_seed, noise_seed = replicate_seeds(seed, k)
            lane.restore(snap)
            lane.reseed_channel(channel_seed)
            lane.reseed_wind(wind_seed)
            if generators is not None:
                generators.append(torch.Generator().manual_seed(noise_seed))
        totals, ends = lane_rollouts(pool[:len(batch)], agent, state, obs, info,
                                     [lanes[a] for _, a in batch], codes, lengths, horizon,
                                     gamma, generators)
        for (k, a), total, end in zip(batch, totals, ends, strict=True):
            returns[k, a], outcomes[k, a] = total, end
    env.restore(snap)
    return returns, outcomes


def gain_summary(returns: np.ndarray, base: int, arms: list[int]) -> dict[str, np.ndarray]:
    """Per arm a of ``arms``: the per-replicate gains G(base) − G(a) (K, A), their mean, its
    standard error (NaN with one replicate)."""
    gains = returns[:, [base]] - returns[:, arms]
    k = gains.shape[0]
    se = gains.std(0, ddof=1) / math.sqrt(k) if k > 1 else np.full(len(arms), np.nan)
    return {"gains": gains, "mean": gains.mean(0), "se": se}


def outcome_flips(outcomes: np.ndarray, base: int, arms: list[int]) -> np.ndarray:
    """Per arm: the replicates whose ending (success / collision / neither within the horizon)
    differs from the base arm's."""
    return (outcomes[:, arms] != outcomes[:, [base]]).sum(0)


def true_gains(env, agent, state, obs: dict, info: dict, mask: np.ndarray, codes: np.ndarray,
               members: np.ndarray, horizon: int, gamma: float, replicates: int,
               seed: int, lanes: list | None = None, protocol: str = "closed_loop",
               withhold_slots: int = 0,
               policy: str = "deterministic") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, standard error, per-replicate) of G(B) − G(B ∖ {n}) for each n in ``members``,
    under ``protocol`` (``withhold_h``: no packet in the ``withhold_slots`` slots after t)."""
    hold = withhold_slots if protocol == "withhold_h" else 0
    arms = [Lane(mask, hold)] + [Lane(np.where(np.arange(len(mask)) == n, 0, mask), hold)
                                 for n in members]
    returns, _ = fork_rollouts(env, agent, state, obs, info, arms, codes, horizon, gamma,
                               replicates, seed, lanes, policy)
    out = gain_summary(returns, 0, list(range(1, len(arms))))
    return out["mean"], out["se"], out["gains"]


def action_changes(agent, state, obs: dict, info: dict, mask: np.ndarray, codes: np.ndarray,
                   members: np.ndarray) -> np.ndarray:
    """‖a_t(B) − a_t(B ∖ {n})‖ per member n: how far removing token n moves slot t's action
    (the deterministic policy, every sent token received): the placebo's nudge norm."""
    header, _ = _header(agent, obs)
    subsets = [mask] + [np.where(np.arange(len(mask)) == n, 0, mask) for n in members]
    receptions = [Reception(received=m.astype(np.int8), codes=codes * m,
                            lost=np.zeros_like(m, np.int8), corrupted=np.zeros_like(m, np.int8),
                            snr_db=None, per=0.0, los=None, header=header) for m in subsets]
    states = [copy.deepcopy(state) for _ in subsets]
    explore = getattr(agent, "explore", None)
    if explore is not None:
        agent.explore = False
    try:
        _, actions = act_many(agent, states, [obs] * len(subsets), [info] * len(subsets),
                              receptions)
    finally:
        if explore is not None:
            agent.explore = explore
    actions = np.asarray(actions, np.float64)
    return np.linalg.norm(actions[1:] - actions[:1], axis=1)


def random_directions(rng: np.random.Generator, count: int, dim: int = 3) -> np.ndarray:
    """``count`` unit vectors uniform on the sphere S^{dim−1} (normalised Gaussians)."""
    v = rng.standard_normal((count, dim))
    return v / np.linalg.norm(v, axis=1, keepdims=True)
