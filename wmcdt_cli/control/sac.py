"""Soft actor-critic (Haarnoja et al. 2018), the policy optimiser of MBPO, as plain functions.

Each loss returns its tensor; the networks are passed in, no state is kept here. What a
learner logs it computes itself, on the updates it logs (a float per metric is a sync and a
handful of small ops, every update).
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


class CriticEnsemble(nn.Module):
    """M critics (z, a) → (M, B) as one network: each layer's M weight matrices are stacked, so
    the M MLPs run as one batched matrix product per layer instead of M small ones (MBPO's
    reward pair Q₁, Q₂ and cost pair C₁, C₂ are its M = 4 members).

    Each member starts as ``nn.Linear`` layers would (uniform in ±1/√fan_in); ``weights[l]`` is
    (M, fan_in, fan_out) and ``biases[l]`` (M, 1, fan_out).
    """

    def __init__(self, members: int, obs_dim: int, action_dim: int, hidden: int):
        super().__init__()
        self.obs_dim, dims = obs_dim, [obs_dim + action_dim, hidden, hidden, 1]
        layers = [[nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:], strict=True)]
                  for _ in range(members)]
        self.weights = nn.ParameterList(
            nn.Parameter(torch.stack([m[i].weight.detach().T for m in layers]))
            for i in range(3))
        self.biases = nn.ParameterList(
            nn.Parameter(torch.stack([m[i].bias.detach()[None] for m in layers]))
            for i in range(3))

    def forward(self, z: Tensor, a: Tensor, frozen: bool = False,
                members: int | None = None) -> Tensor:
        """(B, obs) states and (B, act) actions, shared by all members → (M, B) estimates, or
        the first ``members`` of them only where given (with ``frozen``).

        ``frozen``: the weights as constants, so gradients reach ``a`` alone (the actor's step);
        the first layer is then split as W_z z + W_a a, and its backward pass is a product with
        the action's few columns instead of all of [z, a].
        """
        params = (*self.weights, *self.biases)
        if frozen:
            w1, w2, w3, b1, b2, b3 = (t.detach()[:members] for t in params)
            h = torch.baddbmm(b1, z.expand(len(w1), -1, -1), w1[:, :self.obs_dim])
            h = h + torch.bmm(a.expand(len(w1), -1, -1), w1[:, self.obs_dim:])
        else:
            w1, w2, w3, b1, b2, b3 = params
            h = torch.baddbmm(b1, torch.cat([z, a], dim=-1).expand(len(w1), -1, -1), w1)
        h = torch.baddbmm(b2, h.relu(), w2).relu()
        return torch.baddbmm(b3, h, w3).squeeze(-1)


def soft_q_target(reward: Tensor, done: Tensor, next_q1: Tensor, next_q2: Tensor,
                  next_log_prob: Tensor, gamma: float, temperature: float) -> Tensor:
    """y = r + γ (1 − d) [min(Q̄₁, Q̄₂)(z', a') − τ log π(a'|z')],  a' ~ π(·|z') (SAC eq. 3)."""
    soft = torch.min(next_q1, next_q2) - temperature * next_log_prob
    return reward + gamma * (1.0 - done) * soft


def sac_critic_loss(q: Tensor, target: Tensor) -> Tensor:
    """½ Σ_m E[(Q_m − y_m)²] over (M, B) estimates and their (M, B) targets, y constants: for
    one twin pair with one target, ½ E[(Q₁ − y)²] + ½ E[(Q₂ − y)²]."""
    return 0.5 * (q - target.detach()).pow(2).mean(-1).sum()


def cost_q_target(cost: Tensor, done: Tensor, next_c1: Tensor, next_c2: Tensor,
                  gamma: float) -> Tensor:
    """y_c = c + γ (1 − d) max(C̄₁, C̄₂)(z', a'): the cost critic's target, pessimistic (the
    larger estimate) as the reward critic's min is."""
    return cost + gamma * (1.0 - done) * torch.max(next_c1, next_c2)


def sac_actor_loss(value: Tensor, log_prob: Tensor, temperature: float) -> Tensor:
    """E[τ log π(a|z) − Q(z, a)], a ~ π(·|z) reparameterised (SAC eq. 7); ``value`` is the
    critic's estimate at (z, a), e.g. min(Q₁, Q₂) − α max(C₁, C₂) for a shaped objective."""
    return (temperature * log_prob - value).mean()


def temperature_grad(log_prob: Tensor, target_entropy: float) -> Tensor:
    """∂/∂ log τ of −E[log τ (log π(a|z) + H̄)] (SAC v2, eq. 18), in closed form: the loss is
    linear in log τ, so its gradient −E[log π + H̄] needs no backward pass. Descending it
    raises τ while the entropy is below H̄."""
    return -(log_prob.detach() + target_entropy).mean()


@torch.no_grad()
def polyak(target: nn.Module, source: nn.Module, rate: float) -> None:
    """θ̄ ← (1 − ρ) θ̄ + ρ θ, all tensors in one multi-tensor call."""
    torch._foreach_lerp_(list(target.parameters()), list(source.parameters()), rate)
