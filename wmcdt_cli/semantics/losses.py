"""The encoder objective L_enc (paper Sec. IV-C) and the token-importance scores built on it."""

from __future__ import annotations

import torch
from torch import Tensor

from .encoder import SemanticEncoder

BATCH_KEYS = ("image", "proprio", "action", "next_image", "next_proprio", "ret")


def code_usage(codes: Tensor, num_codes: int) -> tuple[float, int]:
    """(perplexity exp(H(codes)), number of distinct codes) of a batch of codes.

    Perplexity K means uniform use of the codebook; 1 means collapse onto one code.
    """
    counts = torch.bincount(codes.reshape(-1), minlength=num_codes).to(torch.float64)
    probs = counts[counts > 0] / counts.sum()
    return float(torch.exp(-(probs * probs.log()).sum())), int((counts > 0).sum())


def encoder_loss(
    model: SemanticEncoder, batch: dict[str, Tensor], generator: torch.Generator | None = None
) -> tuple[Tensor, dict[str, float]]:
    """L_enc of paper Sec. IV-C (eq. L_enc) plus the VQ commitment term; returns (loss, metrics).

    With z = z_q (straight-through quantised tokens), means over the batch, and ‖·‖² the squared
    L2 norm over all N × D token entries:

    - ``td``, ``frozen``: ‖d_ω(z_t, a_t) − sg(z_{t+1})‖² + β_χ(Ω_χ(z_t) − G_t)² + β·commit
    - ``no_action_cond``: the same with d_ω(z_t) (the action is not an input)
    - ``no_td``: β_χ(Ω_χ(z_t) − G_t)² + β·commit
    - ``reconstruction``: ‖x̂_t − x_t‖² + β_χ(Ω_χ(z_t) − G_t)² + β·commit, the image term
      replacing the TD term: x_t the image in [0, 1], x̂_t = ``reconstruct(z_t)``, the squared
      norm summed over all H × W × 3 entries (the same reduction as the TD term)

    commit = Σ_n ‖z_e,n − sg(e_{k_n})‖² over the frames encoded (t, and t+1 when the TD term is
    used). The target z_{t+1} is the quantised next frame, i.e. the codebook vectors the server
    would receive. Batch keys: ``image`` (B, H, W, 3) uint8, ``proprio`` (B, P), ``action``
    (B, A), ``next_image``, ``next_proprio``, ``ret`` (B,) Monte-Carlo returns G_t.
    ``frozen`` computes its loss for evaluation only; its parameters do not require grad.
    """
    p = model.params
    use_td = p.variant in ("td", "frozen", "no_action_cond")
    image, proprio = batch["image"], batch["proprio"]
    if use_td:  # one pass over [o_t; o_{t+1}] so that both halves share one EMA update
        image = torch.cat([image, batch["next_image"]])
        proprio = torch.cat([proprio, batch["next_proprio"]])
    q = model(image, proprio, generator)
    z_t = q.z_q[: batch["image"].shape[0]]
    value_term = (model.value(z_t) - batch["ret"].to(z_t.dtype)).pow(2).mean()
    loss = p.value_weight * value_term + p.commitment_weight * q.commitment
    perplexity, used = code_usage(q.codes, p.codebook_size)
    metrics = {
        "encoder/value": value_term.item(),
        "encoder/commitment": q.commitment.item(),
        "encoder/perplexity": perplexity,
        "encoder/codes_used": float(used),
        "encoder/restarts": float(q.restarted),
    }
    if use_td:
        z_next = q.z_q[z_t.shape[0] :].detach()
        td_term = (model.predict_next(z_t, batch["action"]) - z_next).pow(2).sum((1, 2)).mean()
        loss = loss + td_term
        metrics["encoder/td"] = td_term.item()
    if p.variant == "reconstruction":
        target = batch["image"].to(z_t.dtype) / 255.0
        recon_term = (model.reconstruct(z_t) - target).pow(2).sum((1, 2, 3)).mean()
        loss = loss + recon_term
        metrics["encoder/recon"] = recon_term.item()
        metrics["encoder/recon_mse"] = recon_term.item() / target[0].numel()
    metrics["encoder/loss"] = loss.item()
    return loss, metrics


def saliency(model: SemanticEncoder, z_q: Tensor) -> Tensor:
    """Token saliency ‖∂Ω_χ(z)/∂z_n‖₂ at z = z_q: (B, N, D) → (B, N) (paper Sec. V-F baseline).

    The gradient of the value head w.r.t. each token; batch rows do not interact, so one
    backward pass of Σ_b Ω_χ(z_b) gives every row's gradient. Does not touch parameter grads.
    Works under ``no_grad`` but not inside ``inference_mode`` (autograd is off there).
    """
    with torch.enable_grad():
        # clone: an inference-mode tensor cannot join a graph, a fresh copy can.
        z = z_q.detach().clone().requires_grad_(True)
        (grad,) = torch.autograd.grad(model.value(z).sum(), z)
    return grad.norm(dim=-1)
