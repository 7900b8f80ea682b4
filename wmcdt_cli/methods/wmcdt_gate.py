"""WM-CDT's gate updates (Algorithm 1, lines 11–14): the CIV targets B*_t by reverse pruning
under the current gate's history, and the gate's balanced BCE toward them. A mixin of
``WmcdtLearner``, whose model, twin, replay batches, RNGs and ``_step`` it uses."""

from __future__ import annotations

import numpy as np
import torch

from ..control.compute import as_numpy, frozen
from ..selection import (
    Pruned,
    balanced_bce,
    explore_outside,
    fit_budget_many,
    gate_priority,
    reverse_prune,
    twin_returns,
)
from ..twin import TwinState, observe


def _nanmean(x: np.ndarray) -> float:
    return float(np.nanmean(x)) if np.isfinite(x).any() else 0.0


class GateUpdates:
    """The gate half of the learner: ``_gate(batch)`` is one gate step and returns its metrics.
    Needs ``model``, ``agent``, ``p``, ``compute``, ``rng``, ``generator``, ``gamma``,
    ``n_image``, ``positions`` and ``_step`` from the learner it is mixed into."""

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
