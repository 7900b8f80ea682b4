"""Symlog two-hot regression (DreamerV3, Hafner et al. 2023, Sec. "Robust predictions").

A scalar head predicts a softmax over fixed bins b_1 < … < b_K, spaced evenly in symlog space;
its prediction is the expectation Σ_k softmax(l)_k b_k and its loss the cross-entropy against the
two-hot encoding of the target. Unlike DreamerV3, the two-hot is taken in reward units (bins at
symexp of an even grid), so the expectation is the mean reward and not symexp of a mean symlog.
The cross-entropy of a ±10 event is on the scale of any other slot's, where squared error
lets a head that is right at the many small rewards ignore the rare large ones (a ±10 crash
or arrival decides an episode of this task).
"""

from __future__ import annotations

import torch
from torch import Tensor


def symlog(x: Tensor) -> Tensor:
    """symlog(x) = sign(x) ln(|x| + 1) (DreamerV3 eq. 9)."""
    return torch.sign(x) * torch.log1p(x.abs())


def symexp(x: Tensor) -> Tensor:
    """symexp(x) = sign(x) (exp(|x|) − 1), the inverse of ``symlog`` (DreamerV3 eq. 9)."""
    return torch.sign(x) * torch.expm1(x.abs())


def symlog_bins(count: int, limit: float) -> Tensor:
    """``count`` bins evenly spaced in symlog space over [−limit, limit], in reward units; the
    grid is made exactly symmetric, so an odd count has a bin at 0."""
    grid = torch.linspace(-limit, limit, count, dtype=torch.float64)
    return symexp((grid - grid.flip(0)) / 2).float()


def two_hot(target: Tensor, bins: Tensor) -> Tensor:
    """(...,) targets → (..., K) weights on the two bins around each target (DreamerV3 eq. 10).

    With b_k ≤ y < b_{k+1} the weights are (b_{k+1} − y)/(b_{k+1} − b_k) on k and the rest on
    k + 1, so Σ_k w_k b_k = y; targets outside the bins go wholly to the nearest end bin.
    """
    y = target.clamp(float(bins[0]), float(bins[-1]))
    upper = torch.searchsorted(bins, y.detach().contiguous(), right=True).clamp(1, len(bins) - 1)
    lower = upper - 1
    span = bins[upper] - bins[lower]
    w_upper = ((y - bins[lower]) / span).clamp(0.0, 1.0)
    out = torch.zeros(*y.shape, len(bins), dtype=y.dtype, device=y.device)
    out.scatter_(-1, lower.unsqueeze(-1), (1 - w_upper).unsqueeze(-1))
    out.scatter_add_(-1, upper.unsqueeze(-1), w_upper.unsqueeze(-1))
    return out


def two_hot_mean(logits: Tensor, bins: Tensor) -> Tensor:
    """The head's prediction: E[b] = Σ_k softmax(logits)_k b_k, (..., K) → (...,)."""
    return torch.softmax(logits, dim=-1) @ bins.to(logits.dtype)


def two_hot_loss(logits: Tensor, target: Tensor, bins: Tensor) -> Tensor:
    """Per-element cross-entropy −Σ_k twohot(y)_k log softmax(l)_k: (..., K), (...,) → (...,)."""
    return -(two_hot(target, bins) * torch.log_softmax(logits, dim=-1)).sum(-1)


__all__ = ["symexp", "symlog", "symlog_bins", "two_hot", "two_hot_loss", "two_hot_mean"]
