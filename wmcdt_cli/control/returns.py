"""Returns as pure functions over arrays (paper Sec. IV-D); time is the leading axis."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor


def discounted_return(rewards: Tensor, gamma: float) -> Tensor:
    """Σ_{τ=0}^{H−1} γ^τ r_τ over the leading axis: (H, ...) → (...).

    This is the twin's imagined return Q̂_t(B) of paper Sec. IV-E for an H-step rollout.
    """
    discounts = gamma ** torch.arange(rewards.shape[0], dtype=rewards.dtype)
    return torch.tensordot(discounts, rewards, dims=([0], [0]))


def lambda_return(rewards: Tensor, values: Tensor, continues: Tensor, gamma: float,
                  lam: float) -> Tensor:
    """λ-returns of paper eq. (lambda-return), computed backwards over an imagined rollout.

        R^λ_τ = r_τ + γ c_{τ+1} [(1 − λ) V(s_{τ+1}) + λ R^λ_{τ+1}],   R^λ_H = V(s_H)

    ``rewards`` (H, ...) r_0..r_{H−1}; ``values`` (H+1, ...) V(s_0)..V(s_H); ``continues``
    (H, ...) c_1..c_H, the probability that s_{τ+1} is not terminal. Returns (H, ...).
    λ = 1 gives the bootstrapped Monte-Carlo return Σ γ^k r_k + γ^H V(s_H); λ = 0 the one-step
    TD target r_τ + γ c V(s_{τ+1}).
    """
    horizon = rewards.shape[0]
    if values.shape[0] != horizon + 1 or continues.shape[0] != horizon:
        raise ValueError("lambda_return needs values of length H+1 and continues of length H")
    out, next_return = [], values[-1]
    for tau in reversed(range(horizon)):
        next_return = rewards[tau] + gamma * continues[tau] * (
            (1 - lam) * values[tau + 1] + lam * next_return)
        out.append(next_return)
    return torch.stack(out[::-1])


def replay_lambda_return(rewards: Tensor, values: Tensor, continues: Tensor, firsts: Tensor,
                         gamma: float, lam: float) -> tuple[Tensor, Tensor]:
    """λ-returns along a replayed window of real slots (DreamerV3's replay value loss).

        R_t = r_{t+1} + γ c_{t+1} [(1 − λ) V(s_{t+1}) + λ R_{t+1}],   R_{T−1} = V(s_{T−1})

    the recursion of ``lambda_return`` on the real rewards and continues, except where slot t+1
    opens another episode (f_{t+1}): there is no transition from t inside the window, so
    R_t = V(s_t) and the recursion restarts. ``rewards`` (T, ...) r_t, the real reward of the
    transition into slot t (the replay's r_{t−1} stored at t); ``values`` V(s_t); ``continues``
    c_t (0 at a terminal slot); ``firsts`` f_t; all (T, ...). Returns R (T−1, ...) for
    t = 0..T−2 and the weights c_t (1 − f_{t+1}) of the slots whose target holds at least one
    real transition.
    """
    if not rewards.shape == values.shape == continues.shape == firsts.shape:
        raise ValueError("replay_lambda_return needs rewards, values, continues and firsts of "
                         "one shape (T, ...)")
    inside = 1.0 - firsts[1:].to(values.dtype)
    out, next_return = [], values[-1]
    for t in reversed(range(rewards.shape[0] - 1)):
        target = rewards[t + 1] + gamma * continues[t + 1] * (
            (1 - lam) * values[t + 1] + lam * next_return)
        next_return = torch.where(inside[t] > 0, target, values[t])
        out.append(next_return)
    return torch.stack(out[::-1]), continues[:-1] * inside


def dinkelbach_price(discounted_returns, discounted_bits, eps: float = 1e-6) -> float:
    """α ← max(0, R̂ / (Ĉ + ε)) (paper Sec. IV-D, Theorem 1) from the latest real episodes:
    ``discounted_returns`` Σ γ^t r_t and ``discounted_bits`` Σ γ^t ℓ(c_t) (bits), one per
    episode; R̂ and Ĉ are their means, so α is in return units per bit."""
    returns = torch.as_tensor(discounted_returns, dtype=torch.float64)
    bits = torch.as_tensor(discounted_bits, dtype=torch.float64)
    if returns.numel() == 0:
        raise ValueError("dinkelbach_price needs at least one episode")
    return max(0.0, float(returns.mean() / (bits.mean() + eps)))


def gae(rewards: np.ndarray, values: np.ndarray, next_values: np.ndarray,
        terminated: np.ndarray, ends: np.ndarray, gamma: float, lam: float) -> np.ndarray:
    """Generalised advantage estimates over one rollout (Schulman et al. 2016, eq. 16).

        δ_t = r_t + γ (1 − d_t) V(s_{t+1}) − V(s_t)
        Â_t = δ_t + γ λ (1 − e_t) Â_{t+1},        Â after the rollout's last slot = 0

    ``rewards``, ``values`` V(s_t), ``next_values`` V(s_{t+1}), ``terminated`` d_t (the world
    ended: no bootstrap) and ``ends`` e_t (the episode ended at t, terminated or truncated: the
    recursion restarts) are (T,) arrays in rollout order. A truncated slot (e_t = 1, d_t = 0)
    still bootstraps from V(s_{t+1}), so a time limit is not mistaken for a terminal state.
    Returns Â (T,); the critic's target is Â + V. λ = 1 gives the bootstrapped Monte-Carlo
    advantage, λ = 0 the one-step TD error.
    """
    rewards, values = np.asarray(rewards, np.float64), np.asarray(values, np.float64)
    delta = rewards + gamma * (1.0 - np.asarray(terminated, np.float64)) * next_values - values
    carry = 1.0 - np.asarray(ends, np.float64)
    out, running = np.zeros_like(delta), 0.0
    for t in reversed(range(len(delta))):
        running = delta[t] + gamma * lam * carry[t] * running
        out[t] = running
    return out
