"""Does the twin foresee the events that decide an episode? Diagnostics on a replayed batch.

An episode of the paper's task is decided by one ±10 event (collision or success), so a twin
whose mean reward error looks small can still never predict a collision. Every figure here is
split by event type or measured open loop, k slots ahead of what was filtered:

- ``twin/reward_event_mse`` and ``twin/reward_plain_mse``: (r̂ − r)² of the posterior's reward
  head at event slots (|r| ≥ 5: a collision or a success) and at every other slot;
  ``twin/reward_at_collision`` and ``twin/reward_at_success``: the mean r̂ at each kind of
  event slot (r ≤ −5 and r ≥ 5), which says which of the two the head misses.
- ``twin/collision_auc_k``: filter up to slot t − k, imagine k prior steps with the replayed
  actions, and rank slots by −r̂_t; the rank AUC of "slot t is a collision" (r ≤ −5) against
  every other slot of the same episode. 0.5 is chance; a twin that foresees crashes k slots
  ahead scores near 1.
- ``twin/code_accuracy_k``: the fraction of image positions whose decoded code, k imagined
  slots ahead, is the codebook entry that was really observed there (the most probable one of
  ``decoder=code``, or the entry nearest the regressed vector);
  ``twin/code_accuracy_0`` decodes the posterior itself (what the decoder can rebuild of the
  slot it has just filtered).
- ``twin/code_persistence_k``: the same fraction for the trivial forecast "the code at slot
  t − k stays", the baseline that says how fast the view changes.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from .events import event_classes
from .rssm import RSSM, TwinState


def rank_auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """P(score of a positive > score of a negative), ties counted half; NaN without both."""
    from scipy.stats import rankdata

    labels = np.asarray(labels, bool)
    n_pos, n_neg = int(labels.sum()), int((~labels).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    ranks = rankdata(scores)
    return float((ranks[labels].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def _imagine_ahead(twin: RSSM, states: list[TwinState], prev_action: Tensor, k: int):
    """States k prior steps after each filtered state t − k, for t = k..T−1: (B, T − k, ...)."""
    h = torch.stack([s.h for s in states[:-k]], 1).flatten(0, 1)
    u = torch.stack([s.u for s in states[:-k]], 1).flatten(0, 1)
    state, length = TwinState(h, u), len(states)
    b = prev_action.shape[0]
    for j in range(1, k + 1):  # a_{t−k+j−1} is prev_action[:, t−k+j]
        action = prev_action[:, j:length - k + j].flatten(0, 1)
        state = twin.imagine_step(state, action)
    return state.features().unflatten(0, (b, length - k))


def _inside(first: Tensor, k: int) -> Tensor:
    """(B, T − k) True where slots t − k + 1..t hold no episode start (one episode throughout)."""
    starts = first.to(torch.int64).cumsum(1)
    return (starts[:, k:] - starts[:, :-k]) == 0


@torch.no_grad()
def event_diagnostics(twin: RSSM, batch: dict[str, Tensor], states: list[TwinState],
                      codebook: Tensor, positions: Tensor,
                      horizons: tuple[int, ...] = (1, 4, 16)) -> dict[str, float]:
    """The module docstring's figures on one batch (``twin_loss``'s batch and states); a figure
    the batch cannot define (no event slot, no crash k slots after a filtered slot) is left out,
    so every logged value is finite."""
    reward = batch["reward_in"]
    valid = ~batch["first"].bool()
    feats = torch.stack([s.features() for s in states], 1)
    predicted = twin.reward(feats)
    error = (predicted - reward).pow(2)
    classes = event_classes(reward)
    event = valid & (classes > 0)
    out = {"twin/reward_event_mse": float(error[event].mean()) if bool(event.any())
           else float("nan"),
           "twin/reward_plain_mse": float(error[valid & ~event].mean())}
    for name, code in (("collision", 1), ("success", 2)):
        kind = valid & (classes == code)
        out[f"twin/reward_at_{name}"] = float(predicted[kind].mean()) if bool(kind.any()) \
            else float("nan")
    n = positions.shape[0]
    truth = batch["codes"] if "codes" in batch else \
        _codes(batch["full"][..., :n, :], codebook, positions)
    posterior = twin.predicted_codes(feats, codebook, positions) == truth
    out["twin/code_accuracy_0"] = float(posterior.float().mean(-1)[valid].mean())
    for k in horizons:
        if k >= len(states):
            continue
        ahead = _imagine_ahead(twin, states, batch["prev_action"], k)
        keep = _inside(batch["first"], k) & valid[:, k:]
        crash = (classes[:, k:] == 1) & keep
        scores = -twin.reward(ahead)[keep].float().cpu().numpy()
        out[f"twin/collision_auc_{k}"] = rank_auc(scores, crash[keep].cpu().numpy())
        decoded = twin.predicted_codes(ahead, codebook, positions)
        hits = (decoded == truth[:, k:]).float().mean(-1)
        same = (truth[:, :-k] == truth[:, k:]).float().mean(-1)
        out[f"twin/code_accuracy_{k}"] = float(hits[keep].mean()) if bool(keep.any()) \
            else float("nan")
        out[f"twin/code_persistence_{k}"] = float(same[keep].mean()) if bool(keep.any()) \
            else float("nan")
    return {k: v for k, v in out.items() if np.isfinite(v)}


def _codes(vectors: Tensor, codebook: Tensor, positions: Tensor) -> Tensor:
    """Nearest codebook entry of each (..., N, D) server-side vector e_k + p_n."""
    content = (vectors - positions).flatten(0, -2)
    distance = torch.cdist(content.float(), codebook.float())
    return distance.min(-1).indices.reshape(vectors.shape[:-1])
