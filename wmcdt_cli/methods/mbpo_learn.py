"""The learner of ``mbpo``: real replay → ensemble fit → branched rollouts → SAC and gate steps."""

from __future__ import annotations

import time

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..control.compute import adam
from ..control.sac import (
    cost_q_target,
    polyak,
    sac_actor_loss,
    sac_critic_loss,
    soft_q_target,
    temperature_grad,
)
from ..selection import bernoulli_log_prob, sample_selections
from ..semantics import header_rows, nearest_codes
from .learned import NonFiniteLoss, PriceTracker, gate_start
from .mbpo import pooled_embedding, stack_old_critic_adam

LOG_EVERY = 10  # env steps between /train records (SAC updates every step)
SAC_FIELDS = ("z", "action", "reward", "next_bits", "next_z", "done")


class TransitionBuffer:
    """A ring of (z, a, r, ℓ', z', d[, codes]) transitions."""

    def __init__(self, capacity: int, obs_dim: int, action_dim: int, n_tokens: int = 0):
        shapes = {"z": (obs_dim,), "action": (action_dim,), "reward": (), "next_bits": (),
                  "next_z": (obs_dim,), "done": ()}
        self.data = {k: np.zeros((capacity, *s), np.float32) for k, s in shapes.items()}
        if n_tokens:
            self.data["codes"] = np.zeros((capacity, n_tokens), np.int64)
        self.capacity, self.size, self.head = capacity, 0, 0

    def add(self, **values) -> None:
        count = len(values["z"])
        rows = (self.head + np.arange(count)) % self.capacity
        for key, value in values.items():
            self.data[key][rows] = value
        self.head = int((self.head + count) % self.capacity)
        self.size = min(self.size + count, self.capacity)

    def sample(self, rng: np.random.Generator, count: int, keys=None) -> dict[str, Tensor]:
        rows = rng.integers(0, self.size, count)
        return {k: torch.from_numpy(self.data[k][rows]) for k in keys or self.data}

    def state_dict(self) -> dict:
        return {"data": {k: v[: self.size].copy() for k, v in self.data.items()},
                "size": self.size, "head": self.head}

    def load_state_dict(self, state: dict) -> None:
        for key, value in state["data"].items():
            self.data[key][: len(value)] = value
        self.size, self.head = state["size"], state["head"]


