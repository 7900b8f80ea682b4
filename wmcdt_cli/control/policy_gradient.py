"""Policy-gradient losses of the model-free baselines (A2C, PPO) as plain functions of tensors.

Each returns ``(loss, metrics)``; minimising the loss ascends the method's objective.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


def gaussian_log_prob(action: Tensor, mean: Tensor, log_std: Tensor) -> Tensor:
    """log N(a; μ, diag σ²) summed over the last axis (independent action dimensions)."""
    z = (action - mean) / log_std.exp()
    return (-0.5 * z.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)


def gaussian_entropy_sum(log_std: Tensor) -> Tensor:
    """H[N(μ, diag σ²)] = Σ_i (½ log 2πe + log σ_i)."""
    return (0.5 * math.log(2 * math.pi * math.e) + log_std).sum(-1)


def advantage_actor_critic_loss(log_prob: Tensor, advantages: Tensor, values: Tensor,
                                returns: Tensor, entropy: Tensor, value_coef: float,
                                entropy_coef: float) -> tuple[Tensor, dict[str, float]]:
    """A2C (Mnih et al. 2016): −E[log π(a|s) Â] + c_v E[(V − R̂)²] − c_H E[H[π]].

    ``advantages`` and ``returns`` are constants (GAE Â and Â + V_old).
    """
    policy = -(log_prob * advantages.detach()).mean()
    value = 0.5 * (values - returns.detach()).pow(2).mean()
    loss = policy + value_coef * value - entropy_coef * entropy.mean()
    return loss, {"train/policy_loss": policy.item(), "train/value_loss": value.item(),
                  "train/entropy": entropy.mean().item()}


def ppo_clip_loss(log_prob: Tensor, old_log_prob: Tensor, advantages: Tensor,
                  clip: float) -> tuple[Tensor, dict[str, float]]:
    """The clipped surrogate of PPO (Schulman et al. 2017, eq. 7), negated:

        L = −E[min(ρ Â, clip(ρ, 1 − ε, 1 + ε) Â)],   ρ = π(a|s) / π_old(a|s)

    Metrics: approx-KL by the unbiased k3 estimator E[(ρ − 1) − log ρ] and the fraction of
    samples whose ratio left [1 − ε, 1 + ε].
    """
    log_ratio = log_prob - old_log_prob
    ratio = log_ratio.exp()
    surrogate = torch.min(ratio * advantages, ratio.clamp(1 - clip, 1 + clip) * advantages)
    with torch.no_grad():
        approx_kl = ((ratio - 1) - log_ratio).mean().item()
        clipfrac = ((ratio - 1).abs() > clip).float().mean().item()
    return -surrogate.mean(), {"train/approx_kl": approx_kl, "train/clipfrac": clipfrac}


def clipped_value_loss(values: Tensor, old_values: Tensor, returns: Tensor,
                       clip: float | None) -> Tensor:
    """½ E[max((V − R̂)², (V_old + clip(V − V_old, ±ε) − R̂)²)] (PPO2's value clipping);
    ``clip=None`` gives the plain ½ E[(V − R̂)²]."""
    plain = (values - returns).pow(2)
    if clip is None:
        return 0.5 * plain.mean()
    clipped = old_values + (values - old_values).clamp(-clip, clip)
    return 0.5 * torch.max(plain, (clipped - returns).pow(2)).mean()


def explained_variance(predicted: Tensor, target: Tensor) -> float:
    """1 − Var[R̂ − V] / Var[R̂]: 1 is a perfect critic, 0 no better than a constant (NaN when
    the targets do not vary)."""
    var = target.var()
    if not torch.isfinite(var) or var.item() == 0.0:
        return float("nan")
    return float(1.0 - (target - predicted).var() / var)
