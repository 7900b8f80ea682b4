"""The RSSM digital twin of paper eq. (rssm) (DESIGN 3.4).

    h_t  = f_φ(h_{t−1}, u_{t−1}, a_{t−1})      deterministic recurrent state (GRU)
    ũ_t  ~ p_φ(ũ_t | h_t)                      prior, for token-free imagination
    u_t  ~ q_φ(u_t | h_t, y_t)                 posterior over the *set* y_t of received tokens
    ŷ_t  ~ p_φ(ŷ_t | h_t, u_t)                 token decoder (all N positions)
    r̂_{t−1}, ĉ_t = heads(h_t, u_t)             reward of the slot that led here, continuation

The received set enters through a masked, permutation-invariant set encoder over codebook
vectors plus position embeddings (``encoder.server_tokens``); the empty set is a valid input.
The decoder either regresses every position's vector (``decoder=vector``) or, with
``decoder=code``, gives each image position a categorical over the K codebook entries (what was
really sent is one of them; the nearest code of a regressed mean vector rarely is), and
regresses only the header's vector. Variants (``TwinParams.variant``) change the latent
(stochastic / deterministic / none), drop the recurrence (h_t from (u_{t−1}, a_{t−1}) only) or
the posterior's access to h_t.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..semantics.quantizer import nearest_codes
from .events import CLASSES, EventHead
from .params import TwinParams
from .twohot import symlog_bins, two_hot_loss, two_hot_mean

# SiLU, not ELU: ELU's expm1 cost 3.6x SiLU per element on CPU, 18 % of an update
# (docs/performance.md); both are smooth, so the dynamics gradients keep their shape.
Activation = nn.SiLU


class TwinState(NamedTuple):
    h: Tensor  # (B, deter)
    u: Tensor  # (B, stoch); (B, 0) for the latent-free variant

    def features(self) -> Tensor:
        return torch.cat([self.h, self.u], dim=-1)


class Gaussian(NamedTuple):
    mean: Tensor
    std: Tensor


def _mlp(n_in: int, hidden: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, hidden), nn.LayerNorm(hidden), Activation(),
                         nn.Linear(hidden, n_out))


class SetEncoder(nn.Module):
    """Masked mean and max pooling of a per-token MLP, plus the received fraction:
    (B, N, D) tokens and (B, N) 0/1 mask → (B, hidden), invariant to the order of tokens."""

    def __init__(self, token_dim: int, hidden: int, token_hidden: int = 64):
        super().__init__()
        # The per-token MLP runs on B × T × N tokens, the bulk of a twin update: kept narrow.
        self.token = nn.Sequential(nn.Linear(token_dim, token_hidden), Activation(),
                                   nn.Linear(token_hidden, token_hidden), Activation())
        self.out = nn.Sequential(nn.Linear(2 * token_hidden + 1, hidden), nn.LayerNorm(hidden),
                                 Activation())

    def forward(self, tokens: Tensor, received: Tensor) -> Tensor:
        weight = received.to(tokens.dtype).unsqueeze(-1)
        x = self.token(tokens) * weight
        count = weight.sum(dim=-2)
        mean = x.sum(dim=-2) / count.clamp(min=1.0)
        peak = torch.where(weight > 0, x, torch.full_like(x, -1e4)).amax(dim=-2)
        peak = torch.where(count > 0, peak, torch.zeros_like(peak))
        return self.out(torch.cat([mean, peak, count / received.shape[-1]], dim=-1))


class RSSM(nn.Module):
    """See the module docstring. All methods take and return batch-first tensors."""

    def __init__(self, params: TwinParams, num_tokens: int, token_dim: int, action_dim: int,
                 codebook_size: int = 0, image_tokens: int | None = None):
        super().__init__()
        p = self.params = params
        self.num_tokens, self.token_dim, self.action_dim = num_tokens, token_dim, action_dim
        self.image_tokens = num_tokens if image_tokens is None else image_tokens
        self.codebook_size = codebook_size if p.decoder == "code" else 0
        if p.decoder == "code" and codebook_size < 2:
            raise ValueError("twin.decoder=code needs the codebook size (>= 2)")
        stoch = 0 if p.latent == "none" else p.stoch_dim
        self.stoch = stoch
        width = 2 * stoch if p.latent == "stochastic" else stoch
        self.set_encoder = SetEncoder(token_dim, p.hidden_dim)
        step_in = stoch + action_dim + (p.hidden_dim if p.latent == "none" else 0)
        self.step_in = nn.Sequential(nn.Linear(step_in, p.hidden_dim), nn.LayerNorm(p.hidden_dim),
                                     Activation())
        self.cell = nn.GRUCell(p.hidden_dim, p.deter_dim) if p.recurrent else \
            nn.Linear(p.hidden_dim, p.deter_dim)
        self.prior_head = _mlp(p.deter_dim, p.hidden_dim, width) if stoch else None
        post_in = p.hidden_dim + (p.deter_dim if p.posterior_reads_state else 0)
        self.post_head = _mlp(post_in, p.hidden_dim, width) if stoch else None
        feat = p.feature_dim
        extra = num_tokens - self.image_tokens  # the header's position(s): always regressed
        self.code_rank = p.code_rank if self.codebook_size else 0
        self.code_width = self.code_rank or self.codebook_size
        self.decoder = _mlp(feat, p.hidden_dim, self.image_tokens * self.code_width +
                            extra * token_dim) if self.codebook_size else \
            _mlp(feat, p.hidden_dim, num_tokens * token_dim)
        if self.code_rank:  # the factorised code head (TwinParams)
            self.code_out = nn.Linear(p.code_rank, self.codebook_size, bias=False)
            self.code_bias = nn.Parameter(torch.zeros(self.image_tokens, self.codebook_size))
        twohot = p.reward_head == "twohot"
        self.reward_head = _mlp(feat, p.hidden_dim, p.reward_bins if twohot else 1)
        if twohot:  # uniform at the start: E[r] = 0 (the bins are symmetric), DreamerV3's init
            self.register_buffer("reward_bins", symlog_bins(p.reward_bins, p.reward_symlog_limit))
            nn.init.zeros_(self.reward_head[-1].weight)
            nn.init.zeros_(self.reward_head[-1].bias)
        self.continue_head = _mlp(feat, p.hidden_dim, 1)
        self.event_head = EventHead(_mlp(feat, p.hidden_dim, len(CLASSES))) if p.event_head \
            else None

    # ---- one slot -----------------------------------------------------------------------------
    def initial(self, batch: int) -> TwinState:
        z = next(self.parameters())
        return TwinState(z.new_zeros(batch, self.params.deter_dim), z.new_zeros(batch, self.stoch))

    def embed(self, tokens: Tensor, received: Tensor) -> Tensor:
        return self.set_encoder(tokens, received)

    def transition(self, state: TwinState, action: Tensor, embed: Tensor | None = None) -> Tensor:
        """h_t from (h_{t−1}, u_{t−1}, a_{t−1}); the latent-free variant also reads y_t here."""
        parts = [state.u, action]
        if self.params.latent == "none":
            parts.append(embed if embed is not None else self._empty_embed(action.shape[0]))
        x = self.step_in(torch.cat(parts, dim=-1))
        return self.cell(x, state.h) if self.params.recurrent else torch.tanh(self.cell(x))

    def prior(self, h: Tensor) -> Gaussian | None:
        return self._gaussian(self.prior_head(h)) if self.stoch else None

    def posterior(self, h: Tensor, embed: Tensor) -> Gaussian | None:
        if not self.stoch:
            return None
        x = torch.cat([h, embed], dim=-1) if self.params.posterior_reads_state else embed
        return self._gaussian(self.post_head(x))

    def sample(self, dist: Gaussian | None, noise: Tensor | None, batch: int) -> Tensor:
        """u = mean + std · ε (stochastic) or the mean (deterministic); ε given → reproducible."""
        if dist is None:
            return self.initial(batch).u
        if self.params.latent == "deterministic":
            return dist.mean
        eps = torch.randn_like(dist.mean) if noise is None else noise
        return dist.mean + dist.std * eps

    def filter(self, state: TwinState, action: Tensor, tokens: Tensor, received: Tensor,
               noise: Tensor | None = None) -> tuple[TwinState, Gaussian | None, Gaussian | None]:
        """One server-side belief update with the tokens of slot t: (state_t, prior, posterior)."""
        return self.filter_embedded(state, action, self.embed(tokens, received), noise)

    def filter_embedded(self, state: TwinState, action: Tensor, embed: Tensor,
                        noise: Tensor | None = None, with_prior: bool = True):
        """``filter`` with the received set already embedded (a whole sequence at once);
        ``with_prior=False`` skips the prior, which acting online does not need."""
        h = self.transition(state, action, embed)
        prior = self.prior(h) if with_prior else None
        post = self.posterior(h, embed)
        return TwinState(h, self.sample(post, noise, h.shape[0])), prior, post

    def imagine_step(self, state: TwinState, action: Tensor,
                     noise: Tensor | None = None) -> TwinState:
        """One prior step: nothing received (the latent-free variant sees the empty set)."""
        h = self.transition(state, action)
        return TwinState(h, self.sample(self.prior(h), noise, h.shape[0]))

    # ---- heads --------------------------------------------------------------------------------
    def decode(self, features: Tensor, codebook: Tensor | None = None,
               positions: Tensor | None = None) -> Tensor:
        """ŷ: (..., N, D) token vectors. With ``decoder=code`` an image position's vector is the
        expectation Σ_k p(k) e_k + p_n, so ``codebook`` (K, D) and ``positions`` are needed."""
        if not self.codebook_size:
            return self.decoder(features).unflatten(-1, (self.num_tokens, self.token_dim))
        if codebook is None or positions is None:
            raise ValueError("decoder=code decodes vectors only with the codebook and positions")
        logits, extra = self._split(self.decoder(features))
        image = torch.softmax(logits.float(), -1) @ codebook.float() + positions.float()
        return torch.cat([image.to(extra.dtype), extra], dim=-2)

    def code_logits(self, features: Tensor) -> Tensor:
        """(..., N_image, K) logits of each image position's code (``decoder=code`` only)."""
        return self._split(self.decoder(features))[0]

    def decoder_loss(self, features: Tensor, full: Tensor, codes: Tensor | None) -> Tensor:
        """The decoder term of eq. (losswm), mean over slots: Σ_n ‖ŷ_n − y_n‖² / N
        (``vector``), or −log p(y_t | h_t, u_t) of the sent codes (B, T, N_image), the
        cross-entropy summed over the image positions, plus the header's squared error
        (``code``). The sum is the ELBO's likelihood of a slot's N tokens; a mean over
        positions would price a token's information N times below the KL that carries it."""
        out = self.decoder(features)
        if not self.codebook_size:
            decoded = out.unflatten(-1, (self.num_tokens, self.token_dim)).float()
            return (decoded - full).pow(2).sum(-1).mean()
        if codes is None:
            raise ValueError("decoder=code needs the batch's codes")
        logits, extra = self._split(out)
        loss = F.cross_entropy(logits.float().flatten(0, -2), codes.flatten(), reduction="none")
        loss = loss.view(codes.shape).sum(-1)
        if extra.shape[-2]:
            loss = loss + (extra.float() - full[..., self.image_tokens:, :]).pow(2).sum((-2, -1))
        return loss.mean()

    def predicted_codes(self, features: Tensor, codebook: Tensor, positions: Tensor) -> Tensor:
        """(..., N_image) the decoder's code at each image position: the most probable
        (``code``) or the entry nearest the regressed vector (``vector``)."""
        if self.codebook_size:
            return self.code_logits(features).argmax(-1)
        content = self.decode(features)[..., :positions.shape[0], :] - positions
        return nearest_codes(content.float(), codebook.float())

    def predicted_packet(self, features: Tensor, codebook: Tensor, positions: Tensor) -> Tensor:
        """(..., N, D): the packet the twin expects, as the server would receive it: e_k + p_n
        of each image position's most probable code (``code``) or the regressed vectors
        (``vector``), with the regressed header row(s)."""
        if not self.codebook_size:
            return self.decode(features)
        logits, extra = self._split(self.decoder(features))
        image = codebook[logits.argmax(-1)] + positions
        return torch.cat([image.to(extra.dtype), extra], dim=-2)

    def reward(self, features: Tensor) -> Tensor:
        """r̂: the head's scalar, or the two-hot head's expectation; with the event head, its
        mixture of that (the event-free reward) and the events' mean rewards."""
        out = self.reward_head(features)
        if self.params.reward_head == "twohot":
            out = two_hot_mean(out.float(), self.reward_bins)
        else:
            out = out.squeeze(-1)
        return out if self.event_head is None else self.event_head.mixture(features, out)

    def reward_loss(self, features: Tensor, target: Tensor) -> Tensor:
        """Per-slot loss of the reward head: (r̂ − r)², or the two-hot cross-entropy."""
        out = self.reward_head(features).float()
        if self.params.reward_head == "twohot":
            return two_hot_loss(out, target, self.reward_bins)
        return (out.squeeze(-1) - target).pow(2)

    def continue_logit(self, features: Tensor) -> Tensor:
        return self.continue_head(features).squeeze(-1)

    # ---- helpers ------------------------------------------------------------------------------
    def _gaussian(self, out: Tensor) -> Gaussian:
        if self.params.latent == "deterministic":
            return Gaussian(out, torch.zeros_like(out))
        mean, raw = out.chunk(2, dim=-1)
        return Gaussian(mean, F.softplus(raw) + self.params.min_std)

    def _split(self, out: Tensor) -> tuple[Tensor, Tensor]:
        """The decoder's output → ((..., N_image, K) code logits, (..., extra, D) header)."""
        n, w = self.image_tokens, self.code_width
        logits = out[..., :n * w].unflatten(-1, (n, w))
        if self.code_rank:
            logits = self.code_out(logits) + self.code_bias
        return logits, out[..., n * w:].unflatten(-1, (self.num_tokens - n, self.token_dim))

    def _empty_embed(self, batch: int) -> Tensor:
        z = next(self.parameters())
        return self.embed(z.new_zeros(batch, self.num_tokens, self.token_dim),
                          z.new_zeros(batch, self.num_tokens))
