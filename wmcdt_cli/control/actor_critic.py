"""Actor π²_θ and critic V_ψ on the twin state [h, u], trained in imagination (DESIGN 3.5).

The actor's gradient is taken through the twin's differentiable dynamics and reward head
(DreamerV1/2 for continuous actions), on λ-returns of the shaped reward r̃ = r̂ − α ℓ(c)
(paper eq. sr), normalised by DreamerV3's percentile return scale; the critic regresses the
λ-returns computed with a slow (EMA) copy of itself.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ..twin import RSSM, TwinState
from .returns import lambda_return, replay_lambda_return

# SiLU, not ELU: ELU's expm1 cost 3.6x SiLU per element on CPU, 18 % of an update
# (docs/performance.md); both are smooth, so the dynamics gradients keep their shape.
Activation = nn.SiLU


@dataclass(frozen=True)
class ControlParams:
    """Imagination actor-critic settings (paper Table II: H = 10, λ = 0.95, hidden 128)."""

    horizon: int = 10
    lam: float = 0.95
    hidden_dim: int = 128
    entropy: float = 1e-3  # β of the (squashed) entropy bonus, on normalised returns
    mean_regulariser: float = 1e-3  # c of c·E[μ²] on the pre-tanh mean (SAC's mean_reg)
    min_std: float = 0.1
    max_std: float = 1.0
    critic_ema: float = 0.02  # per update, slow critic ← (1 − τ) slow + τ critic
    scale_rate: float = 0.01  # EMA rate of the P95 − P5 return range

    def __post_init__(self):
        if self.horizon < 1 or not 0 <= self.lam <= 1 or self.entropy < 0:
            raise ValueError("control needs horizon >= 1, 0 <= lam <= 1, entropy >= 0")
        if not 0 < self.min_std <= self.max_std:
            raise ValueError("control needs 0 < min_std <= max_std")


def _mlp(n_in: int, hidden: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, hidden), nn.LayerNorm(hidden), Activation(),
                         nn.Linear(hidden, hidden), nn.LayerNorm(hidden), Activation(),
                         nn.Linear(hidden, n_out))


class Actor(nn.Module):
    """tanh-Gaussian policy over the 3 normalised action dimensions."""

    def __init__(self, feature_dim: int, action_dim: int, params: ControlParams):
        super().__init__()
        self.net = _mlp(feature_dim, params.hidden_dim, 2 * action_dim)
        self.min_std, self.max_std = params.min_std, params.max_std

    def forward(self, features: Tensor) -> tuple[Tensor, Tensor]:
        """(pre-tanh mean, std), std in [min_std, max_std]."""
        mean, raw = self.net(features).float().chunk(2, dim=-1)  # fp32 under bf16 autocast:
        # tanh rounds to ±1 in bf16, and the squashed entropy's log(1 − a²) to −inf
        std = self.min_std + (self.max_std - self.min_std) * torch.sigmoid(raw + 2.0)
        return mean, std

    def action(self, features: Tensor, noise: Tensor | None = None,
               deterministic: bool = False) -> tuple[Tensor, Tensor]:
        """(a = tanh(μ + σ ε), σ); reparameterised, ε given → common random numbers."""
        mean, std = self(features)
        if deterministic:
            return torch.tanh(mean), std
        eps = torch.randn_like(mean) if noise is None else noise
        return torch.tanh(mean + std * eps), std


def gaussian_entropy(std: Tensor) -> Tensor:
    """Entropy of the pre-tanh Gaussian, summed over action dimensions."""
    return (0.5 * math.log(2 * math.pi * math.e) + std.log()).sum(-1)


def squashed_entropy(std: Tensor, action: Tensor) -> Tensor:
    """One-sample entropy of a = tanh(u): H(u) + Σ log(1 − a²) (the change of variables).

    The Gaussian's entropy alone does not see the squashing; this one falls steeply as an
    action nears ±1, so the bonus keeps the policy out of tanh saturation, where neither the
    dynamics gradient nor exploration can move it (we saw a policy parked at v_f = 0,
    v_z = −3 m/s, ω = +1 rad/s, spinning on the floor, for thousands of steps).
    """
    return gaussian_entropy(std) + torch.log1p(-action.pow(2) + 1e-6).sum(-1)


class Critic(nn.Module):
    def __init__(self, feature_dim: int, params: ControlParams):
        super().__init__()
        self.net = _mlp(feature_dim, params.hidden_dim, 1)

    def forward(self, features: Tensor) -> Tensor:
        return self.net(features).float().squeeze(-1)


class ReturnScale(nn.Module):
    """max(1, EMA of the P95 − P5 range of λ-returns) (DreamerV3 ``retnorm``); a buffer, so it
    is saved with the checkpoint."""

    def __init__(self, rate: float):
        super().__init__()
        self.rate = rate
        self.register_buffer("range", torch.zeros(()))

    def update(self, returns: Tensor) -> Tensor:
        flat = returns.detach().flatten()
        spread = torch.quantile(flat, 0.95) - torch.quantile(flat, 0.05)
        self.range.mul_(1 - self.rate).add_(self.rate * spread)
        return self.range.clamp(min=1.0)


def imagine(twin: RSSM, actor: Actor, start: TwinState, horizon: int,
            action_noise: Tensor | None = None, state_noise: Tensor | None = None):
    """Roll the prior forward ``horizon`` steps under π² from ``start``.

    Returns features (H+1, B, F) of s_0..s_H, actions (H, B, A) and the actor's σ (H, B, A).
    ``action_noise`` (H, B, A) and ``state_noise`` (H, B, stoch) fix the randomness, so that
    rollouts from different counterfactual starts share it (common random numbers).
    """
    feats, actions, stds, state = [start.features()], [], [], start
    for tau in range(horizon):
        action, std = actor.action(feats[-1], None if action_noise is None else action_noise[tau])
        state = twin.imagine_step(state, action, None if state_noise is None else state_noise[tau])
        feats.append(state.features())
        actions.append(action)
        stds.append(std)
    return torch.stack(feats), torch.stack(actions), torch.stack(stds)


class ImaginationAC(nn.Module):
    """Actor, critic, slow critic and return scale, with the losses of one update."""

    def __init__(self, feature_dim: int, action_dim: int, params: ControlParams):
        super().__init__()
        self.params = params
        self.actor = Actor(feature_dim, action_dim, params)
        self.critic = Critic(feature_dim, params)
        self.slow_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.scale = ReturnScale(params.scale_rate)

    def losses(self, twin: RSSM, start: TwinState, start_cont: Tensor, gamma: float,
               alpha: float, bits: Callable[[Tensor], Tensor], rollout: dict | None = None):
        """(actor loss, critic loss, metrics) on rollouts from posterior states ``start``.

        ``bits(features)`` is ℓ of the slot a state stands for: what the current selector would
        send for the tokens the twin decodes there, called only while α ≠ 0 (ℓ is computed
        without gradient, so at α = 0 it changes nothing). ``start_cont`` (B,) is 0 for a terminal
        start slot, whose rollout carries no weight. A ``rollout`` dict receives the detached
        features, task rewards r̂, continues and weights, for a learner's other value heads.
        """
        p = self.params
        feats, actions, stds = imagine(twin, self.actor, start, p.horizon)
        # Kept near the responsive range of tanh: a saturated action has no gradient left.
        mean_penalty = self.actor(feats[:-1].detach())[0].pow(2).mean()
        after = feats[1:]
        reward = twin.reward(after).float()  # the return's arithmetic in fp32 under autocast
        shaped, cost = reward, None
        if alpha != 0:  # at α = 0 the price term is zero: ℓ (decode + gate) is not computed
            with torch.no_grad():
                cost = bits(after)
            shaped = reward - alpha * cost
        cont = torch.sigmoid(twin.continue_logit(after).float())
        values = self.slow_critic(feats)
        returns = lambda_return(shaped, values, cont, gamma, p.lam)
        weight = torch.cumprod(torch.cat([start_cont[None], cont[:-1]]), 0).detach()
        if rollout is not None:
            rollout.update(feats=feats.detach(), reward=reward.detach(), cont=cont.detach(),
                           weight=weight)
        scale = self.scale.update(returns)
        entropy = squashed_entropy(stds, actions)
        actor_loss = -(weight * (returns / scale + p.entropy * entropy)).mean() + \
            p.mean_regulariser * mean_penalty
        value = self.critic(feats[:-1].detach())
        critic_loss = 0.5 * (weight * (value - returns.detach()).pow(2)).mean()
        metrics = {"control/actor": actor_loss.item(), "control/critic": critic_loss.item(),
                   "control/imagined_reward": reward.mean().item(),
                   "control/lambda_return": returns.mean().item(),
                   "control/entropy": entropy.mean().item(), "control/return_scale": float(scale)}
        if cost is not None:
            metrics["control/imagined_bits"] = cost.mean().item()
        return actor_loss, critic_loss, metrics

    def replay_value_loss(self, feats: Tensor, rewards: Tensor, continues: Tensor,
                          firsts: Tensor, gamma: float) -> tuple[Tensor, dict[str, float]]:
        """(critic loss, metrics) on real replayed slots: the critic's squared error to the
        λ-returns of the real rewards along the window, bootstrapped by the slow critic
        (``control.replay_lambda_return``; DreamerV3's replay value loss).

        The imagined λ-returns see a crash only where the twin's prior foresees it; these
        targets hold every real crash, on the posterior states, which have read the tokens.
        ``feats`` (T, B, F) are the filtered states of the twin's batch; ``rewards`` (T, B)
        the rewards of the transitions into each slot, already shaped like the imagined ones;
        ``continues`` and ``firsts`` (T, B).
        """
        feats = feats.detach()
        with torch.no_grad():
            returns, weight = replay_lambda_return(rewards, self.slow_critic(feats), continues,
                                                   firsts, gamma, self.params.lam)
        value = self.critic(feats[:-1])
        loss = 0.5 * (weight * (value - returns).pow(2)).mean()
        return loss, {"control/replay_value": loss.item(),
                      "control/replay_return": float((weight * returns).sum() /
                                                     weight.sum().clamp(min=1.0))}

    @torch.no_grad()
    def update_slow_critic(self) -> None:
        tau = self.params.critic_ema
        for slow, fast in zip(self.slow_critic.parameters(), self.critic.parameters(),
                              strict=True):
            slow.mul_(1 - tau).add_(tau * fast)


__all__ = ["Actor", "ControlParams", "Critic", "ImaginationAC", "ReturnScale",
           "gaussian_entropy", "imagine", "squashed_entropy"]
