"""``method=wmcdt``: the world-model causal digital twin of paper Algorithm 1 (DESIGN 3.7).

Agent side: the encoder turns o_t into N codes; the gate scores them and the selector sends
TopM ∩ {p > ½} (or a non-learned selector's choice) within the budget. Server side: the RSSM
twin filters its belief with the received set, the actor maps [h_t, u_t] to the action. The
learner (``wmcdt_learn``) trains encoder, twin, actor-critic, gate and price from replay.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from ..control import ControlParams, Critic, ImaginationAC, PlanParams, plan
from ..selection import Gate, max_tokens
from ..semantics import SemanticEncoder
from ..twin import RSSM, TwinParams, TwinState, twin_params_from_dict
from .base import MethodContext
from .learned import LearnedTokenAgent, gate_start, params_from_dict


@dataclass(frozen=True)
class WmcdtParams:
    """Learner settings of Algorithm 1 (CPU preset; ``experiment=paper`` has Table II's)."""

    batch_size: int = 16  # sequences per twin update
    sequence_length: int = 32  # L
    replay_capacity: int = 50_000
    prefill_steps: int = 1_000  # env steps before the first update
    train_every: int = 4  # env steps between update stages (docs/results.md, "The update ratio")
    updates_per_stage: int = 1
    twin_lr: float = 3e-4
    actor_lr: float = 1e-4
    critic_lr: float = 3e-4
    gate_lr: float = 3e-4
    encoder_lr: float = 3e-5
    encoder_every: int = 0  # updates between stage-2 L_enc steps (0: frozen after stage 1)
    encoder_batch: int = 64
    # env steps before the gate trains (the twin learns first): gate_start_steps where set,
    # else gate_start_fraction of the run's train.env_steps (a fixed 20k never trained at 20k)
    gate_start_steps: int | None = None
    gate_start_fraction: float = 0.2
    gate_every: int = 4  # updates between gate (selector) steps
    gate_batch: int = 8  # slots whose B*_t is computed by reverse pruning per gate step
    civ_bootstrap: bool = True  # Q̂_t adds γ^H V(s_H) to the H-step twin return
    civ_value: str = "task"  # V of that bootstrap: task (critic of r̂) | shaped (of r̂ − αℓ)
    civ_draws: int = 4  # M imagination draws that CIV̂ averages (docs/wmcdt.md: why 4)
    civ_ucb_z: float = 1.0  # prune a token only when Γ̂ + z·SE(Γ̂) ≤ 0 (budget drops: argmin)
    civ_explore: float = 0.1  # per gate-batch slot: one token from outside TopM put in B⁽⁰⁾
    imagine_starts: int = 128  # posterior states (of B × L) that start imagined rollouts
    replay_value_weight: float = 0.0  # w of the critic's loss on real replayed λ-returns (0: off)
    grad_clip: float = 100.0
    price_mode: str = "adaptive"  # adaptive: Dinkelbach α each stage; fixed: α = price_value
    price_value: float = 0.0
    price_window: int = 10  # latest real episodes behind R̂ and Ĉ
    gate_hidden: int = 64
    horizon: int = 10  # H of imagination and of CIV rollouts (control.horizon)
    lam: float = 0.95
    hidden_dim: int = 128
    entropy: float = 1e-3
    explore_noise: bool = True  # sample π² while training (deterministic mean at evaluation)

    def __post_init__(self):
        if min(self.batch_size, self.sequence_length, self.train_every, self.updates_per_stage,
               self.gate_batch, self.encoder_batch, self.price_window, self.imagine_starts) < 1:
            raise ValueError("method wmcdt needs positive batch, length, train_every, "
                             "updates_per_stage, gate_batch, encoder_batch and price_window")
        if self.sequence_length < 2 or self.replay_capacity < self.sequence_length:
            raise ValueError("method wmcdt needs sequence_length >= 2 and replay_capacity >= it")
        if self.price_mode not in ("adaptive", "fixed"):
            raise ValueError(f"price_mode must be adaptive or fixed, got {self.price_mode!r}")
        if self.prefill_steps < self.sequence_length:
            raise ValueError("prefill_steps must be at least one sequence_length")
        if self.civ_value not in ("task", "shaped"):
            raise ValueError(f"civ_value must be task or shaped, got {self.civ_value!r}")
        gate_start(self.gate_start_steps, self.gate_start_fraction, 0)  # its checks, early
        if self.replay_value_weight < 0:
            raise ValueError("method wmcdt needs replay_value_weight >= 0")
        if self.civ_draws < 1 or self.civ_ucb_z < 0 or not 0 <= self.civ_explore <= 1:
            raise ValueError("method wmcdt needs civ_draws >= 1, civ_ucb_z >= 0 and "
                             "civ_explore in [0, 1]")

    def gate_start(self, total_steps: int) -> int:
        """The env step from which the gate trains: ``gate_start_steps`` where set, else
        ``gate_start_fraction`` of the run's ``total_steps``."""
        return gate_start(self.gate_start_steps, self.gate_start_fraction, total_steps)

    def control(self) -> ControlParams:
        return ControlParams(horizon=self.horizon, lam=self.lam, hidden_dim=self.hidden_dim,
                             entropy=self.entropy)


def wmcdt_params_from_dict(values: dict) -> WmcdtParams:
    return params_from_dict(WmcdtParams, "wmcdt", values)


class WmcdtModel(nn.Module):
    """Everything a checkpoint holds besides optimisers and replay."""

    def __init__(self, encoder: SemanticEncoder, twin: TwinParams, params: WmcdtParams,
                 header_positions: int = 0):
        super().__init__()
        p = encoder.params
        self.encoder = encoder
        # The twin's token set holds the N image positions and, with a header, one more.
        self.twin = RSSM(twin, p.num_tokens + header_positions, p.token_dim, p.action_dim,
                         codebook_size=p.codebook_size, image_tokens=p.num_tokens)
        self.ac = ImaginationAC(twin.feature_dim, p.action_dim, params.control())
        self.gate = Gate(p.token_dim, params.gate_hidden)
        # V of the task return (r̂ alone, no price): CIV̂ estimates the task return, so its
        # bootstrap must not be the shaped critic's r̂ − αℓ (civ_value=task)
        self.task_critic = Critic(twin.feature_dim, params.control())
        self.slow_task_critic = copy.deepcopy(self.task_critic).requires_grad_(False)
        self.register_buffer("alpha", torch.zeros((), dtype=torch.float64))
        self.register_buffer("env_steps", torch.zeros((), dtype=torch.int64))

    def civ_critic(self, params: WmcdtParams) -> nn.Module | None:
        """The V that CIV̂'s rollouts bootstrap with: None without ``civ_bootstrap``, else the
        slow task critic (``civ_value=task``) or the shaped one (``shaped``)."""
        if not params.civ_bootstrap:
            return None
        return self.slow_task_critic if params.civ_value == "task" else self.ac.slow_critic

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        """A model saved before the task critic existed loads with the shaped critic's weights
        in its place: the bootstrap CIV̂ had then."""
        state = dict(state_dict)
        for name, source in (("task_critic.", "ac.critic."), ("slow_task_critic.",
                                                              "ac.slow_critic.")):
            if not any(k.startswith(name) for k in state):
                state.update({name + k[len(source):]: v for k, v in state_dict.items()
                              if k.startswith(source)})
        return super().load_state_dict(state, strict, assign)


class WmcdtAgent(LearnedTokenAgent):
    """The Agent protocol over a ``WmcdtModel``; see the module docstring.

    Evaluation (``wmcdt eval``) loads ``model.pt`` from the run directory; training builds the
    model from the stage-1 encoder (``build_model``) and shares it with the learner.
    """

    name, label, params_type, selectors = "wmcdt", "WM-CDT", WmcdtParams, "counterfactual"
    supports_header = True
    plans = True  # eval.plan: MPPI over its twin (control.plan)

    def __init__(self, world, context: MethodContext | None = None, **params):
        self.twin_params = twin_params_from_dict((context.twin if context else None) or {})
        self.plan = PlanParams(**((context.plan if context else None) or {}))
        super().__init__(world, context, **params)

    def new_model(self, encoder: SemanticEncoder) -> WmcdtModel:
        return WmcdtModel(encoder, self.twin_params, self.params, int(self.header.bits > 0))

    def make_learner(self, gamma: float, seed: int, total_steps: int):
        from .wmcdt_learn import WmcdtLearner

        return WmcdtLearner(self, gamma, seed, total_steps=total_steps)

    # ---- the protocol -------------------------------------------------------------------------
    def reset(self, info: dict[str, Any], seed: int) -> dict:
        return {"rng": np.random.default_rng([seed, 0x3C]), "twin": self.model.twin.initial(1),
                "action": torch.zeros(1, self.model.twin.action_dim)}

    def act(self, state: dict, obs: dict, info: dict[str, Any], reception=None):
        states, actions = self.act_many([state], [obs], [info], [reception])
        return states[0], actions[0], {}

    @torch.inference_mode()
    def act_many(self, states: list[dict], observations: list[dict], infos: list[dict],
                 receptions: list) -> tuple[list[dict], list[np.ndarray]]:
        """``act`` for several closed loops in one batch: filter b_t = f(b_{t−1}, a_{t−1},
        received tokens), then the actor (its mean at evaluation, a sample when exploring)."""
        served = [self.server_tokens(r) for r in receptions]
        tokens, mask = torch.cat([t for t, _ in served]), torch.cat([m for _, m in served])
        twin, b = self.model.twin, len(states)
        before = TwinState(torch.cat([s["twin"].h for s in states]),
                           torch.cat([s["twin"].u for s in states]))
        previous = torch.cat([s["action"] for s in states])
        noise = torch.randn(b, twin.stoch, generator=self.generator) if self.explore \
            else torch.zeros(b, twin.stoch)  # evaluation: the posterior mean
        belief, _, _ = twin.filter_embedded(before, previous, twin.embed(tokens, mask), noise,
                                            with_prior=False)
        feat = belief.features()
        if self.explore:
            action, _ = self.model.ac.actor.action(feat, torch.randn(b, 3,
                                                                     generator=self.generator))
        elif self.plan.samples:
            action = self._planned(belief, states)
        else:
            action, _ = self.model.ac.actor.action(feat, deterministic=True)
        out = [{**s, "twin": TwinState(belief.h[i:i + 1], belief.u[i:i + 1]),
                "action": action[i:i + 1]} for i, s in enumerate(states)]
        return out, [a.numpy().astype(np.float32) for a in action]


    def _planned(self, belief: TwinState, states: list[dict]) -> torch.Tensor:
        """Evaluation with ``eval.plan.samples`` > 0: MPPI over the twin (``control.planning``)
        on the task return, bootstrapped with the task critic where one is trained."""
        m, p, q = self.model, self.params, self.plan
        value = m.task_critic if p.civ_bootstrap and p.civ_value == "task" else m.ac.critic
        shape = (q.iterations, q.samples, p.horizon, m.twin.action_dim)
        noise = torch.from_numpy(np.stack([s["rng"].standard_normal(shape, np.float32)
                                           for s in states]))
        return plan(m.twin, m.ac.actor, value, belief, p.horizon, self.context.gamma, q, noise)


def selector_bits(agent: WmcdtAgent):
    """ℓ(features) for imagined slots: the bits the current selector would send for the tokens
    the twin expects there (learned gate: TopM ∩ {p > ½}; others: their fixed count), plus
    the header's bits. The gate reads the twin's predicted packet (``RSSM.predicted_packet``):
    with ``decoder=code`` each position's most probable code, a vector like those the gate
    is trained on, instead of the expectation over the codebook, which also costs a softmax
    and a product with the codebook per position (docs/performance.md)."""
    model, budget, header = agent.model, agent.token_budget, float(agent.header.bits)
    bits = int(agent.fixed[0])
    n = agent.fixed.shape[0]
    cap = n if agent.selector.ignores_budget else max_tokens(agent.fixed, budget)

    def bits_of(features: torch.Tensor) -> torch.Tensor:
        if not agent.selector.learned:
            return torch.full(features.shape[:-1], float(cap * bits) + header)
        decoded = model.twin.predicted_packet(features, model.encoder.codebook,
                                              model.encoder.position_embedding)
        p = torch.sigmoid(model.gate(decoded[..., :n, :]))
        kept = (p > 0.5).sum(-1).clamp(max=cap)
        return kept.to(features.dtype) * bits + header

    return bits_of
