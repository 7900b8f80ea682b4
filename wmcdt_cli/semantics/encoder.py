"""The semantic encoder f_ω with its TD head d_ω, value head Ω_χ and optional decoder (Sec. IV-C).

Agent side: image (B, H, W, 3) uint8 and proprio (B, 7) → z_e (B, N, D) → 8-bit codes (B, N).
Server side: ``server_tokens(codes, mask)`` = e_{k_n} + p_n for the received positions n, where
p_n is a learned position embedding. Positions are not quantised because the packet carries them
(the server knows which slot n every code fills); the codes carry only *what* is in a patch.

Token n covers grid cell (row, col) = divmod(n, grid_cols) of the image, row 0 at the top.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .params import EncoderParams, patch_shape
from .quantizer import Quantized, VectorQuantizer, nearest_codes


def space_to_depth(x: Tensor, k: int | tuple[int, int]) -> Tensor:
    """(B, H, W, C) → (B, H/kh, W/kw, kh·kw·C), each kh × kw cell flattened as (row, col, channel).

    ``k`` is a side (square cells) or (kh, kw). A Linear layer on the result is exactly a Conv2d
    with kernel = stride = k; at batch 1 it costs about half of ``nn.Conv2d`` on CPU, which is
    what keeps agent-side encoding under 0.2 ms.
    """
    kh, kw = patch_shape(k)
    b, h, w, c = x.shape
    x = x.reshape(b, h // kh, kh, w // kw, kw, c).permute(0, 1, 3, 2, 4, 5)
    return x.reshape(b, h // kh, w // kw, kh * kw * c)


def depth_to_space(x: Tensor, k: int | tuple[int, int], channels: int) -> Tensor:
    """Inverse of ``space_to_depth``: (B, h, w, kh·kw·C) → (B, h·kh, w·kw, C)."""
    kh, kw = patch_shape(k)
    b, h, w, _ = x.shape
    x = x.reshape(b, h, w, kh, kw, channels).permute(0, 1, 3, 2, 4, 5)
    return x.reshape(b, h * kh, w * kw, channels)


def _mlp(n_in: int, hidden: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(n_in, hidden),
        nn.ELU(),
        nn.Linear(hidden, hidden),
        nn.ELU(),
        nn.Linear(hidden, n_out),
    )


class SemanticEncoder(nn.Module):
    """f_ω (patch CNN + proprio FiLM + LayerNorm), the VQ codebook, and the training heads.

    f_ω: each CNN stage is a non-overlapping convolution + ELU; the last feature map is the
    grid_rows × grid_cols token grid. With ``context_rows``/``context_cols`` > 0 a residual
    layer mixes each cell with its neighbourhood; then each cell is projected to D. With
    ``proprio_film`` the proprio vector (scaled by ``proprio_scale``) modulates every token by
    a scale-only FiLM, z ← z·(1 + γ(p)) (the GPS/IMU then reaches the server only inside the
    codes); without it a token's code is a function of the image alone and ``proprio`` is
    ignored. A LayerNorm without affine parameters bounds each token: zero mean, norm √D (= 8).

    Heads, trained only in centralised training: ``predict_next`` = d_ω(z_t, a_t), an MLP over the
    flattened quantised tokens (and the action, unless ``no_action_cond``); ``value`` = Ω_χ(z_t),
    a per-token MLP over z_n + p_n, mean-pooled, then an MLP to a scalar (permutation-invariant
    like the server's set encoder, and it is what trains the position embedding); ``reconstruct``
    (``reconstruction`` variant only) decodes each token back to its own image patch;
    ``geometry`` and ``event_scores``/``event_logit`` exist only with their stage-1 weights > 0.
    """

    def __init__(self, params: EncoderParams | None = None):
        super().__init__()
        p = self.params = params or EncoderParams()
        n, d, hidden = p.num_tokens, p.token_dim, p.hidden_dim
        stages, c_in = [], 3
        for c_out, k in zip(p.cnn_channels, p.cnn_patch_sizes, strict=True):
            stages.append(nn.Linear(math.prod(patch_shape(k)) * c_in, c_out))
            c_in = c_out
        self.stages = nn.ModuleList(stages)
        window = (2 * p.context_rows + 1) * (2 * p.context_cols + 1)
        self.context = nn.Linear(window * c_in, c_in) if window > 1 else None
        self.token_proj = nn.Linear(c_in, d)
        # Scale-only FiLM: an additive term β(p), shared by all 32 tokens of a frame, let the TD
        # objective collapse every token of a frame onto one proprio-driven code (measured: 1.3
        # distinct codes per frame with β, 7.9 without, at a lower TD loss), leaving selection
        # nothing to choose between.
        self.film = nn.Sequential(nn.Linear(p.proprio_dim, hidden), nn.ELU(),
                                  nn.Linear(hidden, d)) if p.proprio_film else None
        self.register_buffer("proprio_scale", torch.tensor(p.proprio_scale, dtype=torch.float32))
        # N(0, 1) entries: a position vector is as long as a token, so positions stay separable.
        self.position_embedding = nn.Parameter(torch.randn(n, d))
        self.quantizer = VectorQuantizer(
            p.codebook_size, d, p.ema_decay, p.ema_epsilon, p.dead_code_fraction
        )
        action_in = 0 if p.variant == "no_action_cond" else p.action_dim
        self.td_head = _mlp(n * d + action_in, hidden, n * d)
        # Ω_χ = offset + scale · MLP(z): the affine is fitted to the training returns once
        # (``set_return_statistics``) so that the MLP works at O(1) scale whatever the rewards.
        self.register_buffer("return_offset", torch.zeros(()))
        self.register_buffer("return_scale", torch.ones(()))
        self.register_buffer("return_statistics_set", torch.zeros((), dtype=torch.bool))
        self.value_token = nn.Sequential(nn.Linear(d, hidden), nn.ELU())
        self.value_out = nn.Sequential(nn.Linear(hidden, hidden), nn.ELU(), nn.Linear(hidden, 1))
        self.geometry_head = _mlp(d, hidden, 2) if p.geometry_weight > 0 else None
        self.event_head = _mlp(d, hidden, 1) if p.event_weight > 0 else None
        patch = math.prod(p.token_patch_px)
        self.decoder = _mlp(d, hidden, patch * 3) if p.variant == "reconstruction" else None
        if not p.trainable:
            self.requires_grad_(False)
            self.quantizer.update_codebook = False

    @property
    def trainable(self) -> bool:
        return self.params.trainable

    @property
    def codebook(self) -> Tensor:
        """The K × D codebook e_k (a buffer shared by agent and server)."""
        return self.quantizer.codebook

    # ---- agent side ---------------------------------------------------------------------------

    def encode(self, image: Tensor, proprio: Tensor) -> Tensor:
        """z_e = f_ω(o_t) (paper eq. for z_t): (B, H, W, 3) uint8, (B, P) → (B, N, D), bounded."""
        p = self.params
        # Cells are cut from the uint8 frame: a quarter of the bytes for the permuting copy,
        # and the same values, since the scaling is elementwise.
        x = space_to_depth(image, p.cnn_patch_sizes[0]).to(torch.float32) / 255.0
        for i, (stage, k) in enumerate(zip(self.stages, p.cnn_patch_sizes, strict=True)):
            x = F.elu(stage(x if i == 0 else space_to_depth(x, k)))
        if self.context is not None:
            x = x + F.elu(self.context(self._neighbourhood(x)))
        x = self.token_proj(x.reshape(x.shape[0], p.num_tokens, -1))
        if self.film is not None:
            x = x * (1 + self.film(proprio / self.proprio_scale).unsqueeze(1))
        return F.layer_norm(x, (p.token_dim,))

    def _neighbourhood(self, x: Tensor) -> Tensor:
        """(B, R, C, ch) grid → (B, R, C, window·ch): each cell's zero-padded neighbourhood."""
        p = self.params
        b, rows, cols, ch = x.shape
        window = (2 * p.context_rows + 1, 2 * p.context_cols + 1)
        cells = F.unfold(x.permute(0, 3, 1, 2), window, padding=(p.context_rows, p.context_cols))
        return cells.transpose(1, 2).reshape(b, rows, cols, -1)

    def forward(
        self, image: Tensor, proprio: Tensor, generator: torch.Generator | None = None
    ) -> Quantized:
        """Encode and quantise; in train mode the codebook's EMA statistics move too."""
        return self.quantizer(self.encode(image, proprio), generator)

    def agent_tokens(self, image: Tensor, proprio: Tensor) -> tuple[Tensor, Tensor]:
        """What the physical agent computes each slot: (codes (B, N) int64, e_codes (B, N, D)).

        No commitment term, EMA or straight-through bookkeeping; call under ``inference_mode``.
        """
        codes = nearest_codes(self.encode(image, proprio), self.quantizer.codebook)
        return codes, self.quantizer.codebook[codes]

    # ---- server side --------------------------------------------------------------------------

    def tokens(self, z_q: Tensor) -> Tensor:
        """Quantised tokens with their positions, z_q + p_n: (B, N, D) → (B, N, D)."""
        return z_q + self.position_embedding

    def server_tokens(self, codes: Tensor, received: Tensor) -> Tensor:
        """e_{k_n} + p_n at received positions, zeros elsewhere: (B, N) codes, (B, N) bool mask.

        Codes at positions that were not received are ignored (they may hold any value).
        """
        received = received.to(torch.bool)
        safe = torch.where(received, codes, torch.zeros_like(codes))
        tokens = self.quantizer.codebook[safe] + self.position_embedding
        return tokens * received.unsqueeze(-1)

    # ---- training heads -----------------------------------------------------------------------

    def predict_next(self, z_q: Tensor, action: Tensor) -> Tensor:
        """ẑ_{t+1} = d_ω(z_t, a_t); ``no_action_cond`` ignores ``action``. (B, N, D) → (B, N, D)."""
        x = z_q.flatten(1)
        if self.params.variant != "no_action_cond":
            x = torch.cat([x, action.to(x.dtype)], dim=-1)
        return self.td_head(x).reshape(z_q.shape)

    def value(self, z_q: Tensor) -> Tensor:
        """Ω_χ(z_t), the predicted discounted return G_t: (B, N, D) → (B,)."""
        pooled = self.value_token(self.tokens(z_q)).mean(dim=1)
        return self.return_offset + self.return_scale * self.value_out(pooled).squeeze(-1)

    def geometry(self, z_q: Tensor) -> Tensor:
        """Each token's predicted (range, top above the UAV) of the nearest obstacle in its
        image columns, in units of ``geometry_scale_m``: (B, N, D) → (B, N, 2)."""
        if self.geometry_head is None:
            raise ValueError("geometry() needs EncoderParams.geometry_weight > 0")
        return self.geometry_head(self.tokens(z_q))

    def event_scores(self, z_q: Tensor) -> Tensor:
        """Each token's own crash evidence, the event head on z_n + p_n: (B, N, D) → (B, N).

        What ``selector=event_topk`` ranks by: the patches that say a crash is coming."""
        if self.event_head is None:
            raise ValueError("the event head needs an encoder trained with "
                             "encoder.event_weight > 0")
        return self.event_head(self.tokens(z_q)).squeeze(-1)

    def event_logit(self, z_q: Tensor) -> Tensor:
        """Logit that a crash follows within ``event_horizon_slots``: (B, N, D) → (B,).

        The frame's logit is the log-mean-exp of ``event_scores``, a soft maximum: one patch
        with an obstacle ahead is enough, and the head cannot hide the evidence in a pooled
        average of 32 mostly empty patches."""
        scores = self.event_scores(z_q)
        return torch.logsumexp(scores, dim=-1) - math.log(scores.shape[-1])

    @torch.no_grad()
    def set_return_statistics(self, mean: float, std: float) -> None:
        """Fix the value head's output affine to the returns' mean and std (std floored at 1e-3).

        Not a change of L_enc: the value term stays (Ω_χ(z_t) − G_t)² in return units; only the
        head's parameterisation is data-scaled, which Adam at lr 3e-4 needs when |G| ~ 10-100.
        """
        self.return_offset.fill_(float(mean))
        self.return_scale.fill_(max(float(std), 1e-3))
        self.return_statistics_set.fill_(True)

    def reconstruct(self, z_q: Tensor) -> Tensor:
        """Decoded image in [0, 1], (B, N, D) → (B, H, W, 3); ``reconstruction`` variant only."""
        if self.decoder is None:
            raise ValueError("reconstruct() needs EncoderParams.variant == 'reconstruction'")
        p = self.params
        cells = torch.sigmoid(self.decoder(z_q)).reshape(z_q.shape[0], p.grid_rows, p.grid_cols, -1)
        return depth_to_space(cells, p.token_patch_px, 3)
