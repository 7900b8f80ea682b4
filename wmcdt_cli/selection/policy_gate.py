"""The gate as a stochastic policy, for the baselines (selector ``policy``; docs/methods.md).

    b_{t,n} ~ Bernoulli(σ(s_{t,n}))   independently for the N tokens
    B_t = the sampled tokens, truncated to U_t in an order drawn independently of the gate

The truncation order is a fresh uniform permutation, so given the sample b_t, what is sent
does not depend on the gate's parameters ϖ. The sample b_t is then the policy's action and
the channel, the budget and the world are its environment, which makes the score-function
gradient ∇_ϖ log π(b_t | z_t) · Â_t an unbiased estimate of ∇_ϖ E[Σ γ^t (r_t − α ℓ_t)]; a
truncation by p itself (TopM) would make what is sent depend on ϖ and bias it.
At evaluation (no sampling) the gate sends its K most probable tokens, K = round(Σ_n p_n) the
expected size of its sample, within the budget. WM-CDT's rule TopM ∩ {p > ½} would send nothing
from a gate whose p are all below ½, although its samples hold Σ p tokens on average.
"""

from __future__ import annotations

import numpy as np
import torch.nn.functional as F
from torch import Tensor

from .budget import fit_budget, fit_budget_many

KIND = "policy"
DESCRIPTION = "the gate's Bernoulli choices truncated to the budget, trained by the method's " \
              "own policy gradient (baselines)"


def sample_selection(probabilities: np.ndarray, lengths: np.ndarray, budget_bits: int,
                     rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(b, mask): the Bernoulli sample b (N,) and the sent subset, b truncated to the budget
    in a uniformly random order."""
    p = np.asarray(probabilities, np.float64)
    sampled = (rng.random(p.shape[0]) < p).astype(np.int8)
    order = np.where(sampled == 1, rng.random(p.shape[0]), -np.inf)
    return sampled, fit_budget(order, lengths, budget_bits)


def sample_selections(probabilities: np.ndarray, lengths: np.ndarray, budget_bits: int,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``sample_selection`` for the K rows of (K, N) ``probabilities`` in one pass: (K, N)
    samples and masks, with the same draws as K calls in row order (each call takes N uniforms
    for b, then N for the order, and ``Generator.random`` fills an array in that order)."""
    p = np.asarray(probabilities, np.float64)
    draws = rng.random((p.shape[0], 2, p.shape[1]))
    sampled = (draws[:, 0] < p).astype(np.int8)
    order = np.where(sampled == 1, draws[:, 1], -np.inf)
    return sampled, fit_budget_many(order, lengths, budget_bits)


def expected_count_topk(probabilities: np.ndarray, lengths: np.ndarray, budget_bits: int,
                        header_bits: int = 0) -> np.ndarray:
    """The deterministic choice: the round(Σ p) most probable tokens that fit the budget."""
    p = np.asarray(probabilities, np.float64)
    return fit_budget(p, lengths, budget_bits, header_bits, limit=int(round(p.sum())))


def bernoulli_log_prob(logits: Tensor, sampled: Tensor) -> Tensor:
    """log π(b | z) = Σ_n [b_n log p_n + (1 − b_n) log(1 − p_n)]: (..., N) → (...)."""
    return -F.binary_cross_entropy_with_logits(logits, sampled.to(logits.dtype),
                                               reduction="none").sum(-1)


def bernoulli_entropy(logits: Tensor) -> Tensor:
    """H[π(· | z)] = Σ_n H[Bernoulli(p_n)]: (..., N) → (...)."""
    p = logits.sigmoid()
    return (F.softplus(logits) - p * logits).sum(-1)
