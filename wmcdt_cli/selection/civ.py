"""The learned gate and CIV-guided counterfactual reverse pruning (paper Sec. IV-E).

    p_{t,n} = σ(g_ϖ(z_{t,n}))                     gate; B⁽⁰⁾ = TopM(p; M_t)
    CIV̂_{t,n}(B) = Q̂_t(B) − Q̂_t(B ∖ {n})          (eq. pciv, from twin rollouts)
    ρ̂_{t,n} = CIV̂ / (ℓ_{t,n} + ε),  Γ̂_{t,n} = CIV̂ − α ℓ_{t,n}
    repeat: drop argmin Γ̂ while the budget is exceeded,
            else drop argmin UCB while some UCB_{t,n} = Γ̂ + z·SE(Γ̂) ≤ 0   → B*_t

CIV̂ is the mean over M imagination draws (distinct noise per draw, the subsets of one draw
sharing it) and SE its standard error over the draws; with M = 1 (or z = 0) the UCB is Γ̂
itself. The gate is trained by BCE toward b* = 1[n ∈ B*]; online the agent sends
TopM ∩ {p > ½}.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

# SiLU, not ELU: ELU's expm1 cost 3.6x SiLU per element on CPU, 18 % of an update
# (docs/performance.md); both are smooth, so the dynamics gradients keep their shape.
Activation = nn.SiLU

# Learned selector kinds: how the gate's targets B*_t are made.
LEARNED = {
    "civ": "reverse pruning on Γ̂ = CIV̂ − αℓ with the twin's H-step rollouts",
    "no_civ": "no counterfactuals: the M_t tokens of largest critic saliency ‖∂V/∂y_n‖",
    "myopic_voi": "reverse pruning with H = 1 (the one-slot value of information)",
    "no_per_bit": "reverse pruning on CIV̂ alone (no price, no per-bit cost)",
    "no_reverse_pruning": "one pass: drop every token of B⁽⁰⁾ with Γ̂ ≤ 0 at once",
}


class Gate(nn.Module):
    """g_ϖ: a per-token MLP over the token and the mean of all N tokens (its context)."""

    def __init__(self, token_dim: int, hidden: int, initial_logit: float = 2.0):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(2 * token_dim, hidden), Activation(),
                                 nn.Linear(hidden, hidden), Activation(), nn.Linear(hidden, 1))
        with torch.no_grad():  # start by keeping every token, so B⁽⁰⁾ fills the budget
            self.net[-1].bias.fill_(initial_logit)

    def forward(self, tokens: Tensor) -> Tensor:
        """(..., N, D) quantised tokens with positions → (..., N) logits s_{t,n}.

        The first layer W [z_n, z̄] + b is split as W_z z_n + (W_c z̄ + b): the context half once
        per slot, not once per token (the same function; the sums round in another order).
        """
        first, d = self.net[0], tokens.shape[-1]
        context = tokens.mean(dim=-2, keepdim=True) @ first.weight[:, d:].T + first.bias
        hidden = tokens @ first.weight[:, :d].T + context
        return self.net[1:](hidden).squeeze(-1)


def balanced_bce(logits: Tensor, targets: Tensor) -> Tensor:
    """BCE toward b* with the kept tokens weighted by (#dropped / #kept) of the batch.

    B*_t is small and changes from slot to slot, so a plain BCE gate learns p < ½ for every
    token and TopM ∩ {p > ½} sends nothing at all; balanced, a token kept more often than the
    average token crosses ½. Slots whose B* is empty or full still count, with weight 1.
    """
    kept = targets.sum()
    weight = ((targets.numel() - kept) / kept.clamp(min=1.0)).clamp(min=1.0)
    return F.binary_cross_entropy_with_logits(logits, targets, pos_weight=weight)


def gate_priority(probabilities: np.ndarray) -> np.ndarray:
    """The ranking ``fit_budget`` turns into TopM ∩ {p > ½}: p, or −inf where p ≤ ½."""
    p = np.asarray(probabilities, np.float64)
    return np.where(p > 0.5, p, -np.inf)


def _leave_one_out(active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Subsets (K, 1 + S, N): B, then B ∖ {n} for each of the ≤ S members n (padded with B),
    and the member index of each column (−1 for padding)."""
    k, n = active.shape
    members = [np.flatnonzero(row) for row in active]
    width = max(1, max(len(m) for m in members))
    masks = np.repeat(active[:, None, :], 1 + width, axis=1).copy()
    index = np.full((k, width), -1, np.int64)
    for row, m in enumerate(members):
        masks[row, 1 + np.arange(len(m)), m] = 0
        index[row, : len(m)] = m
    return masks, index


class Pruned(NamedTuple):
    """What :func:`reverse_prune` found for K slots."""

    masks: np.ndarray  # (K, N) B*_t
    civ: np.ndarray  # (K, N) first-pass CIV̂ (mean over the draws), NaN off B⁽⁰⁾
    civ_se: np.ndarray  # (K, N) its standard error over the draws (0 with one draw), NaN off B⁽⁰⁾
    ucb_pruned: np.ndarray  # (K,) tokens dropped for UCB ≤ 0 rather than for the budget


def civ_draws(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """CIV̂_{t,n} = Q̂_t(B) − Q̂_t(B ∖ {n}) (eq. pciv) as the mean over M draws and its SE.

    ``q`` is (R, 1 + S) for one draw or (M, R, 1 + S) for M; the SE is std / √M with the
    M − 1 denominator, 0 for a single draw (nothing to estimate it from).
    """
    q = np.asarray(q, np.float64)
    civ = q[..., :1] - q[..., 1:]
    if civ.ndim == 2 or civ.shape[0] == 1:
        civ = civ.reshape(civ.shape[-2:])
        return civ, np.zeros_like(civ)
    return civ.mean(0), civ.std(0, ddof=1) / np.sqrt(civ.shape[0])


def reverse_prune(q_values: Callable[[np.ndarray, np.ndarray], np.ndarray], initial: np.ndarray,
                  lengths: np.ndarray, alpha: float, budget_bits: int, priced: bool = True,
                  iterative: bool = True, ucb_z: float = 0.0) -> Pruned:
    """B*_t for K slots at once (module docstring).

    ``q_values(rows, masks)`` maps (R, S, N) subsets of the slots ``rows`` (R indices into K)
    to (R, S) twin returns Q̂_t(B), or (M, R, S) for M draws; ``lengths`` (K, N) bits ℓ_{t,n}.
    ``priced=False`` ranks by CIV̂ alone (Γ̂ = CIV̂); ``iterative=False`` removes every token of
    the first pass with UCB ≤ 0 together (then the lowest Γ̂ until it fits). A slot stops at
    its first pass that removes nothing, and later passes roll out only the slots still
    pruning: the loop is per slot. ``ucb_z`` is z of UCB = Γ̂ + z·SE.
    """
    active = np.asarray(initial, np.int8).copy()
    lengths = np.asarray(lengths, np.float64)
    first, first_se = np.full(active.shape, np.nan), np.full(active.shape, np.nan)
    by_ucb = np.zeros(active.shape[0], np.int64)
    price = alpha if priced else 0.0
    pruning = active.any(1)
    for step in range(active.shape[1] + 1):
        rows = np.flatnonzero(pruning)
        if len(rows) == 0:
            break
        masks, index = _leave_one_out(active[rows])
        civ, se = civ_draws(q_values(rows, masks))  # (R, S) each
        valid = index >= 0
        cost = np.where(valid, np.take_along_axis(lengths[rows], np.maximum(index, 0), 1), 0.0)
        gamma = np.where(valid, civ - price * cost, np.inf)
        ucb = np.where(valid, gamma + ucb_z * se, np.inf)
        r, c = np.nonzero(valid)
        if step == 0:
            first[rows[r], index[r, c]] = civ[r, c]
            first_se[rows[r], index[r, c]] = se[r, c]
        if not iterative:
            return _one_pass(active, rows, index, gamma, ucb, lengths, budget_bits, first,
                             first_se)
        over = ((active[rows] * lengths[rows]).sum(1) > budget_bits) & valid.any(1)
        doubtful = (ucb.min(1) <= 0) & ~over
        pruning[rows[~(over | doubtful)]] = False
        # over budget: the lowest Γ̂ goes (as before); else the token surest to be worth < 0
        column = np.where(over, gamma.argmin(1), ucb.argmin(1))
        drop = np.flatnonzero(over | doubtful)
        active[rows[drop], index[drop, column[drop]]] = 0
        by_ucb[rows[np.flatnonzero(doubtful)]] += 1
        pruning &= active.any(1)
    return Pruned(active, first, first_se, by_ucb)


def _one_pass(active, rows, index, gamma, ucb, lengths, budget_bits, first, first_se) -> Pruned:
    """``iterative=False``: drop every first-pass UCB ≤ 0 at once, then fit by lowest Γ̂."""
    r, c = np.nonzero(index >= 0)
    score, bound = np.full(active.shape, np.inf), np.full(active.shape, np.inf)
    score[rows[r], index[r, c]] = gamma[r, c]
    bound[rows[r], index[r, c]] = ucb[r, c]
    doubtful = (bound <= 0) & (active > 0)
    active[doubtful] = 0
    return Pruned(_fit(active, score, lengths, budget_bits), first, first_se,
                  doubtful.sum(1).astype(np.int64))


def _fit(active: np.ndarray, gamma: np.ndarray, lengths: np.ndarray, budget_bits: int):
    """Drop the lowest first-pass Γ̂ until each row fits the budget (one-pass variant)."""
    for row in range(active.shape[0]):
        order = [n for n in np.argsort(gamma[row], kind="stable") if active[row, n]]
        while (active[row] * lengths[row]).sum() > budget_bits and order:
            active[row, order.pop(0)] = 0
    return active


def explore_outside(initial: np.ndarray, priority: np.ndarray, lengths: np.ndarray,
                    budget_bits: int, probability: float,
                    rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """B⁽⁰⁾ with, per slot with probability ``probability``, one token from outside it put in.

    The outsider is uniform among the tokens not in B⁽⁰⁾; it is added where it fits the
    budget, else it takes the place of the member of lowest ``priority`` (a swap), so the
    packet never grows past ``budget_bits``. Without exploration a token outside TopM gets
    target 0 at every gate step and its value is never measured. Returns the (K, N) masks and
    the (K,) flags of the slots that took one in.
    """
    masks = np.asarray(initial, np.int8).copy()
    lengths = np.asarray(lengths, np.float64)
    explored = np.zeros(masks.shape[0], bool)
    coins = rng.random(masks.shape[0]) < probability  # one coin per slot: same draws per K
    for row in np.flatnonzero(coins):
        outside = np.flatnonzero(masks[row] == 0)
        if len(outside) == 0:
            continue
        new, trial = rng.choice(outside), masks[row].copy()
        trial[new] = 1
        members = np.flatnonzero(masks[row])
        if (trial * lengths[row]).sum() > budget_bits and len(members):
            trial[members[np.argmin(priority[row, members])]] = 0
        if (trial * lengths[row]).sum() <= budget_bits:
            masks[row], explored[row] = trial, True
    return masks, explored


@torch.no_grad()
def twin_returns(twin, actor, before, prev_action: Tensor, full_tokens: Tensor, masks: Tensor,
                 horizon: int, gamma: float, generator: torch.Generator | None = None,
                 critic=None, draws: int | None = None,
                 feedback: Callable[[Tensor], Tensor] | None = None) -> Tensor:
    """Q̂_t(B) for every subset: (K, S) from (K, S, N) masks (paper Sec. IV-E).

    Each subset re-filters slot t from the same state ``before`` (K) and a_{t−1}, with only the
    tokens of B received, then rolls the prior ``horizon`` steps under π²; the rewards are
    summed as Σ_τ γ^τ (Π ĉ) r̂_τ. All S subsets of a slot share one draw of every noise
    (common random numbers), so Q̂(B) − Q̂(B ∖ {n}) is the effect of token n alone. With a
    ``critic``, γ^H (Π ĉ) V(s_H) is added: CIV (paper eq. CIV) is a difference of long-term
    returns, and H = 10 slots (5 s) is short of an episode.

    ``draws`` = M gives (M, K, S): M independent draws of the noise per slot (each shared by
    the slot's S subsets), rolled out in one batch of M·K·S starts; ``None`` the (K, S) of one
    draw, the same numbers as ``draws=1`` for the same generator state.

    ``feedback`` (features → (…, N, D) token vectors): the closed-loop variant. After slot t
    the tokens keep flowing as in the real loop, where the gate keeps sending: each imagined
    slot filters the packet the twin predicts for itself there, at the positions of the full
    subset (``masks[:, 0]``, the sent B_t), in every arm. Without it, nothing is received
    after t (the withhold_h estimand).
    """
    from ..control import imagine
    from ..twin import TwinState

    m = 1 if draws is None else int(draws)
    k0, s, n = masks.shape
    k = m * k0  # draw-major: row d·K + i is draw d of slot i

    def spread(x: Tensor) -> Tensor:
        x = x.repeat(m, *[1] * (x.dim() - 1)) if m > 1 else x
        return x[:, None].expand(k, s, *x.shape[1:]).reshape(k * s, *x.shape[1:])

    def shared(*shape: int) -> Tensor:
        noise = torch.randn(shape[0], k, 1, *shape[1:], generator=generator)
        noise = noise.to(full_tokens.device)  # drawn on the generator's CPU, used on the device
        return noise.expand(shape[0], k, s, *shape[1:]).reshape(shape[0], k * s, *shape[1:])

    received = (masks.repeat(m, 1, 1) if m > 1 else masks).reshape(k * s, n)
    received = received.to(full_tokens.dtype)
    tokens = spread(full_tokens) * received.unsqueeze(-1)
    start, _, _ = twin.filter(TwinState(spread(before.h), spread(before.u)), spread(prev_action),
                              tokens, received, shared(1, twin.stoch)[0])
    action_noise, state_noise = shared(horizon, prev_action.shape[-1]), shared(horizon, twin.stoch)
    if feedback is None:
        feats, _, _ = imagine(twin, actor, start, horizon, action_noise, state_noise)
    else:
        sent = masks[:, :1].expand(k0, s, n).repeat(m, 1, 1).reshape(k * s, n)
        feats = _imagine_fed(twin, actor, start, feedback, sent.to(full_tokens.dtype),
                             action_noise, state_noise, shared(horizon, twin.stoch))
    after = feats[1:]
    cont = torch.sigmoid(twin.continue_logit(after))
    alive = torch.cumprod(torch.cat([torch.ones_like(cont[:1]), cont[:-1]]), 0)
    discounts = gamma ** torch.arange(horizon, dtype=after.dtype, device=after.device)[:, None]
    q = (discounts * alive * twin.reward(after)).sum(0)
    if critic is not None:
        q = q + gamma ** horizon * alive[-1] * cont[-1] * critic(after[-1])
    return q.reshape(k0, s) if draws is None else q.reshape(m, k0, s)


def _imagine_fed(twin, actor, start, feedback: Callable[[Tensor], Tensor], received: Tensor,
                 action_noise: Tensor, state_noise: Tensor, post_noise: Tensor) -> Tensor:
    """``imagine``'s rollout in which each slot then filters the packet the twin predicts
    for itself: features (H+1, B, F). The prediction is made from the prior sample of the
    slot, so the slot commits to one hypothesis as a real packet would resolve it."""
    feats, state = [start.features()], start
    for tau in range(action_noise.shape[0]):
        action, _ = actor.action(feats[-1], action_noise[tau])
        guess = twin.imagine_step(state, action, state_noise[tau])
        tokens = feedback(guess.features()) * received.unsqueeze(-1)
        state, _, _ = twin.filter_embedded(state, action, twin.embed(tokens, received),
                                           post_noise[tau], with_prior=False)
        feats.append(state.features())
    return torch.stack(feats)
