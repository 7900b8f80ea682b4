"""``method=mbpo``: model-based policy optimisation (Janner et al. 2019) on the token pipeline.

The server's state is a fixed pooled embedding of the received tokens, without any belief:

    z_t = [mean_n y_{t,n}, max_n y_{t,n}, |B_t| / N]          over the received tokens y_{t,n}

and, with ``tokens.header=gps``, the header's vector and whether it arrived, [z_t, y_{t,N}, h_t]
(a pooled mean would blur the header into the image tokens).

A probabilistic ensemble p_k(z_{t+1} − z_t, r_t, ℓ_{t+1} | z_t, a_t) of ``ensemble_size``
Gaussian MLPs (the ``elites`` of lowest held-out error are used) and a termination classifier
are fitted to real transitions; short branched rollouts from real z_t under the current actor
fill a model buffer; SAC learns π(a|z) on batches that mix ``real_ratio`` real with model
transitions, on the shaped reward r_t − α ℓ_{t+1}. As in Lagrangian safe RL, the reward and
the bit cost have their own critics, Q(z, a) − α U C(z, a), so the Dinkelbach price can move
without invalidating what the critics have learned. The gate, not part of SAC's
action, is trained with the critic's soft value: for real z_t's tokens it samples K choices
b^k, scores each by V(z(b^k)) − α ℓ(b^k) and ascends the score-function gradient with a
leave-one-out baseline (docs/methods.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from ..control.sac import CriticEnsemble, SquashedGaussianActor
from ..selection import Gate
from ..semantics import SemanticEncoder
from .learned import LearnedTokenAgent, gate_start


@dataclass(frozen=True)
class MbpoParams:
    """MBPO's settings; the CPU preset scales MBPO's official ones down (docs/methods.md)."""

    ensemble_size: int = 7
    elites: int = 5
    model_hidden: int = 128
    model_layers: int = 4
    model_lr: float = 1e-3
    model_train_every: int = 250  # env steps between model fits (MBPO: 250)
    model_updates: int = 50  # gradient steps per fit (MBPO: until the held-out loss stalls)
    model_batch: int = 128
    holdout_fraction: float = 0.1
    rollout_batch: int = 500  # real start states per branch (MBPO: 1e5)
    rollout_schedule: tuple[int, int, int, int] = (20_000, 60_000, 1, 5)  # steps a→b: length
    model_capacity: int = 20_000
    real_ratio: float = 0.05
    updates_per_step: int = 1  # SAC updates per env step (MBPO: 20–40)
    batch_size: int = 128
    replay_capacity: int = 50_000
    prefill_steps: int = 1_000  # uniform random actions before the first update
    hidden_dim: int = 128
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    tau: float = 0.005
    initial_temperature: float = 0.1
    gate_lr: float = 3e-4
    # env steps before the gate trains (the critic learns first): gate_start_steps where set,
    # else gate_start_fraction of the run's train.env_steps (as WM-CDT's, methods/wmcdt.py)
    gate_start_steps: int | None = None
    gate_start_fraction: float = 0.1
    gate_every: int = 8  # SAC updates between gate steps
    gate_batch: int = 64
    gate_samples: int = 4  # K choices per state (leave-one-out baseline)
    gate_hidden: int = 64
    counterfactual_batch: int = 64  # real rows per SAC update with a re-drawn selection
    grad_clip: float = 100.0
    price_mode: str = "adaptive"
    price_value: float = 0.0
    price_window: int = 10

    def __post_init__(self):
        object.__setattr__(self, "rollout_schedule", tuple(int(x) for x in self.rollout_schedule))
        if len(self.rollout_schedule) != 4:
            raise ValueError("rollout_schedule is [from_step, to_step, from_length, to_length]")
        if not 1 <= self.elites <= self.ensemble_size:
            raise ValueError("mbpo needs 1 <= elites <= ensemble_size")
        if not 0.0 <= self.real_ratio <= 1.0:
            raise ValueError("mbpo needs real_ratio in [0, 1]")
        if self.gate_samples < 2:
            raise ValueError("mbpo needs gate_samples >= 2 (the leave-one-out baseline)")
        a, b, lo, hi = self.rollout_schedule
        if not (a <= b and lo >= 1 and hi >= 1):
            raise ValueError("rollout_schedule is [from_step, to_step, from_length, to_length] "
                             "with lengths >= 1")
        if min(self.model_train_every, self.model_updates, self.batch_size, self.rollout_batch,
               self.model_capacity, self.gate_every, self.gate_batch) < 1:
            raise ValueError("mbpo's counts and batch sizes must be >= 1")
        gate_start(self.gate_start_steps, self.gate_start_fraction, 0)  # its checks, early

    def rollout_length(self, env_steps: int) -> int:
        """MBPO's linear schedule: ``from_length`` until ``from_step``, ``to_length`` after."""
        a, b, lo, hi = self.rollout_schedule
        frac = 0.0 if b == a else min(max((env_steps - a) / (b - a), 0.0), 1.0)
        return int(round(lo + frac * (hi - lo)))


