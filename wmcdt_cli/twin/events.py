"""The twin's terminal-event head: which event, if any, ended the slot that led here.

An episode of this task is decided by one ±10 event (a collision or an arrival) in one slot of
100–200, so a reward head fitted by squared error, or a continue head by plain BCE, learns to
predict "no event" everywhere. This head classifies the slot as none / collision / success from
the twin's state, trained with class-balanced cross-entropy (each class present in the batch
weighs the same); the imagined reward is then the mixture

    r̂ = P(none | s) · r̂_plain(s) + P(collision | s) · R̄_collision + P(success | s) · R̄_success

with r̂_plain the reward head trained on the event-free slots only and R̄_e the running mean
reward of event e. Balanced training inflates the rare classes: a Bayes-optimal balanced
classifier outputs p_b(e | s) ∝ p(e | s) / π_e, so the mixture uses p(e | s) ∝ p_b(e | s) · π_e
with π the running class frequencies (the prior-shift correction of Saerens et al. 2002).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

EVENT_REWARD = 5.0  # |r| at or above this is a terminal event (the per-slot terms are < 2)
CLASSES = ("none", "collision", "success")


def event_classes(reward: Tensor) -> Tensor:
    """0 (none), 1 (collision: r ≤ −5) or 2 (success: r ≥ 5) per slot."""
    return (reward <= -EVENT_REWARD).long() + 2 * (reward >= EVENT_REWARD).long()


def balanced_cross_entropy(logits: Tensor, classes: Tensor, valid: Tensor) -> Tensor:
    """Mean over the classes present among ``valid`` slots of each class's mean cross-entropy."""
    loss = F.cross_entropy(logits[valid], classes[valid], reduction="none")
    kinds = classes[valid]
    means = [loss[kinds == c].mean() for c in range(len(CLASSES)) if bool((kinds == c).any())]
    return torch.stack(means).mean() if means else logits.sum() * 0.0


class EventHead(nn.Module):
    """Logits over ``CLASSES`` from the twin's features, and the running statistics the mixture
    needs (buffers, saved with the model)."""

    def __init__(self, net: nn.Module, rate: float = 0.01):
        super().__init__()
        self.net, self.rate = net, rate
        self.register_buffer("frequency", torch.tensor([0.98, 0.01, 0.01]))
        self.register_buffer("mean_reward", torch.tensor([0.0, -10.0, 10.0]))

    def forward(self, features: Tensor) -> Tensor:
        return self.net(features).float()

    def probabilities(self, features: Tensor) -> Tensor:
        """Calibrated p(e | s): the balanced softmax times the class frequencies, renormalised."""
        p = torch.softmax(self(features), dim=-1) * self.frequency
        return p / p.sum(-1, keepdim=True)

    def mixture(self, features: Tensor, plain: Tensor) -> Tensor:
        """The module docstring's r̂ from the plain reward head's ``plain`` (...,)."""
        p = self.probabilities(features)
        return p[..., 0] * plain + p[..., 1] * self.mean_reward[1] + p[..., 2] * self.mean_reward[2]

    @torch.no_grad()
    def track(self, reward: Tensor, valid: Tensor) -> None:
        """EMA steps of the class frequencies and of each present event's mean reward."""
        classes = event_classes(reward)[valid]
        if classes.numel() == 0:
            return
        counts = torch.bincount(classes, minlength=len(CLASSES)).float()
        self.frequency.mul_(1 - self.rate).add_(self.rate * counts / counts.sum())
        for c in (1, 2):
            if counts[c] > 0:
                seen = reward[valid][classes == c].mean()
                self.mean_reward[c].mul_(1 - self.rate).add_(self.rate * seen)
