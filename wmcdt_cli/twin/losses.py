"""The twin's ELBO (paper eq. losswm) over replayed sequences, and its diagnostics."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor
from torch.distributions import Independent, Normal, kl_divergence

from .events import balanced_cross_entropy, event_classes
from .rssm import RSSM, Gaussian, TwinState


def training_masks(received: np.ndarray, rng: np.random.Generator, fraction: float) -> np.ndarray:
    """Replace a ``fraction`` of the (..., N) received masks by random subsets of all N tokens.

    The subset size is uniform on 0..N and the subset uniform given its size, so the empty set,
    single tokens and the full set all occur; the rest keep what the channel delivered.
    """
    shape, n = received.shape[:-1], received.shape[-1]
    size = rng.integers(0, n + 1, shape)
    ranks = np.argsort(rng.random((*shape, n)), axis=-1).argsort(axis=-1)
    random = (ranks < size[..., None]).astype(received.dtype)
    swap = rng.random(shape) < fraction
    return np.where(swap[..., None], random, received)


def observe(twin: RSSM, tokens: Tensor, received: Tensor, prev_action: Tensor, first: Tensor,
            noise: Tensor | None = None, with_prior: bool = True):
    """Filter a (B, T) batch of slots; the state and action are reset where ``first`` is set.

    ``prev_action[:, t]`` is a_{t−1}. Returns the posterior states (list of T ``TwinState``),
    the priors (None without ``with_prior``) and posteriors (lists of ``Gaussian`` or None),
    and the states *before* each slot (what a counterfactual re-filter of slot t starts from).
    The prior p(ũ_t | h_t) feeds nothing inside the loop, so it is one call over all T slots.
    """
    batch, length = tokens.shape[:2]
    embeds = twin.embed(tokens, received)  # the set encoder does not depend on h: one pass
    state = twin.initial(batch)
    states, posts, before = [], [], []
    for t in range(length):
        keep = (1.0 - first[:, t].to(tokens.dtype)).unsqueeze(-1)
        state = TwinState(state.h * keep, state.u * keep)
        action = prev_action[:, t] * keep
        before.append((state, action))
        state, _, post = twin.filter_embedded(state, action, embeds[:, t],
                                              None if noise is None else noise[:, t],
                                              with_prior=False)
        states.append(state)
        posts.append(post)
    priors = [None] * length
    if with_prior and twin.stoch:
        prior = twin.prior(torch.stack([s.h for s in states], 1))
        priors = [Gaussian(prior.mean[:, t], prior.std[:, t]) for t in range(length)]
    return states, priors, posts, before


def kl_terms(prior: Gaussian, post: Gaussian, free_nats: float, stochastic: bool):
    """(dynamics, representation) terms, each (B,), clipped below at ``free_nats``.

    Stochastic: KL(sg(q) ‖ p) and KL(q ‖ sg(p)) summed over the latent dimensions (DreamerV3's
    balancing). Deterministic latent: the squared error between prior and posterior means.
    """
    if not stochastic:
        dyn = (prior.mean - post.mean.detach()).pow(2).sum(-1)
        rep = (prior.mean.detach() - post.mean).pow(2).sum(-1)
        return dyn, rep

    def dist(g: Gaussian, detach: bool):
        mean, std = (g.mean.detach(), g.std.detach()) if detach else (g.mean, g.std)
        return Independent(Normal(mean, std), 1)

    dyn = kl_divergence(dist(post, True), dist(prior, False))
    rep = kl_divergence(dist(post, False), dist(prior, True))
    return dyn.clamp(min=free_nats), rep.clamp(min=free_nats)


def stacked(dists: list[Gaussian]) -> Gaussian:
    """T per-slot (B, d) Gaussians as one (B, T, d): the KL terms in one call, not T."""
    return Gaussian(torch.stack([g.mean for g in dists], 1).float(),
                    torch.stack([g.std for g in dists], 1).float())  # fp32 under bf16 autocast


def twin_loss(twin: RSSM, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float], tuple]:
    """The negative ELBO of paper eq. (losswm) on a (B, T) batch.

    Returns (loss, metrics, (states, before)): the posterior states and the states before each
    slot, as ``observe`` gives them, for the actor-critic and the selector to start from.

    Batch keys: ``tokens`` (B, T, N, D) received tokens, ``received`` (B, T, N) the mask the
    posterior reads, ``full`` (B, T, N, D) all N tokens (decoder target, available under
    centralised training), ``codes`` (B, T, N_image) their code indices (needed by
    ``decoder=code``), ``prev_action`` (B, T, A), ``reward_in`` (B, T) r_{t−1},
    ``cont`` (B, T) 0 at a terminal slot, ``first`` (B, T).

        L = Σ_t  w_y ‖ŷ_t − y_t‖² + w_r (r̂_{t−1} − r_{t−1})² + w_c BCE(ĉ_t, c_t)
                 + β_dyn KL_dyn + β_rep KL_rep

    (``decoder=code``: the decoder term is the cross-entropy of the sent codes.)

    With ``reward_head=twohot`` the reward term is the two-hot cross-entropy (``twin.twohot``);
    with ``event_head`` it covers the event-free slots, and w_e × the event head's balanced
    cross-entropy is added (``twin.events``).
    """
    p = twin.params
    states, priors, posts, before = observe(twin, batch["tokens"], batch["received"],
                                       batch["prev_action"], batch["first"])
    feats = torch.stack([s.features() for s in states], dim=1)
    decoder = twin.decoder_loss(feats, batch["full"], batch.get("codes"))  # fp32 terms
    valid = 1.0 - batch["first"].float()  # no r_{t−1} at an episode's first slot
    plain, events = _event_term(twin, feats, batch["reward_in"], valid)
    reward = _reward_term(twin, feats, batch["reward_in"], plain)
    cont = F.binary_cross_entropy_with_logits(twin.continue_logit(feats).float(), batch["cont"])
    loss = p.decoder_weight * decoder + p.reward_weight * reward + p.continue_weight * cont
    metrics = {"twin/decoder": decoder.item(), "twin/reward": reward.item(),
               "twin/continue": cont.item()}
    if events is not None:
        loss = loss + p.event_weight * events
        metrics["twin/events"] = events.item()
    if p.overshoot:
        ahead = overshoot_loss(twin, states, batch, p.overshoot)
        loss = loss + p.overshoot_weight * ahead
        metrics["twin/overshoot"] = ahead.item()
    if twin.stoch:
        stochastic = p.latent == "stochastic"
        free = p.free_nats if stochastic else 0.0
        dyn, rep = kl_terms(stacked(priors), stacked(posts), free, stochastic)  # (B, T) each
        dyn, rep = dyn.mean(), rep.mean()
        loss = loss + p.kl_dynamics * dyn + p.kl_representation * rep
        metrics["twin/kl"] = dyn.item()
    metrics["twin/loss"] = loss.item()
    return loss, metrics, (states, before)


def overshoot_loss(twin: RSSM, states: list[TwinState], batch: dict[str, Tensor],
                   horizon: int) -> Tensor:
    """The reward (and event) terms of ``twin_loss`` on states imagined j = 1..K prior steps
    from each posterior state t with the replayed actions, against the rewards of slot t + j,
    mean over j (PlaNet's latent overshooting). Imagination scores the actor's rollouts with
    the heads on prior states, which the posterior-only loss never fits; a state whose window
    crosses an episode start is left out. Gradients reach the dynamics and the start states."""
    b, length = batch["first"].shape
    state = TwinState(torch.stack([s.h for s in states], 1), torch.stack([s.u for s in states], 1))
    starts = batch["first"].to(torch.int64).cumsum(1)
    total, terms = state.h.new_zeros(()), 0
    for j in range(1, min(horizon, length - 1) + 1):  # one chain: step j serves horizon j
        n = length - j  # starts t = 0..n−1 have a slot t + j
        flat = TwinState(state.h[:, :n].flatten(0, 1), state.u[:, :n].flatten(0, 1))
        action = batch["prev_action"][:, j:].flatten(0, 1)  # a_{t+j−1} is prev_action[:, t + j]
        step = twin.imagine_step(flat, action)
        state = TwinState(step.h.unflatten(0, (b, n)), step.u.unflatten(0, (b, n)))
        feats = state.features()
        inside = (starts[:, j:] == starts[:, :-j]).to(feats.dtype)
        plain, events = _event_term(twin, feats, batch["reward_in"][:, j:], inside,
                                    track=False)
        total = total + _reward_term(twin, feats, batch["reward_in"][:, j:], plain)
        if events is not None:
            total = total + twin.params.event_weight * events
        terms += 1
    return total / max(terms, 1)


def _reward_term(twin: RSSM, feats: Tensor, reward: Tensor, weight: Tensor) -> Tensor:
    """The reward head's loss, averaged over the slots ``weight`` keeps."""
    return (twin.reward_loss(feats, reward) * weight).sum() / weight.sum().clamp(min=1.0)


def _event_term(twin: RSSM, feats: Tensor, reward: Tensor, valid: Tensor, track: bool = True):
    """(slots the reward head fits, the event head's balanced loss or None). With the event
    head the reward head fits the event-free slots only (``twin.events``), and the head's
    running class frequencies and event rewards take one step on this batch."""
    if twin.event_head is None:
        return valid, None
    classes = event_classes(reward)
    mask = valid.bool()
    if track:
        twin.event_head.track(reward, mask)
    loss = balanced_cross_entropy(twin.event_head(feats), classes, mask)
    return valid * (classes == 0).to(valid.dtype), loss


@torch.no_grad()
def open_loop_errors(twin: RSSM, batch: dict[str, Tensor], context: int, gamma: float,
                     codebook: Tensor | None = None,
                     positions: Tensor | None = None) -> dict[str, float]:
    """Open-loop prediction error vs horizon and the imagined-vs-real return gap.

    The first ``context`` slots are filtered; the rest are imagined with the replayed actions
    and no tokens. Returns ``twin/open_loop_k`` (mean squared token error at horizon k) and
    ``twin/return_gap`` (mean |Σ γ^k r̂ − Σ γ^k r| over the imagined horizon), over sequences
    that stay inside one episode. ``decoder=code`` decodes with ``codebook`` and ``positions``.
    """
    length = batch["tokens"].shape[1]
    inside = batch["first"][:, 1:].sum(1) == 0
    if context >= length or not bool(inside.any()):
        return {}
    keys = ("tokens", "received", "prev_action", "first", "full", "reward_in")
    sub = {k: batch[k][inside] for k in keys}
    states, *_ = observe(twin, *(sub[k][:, :context] for k in ("tokens", "received",
                                                                 "prev_action", "first")),
                         with_prior=False)
    state, out = states[-1], {}
    imagined = real = 0.0
    for k, t in enumerate(range(context, length), start=1):
        state = twin.imagine_step(state, sub["prev_action"][:, t])
        feat = state.features()
        error = (twin.decode(feat, codebook, positions) - sub["full"][:, t]).pow(2).sum(-1).mean()
        if k in (1, 2, 4, 8, 16):
            out[f"twin/open_loop_{k}"] = error.item()
        imagined = imagined + gamma ** (k - 1) * twin.reward(feat)
        real = real + gamma ** (k - 1) * sub["reward_in"][:, t]
    out["twin/return_gap"] = (imagined - real).abs().mean().item()
    return out
