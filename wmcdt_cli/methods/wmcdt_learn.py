"""The learner of Algorithm 1: replay → twin, actor-critic, gate, encoder and price updates."""

from __future__ import annotations

import time
from contextlib import contextmanager
from types import SimpleNamespace

import numpy as np
import torch
from torch import Tensor, nn

from ..control.compute import CPU, Compute, adam, learner_model, sync
from ..control.returns import lambda_return
from ..selection import (
    Pruned,
    balanced_bce,
    explore_outside,
    fit_budget_many,
    gate_priority,
    reverse_prune,
    twin_returns,
)
from ..semantics import encoder_loss, header_rows, nearest_codes
from ..twin import (
    TwinState,
    event_diagnostics,
    observe,
    open_loop_errors,
    training_masks,
    twin_loss,
)
from .learned import NonFiniteLoss, PriceTracker
from .replay import EpisodeReplay
from .wmcdt import WmcdtAgent, selector_bits


@contextmanager
def frozen(module: nn.Module):
    """Gradients flow through ``module`` to its inputs but not into its parameters."""
    flags = [p.requires_grad for p in module.parameters()]
    module.requires_grad_(False)
    try:
        yield
    finally:
        for p, flag in zip(module.parameters(), flags, strict=True):
            p.requires_grad_(flag)


def as_numpy(x: Tensor) -> np.ndarray:
    """A learner tensor on the host in fp32 (it may be on a GPU, or bf16 under autocast)."""
    return x.detach().float().cpu().numpy()


def _nanmean(x: np.ndarray) -> float:
    return float(np.nanmean(x)) if np.isfinite(x).any() else 0.0


