"""The on-policy baselines (paper Sec. V-B; docs/methods.md): ``ac``, ``ac_rrl`` and ``ppo``.

One joint policy per slot, split at the uplink as every method is:

    agent:  b_t ~ π_gate(· | z_t)          Bernoulli per token, truncated to U_t (selector policy)
    server: a_t ~ N(μ_θ(x_t), diag σ²)      σ state-independent; the env clips a_t to [-1, 1]

``x_t`` is what the server can know. ``ac`` and ``ppo`` (feedforward): the set of tokens
received at t, pooled. ``ac_rrl`` (recurrent): h_t = GRU(h_{t−1}, [pool(received_t), a_{t−1}]),
so tokens of earlier slots are remembered. The critic is centralised, as training allows:
V(s_t) reads all N tokens of o_t (and, recurrent, h_{t−1}), which is sound because none of it
depends on the slot's own choices (b_t, a_t). Both parts are trained from real interactions on
the Dinkelbach-shaped reward r_t − α ℓ_t, with log π = log π_gate(b_t) + log π(a_t | x_t).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from ..selection import Gate
from ..semantics import SemanticEncoder
from ..twin import SetEncoder
from .learned import LearnedTokenAgent


@dataclass(frozen=True)
class A2cParams:
    """Advantage actor-critic from real interactions (``ac``, ``ac_rrl``; docs/methods.md)."""

    rollout_steps: int = 64  # env steps per update (one env)
    lr: float = 3e-4
    gae_lambda: float = 0.95
    value_coef: float = 0.5
    entropy_coef: float = 0.0  # of the Gaussian control policy
    gate_entropy_coef: float = 0.0
    max_grad_norm: float = 0.5
    hidden_dim: int = 128
    token_hidden: int = 64
    init_log_std: float = -0.5
    normalize_observations: bool = True  # running mean/std of the token vectors, clipped
    normalize_rewards: bool = True  # by the std of the discounted shaped return, clipped
    clip_observations: float = 10.0
    clip_rewards: float = 10.0
    anneal_lr: bool = False
    price_mode: str = "adaptive"
    price_value: float = 0.0
    price_window: int = 10
    gate_hidden: int = 64
    gate_start_steps: int = 0  # env steps before the gate's log-probability enters the update

    def __post_init__(self):
        if self.gate_start_steps is None:  # null means "a fraction of the run" for wmcdt, mbpo
            raise ValueError("method.gate_start_steps=null (a fraction of the run) is for "
                             "wmcdt and mbpo; give this method a count of env steps, e.g. 0")
        if self.gate_start_steps < 0:
            raise ValueError("gate_start_steps must be >= 0")
        if min(self.rollout_steps, self.hidden_dim, self.token_hidden, self.price_window) < 1:
            raise ValueError("rollout_steps, hidden_dim, token_hidden and price_window must be "
                             ">= 1")
        if not 0.0 <= self.gae_lambda <= 1.0 or self.lr <= 0:
            raise ValueError("gae_lambda must be in [0, 1] and lr positive")


@dataclass(frozen=True)
class PpoParams(A2cParams):
    """Clipped PPO with CleanRL's continuous-action details (``ppo``; docs/methods.md)."""

    rollout_steps: int = 1024
    epochs: int = 10
    minibatches: int = 16
    clip: float = 0.2
    value_clip: float | None = 0.2
    target_kl: float | None = None
    anneal_lr: bool = True
    init_log_std: float = 0.0

    def __post_init__(self):
        super().__post_init__()
        if self.epochs < 1 or not 1 <= self.minibatches <= self.rollout_steps:
            raise ValueError("ppo needs epochs >= 1 and 1 <= minibatches <= rollout_steps")
        if self.clip <= 0:
            raise ValueError("ppo needs clip > 0")


def _orthogonal(layer: nn.Linear, gain: float) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


def _head(n_in: int, hidden: int, n_out: int, gain: float) -> nn.Sequential:
    """A tanh MLP with orthogonal weights (gain √2) and an output layer of gain ``gain``."""
    return nn.Sequential(_orthogonal(nn.Linear(n_in, hidden), np.sqrt(2)), nn.Tanh(),
                         _orthogonal(nn.Linear(hidden, n_out), gain))


class TokenNormalizer(nn.Module):
    """Running mean and variance of token vectors (Chan et al.'s parallel update), saved with
    the model; ``forward`` standardises and clips."""

    def __init__(self, dim: int, clip: float, enabled: bool):
        super().__init__()
        self.clip, self.enabled = clip, enabled
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: Tensor) -> None:
        x = x.reshape(-1, x.shape[-1]).to(torch.float64)
        n, mean, var = x.shape[0], x.mean(0), x.var(0, unbiased=False)
        delta, total = mean - self.mean, self.count + x.shape[0]
        self.var.copy_((self.var * self.count + var * n + delta.pow(2) * self.count * n / total)
                       / total)
        self.mean.add_(delta * n / total)
        self.count.fill_(float(total))

    def forward(self, x: Tensor) -> Tensor:
        if not self.enabled:
            return x
        z = (x - self.mean.to(x.dtype)) / (self.var.to(x.dtype) + 1e-8).sqrt()
        return z.clamp(-self.clip, self.clip)


