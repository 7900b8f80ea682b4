"""Codebook vector quantiser of the semantic tokens: 8-bit codes, EMA codebook, dead-code restarts.

Follows VQ-VAE (van den Oord et al. 2017, eqs. 1-3) with the EMA codebook of Razavi et al. 2019
(App. A.1): nearest-neighbour codes k_n = argmin_k ‖z_n − e_k‖², straight-through tokens
z_q = z_e + sg(e_k − z_e), commitment β‖z_e − sg(e_k)‖², and codebook statistics
N_k ← λN_k + (1−λ)n_k, m_k ← λm_k + (1−λ)Σ_{n: k_n=k} z_n, e_k = m_k / Ñ_k (Laplace-smoothed).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor, nn


class Quantized(NamedTuple):
    """Result of quantising a batch of encoder outputs z_e (B, N, D)."""

    z_q: Tensor  # (B, N, D) straight-through tokens: value e_{k_n}, gradient of z_e
    codes: Tensor  # (B, N) int64 in [0, K)
    # β-free commitment term: mean over the batch of Σ_n ‖z_e,n − sg(e_{k_n})‖².
    commitment: Tensor
    restarted: int  # codes re-seeded by this call (0 outside train mode)


def squared_distances(z: Tensor, codebook: Tensor) -> Tensor:
    """‖z_n − e_k‖² for z (..., D) and codebook (K, D) → (..., K), clamped at 0.

    Expanded as ‖z‖² − 2 z·e + ‖e‖² so that one matmul does the work.
    """
    cross = z @ codebook.T
    return ((z * z).sum(-1, keepdim=True) - 2 * cross + (codebook * codebook).sum(-1)).clamp_min(0)


def nearest_codes(z: Tensor, codebook: Tensor) -> Tensor:
    """k_n = argmin_k ‖z_n − e_k‖² (VQ-VAE eq. 1); (..., D) → (...,) int64.

    ‖z‖² is the same for every k, so it is left out of the argmin; one fused addmm computes
    ‖e_k‖² − 2 z·e_k (this is on the agent's per-slot path). ``min(-1).indices`` is the same
    first-minimum index as ``argmin`` and 2.6× faster on CPU for a replay batch.
    """
    flat = z.reshape(-1, z.shape[-1])
    scores = torch.addmm((codebook * codebook).sum(-1), flat, codebook.T, alpha=-2)
    return scores.min(-1).indices.reshape(z.shape[:-1])


def confidence(z_e: Tensor, codebook: Tensor, temperature: float) -> Tensor:
    """Soft-assignment confidence max_k softmax_k(−‖z_n − e_k‖² / τ); (B, N, D) → (B, N).

    In [1/K, 1]: 1/K only when z_n is equidistant from every code, → 1 as τ → 0 or as z_n
    approaches one code. Used by the confidence Top-K selection baseline (paper Sec. V-F).
    """
    if temperature <= 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    logits = -squared_distances(z_e, codebook) / temperature
    return torch.softmax(logits, dim=-1).amax(-1)


class VectorQuantizer(nn.Module):
    """K × D codebook with EMA updates (train mode only) and dead-code restarts.

    The codebook is a buffer, not a parameter: it moves only by the EMA statistics, never by the
    optimiser. ``cluster_size`` starts at zero, which marks the codebook as not yet fitted: the
    first train-mode call seeds all K codes from that batch's encoder outputs (data-dependent
    initialisation), so no code starts dead far from the data. An unused code keeps its vector
    (m_k and N_k decay together) until N_k nears ε, after which the smoothing shrinks it toward
    the origin; the dead-code restart replaces it long before (after ~ln(f)/ln(λ) ≈ 300
    updates for f = 0.05, λ = 0.99).
    """

    def __init__(
        self, num_codes: int, dim: int, decay: float, epsilon: float, dead_fraction: float
    ):
        super().__init__()
        self.num_codes, self.dim = num_codes, dim
        self.decay, self.epsilon, self.dead_fraction = decay, epsilon, dead_fraction
        # False pins the codebook (the ``frozen`` ablation): train mode then changes nothing.
        self.update_codebook = True
        # Before fitting, random points on the LayerNorm sphere (zero mean, norm √D) like z_e.
        init = nn.functional.layer_norm(torch.randn(num_codes, dim), (dim,))
        self.register_buffer("codebook", init)
        self.register_buffer("cluster_size", torch.zeros(num_codes))
        self.register_buffer("embed_sum", init.clone())

    @property
    def fitted(self) -> bool:
        return bool(self.cluster_size.sum() > 0)

    def forward(self, z_e: Tensor, generator: torch.Generator | None = None) -> Quantized:
        """Quantise z_e (B, N, D); in train mode (if ``update_codebook``) then move the codebook."""
        flat = z_e.detach().reshape(-1, self.dim)
        update = self.training and self.update_codebook
        if update and not self.fitted:
            self.seed_codebook(flat, generator)
        codes = nearest_codes(flat, self.codebook)
        chosen = self.codebook[codes].reshape(z_e.shape)
        commitment = (z_e - chosen).pow(2).sum((-2, -1)).mean()
        z_q = z_e + (chosen - z_e).detach()
        restarted = self._ema_update(flat, codes, generator) if update else 0
        return Quantized(z_q, codes.reshape(z_e.shape[:-1]), commitment, restarted)

    @torch.no_grad()
    def seed_codebook(self, flat: Tensor, generator: torch.Generator | None = None) -> None:
        """Set every code to a distinct random row of ``flat`` (M, D) with uniform usage."""
        rows = _sample_rows(flat, self.num_codes, generator)
        share = max(flat.shape[0] / self.num_codes, 1.0)
        self.codebook.copy_(rows)
        self.cluster_size.fill_(share)
        self.embed_sum.copy_(rows * share)

    @torch.no_grad()
    def _ema_update(self, flat: Tensor, codes: Tensor, generator: torch.Generator | None) -> int:
        """EMA step of (N_k, m_k), then restart dead codes; returns the number restarted."""
        counts = torch.bincount(codes, minlength=self.num_codes).to(flat.dtype)
        sums = torch.zeros_like(self.embed_sum).index_add_(0, codes, flat)
        self.cluster_size.mul_(self.decay).add_(counts, alpha=1 - self.decay)
        self.embed_sum.mul_(self.decay).add_(sums, alpha=1 - self.decay)
        dead = self.cluster_size < self.dead_fraction * self.cluster_size.mean()
        n_dead = int(dead.sum())
        if n_dead:
            # A dead code restarts at a recent encoder output with the uniform share of usage,
            # which gives it ~ln(dead_fraction)/ln(λ) updates to attract assignments.
            share = self.cluster_size.mean()
            rows = _sample_rows(flat, n_dead, generator)
            self.cluster_size[dead] = share
            self.embed_sum[dead] = rows * share
        total = self.cluster_size.sum()
        smoothed = (self.cluster_size + self.epsilon) / (total + self.num_codes * self.epsilon)
        self.codebook.copy_(self.embed_sum / (smoothed * total).unsqueeze(-1))
        return n_dead


def _sample_rows(flat: Tensor, count: int, generator: torch.Generator | None) -> Tensor:
    """``count`` rows of ``flat``: distinct when there are enough, else with replacement."""
    m = flat.shape[0]
    if m >= count:
        index = torch.randperm(m, generator=generator)[:count]
    else:
        index = torch.randint(m, (count,), generator=generator)
    return flat[index].clone()
