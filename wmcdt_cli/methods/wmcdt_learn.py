"""The learner of Algorithm 1: replay → twin, actor-critic, gate, encoder and price updates."""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import torch
from torch import Tensor, nn

from ..control.compute import CPU, Compute, adam, frozen, learner_model, sync
from ..control.returns import lambda_return
from ..semantics import encoder_loss, header_rows, nearest_codes
from ..twin import (
    TwinState,
    event_diagnostics,
    open_loop_errors,
    training_masks,
    twin_loss,
)
from .learned import NonFiniteLoss, PriceTracker
from .replay import EpisodeReplay
from .wmcdt import WmcdtAgent, selector_bits
from .wmcdt_gate import GateUpdates


class WmcdtLearner(GateUpdates):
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