class WmcdtLearner:
    """Holds the replay, optimisers and counters; ``record`` slots, ``update`` from replay."""

    def __init__(self, agent: WmcdtAgent, gamma: float, seed: int, compute: Compute = CPU,
                 total_steps: int = 0):
        self.agent, self.p = agent, agent.params
        self.gate_start = self.p.gate_start(total_steps)  # env steps; a fraction of the run's
        enc = agent.model.encoder.params
        self.gamma = gamma
        # With a header, the replay's received mask has one more column: the header arrived.
        self.n_image = enc.num_tokens
        self.positions = agent.model.twin.num_tokens
        # A frozen encoder sends the codes the learner would re-encode: keep them in the replay
        self.cached = not (self.p.encoder_every and agent.model.encoder.trainable)
        self.replay = EpisodeReplay(self.p.replay_capacity,
                                    (enc.image_height_px, enc.image_width_px, 3),
                                    enc.proprio_dim, self.positions, enc.action_dim, gamma,
                                    n_codes=self.n_image if self.cached else 0)
        self.rng = np.random.default_rng([seed, 0x1EA])
        self.generator = torch.Generator().manual_seed(seed + 1)
        self.updates, self.previous_reward, self.gate_steps = 0, None, 0
        self.length = agent.twin_params.sequence_length or self.p.sequence_length
        self.use(compute)

    def use(self, compute: Compute) -> None:
        """Train on ``compute``'s device and precision (before the first update or resume):
        off the CPU the learner trains a mirror of the agent's model (``control.compute``)."""
        agent, p = self.agent, self.p
        self.compute = compute
        self.model = m = learner_model(agent.model, compute)
        self.optimizers = {
            "twin": adam(m.twin.parameters(), p.twin_lr),
            "actor": adam(m.ac.actor.parameters(), p.actor_lr),
            "critic": adam(m.ac.critic.parameters(), p.critic_lr),
            "task_critic": adam(m.task_critic.parameters(), p.critic_lr),
            "gate": adam(m.gate.parameters(), p.gate_lr),
            "encoder": adam(m.encoder.parameters(), p.encoder_lr),
        }
        # ℓ of imagined slots with the mirror's twin and gate (the agent's own on the CPU)
        self.bits_of = selector_bits(SimpleNamespace(
            model=m, context=agent.context, fixed=agent.fixed, selector=agent.selector,
            token_budget=agent.token_budget, header=agent.header))
        self.price = PriceTracker(m.alpha, agent.fixed, self.gamma, p.price_mode, p.price_value,
                                  p.price_window)

    # ---- data ---------------------------------------------------------------------------------
    def record(self, slot) -> None:
        """Append slot t (and, at the episode's end, the final observation) to the replay."""
        n = self.positions
        received = self._received(slot.reception)
        lost = slot.reception is not None and (bool(np.any(slot.reception.lost)) or
                                               received.shape[0] > self.n_image and
                                               not received[-1])
        first = self.previous_reward is None
        self.replay.add(slot.obs["image"], slot.obs["proprio"], received, slot.action,
                        0.0 if first else self.previous_reward, True, first, lost,
                        self._codes(slot.obs, slot.packet))
        self.previous_reward = slot.reward
        if slot.terminated or slot.truncated:
            self.replay.add(slot.next_obs["image"], slot.next_obs["proprio"], np.zeros(n),
                            np.zeros_like(slot.action), slot.reward, not slot.terminated, False,
                            codes=self._codes(slot.next_obs, None))
            self.replay.end_episode()
            self.previous_reward = None

    def _codes(self, obs: dict, packet) -> np.ndarray | None:
        """The N codes of o_t for the replay's cache (None when it keeps none): the packet's,
        which the agent encoded this slot, else o_t encoded here (the episode's last entry)."""
        if not self.cached:
            return None
        if packet is not None and np.shape(packet.codes) == (self.n_image,):
            return packet.codes
        with torch.inference_mode():
            codes, _ = self.agent.model.encoder.agent_tokens(
                torch.as_tensor(obs["image"])[None], torch.as_tensor(obs["proprio"])[None])
        return codes[0].numpy()

    def _received(self, reception) -> np.ndarray:
        """The (positions,) 0/1 mask of what arrived: the N tokens, then the header if any."""
        if reception is None:
            return np.zeros(self.positions)
        if self.positions == self.n_image:
            return reception.received
        return np.append(reception.received, float(reception.header is not None))

    def end_episode(self, record: dict) -> None:
        self.price.add_episode(record)

    def update_price(self) -> None:
        self.price.update()

    def after_step(self, env_steps: int) -> dict[str, float] | None:
        """Every ``train_every`` env steps once the replay is filled: an update stage, then the
        price; returns the last update's metrics with the achieved replay ratio."""
        if not self.ready or env_steps % self.p.train_every:
            return None
        for _ in range(self.p.updates_per_stage):
            metrics = self.update()
        self.update_price()
        if self.compute.mirrored:  # acting uses the new weights from the next slot on
            self.model.env_steps.copy_(self.agent.model.env_steps)  # the loop counts there
            sync(self.model, self.agent.model)
        metrics["train/ratio"] = self.updates * self.p.batch_size * self.length / env_steps
        return metrics

    @property
    def ready(self) -> bool:
        return self.replay.size >= max(self.p.prefill_steps, self.length)

    def batch(self) -> dict[str, Tensor]:
        raw = self.replay.sample(self.rng, self.p.batch_size, self.length)
        encoder, put = self.model.encoder, self.compute.tensor
        with torch.no_grad(), torch.autocast(self.compute.device.type, enabled=False):
            codes = self._batch_codes(raw)
            full = encoder.tokens(encoder.codebook[codes]).float()
            if self.positions > self.n_image:  # the header's position, as the server embeds it
                rows = header_rows(raw["proprio"], self.agent.header,
                                   full.shape[-1]).to(full.device)
                full = torch.cat([full, rows.unsqueeze(2)], dim=2)
        masks = training_masks(raw["received"], self.rng, self.agent.twin_params.submask_fraction)
        received = put(masks.astype(np.float32))
        action = put(raw["action"])
        prev = torch.cat([torch.zeros_like(action[:, :1]), action[:, :-1]], dim=1)
        return {"tokens": full * received.unsqueeze(-1), "received": received, "full": full,
                "codes": codes, "prev_action": prev, "reward_in": put(raw["reward_in"]),
                "cont": put(raw["cont"]), "first": put(raw["first"]), "raw": raw}

    def _batch_codes(self, raw: dict) -> Tensor:
        """(B, L, N) codes of the sampled frames: the replay's cache where every row has one,
        else the frames re-encoded (fp32 even under bf16 autocast: the codes must be the ones
        the agent would send)."""
        if self.cached and (raw["codes"] >= 0).all():
            return self.compute.tensor(raw["codes"].astype(np.int64))
        encoder, put = self.model.encoder, self.compute.tensor
        b, length = raw["first"].shape
        image, proprio = put(raw["image"]).flatten(0, 1), put(raw["proprio"]).flatten(0, 1)
        return nearest_codes(encoder.encode(image, proprio), encoder.codebook).unflatten(
            0, (b, length))

    # ---- one update ---------------------------------------------------------------------------
    def update(self) -> dict[str, float]:
        """One gradient step of the twin and the actor-critic, and on schedule of the gate and
        the encoder; returns the metrics (raises ``NonFiniteLoss`` on NaN/inf)."""
        start = time.perf_counter()
        with self.compute.autocast():
            metrics = self._update_parts()
        self.updates += 1
        metrics["train/alpha"] = float(self.model.alpha)
        metrics["train/update_ms"] = 1e3 * (time.perf_counter() - start)
        return metrics

    def _update_parts(self) -> dict[str, float]:
        batch = self.batch()
        loss, metrics, (states, _) = twin_loss(self.model.twin, batch)
        self._step("twin", loss, self.model.twin)
        metrics.update(self._control(states, batch))
        if self.agent.selector.learned:
            if self.updates % self.p.gate_every == 0 and \
                    int(self.agent.model.env_steps) >= self.gate_start:
                metrics.update(self._gate(batch))
                self.gate_steps += 1
            # in every record: the report flags a run whose gate never trained (docs/logs.md)
            metrics.update({"selector/gate_steps": self.gate_steps,
                            "selector/gate_start": self.gate_start})
        if self.p.encoder_every and self.model.encoder.trainable and \
                self.updates % self.p.encoder_every == 0:
            with torch.autocast(self.compute.device.type, enabled=False):  # codebook EMA in fp32
                metrics.update(self._encoder(batch["raw"]))
        if self.updates % 50 == 0:
            encoder = self.model.encoder
            metrics.update(open_loop_errors(self.model.twin, batch, self.length // 4, self.gamma,
                                            encoder.codebook, encoder.position_embedding))
            metrics.update(event_diagnostics(self.model.twin, batch, states, encoder.codebook,
                                             encoder.position_embedding))
        return metrics

    def _step(self, name: str, loss: Tensor, module: nn.Module) -> None:
        if not torch.isfinite(loss):
            raise NonFiniteLoss(f"the {name} loss is {float(loss.detach())}")
        optimizer = self.optimizers[name]
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(module.parameters(), self.p.grad_clip)
        optimizer.step()

    def _control(self, states, batch) -> dict[str, float]:
        ac, twin = self.model.ac, self.model.twin
        h, u = torch.cat([s.h for s in states]), torch.cat([s.u for s in states])
        cont = batch["cont"].transpose(0, 1).reshape(-1)
        pick = self.compute.tensor(self.rng.permutation(len(h))[: self.p.imagine_starts])
        start, cont = TwinState(h[pick].detach(), u[pick].detach()), cont[pick]
        rollout: dict = {}
        with frozen(twin):
            actor_loss, critic_loss, metrics = ac.losses(
                twin, start, cont, self.gamma, float(self.model.alpha), self.bits_of, rollout)
        self._step("actor", actor_loss, ac.actor)
        if self.p.replay_value_weight:
            replay_loss, replay_metrics = self._replay_value(states, batch)
            critic_loss = critic_loss + self.p.replay_value_weight * replay_loss
            metrics.update(replay_metrics)
        self._step("critic", critic_loss, ac.critic)
        ac.update_slow_critic()
        if self.p.civ_bootstrap and self.p.civ_value == "task":
            metrics.update(self._task_critic(rollout))
        return metrics

    def _replay_value(self, states, batch) -> tuple[Tensor, dict[str, float]]:
        """The critic's loss on the batch's real slots, on the reward it is the critic of:
        r − α ℓ, with ℓ what the current selector would send there (as in imagination)."""
        feats = torch.stack([s.features() for s in states]).detach()  # (L, B, F)
        reward = batch["reward_in"].transpose(0, 1).float()
        alpha = float(self.model.alpha)
        if alpha != 0:
            with torch.no_grad():
                reward = reward - alpha * self.bits_of(feats).float()
        return self.model.ac.replay_value_loss(feats, reward, batch["cont"].transpose(0, 1),
                                               batch["first"].transpose(0, 1), self.gamma)

    def _task_critic(self, rollout: dict) -> dict[str, float]:
        """V_task on the λ-returns (paper eq. lambda-return) of the twin's task reward r̂ over the
        actor-critic's own rollouts (no price): the bootstrap of CIV̂, which estimates the task
        return. One more critic forward and backward per update."""
        m, feats = self.model, rollout["feats"]
        with torch.no_grad():
            returns = lambda_return(rollout["reward"], m.slow_task_critic(feats), rollout["cont"],
                                    self.gamma, self.p.lam)
        value = m.task_critic(feats[:-1])
        loss = 0.5 * (rollout["weight"] * (value - returns).pow(2)).mean()
        self._step("task_critic", loss, m.task_critic)
        with torch.no_grad():
            tau = m.ac.params.critic_ema
            for slow, fast in zip(m.slow_task_critic.parameters(), m.task_critic.parameters(),
                                  strict=True):
                slow.mul_(1 - tau).add_(tau * fast)
        return {"control/task_critic": loss.item()}

    def _encoder(self, raw: dict) -> dict[str, float]:
        """One L_enc step (stage 2) on replayed transitions whose G_t is known."""
        ok = raw["ret_known"][:, :-1] & ~raw["first"][:, 1:]
        rows, cols = np.nonzero(ok)
        if len(rows) == 0:
            return {}
        pick = self.rng.permutation(len(rows))[: self.p.encoder_batch]
        rows, cols = rows[pick], cols[pick]

        def take(key, shift=0):
            return self.compute.tensor(raw[key][rows, cols + shift])

        data = {"image": take("image"), "proprio": take("proprio"), "action": take("action"),
                "next_image": take("image", 1), "next_proprio": take("proprio", 1),
                "ret": take("ret")}
        encoder = self.model.encoder.train()
        loss, metrics = encoder_loss(encoder, data, self.generator)
        self._step("encoder", loss, encoder)
        encoder.eval()
        return metrics

    def _gate(self, batch) -> dict[str, float]:
        """BCE of the gate toward B*_t, the reverse-pruned subsets of ``gate_batch`` slots.

        The belief that CIV̂ starts from is re-filtered with what the *current* gate sends (minus
        the packets the channel lost), not with the replayed masks: the value of slot t's
        tokens depends on what the history already told the server, and under a gate that
        sends little the history is poor. Judging tokens against a history of full packets
        makes each one look redundant, and the gate then learns to send nothing.
        """
        b, length = batch["first"].shape
        before = self._on_policy_history(batch)
        late = np.arange(length // 2, length)  # slots with at least L/2 of history
        pick = self.rng.choice(b * len(late), size=min(self.p.gate_batch, b * len(late)),
                               replace=False)
        rows, cols = pick // len(late), late[pick % len(late)]
        at = (self.compute.tensor(rows), self.compute.tensor(cols))
        full = batch["full"][at]
        h = torch.stack([s.h for s, _ in before]).detach()  # (L, B, deter)
        u = torch.stack([s.u for s, _ in before]).detach()
        state = TwinState(h[at[::-1]], u[at[::-1]])
        prev = torch.stack([a for _, a in before])[at[::-1]]
        logits = self.model.gate(full[:, :self.n_image]).float()
        pruned, explored = self._targets(full, state, prev, as_numpy(torch.sigmoid(logits)))
        loss = balanced_bce(logits, self.compute.tensor(pruned.masks).float())
        self._step("gate", loss, self.model.gate)
        return {"selector/bce": loss.item(), "selector/kept_tokens": float(
                    pruned.masks.sum(1).mean()),
                "selector/civ_mean": _nanmean(pruned.civ), "selector/civ_se_mean": _nanmean(
                    pruned.civ_se), "selector/ucb_pruned": float(pruned.ucb_pruned.mean()),
                "selector/explored": float(explored.mean())}

    @torch.no_grad()
    def _on_policy_history(self, batch) -> list:
        full = batch["full"]
        probs = as_numpy(torch.sigmoid(self.model.gate(full[..., :self.n_image, :])))
        agent, budget = self.agent, self.agent.token_budget
        sent = fit_budget_many(gate_priority(probs.reshape(-1, probs.shape[-1])), agent.fixed,
                               budget).reshape(probs.shape).astype(np.float32)
        sent = self._with_header(sent) * ~batch["raw"]["lost"][..., None]
        mask = self.compute.tensor(sent)
        _, _, _, before = observe(self.model.twin, full * mask.unsqueeze(-1), mask,
                                  batch["prev_action"], batch["first"], with_prior=False)
        return before

    def _targets(self, full, state, prev, probs) -> tuple[Pruned, np.ndarray]:
        """B*_t of the gate batch, and which slots took a token from outside TopM into B⁽⁰⁾."""
        agent, twin, actor, p = self.agent, self.model.twin, self.model.ac.actor, self.p
        kind, budget = agent.selector.kind, agent.token_budget
        codes_lengths = np.stack([agent.fixed] * len(probs))
        initial = fit_budget_many(probs, agent.fixed, budget)
        if kind == "no_civ":
            none = np.full(probs.shape, np.nan)
            return (Pruned(self._saliency_targets(full, state, prev, initial), none, none,
                           np.zeros(len(probs), np.int64)), np.zeros(len(probs), bool))
        initial, explored = explore_outside(initial, probs, codes_lengths, budget,
                                            p.civ_explore, self.rng)
        myopic = kind == "myopic_voi"  # the one-slot value of information: no bootstrap
        horizon = 1 if myopic else p.horizon
        critic = None if myopic else self.model.civ_critic(p)

        def q(rows: np.ndarray, masks: np.ndarray) -> np.ndarray:
            at = self.compute.tensor(rows)
            masks = self._with_header(masks)
            return as_numpy(twin_returns(twin, actor, TwinState(state.h[at], state.u[at]),
                                         prev[at], full[at], self.compute.tensor(masks), horizon,
                                         self.gamma, self.generator, critic, draws=p.civ_draws))

        return reverse_prune(q, initial, codes_lengths, float(self.model.alpha), budget,
                             priced=kind != "no_per_bit", iterative=kind != "no_reverse_pruning",
                             ucb_z=p.civ_ucb_z), explored

    def _saliency_targets(self, full, state, prev, initial) -> np.ndarray:
        """``no_civ``: the M_t tokens whose received vector moves V(s_t) most (one backward)."""
        twin, critic = self.model.twin, self.model.ac.critic
        tokens = full.detach().clone().requires_grad_(True)
        ones = tokens.new_ones(tokens.shape[:2])
        with frozen(twin), frozen(critic):
            belief, _, _ = twin.filter(state, prev, tokens, ones,
                                       tokens.new_zeros(len(full), twin.stoch))
            (grad,) = torch.autograd.grad(critic(belief.features()).sum(), tokens)
        score = as_numpy(grad.norm(dim=-1))[:, :self.n_image]
        count = initial.sum(1)
        return fit_budget_many(score, self.agent.fixed, count.astype(np.int64) *
                               int(self.agent.fixed[0]))

    def _with_header(self, masks: np.ndarray) -> np.ndarray:
        """Image-position masks (..., N) with the header's position appended as sent."""
        if self.positions == self.n_image:
            return masks
        return np.concatenate([masks, np.ones((*masks.shape[:-1], 1), masks.dtype)], axis=-1)

    # ---- checkpoints --------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
                "replay": self.replay.state_dict(), "rng": self.rng.bit_generator.state,
                "generator": self.generator.get_state(),
                "agent_generator": self.agent.generator.get_state(),
                "recent": self.price.state_dict(), "updates": self.updates,
                "previous_reward": self.previous_reward, "gate_steps": self.gate_steps}

    def load_state_dict(self, state: dict) -> None:
        sync(self.agent.model, self.model)  # the resumed weights, into the mirror
        for key, opt in self.optimizers.items():
            if key in state["optimizers"]:  # a checkpoint from before the task critic: fresh
                opt.load_state_dict(state["optimizers"][key])
        self.replay.load_state_dict(state["replay"])
        self.rng.bit_generator.state = state["rng"]
        self.generator.set_state(state["generator"])
        self.agent.generator.set_state(state["agent_generator"])
        self.price.load_state_dict(state["recent"])
        self.updates, self.previous_reward = state["updates"], state["previous_reward"]
        self.gate_steps = state.get("gate_steps", 0)