class MbpoLearner:
    """Holds both buffers, the optimisers, the price and counters (see ``methods.mbpo``)."""

    def __init__(self, agent, gamma: float, seed: int, total_steps: int = 0):
        self.agent, self.model, self.p = agent, agent.model, agent.params
        self.gate_start = gate_start(self.p.gate_start_steps, self.p.gate_start_fraction,
                                     total_steps)
        enc, m, p = self.model.encoder.params, self.model, self.p
        obs_dim = m.obs_dim
        self.pooled_dim = 2 * enc.token_dim + 1  # z's image part; a header's part follows
        self.gamma, self.target_entropy = gamma, -float(enc.action_dim)
        self.real = TransitionBuffer(p.replay_capacity, obs_dim, enc.action_dim, enc.num_tokens)
        self.imagined = TransitionBuffer(p.model_capacity, obs_dim, enc.action_dim)
        self.rng = np.random.default_rng([seed, 0x3B0])
        self.generator = torch.Generator().manual_seed(seed + 3)
        self.critic_params = list(m.critics.parameters())
        self.actor_params = list(m.actor.parameters())
        self.gate_params = list(m.gate.parameters())
        self.model_params = list(m.dynamics.parameters())
        self.optimizers = {
            "model": adam(self.model_params, p.model_lr, weight_decay=1e-5),
            "actor": adam(self.actor_params, p.actor_lr),
            "critic": adam(self.critic_params, p.critic_lr),
            "temperature": adam([m.log_temperature], p.actor_lr),
            "gate": adam(self.gate_params, p.gate_lr)}
        self.price = PriceTracker(m.alpha, agent.fixed, gamma, p.price_mode, p.price_value,
                                  p.price_window)
        self.pending: dict | None = None  # slot t, waiting for z_{t+1} and ℓ_{t+1}
        self.updates, self.model_metrics, self.gate_metrics, self.gate_steps = 0, {}, {}, 0

    # ---- data ---------------------------------------------------------------------------------
    def record(self, slot) -> None:
        z, bits = slot.extra["z"], slot.packet.bits
        if self.pending is not None:
            self._push(next_z=z, next_bits=bits, done=0.0)
        self.pending = {"z": z, "action": slot.action, "reward": slot.reward,
                        "codes": slot.packet.codes}
        if slot.terminated:
            self._push(next_z=np.zeros_like(z), next_bits=0.0, done=1.0)
        elif slot.truncated:  # no slot t+1 is played: its z under the deterministic gate
            next_z, next_bits = self._next_state(slot.next_obs)
            self._push(next_z=next_z, next_bits=next_bits, done=0.0)

    def _push(self, **completion) -> None:
        row = {**self.pending, **completion}
        self.real.add(**{k: np.asarray(v)[None] for k, v in row.items()})
        self.pending = None

    @torch.no_grad()
    def _next_state(self, obs: dict) -> tuple[np.ndarray, float]:
        enc, agent = self.model.encoder, self.agent
        image = torch.from_numpy(np.ascontiguousarray(obs["image"]))[None]
        proprio = torch.from_numpy(np.asarray(obs["proprio"], np.float32))[None]
        codes = nearest_codes(enc.encode(image, proprio), enc.codebook)
        full = enc.tokens(enc.codebook[codes])
        p = torch.sigmoid(self.model.gate(full))[0].numpy()
        mask = agent.selector.select(agent.fixed, agent.token_budget, self.rng, p)
        m = torch.from_numpy(mask.astype(np.float32))[None]
        z = pooled_embedding(full * m.unsqueeze(-1), m)
        if agent.header.bits:  # the header of o_{t+1}, arrived (an ideal-channel guess)
            row = header_rows(proprio.numpy(), agent.header, enc.params.token_dim).float()
            z = torch.cat([z, row, torch.ones(1, 1)], dim=-1)
        return z[0].numpy(), float(mask @ agent.fixed) + agent.header.bits

    def end_episode(self, record: dict) -> None:
        self.price.add_episode(record)

    def after_step(self, env_steps: int) -> dict[str, float] | None:
        if self.real.size < max(self.p.prefill_steps, self.p.batch_size):
            return None
        start = time.perf_counter()
        if env_steps % self.p.model_train_every == 0 or not self.model_metrics:
            self.model_metrics = {**self._fit_model(), **self._rollout(env_steps)}
        metrics: dict[str, float] = {}
        logged = env_steps % LOG_EVERY == 0
        for i in range(self.p.updates_per_step):  # the record holds the last update's metrics
            metrics = self._sac(log=logged and i == self.p.updates_per_step - 1)
            if self.updates % self.p.gate_every == 0 and self.agent.selector.learned and \
                    env_steps >= self.gate_start:
                self.gate_metrics = self._gate()
                self.gate_steps += 1
            self.updates += 1
        metrics["train/alpha"] = self.price.update()
        if not logged:
            return None
        metrics["train/update_ms"] = 1e3 * (time.perf_counter() - start)
        if self.agent.selector.learned:  # the report flags a run whose gate never trained
            metrics.update({"selector/gate_steps": self.gate_steps,
                            "selector/gate_start": self.gate_start})
        return {**self.model_metrics, **self.gate_metrics, **metrics}

    # ---- the model ----------------------------------------------------------------------------
    def _model_data(self) -> tuple[Tensor, Tensor, int]:
        """The real transitions as one (n, in + out + 1) table [z, a | Δz, r, ℓ'/U | d] (one
        gather per gradient step instead of four), and the hold-out/train split."""
        d, n = self.real.data, self.real.size
        z = torch.from_numpy(d["z"][:n])
        scale = float(self.agent.context.budget) or 1.0
        table = torch.cat([z, torch.from_numpy(d["action"][:n]),
                           torch.from_numpy(d["next_z"][:n]) - z,
                           torch.from_numpy(d["reward"][:n])[:, None],
                           torch.from_numpy(d["next_bits"][:n])[:, None] / scale,
                           torch.from_numpy(d["done"][:n])[:, None]], dim=-1)
        order = torch.from_numpy(self.rng.permutation(n))
        return table, order, min(int(self.p.holdout_fraction * n), 2000)

    def _model_loss(self, rows: Tensor, mse: bool = False) -> Tensor:
        """Gaussian NLL (Δz masked after termination) + termination BCE of (E, B, ·) rows of
        the table, their inputs standardised; with ``mse``, the per-member MSE instead."""
        dyn = self.model.dynamics
        target, done = rows[..., dyn.n_in:-1], rows[..., -1]
        mean, logvar, done_logit = dyn.standardised(rows[..., :dyn.n_in])
        weight = torch.ones_like(target)
        weight[..., :-2] = (1.0 - done).unsqueeze(-1)
        if mse:
            return ((mean - target).pow(2) * weight).mean(dim=(1, 2))
        nll = (((mean - target).pow(2) * (-logvar).exp() + logvar) * weight).mean()
        bounds = 0.01 * (dyn.max_logvar.sum() - dyn.min_logvar.sum())
        return nll + bounds + F.binary_cross_entropy_with_logits(done_logit, done)

    def _fit_model(self) -> dict[str, float]:
        """``model_updates`` bootstrapped steps per member; elites by held-out MSE."""
        table, order, n_hold = self._model_data()
        dyn, p = self.model.dynamics, self.p
        train = order[n_hold:]
        inputs = table[train, :dyn.n_in]
        dyn.in_mean.copy_(inputs.mean(0))
        dyn.in_std.copy_(inputs.std(0).clamp(min=1e-6))
        # standardised once per fit (the statistics are fixed until the next), not per step
        table[:, :dyn.n_in] = (table[:, :dyn.n_in] - dyn.in_mean) / dyn.in_std
        members, width = dyn.head.weight.shape[0], table.shape[1]
        for _ in range(p.model_updates):
            rows = train[torch.from_numpy(self.rng.integers(0, len(train),
                                                            members * p.model_batch))]
            loss = self._model_loss(table.index_select(0, rows).view(members, -1, width))
            self._step("model", loss, self.model_params)
        with torch.no_grad():
            mse = self._model_loss(table[order[:n_hold]].expand(members, -1, -1), mse=True)
        ranked = torch.argsort(mse)
        dyn.elite_index.copy_(ranked)
        return {"train/model_loss": loss.item(),
                "train/model_holdout_mse": float(mse[ranked[: p.elites]].mean())}

    @torch.no_grad()
    def _rollout(self, env_steps: int) -> dict[str, float]:
        """Branched rollouts of length k(env_steps) from real z under the current actor."""
        m, p = self.model, self.p
        k = p.rollout_length(env_steps)
        z = self.real.sample(self.rng, p.rollout_batch)["z"]
        elites = m.dynamics.elite_index[: p.elites]
        members = m.dynamics.head.weight.shape[0]
        scale = float(self.agent.context.budget)
        added = 0
        for _ in range(k):
            if len(z) == 0:
                break
            action, _ = m.actor(z, torch.randn(len(z), 3, generator=self.generator))
            mean, logvar, done_logit = m.dynamics(z.expand(members, -1, -1),
                                                  action.expand(members, -1, -1))
            pick = elites[torch.randint(len(elites), (len(z),), generator=self.generator)]
            col = torch.arange(len(z))
            mu, std = mean[pick, col], (0.5 * logvar[pick, col]).exp()
            sample = mu + std * torch.randn(mu.shape, generator=self.generator)
            done = (done_logit[pick, col] > 0).float()
            next_z = z + sample[:, :-2]
            self.imagined.add(z=z.numpy(), action=action.numpy(), reward=sample[:, -2].numpy(),
                              next_bits=(sample[:, -1] * scale).clamp(min=0).numpy(),
                              next_z=next_z.numpy(), done=done.numpy())
            added += len(z)
            z = next_z[done == 0]
        return {"train/rollout_length": float(k), "train/model_transitions": float(added)}

    # ---- SAC and the gate ---------------------------------------------------------------------
    def _batch(self) -> dict[str, Tensor]:
        """``real_ratio`` real rows, model rows, then the counterfactual rows (``_counterfactual``),
        each field gathered into one array, so one tensor per field and no concatenations."""
        p, real = self.p, self.real
        n_real = p.batch_size if self.imagined.size == 0 else \
            max(1, int(round(p.real_ratio * p.batch_size)))
        parts = [(real, self.rng.integers(0, real.size, n_real))]
        if n_real < p.batch_size:
            parts.append((self.imagined, self.rng.integers(0, self.imagined.size,
                                                           p.batch_size - n_real)))
        counterfactual = p.counterfactual_batch and self.agent.selector.learned
        if counterfactual:
            parts.append((real, self.rng.integers(0, real.size, p.counterfactual_batch)))
        batch = {k: np.concatenate([buf.data[k][rows] for buf, rows in parts])
                 for k in SAC_FIELDS}
        if counterfactual:
            codes = real.data["codes"][parts[-1][1]]
            batch["z"][p.batch_size:, :self.pooled_dim] = self._counterfactual(codes)
        return {k: torch.from_numpy(v) for k, v in batch.items()}

    @torch.no_grad()
    def _counterfactual(self, codes: np.ndarray) -> np.ndarray:
        """The image part of z for real transitions re-pooled from another selection of the same
        tokens, drawn as the current gate samples (``counterfactual_batch`` rows; the header
        part stays as it was).

        What arrives does not change the world: given (o_t, a_t), r_t and o_{t+1} are the same
        whatever was sent, so the real targets are unbiased for Q(z(b'), a_t) too. Without
        these rows the critics never see the sparse sets the gate asks about and extrapolate
        there (measured: the gate fell to < 1 token per slot at α = 0).
        """
        agent, enc = self.agent, self.model.encoder
        full = enc.tokens(enc.codebook[torch.from_numpy(codes)])
        probs = torch.sigmoid(self.model.gate(full)).numpy()
        _, sent = sample_selections(probs, agent.fixed, agent.token_budget, self.rng)
        # pooling masks the tokens itself: no need to zero the unsent ones first
        return pooled_embedding(full, torch.from_numpy(sent.astype(np.float32))).numpy()

    def _sac(self, log: bool = True) -> dict[str, float]:
        """One SAC update of the four critics (one ensemble), the actor and the temperature;
        the metrics only where ``log`` (the updates a /train record shows)."""
        m, b = self.model, self._batch()
        temperature = float(m.log_temperature.detach().exp())
        scale = float(self.agent.context.budget) or 1.0
        price = float(m.alpha) * scale  # α per budget-normalised bit
        with torch.no_grad():
            next_a, next_lp = m.actor(b["next_z"])
            nq = m.critics_target(b["next_z"], next_a)  # Q̄₁, Q̄₂, C̄₁, C̄₂
            y_r = soft_q_target(b["reward"], b["done"], nq[0], nq[1], next_lp, self.gamma,
                                temperature)
            y_c = cost_q_target(b["next_bits"] / scale, b["done"], nq[2], nq[3], self.gamma)
            y = torch.stack([y_r, y_r, y_c, y_c])
        q = m.critics(b["z"], b["action"])
        self._step("critic", sac_critic_loss(q, y), self.critic_params)
        action, log_prob = m.actor(b["z"])
        actor_loss = sac_actor_loss(m.shaped_value(b["z"], action, price), log_prob,
                                    temperature)
        self._step("actor", actor_loss, self.actor_params)
        self._temperature_step(log_prob)
        polyak(m.critics_target, m.critics, self.p.tau)
        if not log:
            return {}
        with torch.no_grad():
            mse = (q.detach() - y).pow(2).mean(-1)
            return {"train/q_loss": float(0.5 * (mse[0] + mse[1])),
                    "train/q_mean": float(q[0].mean()),
                    "train/actor_loss": float(actor_loss), "train/entropy": -float(log_prob
                                                                                  .mean()),
                    "train/temperature": temperature,
                    "train/cost_q_loss": float(0.5 * (mse[2] + mse[3])),
                    "train/cost_q_mean": float(q[2].mean()),
                    "train/shaped_reward": float((b["reward"] - float(m.alpha) * b["next_bits"])
                                                 .mean())}

    def _temperature_step(self, log_prob: Tensor) -> None:
        """Adam on log τ with the loss's closed-form gradient (no graph, no backward pass)."""
        grad = temperature_grad(log_prob, self.target_entropy)
        if not torch.isfinite(grad):
            raise NonFiniteLoss(f"the mbpo temperature gradient is {float(grad)}")
        self.model.log_temperature.grad = grad
        self.optimizers["temperature"].step()

    def _gate(self) -> dict[str, float]:
        """Score-function step on E_b[V(z(b)) − α ℓ(b)] with a leave-one-out baseline."""
        m, p, agent = self.model, self.p, self.agent
        enc = m.encoder
        real = self.real.sample(self.rng, p.gate_batch, ("codes", "z"))
        codes, header = real["codes"], real["z"][:, self.pooled_dim:]
        with torch.no_grad():
            full = enc.tokens(enc.codebook[codes])  # (B, N, D)
        logits = m.gate(full)
        probs = torch.sigmoid(logits).detach().numpy()
        draws = sample_selections(np.repeat(probs, p.gate_samples, axis=0), agent.fixed,
                                  agent.token_budget, self.rng)
        sampled, mask = (torch.from_numpy(x.astype(np.float32)) for x in draws)
        rep = full.repeat_interleave(p.gate_samples, dim=0)
        with torch.no_grad():
            z = torch.cat([pooled_embedding(rep, mask),  # it masks the tokens itself
                           header.repeat_interleave(p.gate_samples, dim=0)], dim=-1)
            a, lp = m.actor(z)
            scale = float(agent.context.budget) or 1.0
            v = m.shaped_value(z, a, float(m.alpha) * scale) - m.log_temperature.exp() * lp
            v = (v - float(m.alpha) * (mask @ torch.from_numpy(agent.fixed).float()))
            v = v.reshape(-1, p.gate_samples)
            baseline = (v.sum(1, keepdim=True) - v) / (p.gate_samples - 1)
        log_prob = bernoulli_log_prob(logits.repeat_interleave(p.gate_samples, dim=0), sampled)
        loss = -(log_prob.reshape(-1, p.gate_samples) * (v - baseline)).mean()
        self._step("gate", loss, self.gate_params)
        return {"selector/pg_loss": loss.item(), "selector/sent_tokens": float(mask.sum(1).mean()),
                "selector/mean_p": float(probs.mean())}

    def _step(self, name: str, loss: Tensor, params: list) -> None:
        """Backward, clip and step; ``params`` are all of the optimiser's."""
        if not torch.isfinite(loss):
            raise NonFiniteLoss(f"the mbpo {name} loss is {float(loss.detach())}")
        for param in params:  # zero_grad(set_to_none=True), without its per-call overhead
            param.grad = None
        loss.backward()
        nn.utils.clip_grad_norm_(params, self.p.grad_clip)
        self.optimizers[name].step()

    # ---- checkpoints --------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
                "real": self.real.state_dict(), "imagined": self.imagined.state_dict(),
                "rng": self.rng.bit_generator.state, "generator": self.generator.get_state(),
                "agent_generator": self.agent.generator.get_state(),
                "price": self.price.state_dict(), "pending": self.pending,
                "updates": self.updates, "model_metrics": self.model_metrics,
                "gate_steps": self.gate_steps}

    def load_state_dict(self, state: dict) -> None:
        for key, opt in self.optimizers.items():
            saved = state["optimizers"][key]
            opt.load_state_dict(stack_old_critic_adam(saved) if key == "critic" else saved)
        self.real.load_state_dict(state["real"])
        self.imagined.load_state_dict(state["imagined"])
        self.rng.bit_generator.state = state["rng"]
        self.generator.set_state(state["generator"])
        self.agent.generator.set_state(state["agent_generator"])
        self.price.load_state_dict(state["price"])
        self.pending, self.updates = state["pending"], state["updates"]
        self.model_metrics = state["model_metrics"]
        self.gate_steps = state.get("gate_steps", 0)

