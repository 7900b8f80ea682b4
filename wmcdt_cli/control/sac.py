"""Soft actor-critic (Haarnoja et al. 2018), the policy optimiser of MBPO, as plain functions.

Each loss returns ``(loss, metrics)``; the networks are passed in, no state is kept here.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class SquashedGaussianActor(nn.Module):
    """π(a|z): a = tanh(u), u ~ N(μ(z), σ(z)²), log σ bounded to [−5, 2]."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(obs_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden),
                                 nn.ReLU(), nn.Linear(hidden, 2 * action_dim))

    def forward(self, z: Tensor, noise: Tensor | None = None,
                deterministic: bool = False) -> tuple[Tensor, Tensor]:
        """(action in (−1, 1), log π(action | z)); ``noise`` ε ~ N(0, I) makes it reproducible."""
        mean, log_std = self.net(z).chunk(2, dim=-1)
        log_std = log_std.clamp(-5.0, 2.0)
        if deterministic:
            return torch.tanh(mean), torch.zeros(z.shape[:-1])
        eps = torch.randn_like(mean) if noise is None else noise
        u = mean + log_std.exp() * eps
        normal = (-0.5 * eps.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        # log|det ∂tanh/∂u| = Σ 2 (log 2 − u − softplus(−2u)), the stable form
        jacobian = (2 * (math.log(2.0) - u - F.softplus(-2 * u))).sum(-1)
        return torch.tanh(u), normal - jacobian


class TwinQ(nn.Module):
    """Q₁, Q₂ (z, a) → two (B,) estimates (clipped double-Q)."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: int):
        super().__init__()

        def q() -> nn.Sequential:
            return nn.Sequential(nn.Linear(obs_dim + action_dim, hidden), nn.ReLU(),
                                 nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1))

        self.q1, self.q2 = q(), q()

    def forward(self, z: Tensor, a: Tensor) -> tuple[Tensor, Tensor]:
        x = torch.cat([z, a], dim=-1)
        return self.q1(x).squeeze(-1), self.q2(x).squeeze(-1)


def soft_q_target(reward: Tensor, done: Tensor, next_q1: Tensor, next_q2: Tensor,
                  next_log_prob: Tensor, gamma: float, temperature: float) -> Tensor:
    """y = r + γ (1 − d) [min(Q̄₁, Q̄₂)(z', a') − τ log π(a'|z')],  a' ~ π(·|z') (SAC eq. 3)."""
    soft = torch.min(next_q1, next_q2) - temperature * next_log_prob
    return reward + gamma * (1.0 - done) * soft


def sac_critic_loss(q1: Tensor, q2: Tensor, target: Tensor) -> tuple[Tensor, dict[str, float]]:
    """½ E[(Q₁ − y)²] + ½ E[(Q₂ − y)²], y a constant."""
    target = target.detach()
    loss = 0.5 * ((q1 - target).pow(2).mean() + (q2 - target).pow(2).mean())
    return loss, {"train/q_loss": loss.item(), "train/q_mean": q1.mean().item()}


def cost_q_target(cost: Tensor, done: Tensor, next_c1: Tensor, next_c2: Tensor,
                  gamma: float) -> Tensor:
    """y_c = c + γ (1 − d) max(C̄₁, C̄₂)(z', a'): the cost critic's target, pessimistic (the
    larger estimate) as the reward critic's min is."""
    return cost + gamma * (1.0 - done) * torch.max(next_c1, next_c2)


def sac_actor_loss(value: Tensor, log_prob: Tensor,
                   temperature: float) -> tuple[Tensor, dict[str, float]]:
    """E[τ log π(a|z) − Q(z, a)], a ~ π(·|z) reparameterised (SAC eq. 7); ``value`` is the
    critic's estimate at (z, a), e.g. min(Q₁, Q₂) − α max(C₁, C₂) for a shaped objective."""
    loss = (temperature * log_prob - value).mean()
    return loss, {"train/actor_loss": loss.item(), "train/entropy": -log_prob.mean().item()}


def temperature_loss(log_temperature: Tensor, log_prob: Tensor,
                     target_entropy: float) -> tuple[Tensor, dict[str, float]]:
    """−E[log τ (log π(a|z) + H̄)]: raises τ while the entropy is below H̄ (SAC v2, eq. 18)."""
    loss = -(log_temperature * (log_prob.detach() + target_entropy)).mean()
    return loss, {"train/temperature": log_temperature.exp().item()}


@torch.no_grad()
def polyak(target: nn.Module, source: nn.Module, rate: float) -> None:
    """θ̄ ← (1 − ρ) θ̄ + ρ θ."""
    for t, s in zip(target.parameters(), source.parameters(), strict=True):
        t.lerp_(s, rate)
