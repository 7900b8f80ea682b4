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
    temperature_loss,
)
from ..selection import bernoulli_log_prob, sample_selections
from ..semantics import header_rows, nearest_codes
from .learned import NonFiniteLoss, PriceTracker, gate_start
from .mbpo import pooled_embedding

LOG_EVERY = 10  # env steps between /train records (SAC updates every step)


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

    def sample(self, rng: np.random.Generator, count: int) -> dict[str, Tensor]:
        rows = rng.integers(0, self.size, count)
        return {k: torch.from_numpy(v[rows]) for k, v in self.data.items()}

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
        self.critic_params = [*m.critic.parameters(), *m.cost_critic.parameters()]
        self.optimizers = {
            "model": adam(m.dynamics.parameters(), p.model_lr, weight_decay=1e-5),
            "actor": adam(m.actor.parameters(), p.actor_lr),
            "critic": adam(self.critic_params, p.critic_lr),
            "temperature": adam([m.log_temperature], p.actor_lr),
            "gate": adam(m.gate.parameters(), p.gate_lr)}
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
        for _ in range(self.p.updates_per_step):
            metrics = self._sac()
            if self.updates % self.p.gate_every == 0 and self.agent.selector.learned and \
                    env_steps >= self.gate_start:
                self.gate_metrics = self._gate()
                self.gate_steps += 1
            self.updates += 1
        metrics["train/alpha"] = self.price.update()
        if env_steps % LOG_EVERY:
            return None
        metrics["train/update_ms"] = 1e3 * (time.perf_counter() - start)
        if self.agent.selector.learned:  # the report flags a run whose gate never trained
            metrics.update({"selector/gate_steps": self.gate_steps,
                            "selector/gate_start": self.gate_start})
        return {**self.model_metrics, **self.gate_metrics, **metrics}

    # ---- the model ----------------------------------------------------------------------------
    def _model_data(self) -> tuple[Tensor, ...]:
        d, n = self.real.data, self.real.size
        z, a = torch.from_numpy(d["z"][:n]), torch.from_numpy(d["action"][:n])
        done = torch.from_numpy(d["done"][:n])
        scale = float(self.agent.context.budget) or 1.0
        target = torch.cat([torch.from_numpy(d["next_z"][:n]) - z,
                            torch.from_numpy(d["reward"][:n])[:, None],
                            torch.from_numpy(d["next_bits"][:n])[:, None] / scale], dim=-1)
        return z, a, target, done

    def _model_loss(self, z, a, target, done) -> tuple[Tensor, Tensor]:
        """Gaussian NLL (Δz masked after termination) + termination BCE; and per-member MSE."""
        dyn = self.model.dynamics
        mean, logvar, done_logit = dyn(z, a)
        weight = torch.ones_like(target)
        weight[..., :-2] = (1.0 - done).unsqueeze(-1)
        nll = (((mean - target).pow(2) * (-logvar).exp() + logvar) * weight).mean()
        bounds = 0.01 * (dyn.max_logvar.sum() - dyn.min_logvar.sum())
        bce = F.binary_cross_entropy_with_logits(done_logit, done)
        mse = ((mean - target).pow(2) * weight).mean(dim=(1, 2))
        return nll + bounds + bce, mse

    def _fit_model(self) -> dict[str, float]:
        """``model_updates`` bootstrapped steps per member; elites by held-out MSE."""
        z, a, target, done = self._model_data()
        dyn, p, n = self.model.dynamics, self.p, len(z)
        order = self.rng.permutation(n)
        hold = order[: min(int(p.holdout_fraction * n), 2000)]
        train = order[len(hold):]
        inputs = torch.cat([z[train], a[train]], dim=-1)
        dyn.in_mean.copy_(inputs.mean(0))
        dyn.in_std.copy_(inputs.std(0).clamp(min=1e-6))
        members = dyn.head.weight.shape[0]
        for _ in range(p.model_updates):
            rows = torch.from_numpy(train[self.rng.integers(0, len(train),
                                                            (members, p.model_batch))])
            loss, _ = self._model_loss(z[rows], a[rows], target[rows], done[rows])
            self._step("model", loss, dyn.parameters())
        with torch.no_grad():
            h = torch.from_numpy(hold).expand(members, -1)
            _, mse = self._model_loss(z[h], a[h], target[h], done[h])
        elites = torch.argsort(mse)[: p.elites]
        dyn.elite_index.copy_(torch.cat([elites, torch.argsort(mse)[p.elites:]]))
        return {"train/model_loss": loss.item(), "train/model_holdout_mse": float(mse[elites]
                                                                                 .mean())}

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
        p = self.p
        n_real = p.batch_size if self.imagined.size == 0 else \
            max(1, int(round(p.real_ratio * p.batch_size)))
        real = self.real.sample(self.rng, n_real)
        real.pop("codes")
        if n_real == p.batch_size:
            return real
        model = self.imagined.sample(self.rng, p.batch_size - n_real)
        return {k: torch.cat([real[k], model[k]]) for k in real}

    def _counterfactual(self) -> dict[str, Tensor]:
        """Real transitions whose z_t is re-pooled from another selection of the same tokens,
        drawn as the current gate samples (``counterfactual_batch`` of them).

        What arrives does not change the world: given (o_t, a_t), r_t and o_{t+1} are the same
        whatever was sent, so the real targets are unbiased for Q(z(b'), a_t) too. Without
        these rows the critics never see the sparse sets the gate asks about and extrapolate
        there (measured: the gate fell to < 1 token per slot at α = 0).
        """
        agent, enc = self.agent, self.model.encoder
        real = self.real.sample(self.rng, self.p.counterfactual_batch)
        with torch.no_grad():
            full = enc.tokens(enc.codebook[real.pop("codes")])
            probs = torch.sigmoid(self.model.gate(full)).numpy()
        _, sent = sample_selections(probs, agent.fixed, agent.token_budget, self.rng)
        mask = torch.from_numpy(sent.astype(np.float32))
        real["z"] = torch.cat([pooled_embedding(full * mask.unsqueeze(-1), mask),
                               real["z"][:, self.pooled_dim:]], dim=-1)  # the header as it was
        return real

    def _sac(self) -> dict[str, float]:
        m, b, p = self.model, self._batch(), self.p
        if p.counterfactual_batch and self.agent.selector.learned:
            extra = self._counterfactual()
            b = {k: torch.cat([b[k], extra[k]]) for k in b}
        temperature = float(m.log_temperature.detach().exp())
        scale = float(self.agent.context.budget) or 1.0
        price = float(m.alpha) * scale  # α per budget-normalised bit
        with torch.no_grad():
            next_a, next_lp = m.actor(b["next_z"])
            y_r = soft_q_target(b["reward"], b["done"], *m.critic_target(b["next_z"], next_a),
                                next_lp, self.gamma, temperature)
            y_c = cost_q_target(b["next_bits"] / scale, b["done"],
                                *m.cost_target(b["next_z"], next_a), self.gamma)
        loss_r, metrics = sac_critic_loss(*m.critic(b["z"], b["action"]), y_r)
        loss_c, cost_metrics = sac_critic_loss(*m.cost_critic(b["z"], b["action"]), y_c)
        self._step("critic", loss_r + loss_c, self.critic_params)
        action, log_prob = m.actor(b["z"])
        for critic in (m.critic, m.cost_critic):
            critic.requires_grad_(False)
        actor_loss, actor_metrics = sac_actor_loss(m.shaped_value(b["z"], action, price),
                                                   log_prob, temperature)
        for critic in (m.critic, m.cost_critic):
            critic.requires_grad_(True)
        self._step("actor", actor_loss, m.actor.parameters())
        t_loss, t_metrics = temperature_loss(m.log_temperature, log_prob, self.target_entropy)
        self._step("temperature", t_loss, None)
        polyak(m.critic_target, m.critic, p.tau)
        polyak(m.cost_target, m.cost_critic, p.tau)
        return {**metrics, **actor_metrics, **t_metrics,
                "train/cost_q_loss": cost_metrics["train/q_loss"],
                "train/cost_q_mean": cost_metrics["train/q_mean"],
                "train/shaped_reward": (b["reward"] - float(m.alpha) * b["next_bits"]).mean()
                .item()}

    def _gate(self) -> dict[str, float]:
        """Score-function step on E_b[V(z(b)) − α ℓ(b)] with a leave-one-out baseline."""
        m, p, agent = self.model, self.p, self.agent
        enc = m.encoder
        real = self.real.sample(self.rng, p.gate_batch)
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
            z = torch.cat([pooled_embedding(rep * mask.unsqueeze(-1), mask),
                           header.repeat_interleave(p.gate_samples, dim=0)], dim=-1)
            a, lp = m.actor(z)
            scale = float(agent.context.budget) or 1.0
            v = m.shaped_value(z, a, float(m.alpha) * scale) - m.log_temperature.exp() * lp
            v = (v - float(m.alpha) * (mask @ torch.from_numpy(agent.fixed).float()))
            v = v.reshape(-1, p.gate_samples)
            baseline = (v.sum(1, keepdim=True) - v) / (p.gate_samples - 1)
        log_prob = bernoulli_log_prob(logits.repeat_interleave(p.gate_samples, dim=0), sampled)
        loss = -(log_prob.reshape(-1, p.gate_samples) * (v - baseline)).mean()
        self._step("gate", loss, m.gate.parameters())
        return {"selector/pg_loss": loss.item(), "selector/sent_tokens": float(mask.sum(1).mean()),
                "selector/mean_p": float(probs.mean())}

    def _step(self, name: str, loss: Tensor, params) -> None:
        if not torch.isfinite(loss):
            raise NonFiniteLoss(f"the mbpo {name} loss is {float(loss.detach())}")
        opt = self.optimizers[name]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if params is not None:
            nn.utils.clip_grad_norm_(params, self.p.grad_clip)
        opt.step()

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
            opt.load_state_dict(state["optimizers"][key])
        self.real.load_state_dict(state["real"])
        self.imagined.load_state_dict(state["imagined"])
        self.rng.bit_generator.state = state["rng"]
        self.generator.set_state(state["generator"])
        self.agent.generator.set_state(state["agent_generator"])
        self.price.load_state_dict(state["price"])
        self.pending, self.updates = state["pending"], state["updates"]
        self.model_metrics = state["model_metrics"]
        self.gate_steps = state.get("gate_steps", 0)

