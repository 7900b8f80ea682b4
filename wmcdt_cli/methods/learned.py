"""What every method trained by `wmcdt train` shares: its parameter slice, the stage-1 encoder,
the budget's token lengths, its files (``checkpoint.pt``, ``model.pt``) and the agent side of
the token pipeline (encode, score, select)."""

from __future__ import annotations

from collections import deque
from dataclasses import fields
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..control import dinkelbach_price
from ..selection import packet_bits, sample_selection
from ..semantics import (
    SemanticEncoder,
    append_header,
    encoder_params_from_dict,
    header_features,
    header_params,
)
from .base import MethodContext, Packet, context_selector, fixed_token_lengths

CHECKPOINT, WEIGHTS = "checkpoint.pt", "model.pt"


class NonFiniteLoss(RuntimeError):
    """A loss became NaN or inf; the trainer stops and keeps the last good checkpoint."""


class PriceTracker:
    """The Dinkelbach price α of a run (paper Theorem 1), kept in the model's ``alpha`` buffer.

    ``mode="adaptive"``: α ← max(0, R̂ / (Ĉ + ε)) over the latest ``window`` real episodes;
    ``mode="fixed"``: α = ``value`` throughout. ε is the discounted cost of one token per slot,
    not a vanishing constant: with Ĉ → 0 (a gate that has learned to send nothing) the plain
    ratio explodes, every token then costs more than it can return and the selector never
    recovers; with this ε, α stays at most the return per bit of the cheapest non-empty
    transmission.
    """

    def __init__(self, alpha: torch.Tensor, lengths: np.ndarray, gamma: float, mode: str,
                 value: float, window: int):
        if mode not in ("adaptive", "fixed"):
            raise ValueError(f"price_mode must be adaptive or fixed, got {mode!r}")
        self.alpha, self.token_bits, self.gamma, self.mode = alpha, int(lengths.min()), gamma, mode
        self.recent: deque = deque(maxlen=window)
        if mode == "fixed":
            alpha.fill_(value)

    def add_episode(self, record: dict) -> None:
        """Remember a real episode: its discounted return and bits, and the discounted bits of
        sending one token in each of its slots."""
        one_token = self.token_bits * sum(self.gamma ** t for t in range(record["length"]))
        self.recent.append((record["discounted_return"], record["discounted_bits"], one_token))

    def update(self) -> float:
        if self.mode == "adaptive" and self.recent:
            returns, bits, one_token = zip(*self.recent, strict=True)
            self.alpha.fill_(dinkelbach_price(returns, bits, float(np.mean(one_token))))
        return float(self.alpha)

    def state_dict(self) -> list:
        return list(self.recent)

    def load_state_dict(self, state: list) -> None:
        self.recent.clear()
        self.recent.extend(tuple(x) for x in state)


def gate_start(steps: int | None, fraction: float, total_steps: int) -> int:
    """An explicit ``steps``, else round(``fraction`` · ``total_steps``) (WM-CDT and MBPO)."""
    if steps is not None:
        if steps < 0:
            raise ValueError("gate_start_steps must be >= 0 (or null for gate_start_fraction)")
        return int(steps)
    if not 0 <= fraction <= 1:
        raise ValueError(f"gate_start_fraction must be in [0, 1], got {fraction}")
    return int(round(fraction * total_steps))


def params_from_dict(kind: type, method: str, values: dict):
    """``kind(**values)``, naming the unknown keys of method ``method`` in the error."""
    unknown = sorted(set(values) - {f.name for f in fields(kind)})
    if unknown:
        raise ValueError(f"method {method} has no parameter(s) {unknown}")
    return kind(**values)


