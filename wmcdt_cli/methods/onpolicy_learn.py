"""The learner of the on-policy baselines: a rollout of real slots → GAE → A2C or PPO update.

Order of one update (docs/methods.md): the rollout was played with the current parameters and
token statistics, so the log-probabilities recomputed before the update are the behaviour
policy's; the token normaliser takes in the rollout's tokens only after the update, and the
price α (fixed during a rollout, so the shaped rewards of one rollout share it) is re-estimated
after it.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from torch import Tensor, nn

from ..control import gae
from ..control.policy_gradient import (
    advantage_actor_critic_loss,
    clipped_value_loss,
    explained_variance,
    gaussian_entropy_sum,
    gaussian_log_prob,
    ppo_clip_loss,
)
from ..selection import bernoulli_entropy, bernoulli_log_prob
from ..semantics import header_rows, nearest_codes
from .learned import NonFiniteLoss, PriceTracker

FIELDS = ("codes", "sampled", "received", "raw_action", "prev_action", "reward", "bits",
          "terminated", "end", "first", "gated", "norm_reward", "proprio", "header_ok")


class RewardScaler:
    """r / std(G) with G the running discounted shaped return, clipped (CleanRL's
    ``NormalizeReward``); its statistics are part of the checkpoint."""

    def __init__(self, gamma: float, clip: float, enabled: bool):
        self.gamma, self.clip, self.enabled = gamma, clip, enabled
        self.ret, self.mean, self.var, self.count = 0.0, 0.0, 1.0, 1e-4

    def __call__(self, reward: float, end: bool) -> float:
        if not self.enabled:
            return reward
        self.ret = self.ret * self.gamma + reward
        delta, total = self.ret - self.mean, self.count + 1
        self.mean += delta / total
        self.var = (self.var * self.count + delta**2 * self.count / total) / total
        self.count = total
        if end:
            self.ret = 0.0
        return float(np.clip(reward / np.sqrt(self.var + 1e-8), -self.clip, self.clip))

    def state_dict(self) -> dict:
        return {"ret": self.ret, "mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, state: dict) -> None:
        self.ret, self.mean, self.var, self.count = (state[k] for k in ("ret", "mean", "var",
                                                                         "count"))


class OnPolicyLearner:
    """Holds the rollout, optimiser, price and counters; ``record`` slots, ``after_step``
    updates when ``rollout_steps`` slots are in."""

    def __init__(self, agent, gamma: float, seed: int, total_steps: int):
        self.agent, self.model, self.p = agent, agent.model, agent.params
        self.gamma, self.total_steps = gamma, total_steps
        # The per-parameter Adam, not fused: AC-RRL's seed-0 easy-world run fell to 55 % with
        # the fused one (100 % with this); these learners are acting-bound, so it saves little.
        self.trainable = [q for q in self.model.parameters() if q.requires_grad]
        self.optimizer = torch.optim.Adam(self.trainable, lr=self.p.lr, eps=1e-5)
        self.price = PriceTracker(self.model.alpha, agent.fixed, gamma, self.p.price_mode,
                                  self.p.price_value, self.p.price_window)
        self.scaler = RewardScaler(gamma, self.p.clip_rewards, self.p.normalize_rewards)
        self.rng = np.random.default_rng([seed, 0x0B])
        self.rollout: list[dict] = []
        self.h_start: np.ndarray | None = None
        self.bootstrap: dict[int, np.ndarray] = {}  # slot → codes of o_{t+1} (truncation, last)
        self.boot_proprio: dict[int, np.ndarray] = {}  # slot → proprio of o_{t+1} (its header)
        self.first, self.updates = True, 0

    # ---- data ---------------------------------------------------------------------------------
    def record(self, slot) -> None:
        n = self.agent.fixed.shape[0]
        packet, reception, extra = slot.packet, slot.reception, slot.extra
        end = slot.terminated or slot.truncated
        shaped = slot.reward - float(self.model.alpha) * packet.bits
        if not self.rollout:
            self.h_start = extra["h_before"]
        self.rollout.append({
            "codes": packet.codes, "received": np.zeros(n, np.int8) if reception is None
            else reception.received, "sampled": packet.sampled if packet.sampled is not None
            else np.zeros(n, np.int8), "gated": packet.sampled is not None
            and int(self.model.env_steps) >= self.p.gate_start_steps,
            "raw_action": extra["raw_action"], "prev_action": extra["prev_action"],
            "reward": shaped, "bits": packet.bits, "terminated": slot.terminated, "end": end,
            "first": self.first, "norm_reward": self.scaler(shaped, end),
            "proprio": np.asarray(slot.obs["proprio"], np.float32),
            "header_ok": reception is not None and reception.header is not None})
        self.first = end
        if slot.truncated and not slot.terminated or len(self.rollout) == self.p.rollout_steps:
            self.bootstrap[len(self.rollout) - 1] = self._codes(slot.next_obs)
            self.boot_proprio[len(self.rollout) - 1] = np.asarray(slot.next_obs["proprio"],
                                                                  np.float32)

    def _codes(self, obs: dict) -> np.ndarray:
        encoder = self.model.encoder
        with torch.no_grad():
            image = torch.from_numpy(np.ascontiguousarray(obs["image"]))[None]
            proprio = torch.from_numpy(np.asarray(obs["proprio"], np.float32))[None]
            return nearest_codes(encoder.encode(image, proprio), encoder.codebook)[0].numpy()

    def end_episode(self, record: dict) -> None:
        self.price.add_episode(record)

    def after_step(self, env_steps: int) -> dict[str, float] | None:
        if len(self.rollout) < self.p.rollout_steps:
            return None
        metrics = self.update()
        metrics["train/alpha"] = self.price.update()
        return metrics

    # ---- one update ---------------------------------------------------------------------------
    def _batch(self) -> dict[str, Tensor]:
        raw = {k: np.stack([np.asarray(s[k]) for s in self.rollout]) for k in FIELDS}
        enc = self.model.encoder
        with torch.no_grad():
            codes = torch.from_numpy(raw["codes"].astype(np.int64))
            received = torch.from_numpy(raw["received"].astype(np.float32))
            full = enc.tokens(enc.codebook[codes])
            tokens = enc.server_tokens(codes, received.bool())
            rows = sorted(self.bootstrap)
            boot = torch.from_numpy(np.stack([self.bootstrap[r] for r in rows]).astype(np.int64))
            boot_full = enc.tokens(enc.codebook[boot])
            value_in = full
            if self.agent.header.bits:  # the header's position N, as the server embeds it
                ok = torch.from_numpy(raw["header_ok"].astype(np.float32))[:, None]
                head = self._header_rows(raw["proprio"])
                tokens = torch.cat([tokens, (head * ok)[:, None]], dim=1)
                received = torch.cat([received, ok], dim=1)
                value_in = torch.cat([full, head[:, None]], dim=1)
                boot_head = self._header_rows(np.stack([self.boot_proprio[r] for r in rows]))
                boot_full = torch.cat([boot_full, boot_head[:, None]], dim=1)
        batch = {k: torch.from_numpy(np.asarray(v, np.float32)) for k, v in raw.items()
                 if k not in ("codes", "received", "proprio", "header_ok")}
        return {**batch, "full": full, "tokens": tokens, "received": received,
                "value_in": value_in, "boot_rows": torch.tensor(rows, dtype=torch.long),
                "boot_full": boot_full}

    def _header_rows(self, proprio: np.ndarray) -> Tensor:
        return header_rows(proprio, self.agent.header, self.model.encoder.params.token_dim)

    def _evaluate(self, batch: dict[str, Tensor], rows: Tensor | None = None) -> dict[str, Tensor]:
        """log π (joint), entropy and V(s_t) of ``rows`` (all), and V(s_{t+1}) where bootstrapped.

        Recurrent: the memory is recomputed along the whole rollout from the memory at its
        start, reset at each episode's first slot (so only ``rows=None`` is allowed)."""
        m = self.model
        take = (lambda x: x) if rows is None else (lambda x: x[rows])
        h_before = None
        if m.recurrent:
            feats, h_before, h_after = self._unroll(batch)
        else:
            feats, _ = m.actor_step(take(batch["tokens"]), take(batch["received"]), None, None)
        mean = m.actor(feats)
        log_std = m.log_std.expand_as(mean)
        log_prob = gaussian_log_prob(take(batch["raw_action"]), mean, log_std)
        entropy = gaussian_entropy_sum(log_std)
        logits = m.gate(take(batch["full"]))
        gate_lp = bernoulli_log_prob(logits, take(batch["sampled"])) * take(batch["gated"])
        gate_h = bernoulli_entropy(logits) * take(batch["gated"])
        out = {"log_prob": log_prob + gate_lp, "entropy": entropy, "gate_entropy": gate_h,
               "value": m.value(take(batch["value_in"]), h_before)}
        if rows is None:
            b = batch["boot_rows"]
            out["boot_value"] = m.value(batch["boot_full"], None if h_before is None
                                        else h_after[b])
        return out

    def _unroll(self, batch) -> tuple[Tensor, Tensor, Tensor]:
        m = self.model
        h = torch.from_numpy(np.asarray(self.h_start, np.float32))[None]
        before, after = [], []
        for t in range(batch["first"].shape[0]):
            if batch["first"][t] > 0:
                h = torch.zeros_like(h)
            before.append(h)
            h, _ = m.actor_step(batch["tokens"][t:t + 1], batch["received"][t:t + 1],
                                batch["prev_action"][t:t + 1], h)
            after.append(h)
        after_t = torch.cat(after)
        return after_t, torch.cat(before), after_t

    def _advantages(self, batch, old) -> tuple[Tensor, Tensor]:
        values = old["value"].double().numpy()
        next_values = np.append(values[1:], 0.0)
        next_values[batch["boot_rows"].numpy()] = old["boot_value"].double().numpy()
        rewards = batch["norm_reward"].double().numpy()
        adv = gae(rewards, values, next_values, batch["terminated"].numpy(),
                  batch["end"].numpy(), self.gamma, self.p.gae_lambda)
        adv_t = torch.from_numpy(adv.astype(np.float32))
        return adv_t, adv_t + old["value"]

    def update(self) -> dict[str, float]:
        """One A2C step or PPO's epochs on the rollout; clears it. Raises ``NonFiniteLoss``."""
        start = time.perf_counter()
        batch = self._batch()
        with torch.no_grad():
            old = self._evaluate(batch)
        advantages, returns = self._advantages(batch, old)
        lr = self.p.lr * (max(0.0, 1.0 - self.updates * self.p.rollout_steps / self.total_steps)
                          if self.p.anneal_lr else 1.0)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        if self.agent.algorithm == "ppo":
            metrics = self._ppo(batch, old, advantages, returns)
        else:
            metrics = self._a2c(batch, advantages, returns)
        with torch.no_grad():
            self.model.norm.update(batch["full"])
        metrics.update({
            "train/explained_variance": explained_variance(old["value"], returns),
            "train/lr": lr, "train/shaped_reward": float(batch["reward"].mean()),
            "train/bits": float(batch["bits"].mean()),
            "train/action_std": float(self.model.log_std.detach().exp().mean()),
            "train/update_ms": 1e3 * (time.perf_counter() - start)})
        self.rollout, self.bootstrap, self.boot_proprio = [], {}, {}
        self.updates += 1
        return metrics

    def _a2c(self, batch, advantages, returns) -> dict[str, float]:
        new = self._evaluate(batch)
        p = self.p
        entropy = p.entropy_coef * new["entropy"] + p.gate_entropy_coef * new["gate_entropy"]
        loss, metrics = advantage_actor_critic_loss(new["log_prob"], advantages, new["value"],
                                                    returns, entropy, p.value_coef, 1.0)
        self._step(loss)
        return {**metrics, "train/entropy": new["entropy"].mean().item(),
                "train/gate_entropy": new["gate_entropy"].mean().item()}

    def _ppo(self, batch, old, advantages, returns) -> dict[str, float]:
        p, size = self.p, batch["first"].shape[0]
        per = size // p.minibatches
        logs: list[dict] = []
        for _ in range(p.epochs):
            order = torch.from_numpy(self.rng.permutation(size))
            for k in range(p.minibatches):
                rows = order[k * per:(k + 1) * per]
                new = self._evaluate(batch, rows)
                adv = advantages[rows]
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)  # per-minibatch normalisation
                policy, metrics = ppo_clip_loss(new["log_prob"], old["log_prob"][rows], adv,
                                                p.clip)
                value = clipped_value_loss(new["value"], old["value"][rows], returns[rows],
                                           p.value_clip)
                entropy = (p.entropy_coef * new["entropy"]
                           + p.gate_entropy_coef * new["gate_entropy"]).mean()
                self._step(policy + p.value_coef * value - entropy)
                logs.append({**metrics, "train/policy_loss": policy.item(),
                             "train/value_loss": value.item(),
                             "train/entropy": new["entropy"].mean().item(),
                             "train/gate_entropy": new["gate_entropy"].mean().item()})
            if p.target_kl is not None and logs[-1]["train/approx_kl"] > p.target_kl:
                break
        return {k: float(np.mean([x[k] for x in logs])) for k in logs[0]}

    def _step(self, loss: Tensor) -> None:
        if not torch.isfinite(loss):
            raise NonFiniteLoss(f"the {self.agent.name} loss is {float(loss.detach())}")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        # Over the optimiser's parameters only: a frozen encoder's stale .grad must not count
        nn.utils.clip_grad_norm_(self.trainable, self.p.max_grad_norm)
        self.optimizer.step()

    # ---- checkpoints --------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"optimizer": self.optimizer.state_dict(), "price": self.price.state_dict(),
                "scaler": self.scaler.state_dict(), "rng": self.rng.bit_generator.state,
                "agent_generator": self.agent.generator.get_state(), "rollout": self.rollout,
                "h_start": self.h_start, "bootstrap": self.bootstrap,
                "boot_proprio": self.boot_proprio, "first": self.first,
                "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
        self.price.load_state_dict(state["price"])
        self.scaler.load_state_dict(state["scaler"])
        self.rng.bit_generator.state = state["rng"]
        self.agent.generator.set_state(state["agent_generator"])
        self.rollout, self.h_start = state["rollout"], state["h_start"]
        self.bootstrap, self.first, self.updates = state["bootstrap"], state["first"], \
            state["updates"]
        self.boot_proprio = state.get("boot_proprio", {})
