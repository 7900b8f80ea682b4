"""The encoder objective L_enc (paper Sec. IV-C) and the token-importance scores built on it."""

from __future__ import annotations

import torch
from torch import Tensor

from .encoder import SemanticEncoder
from .quantizer import Quantized

BATCH_KEYS = ("image", "proprio", "action", "next_image", "next_proprio", "ret")


def code_usage(codes: Tensor, num_codes: int) -> tuple[float, int]:
    """(perplexity exp(H(codes)), number of distinct codes) of a batch of codes.

    Perplexity K means uniform use of the codebook; 1 means collapse onto one code.
    """
    counts = torch.bincount(codes.reshape(-1), minlength=num_codes).to(torch.float64)
    probs = counts[counts > 0] / counts.sum()
    return float(torch.exp(-(probs * probs.log()).sum())), int((counts > 0).sum())


TD_VARIANTS = ("td", "frozen", "no_action_cond")


def td_term(prediction: Tensor, target: Tensor) -> Tensor:
    """‖ẑ_{t+1} − sg(z_{t+1})‖², summed over the N × D token entries, mean over the batch."""
    return (prediction - target.detach()).pow(2).sum((1, 2)).mean()


def value_term(value: Tensor, ret: Tensor) -> Tensor:
    """(Ω_χ(z_t) − G_t)², mean over the batch (β_χ is applied by the caller)."""
    return (value - ret.to(value.dtype)).pow(2).mean()


def reconstruction_term(decoded: Tensor, image: Tensor) -> Tensor:
    """‖x̂_t − x_t‖² with x_t = image / 255 ∈ [0, 1], summed over H × W × 3, mean over the batch."""
    return (decoded - image.to(decoded.dtype) / 255.0).pow(2).sum((1, 2, 3)).mean()


