"""Decision-time planning over the twin: MPPI on imagined task returns (TD-MPC2's planner).

The actor π² acts from the belief alone; the planner also asks the twin what each candidate
action sequence leads to. From the belief s_t it imagines ``samples`` sequences of H actions
(``policy_samples`` of them rollouts of π² itself, the rest Gaussian around a mean that starts
at π²'s own deterministic rollout), scores each by its imagined task return, and refits the
mean and spread to the ``elites`` best, weighted by exp(temperature · (G − max G)), for
``iterations`` rounds. The action sent is the first of the final mean.

The score is the task return, not the shaped one: the price α ℓ of what the UAV will send
hardly depends on how it flies, but a shaped score makes a crash look cheap (it also ends the
bits the UAV pays for). The twin's latent is rolled at its mean (no state noise): one
prediction per candidate, and the same plan for the same belief.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ..twin import RSSM, TwinState
from .actor_critic import Actor, imagine
from .returns import lambda_return


@dataclass(frozen=True)
class PlanParams:
    """MPPI settings (TD-MPC2: 512 samples, 24 of them the policy's, 64 elites, 6 rounds)."""

    samples: int = 0  # action sequences per round; 0: no planning, π²'s mean acts
    policy_samples: int = 16  # of them, sampled rollouts of π²
    elites: int = 32
    iterations: int = 4
    temperature: float = 0.5  # per unit of imagined return
    init_std: float = 0.5  # spread of the first round around π²'s rollout, in action units
    min_std: float = 0.05

    def __post_init__(self):
        if self.samples < 0 or self.iterations < 1 or self.temperature < 0:
            raise ValueError("plan needs samples >= 0, iterations >= 1 and temperature >= 0")
        if self.samples and not 0 <= self.policy_samples < self.samples:
            raise ValueError("plan needs 0 <= policy_samples < samples")
        if self.samples and not 1 <= self.elites <= self.samples:
            raise ValueError("plan needs 1 <= elites <= samples")
        if not 0 < self.min_std <= self.init_std:
            raise ValueError("plan needs 0 < min_std <= init_std")


def sequence_returns(twin: RSSM, value: nn.Module, start: TwinState, actions: Tensor,
                     gamma: float) -> Tensor:
    """Imagined task return of each action sequence (paper eq. lambda-return at λ = 1):

        G = Σ_τ γ^τ (Π_{k≤τ} ĉ_k) r̂_{τ+1} + γ^H (Π_k ĉ_k) V(s_H)

    ``start`` (B) states, ``actions`` (H, B, A) in [−1, 1]; the prior is rolled at its mean.
    Returns (B,)."""
    feats, state = [start.features()], start
    zeros = start.u.new_zeros(start.u.shape)
    for action in actions:
        state = twin.imagine_step(state, action, zeros)
        feats.append(state.features())
    after = torch.stack(feats[1:])
    reward = twin.reward(after).float()
    cont = torch.sigmoid(twin.continue_logit(after).float())
    # at λ = 1 only V(s_H) enters the return: the critic runs on the last state alone
    values = reward.new_zeros((len(feats), *reward.shape[1:]))
    values[-1] = value(feats[-1]).float()
    return lambda_return(reward, values, cont, gamma, 1.0)[0]


def plan(twin: RSSM, actor: Actor, value: nn.Module, start: TwinState, horizon: int,
         gamma: float, params: PlanParams, noise: Tensor) -> Tensor:
    """The planned first action (B, A) for each belief of ``start`` (B).

    ``noise`` (B, iterations, samples, H, A): standard normals that the caller draws from each
    episode's own generator, so that a plan does not depend on which episodes share a batch.
    Round 0's first ``policy_samples`` rows drive π²'s sampled rollouts (kept in every round);
    the other rows of each round, the Gaussian candidates."""
    b, n, p, k = start.h.shape[0], params.samples, params.policy_samples, params.elites
    a = noise.shape[-1]
    many = _repeat(start, n)
    mean = _rollout_actions(twin, actor, start, noise.new_zeros((b, 1, horizon, a)))[:, 0]
    policy = _rollout_actions(twin, actor, start, noise[:, 0, :p])  # (B, p, H, A)
    std = torch.full_like(mean, params.init_std)
    for it in range(params.iterations):
        sampled = (mean[:, None] + std[:, None] * noise[:, it, p:]).clamp(-1, 1)
        candidates = torch.cat([policy, sampled], 1)  # (B, n, H, A)
        flat = candidates.flatten(0, 1).transpose(0, 1)  # (H, B·n, A)
        score = sequence_returns(twin, value, many, flat, gamma).view(b, n)
        top, idx = score.topk(k, dim=1)
        elite = candidates.gather(1, idx[:, :, None, None].expand(-1, -1, horizon, a))
        weight = torch.softmax(params.temperature * (top - top[:, :1]), 1)[:, :, None, None]
        mean = (weight * elite).sum(1)
        std = (weight * (elite - mean[:, None]).pow(2)).sum(1).sqrt().clamp(min=params.min_std)
    return mean[:, 0]


def _repeat(state: TwinState, n: int) -> TwinState:
    """Each belief of ``state`` (B) ``n`` times in a row: (B·n), candidate-major per belief."""
    return TwinState(state.h.repeat_interleave(n, 0), state.u.repeat_interleave(n, 0))


def _rollout_actions(twin: RSSM, actor: Actor, start: TwinState, eps: Tensor) -> Tensor:
    """The actions of π²'s rollouts from each belief, one per row of ``eps`` (B, m, H, A) (zero
    rows: its deterministic rollout), the prior at its mean: (B, m, H, A)."""
    b, m, horizon, a = eps.shape
    if m == 0:
        return eps
    many = _repeat(start, m)
    zeros = start.u.new_zeros((horizon, b * m, start.u.shape[-1]))
    _, actions, _ = imagine(twin, actor, many, horizon, eps.flatten(0, 1).transpose(0, 1), zeros)
    return actions.transpose(0, 1).reshape(b, m, horizon, a)