def pooled_embedding(tokens: Tensor, mask: Tensor) -> Tensor:
    """z = [masked mean, masked max, count / N] of (..., N, D) tokens: (..., 2D + 1); the
    empty set pools to zeros."""
    w = mask.to(tokens.dtype).unsqueeze(-1)
    count = w.sum(-2)
    mean = (tokens * w).sum(-2) / count.clamp(min=1.0)
    peak = torch.where(w > 0, tokens, -1e4).amax(-2)  # scalar fills: no (…, N, D) temporaries
    peak = torch.where(count > 0, peak, 0.0)
    return torch.cat([mean, peak, count / mask.shape[-1]], dim=-1)


def mbpo_state(tokens: Tensor, mask: Tensor, n_image: int) -> Tensor:
    """The server's state z from what arrived: the pooled image tokens (positions < N) and,
    where a header position N follows, its vector and its arrival flag."""
    z = pooled_embedding(tokens[..., :n_image, :], mask[..., :n_image])
    if tokens.shape[-2] == n_image:
        return z
    return torch.cat([z, tokens[..., n_image, :], mask[..., n_image:n_image + 1]], dim=-1)


class EnsembleLinear(nn.Module):
    """E independent affine maps applied in one batched matmul: (E, B, i) → (E, B, o)."""

    def __init__(self, members: int, n_in: int, n_out: int):
        super().__init__()
        self.weight = nn.Parameter(torch.randn(members, n_in, n_out) / np.sqrt(n_in))
        self.bias = nn.Parameter(torch.zeros(members, 1, n_out))

    def forward(self, x: Tensor) -> Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class DynamicsEnsemble(nn.Module):
    """Gaussian MLPs p_k(Δz, r, ℓ' | z, a) with learned, softly bounded log-variances (MBPO's
    PE model) and a termination logit per member; inputs standardised by stored statistics."""

    def __init__(self, members: int, obs_dim: int, action_dim: int, hidden: int, layers: int):
        super().__init__()
        n_in = self.n_in = obs_dim + action_dim
        self.n_out = obs_dim + 2
        dims = [n_in] + [hidden] * layers
        self.body = nn.ModuleList(EnsembleLinear(members, a, b)
                                  for a, b in zip(dims[:-1], dims[1:], strict=True))
        self.head = EnsembleLinear(members, hidden, 2 * self.n_out + 1)
        self.max_logvar = nn.Parameter(torch.full((self.n_out,), 0.5))
        self.min_logvar = nn.Parameter(torch.full((self.n_out,), -10.0))
        self.register_buffer("in_mean", torch.zeros(n_in))
        self.register_buffer("in_std", torch.ones(n_in))
        self.register_buffer("elite_index", torch.arange(members))

    def forward(self, z: Tensor, a: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """(E, B, ·) inputs → mean (E, B, n_out), log-variance (E, B, n_out), done logit (E, B)."""
        return self.standardised((torch.cat([z, a], dim=-1) - self.in_mean) / self.in_std)

    def standardised(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """``forward`` of inputs [z, a] already standardised by the stored statistics."""
        for layer in self.body:
            x = nn.functional.silu(layer(x))
        out = self.head(x)
        mean, logvar, done = out.split([self.n_out, self.n_out, 1], dim=-1)
        logvar = self.max_logvar - nn.functional.softplus(self.max_logvar - logvar)
        logvar = self.min_logvar + nn.functional.softplus(logvar - self.min_logvar)
        return mean, logvar, done.squeeze(-1)


# MBPO's critics before they were stacked: model keys of a checkpoint written then, mapped onto
# the members (Q₁, Q₂, C₁, C₂) of the stacked ensembles that replaced them
OLD_CRITICS = {"critics": ("critic", "cost_critic"),
               "critics_target": ("critic_target", "cost_target")}


def stack_old_critics(state: dict, prefix: str = "") -> None:
    """Rewrite, in place, a state dict's twin critics ``critic.q1.0.weight`` … into the stacked
    ``critics.weights.0`` … layout (nn.Linear's (out, in) weights become (in, out))."""
    for new, pairs in OLD_CRITICS.items():
        names = [f"{prefix}{pair}.{q}" for pair in pairs for q in ("q1", "q2")]
        if f"{names[0]}.0.weight" not in state:
            continue
        for i, layer in enumerate((0, 2, 4)):
            state[f"{prefix}{new}.weights.{i}"] = torch.stack(
                [state.pop(f"{n}.{layer}.weight").T for n in names])
            state[f"{prefix}{new}.biases.{i}"] = torch.stack(
                [state.pop(f"{n}.{layer}.bias")[None] for n in names])


def stack_old_critic_adam(state: dict) -> dict:
    """The critics' Adam state of such a checkpoint (24 tensors: Q₁, Q₂, C₁, C₂ × 3 layers ×
    weight, bias, in ``stack_old_critics``'s member order) for the six stacked tensors; a state
    that is already stacked is returned as it is."""
    (group,) = state["param_groups"]
    if len(group["params"]) != 24:
        return state
    old, stacked = state["state"], {}
    for new in range(6) if old else ():
        layer, bias = new % 3, new >= 3
        per_member = [old[group["params"][6 * k + 2 * layer + bias]] for k in range(4)]
        stacked[new] = {"step": torch.as_tensor(per_member[0]["step"]).clone(), **{
            key: torch.stack([s[key][None] if bias else s[key].T for s in per_member])
            for key in ("exp_avg", "exp_avg_sq")}}
    return {"state": stacked, "param_groups": [{**group, "params": list(range(6))}]}


class MbpoModel(nn.Module):
    """Encoder (frozen stage-1 artifact), gate, ensemble, actor, the reward and cost critics
    (and their targets).

    The critics are one ensemble of four members, Q₁, Q₂ (reward) and C₁, C₂ (cost): every SAC
    update evaluates all four on the same (z, a), so one batched product per layer replaces
    four networks' worth of small ones, and one clip, Adam step and Polyak step cover them.
    """

    def shaped_value(self, z: Tensor, action: Tensor, price_per_budget: float) -> Tensor:
        """min(Q₁, Q₂) − αU · max(C₁, C₂): the value of r − αℓ, pessimistic in both parts; the
        critics are constants here (gradients reach ``action`` only).

        At α = 0 the cost term is 0 · max(C₁, C₂), which adds nothing to the value or to its
        gradient, so only Q₁, Q₂ are evaluated (half the critics' work while the price is 0).
        """
        if price_per_budget == 0:
            q = self.critics(z, action, frozen=True, members=2)
            return torch.min(q[0], q[1])
        q = self.critics(z, action, frozen=True)
        return torch.min(q[0], q[1]) - price_per_budget * torch.max(q[2], q[3])

    def __init__(self, encoder: SemanticEncoder, p: MbpoParams, header: bool = False):
        super().__init__()
        e = encoder.params
        obs_dim = self.obs_dim = 2 * e.token_dim + 1 + (e.token_dim + 1 if header else 0)
        self.encoder = encoder.requires_grad_(False)
        self.gate = Gate(e.token_dim, p.gate_hidden)
        self.dynamics = DynamicsEnsemble(p.ensemble_size, obs_dim, e.action_dim,
                                         p.model_hidden, p.model_layers)
        self.actor = SquashedGaussianActor(obs_dim, e.action_dim, p.hidden_dim)
        # the cost members: C(z, a) = E[Σ γ^k ℓ_{t+1+k} / U], so that Q − αU·C is the shaped
        # value for whatever α the price is at (no critic re-learns when α moves)
        self.critics = CriticEnsemble(4, obs_dim, e.action_dim, p.hidden_dim)
        self.critics_target = CriticEnsemble(4, obs_dim, e.action_dim, p.hidden_dim)
        self.critics_target.requires_grad_(False).load_state_dict(self.critics.state_dict())
        self.log_temperature = nn.Parameter(torch.tensor(float(np.log(p.initial_temperature))))
        self.register_buffer("alpha", torch.zeros((), dtype=torch.float64))
        self.register_buffer("env_steps", torch.zeros((), dtype=torch.int64))
        self.register_load_state_dict_pre_hook(
            lambda module, state, prefix, *_: stack_old_critics(state, prefix))


class MbpoAgent(LearnedTokenAgent):
    """The Agent protocol of ``mbpo``: pool what arrived, act with the SAC actor (a sample
    while training, uniform before ``prefill_steps``; tanh(μ) at evaluation)."""

    name, label, params_type, selectors = "mbpo", "MBPO", MbpoParams, "policy"
    supports_header = True

    def new_model(self, encoder: SemanticEncoder) -> MbpoModel:
        return MbpoModel(encoder, self.params, header=bool(self.header.bits))

    def make_learner(self, gamma: float, seed: int, total_steps: int):
        from .mbpo_learn import MbpoLearner

        return MbpoLearner(self, gamma, seed, total_steps)

    def reset(self, info: dict[str, Any], seed: int) -> dict:
        return {"rng": np.random.default_rng([seed, 0x3B])}

    @torch.inference_mode()
    def act(self, state: dict, obs: dict, info: dict[str, Any], reception=None):
        tokens, mask = self.server_tokens(reception)
        z = mbpo_state(tokens, mask, self.fixed.shape[0])
        if self.explore and int(self.model.env_steps) < self.params.prefill_steps:
            action = torch.rand(1, 3, generator=self.generator) * 2 - 1
        elif self.explore:
            action, _ = self.model.actor(z, torch.randn(1, 3, generator=self.generator))
        else:
            action, _ = self.model.actor(z, deterministic=True)
        return state, action[0].numpy().astype(np.float32), {"z": z[0].numpy()}