class LearnedTokenAgent:
    """Base of the trained methods. Subclasses set ``name``, ``params_type``, ``label`` and
    ``selectors`` (``"counterfactual"``: WM-CDT's twin-trained gates; ``"policy"``: the
    policy-gradient gate) and define ``new_model(encoder)`` and ``make_learner(...)``.

    Every model has an ``encoder``, a ``gate`` and the buffers ``alpha`` (the price) and
    ``env_steps`` (what it was trained for). ``explore`` is set by the trainer: True while
    playing training episodes (sampled actions and selections), False for evaluation.
    """

    name: str
    label: str
    params_type: type
    selectors: str
    transmits = True
    supports_header = False  # True where the server-side networks read the header position
    plans = False  # True where eval.plan can plan over the method's twin

    def __init__(self, world, context: MethodContext | None = None, **params):
        if context is None:
            raise ValueError(f"method {self.name} needs the run context (encoder, selector, "
                             "budget)")
        self.params = params_from_dict(self.params_type, self.name, params)
        self.world, self.context = world, context
        self.selector = context_selector(context)
        self.selector_name = self.selector.kind
        self._check_selector()
        self.fixed = fixed_token_lengths(context, self.selector)
        self.header = header_params(context.header)
        if self.header.bits and not self.supports_header:
            raise ValueError(f"method {self.name} does not read a packet header; use "
                             "tokens.header=none with it")
        # The selector fills what the header leaves of the budget.
        self.token_budget = context.budget - self.header.bits
        self.model: nn.Module | None = None
        self.code_lengths = None
        self.explore = False
        self.generator = torch.Generator().manual_seed(context.seed)

    def _check_selector(self) -> None:
        s = self.selector
        if s.learned and (s.counterfactual != (self.selectors == "counterfactual")):
            fix = "civ or one of its variants" if self.selectors == "counterfactual" \
                else "policy"
            raise ValueError(f"selector {s.kind} is not a gate that method {self.name} can "
                             f"train; use selector={fix}, or a non-learned selector")

    # ---- building and loading -----------------------------------------------------------------
    def new_model(self, encoder: SemanticEncoder) -> nn.Module:
        raise NotImplementedError

    def build_model(self, log=lambda _: None) -> nn.Module:
        """A fresh model on the stage-1 encoder artifact (built or found); returns it."""
        from ..pretrain import pretrained_encoder

        c = self.context
        artifact = pretrained_encoder(c.world, c.encoder, c.pretrain, c.seed, c.gamma,
                                      c.runs_root, log)
        torch.manual_seed(c.seed)
        self.model = self.new_model(artifact.model)
        self.code_lengths = artifact.code_lengths if c.coding == "entropy" else None
        return self.model

    def weights_path(self) -> Path:
        return Path(self.context.run_dir) / WEIGHTS

    def check_trained(self) -> None:
        """Raise ValueError unless the run directory holds trained weights (for eval)."""
        if not self.weights_path().is_file():
            raise ValueError(f"no trained {self.label} in {self.context.run_dir} (no {WEIGHTS}); "
                             f"run `wmcdt train` with the same overrides first")

    def prepare(self, log=lambda _: None) -> None:
        """Load the latest trained weights of this run for evaluation."""
        self.check_trained()
        saved = torch.load(self.weights_path(), weights_only=False)
        self.model = self.new_model(SemanticEncoder(encoder_params_from_dict(
            self.context.encoder)))
        self.model.load_state_dict(saved["model"])
        self.code_lengths = saved.get("code_lengths")
        self.model.eval()

    @property
    def trained_steps(self) -> int:
        return 0 if self.model is None else int(self.model.env_steps)

    # ---- the agent side -----------------------------------------------------------------------
    def lengths(self, codes: np.ndarray) -> np.ndarray:
        return self.fixed if self.code_lengths is None else self.code_lengths[codes]

    @torch.no_grad()
    def packet(self, state: dict, obs: dict):
        """Encode o_t, score the tokens, select within the budget. A policy gate samples its
        choice while training (``explore``) and sends TopM ∩ {p > ½} otherwise."""
        states, packets = self.packet_many([state], [obs])
        return states[0], packets[0]

    @torch.no_grad()
    def packet_many(self, states: list[dict], observations: list[dict]):
        """``packet`` for several closed loops, the encoder and scores in one batch."""
        image = torch.from_numpy(np.stack([np.ascontiguousarray(o["image"])
                                           for o in observations]))
        proprio = torch.from_numpy(np.stack([np.asarray(o["proprio"], np.float32)
                                             for o in observations]))
        codes, scores = self._scores(image, proprio)
        headers = header_features(proprio.numpy(), self.header) if self.header.bits else None
        return states, [self._select(state, codes[i], None if scores is None else scores[i],
                                     None if headers is None else headers[i])
                        for i, state in enumerate(states)]

    def _select(self, state: dict, codes: np.ndarray, scores: np.ndarray | None,
                header: np.ndarray | None = None) -> Packet:
        lengths, budget, extra = self.lengths(codes), self.token_budget, self.header.bits
        if self.explore and self.selector.learned and not self.selector.counterfactual:
            sampled, mask = sample_selection(scores, lengths, budget, state["rng"])
            return Packet(mask, codes, packet_bits(mask, lengths) + extra, sampled, header)
        mask = self.selector.select(lengths, budget, state["rng"], scores)
        return Packet(mask, codes, packet_bits(mask, lengths) + extra, None, header)

    def _scores(self, image, proprio) -> tuple[np.ndarray, np.ndarray | None]:
        """(B, N) codes and scores (None for selectors that need none) of a batch of frames."""
        from .bc import token_scores

        encoder = self.model.encoder
        if not self.selector.learned:
            codes, scores = token_scores(encoder, image, proprio, self.selector.needs, 1.0)
            return codes, scores
        with torch.inference_mode():  # no saliency here, so autograd can be off entirely
            codes, _ = encoder.agent_tokens(image, proprio)
            full = encoder.tokens(encoder.codebook[codes])
            return codes.numpy(), torch.sigmoid(self.model.gate(full)).numpy()

    def server_tokens(self, reception) -> tuple[torch.Tensor, torch.Tensor]:
        """What the server holds after the uplink: (1, N, D) token vectors (zeros where nothing
        arrived) and the (1, N) 0/1 mask of received positions; with a header, one more
        position N holds its embedding (``semantics.header_embedding``) where it arrived."""
        n = self.fixed.shape[0]
        received = np.zeros(n, np.int8) if reception is None else reception.received
        codes = np.zeros(n, np.int64) if reception is None else reception.codes
        mask = torch.from_numpy(np.asarray(received, np.int8))[None]
        tokens = self.model.encoder.server_tokens(torch.from_numpy(codes)[None], mask.bool())
        if not self.header.bits:
            return tokens, mask.float()
        arrived = reception is not None and reception.header is not None
        features = reception.header[None] if arrived else np.zeros((1, 4), np.float32)
        return append_header(tokens, mask, features, np.array([arrived]))