class OnPolicyModel(nn.Module):
    """Encoder (frozen stage-1 artifact), gate, actor, critic and the token normaliser."""

    def __init__(self, encoder: SemanticEncoder, params: A2cParams, recurrent: bool):
        super().__init__()
        e, p = encoder.params, params
        self.recurrent = recurrent
        self.encoder = encoder.requires_grad_(False)
        self.gate = Gate(e.token_dim, p.gate_hidden)
        self.norm = TokenNormalizer(e.token_dim, p.clip_observations, p.normalize_observations)
        self.actor_set = SetEncoder(e.token_dim, p.hidden_dim, p.token_hidden)
        self.gru = nn.GRUCell(p.hidden_dim + e.action_dim, p.hidden_dim) if recurrent else None
        self.actor = _head(p.hidden_dim, p.hidden_dim, e.action_dim, 0.01)
        self.log_std = nn.Parameter(torch.full((e.action_dim,), float(p.init_log_std)))
        self.critic_set = SetEncoder(e.token_dim, p.hidden_dim, p.token_hidden)
        critic_in = p.hidden_dim * (2 if recurrent else 1)
        self.critic = _head(critic_in, p.hidden_dim, 1, 1.0)
        self.register_buffer("alpha", torch.zeros((), dtype=torch.float64))
        self.register_buffer("env_steps", torch.zeros((), dtype=torch.int64))

    @property
    def hidden_dim(self) -> int:
        return self.actor_set.out[0].out_features

    def actor_step(self, tokens: Tensor, mask: Tensor, prev_action: Tensor,
                   h: Tensor | None) -> tuple[Tensor, Tensor | None]:
        """(features x_t, memory h_t) from the received tokens (B, N, D), mask (B, N), a_{t−1}
        and h_{t−1} (recurrent; None otherwise)."""
        x = self.actor_set(self.norm(tokens) * mask.unsqueeze(-1), mask)
        if self.gru is None:
            return x, None
        h = self.gru(torch.cat([x, prev_action], dim=-1), h)
        return h, h

    def value(self, full: Tensor, h_before: Tensor | None) -> Tensor:
        """V(s_t) from all N tokens of o_t (B, N, D) and, recurrent, h_{t−1}: (B,)."""
        x = self.critic_set(self.norm(full), torch.ones(full.shape[:2]))
        if self.gru is not None:
            x = torch.cat([x, h_before.detach()], dim=-1)
        return self.critic(x).squeeze(-1)


class OnPolicyAgent(LearnedTokenAgent):
    """The Agent protocol of the on-policy baselines; see the module docstring."""

    selectors = "policy"
    supports_header = True
    recurrent = False
    algorithm = "a2c"

    def new_model(self, encoder: SemanticEncoder) -> OnPolicyModel:
        return OnPolicyModel(encoder, self.params, self.recurrent)

    def make_learner(self, gamma: float, seed: int, total_steps: int):
        from .onpolicy_learn import OnPolicyLearner

        return OnPolicyLearner(self, gamma, seed, total_steps)

    def reset(self, info: dict[str, Any], seed: int) -> dict:
        m = self.model
        h = torch.zeros(1, m.hidden_dim) if self.recurrent else None
        return {"rng": np.random.default_rng([seed, 0x0A]), "h": h,
                "action": torch.zeros(1, m.log_std.shape[0])}

    @torch.inference_mode()
    def act(self, state: dict, obs: dict, info: dict[str, Any], reception=None):
        tokens, mask = self.server_tokens(reception)
        feat, h = self.model.actor_step(tokens, mask, state["action"], state["h"])
        mean = self.model.actor(feat)
        raw = mean
        if self.explore:
            eps = torch.randn(mean.shape, generator=self.generator)
            raw = mean + self.model.log_std.exp() * eps
        action = raw.clamp(-1.0, 1.0)  # the env's bounds; the unclipped sample is the action
        extra = {"raw_action": raw[0].numpy().copy(), "prev_action": state["action"][0].numpy(),
                 "h_before": None if state["h"] is None else state["h"][0].numpy()}
        state = {**state, "h": h, "action": action}
        return state, action[0].numpy().astype(np.float32), extra


class AcAgent(OnPolicyAgent):
    """``ac``: feedforward advantage actor-critic on the currently received tokens only."""

    name, label, params_type = "ac", "AC", A2cParams


class AcRrlAgent(OnPolicyAgent):
    """``ac_rrl``: recurrent advantage actor-critic (GRU over received token sets and actions)."""

    name, label, params_type, recurrent = "ac_rrl", "AC-RRL", A2cParams, True


class PpoAgent(OnPolicyAgent):
    """``ppo``: clipped PPO for selection and control, feedforward like CleanRL's."""

    name, label, params_type, algorithm = "ppo", "PPO", PpoParams, "ppo"