def geometry_targets(geometry: Tensor, grid_rows: int, grid_cols: int,
                     scale_m: tuple[float, float]) -> Tensor:
    """Per-token targets of ``geometry_term``: (B, W, 2) metres → (B, N, 2) in [0, 1].

    Token n covers grid column c = n mod grid_cols, i.e. W / grid_cols image columns; its target
    is the column of those with the nearest blocking obstacle: that range / scale_m[0] and that
    obstacle's top above the UAV / scale_m[1] (the fence's infinite top clips to 1)."""
    b, w, _ = geometry.shape
    cells = geometry.reshape(b, grid_cols, w // grid_cols, 2)
    nearest = cells[..., 0].argmin(-1, keepdim=True)  # (B, cols, 1)
    picked = cells.gather(2, nearest[..., None].expand(-1, -1, -1, 2))[:, :, 0]  # (B, cols, 2)
    scale = picked.new_tensor(scale_m)
    per_column = (picked / scale).clamp(0.0, 1.0)
    return per_column.repeat(1, grid_rows, 1)  # token n = r · cols + c


def geometry_term(prediction: Tensor, target: Tensor) -> Tensor:
    """‖ĝ − g‖² summed over the N tokens' two fields, mean over the batch (β_g by the caller)."""
    return (prediction - target).pow(2).sum((1, 2)).mean()


def event_term(logit: Tensor, crash: Tensor) -> Tensor:
    """Class-balanced BCE: ½ mean over the crash frames + ½ mean over the others (a class
    absent from the batch is left out), so that the rare crashes (~10 % of frames) weigh as
    much as the safe frames."""
    losses = torch.nn.functional.binary_cross_entropy_with_logits(
        logit, crash.to(logit.dtype), reduction="none")
    parts = [losses[mask].mean() for mask in (crash, ~crash) if bool(mask.any())]
    return torch.stack(parts).mean()


def encoder_loss(
    model: SemanticEncoder, batch: dict[str, Tensor], generator: torch.Generator | None = None
) -> tuple[Tensor, dict[str, float]]:
    """L_enc of paper Sec. IV-C (eq. L_enc) plus the VQ commitment term; returns (loss, metrics).

    With z = z_q (straight-through quantised tokens) and commit = Σ_n ‖z_e,n − sg(e_{k_n})‖²:

    - ``td``, ``frozen``: ``td_term`` + β_χ ``value_term`` + β commit (``frozen``: evaluation only)
    - ``no_action_cond``: the same, with d_ω(z_t) not given the action
    - ``no_td``: β_χ ``value_term`` + β commit
    - ``reconstruction``: ``reconstruction_term`` (in place of the TD term) + β_χ ``value_term``
      + β commit, x̂_t = ``reconstruct(z_t)``
    - with ``geometry_weight`` β_g > 0 and a batch that holds ``geometry`` ((B, W, 2) metres;
      stage 1 only: stage 2's replay holds no simulator geometry), any variant adds
      β_g ``geometry_term`` (``geometry_targets``). Not in the paper: an auxiliary target that
      makes each code carry the obstacle geometry of its columns.
    - with ``event_weight`` β_e > 0 and a batch that holds ``collision_slots`` (stage 1 only),
      any variant adds β_e ``event_term``: the tokens predict a crash within
      ``event_horizon_slots`` slots (``SemanticEncoder.event_logit``). Not in the paper.

    The TD target z_{t+1} is the quantised next frame, the codebook vectors the server would
    receive. commit covers the frames encoded (t, and t+1 for the TD variants). Batch keys:
    ``image`` (B, H, W, 3) uint8, ``proprio`` (B, P), ``action`` (B, A), ``next_image``,
    ``next_proprio``, ``ret`` (B,) Monte-Carlo returns G_t.
    """
    p = model.params
    q, z_t = _encode(model, batch, p.variant in TD_VARIANTS, generator)
    value_loss = value_term(model.value(z_t), batch["ret"])
    loss = p.value_weight * value_loss + p.commitment_weight * q.commitment
    perplexity, used = code_usage(q.codes, p.codebook_size)
    metrics = {
        "encoder/value": value_loss.item(),
        "encoder/commitment": q.commitment.item(),
        "encoder/perplexity": perplexity,
        "encoder/codes_used": float(used),
        "encoder/restarts": float(q.restarted),
    }
    if p.variant in TD_VARIANTS:
        td_loss = td_term(model.predict_next(z_t, batch["action"]), q.z_q[len(z_t) :])
        loss = loss + td_loss
        metrics["encoder/td"] = td_loss.item()
    if p.variant == "reconstruction":
        recon_loss = reconstruction_term(model.reconstruct(z_t), batch["image"])
        loss = loss + recon_loss
        metrics["encoder/recon"] = recon_loss.item()
        metrics["encoder/recon_mse"] = recon_loss.item() / batch["image"][0].numel()
    if p.geometry_weight > 0 and "geometry" in batch:
        target = geometry_targets(batch["geometry"], p.grid_rows, p.grid_cols,
                                  p.geometry_scale_m)
        geometry_loss = geometry_term(model.geometry(z_t), target)
        loss = loss + p.geometry_weight * geometry_loss
        metrics["encoder/geometry"] = geometry_loss.item()
    if p.event_weight > 0 and "collision_slots" in batch:
        crash = batch["collision_slots"] <= p.event_horizon_slots
        event_loss = event_term(model.event_logit(z_t), crash)
        loss = loss + p.event_weight * event_loss
        metrics["encoder/event"] = event_loss.item()
    metrics["encoder/loss"] = loss.item()
    return loss, metrics


def _encode(model, batch, with_next: bool, generator) -> tuple[Quantized, Tensor]:
    """Quantise o_t (and o_{t+1}) in one pass, so that both share one EMA codebook update."""
    image, proprio = batch["image"], batch["proprio"]
    if with_next:
        image = torch.cat([image, batch["next_image"]])
        proprio = torch.cat([proprio, batch["next_proprio"]])
    q = model(image, proprio, generator)
    return q, q.z_q[: len(batch["image"])]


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
