"""Frozen parameters of the semantic encoder f_ω and its training heads (paper Sec. IV-C).

The defaults are the paper's setting where it states one (N = 32 tokens of 64 dimensions, 8-bit
codes, hidden width 128, β_χ ∈ (0, 1); Sec. V-A, Table II) and documented choices where it does
not (grid shape, patch sizes, VQ-VAE commitment 0.25 and EMA decay 0.99 from van den Oord et al.
2017 / Razavi et al. 2019).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

# Encoder ablations of paper Fig. "encoder" (Sec. V-F).
VARIANTS = ("td", "reconstruction", "no_td", "no_action_cond", "frozen")


@dataclass(frozen=True)
class EncoderParams:
    """Shapes, architecture and loss weights of the semantic encoder.

    Image and grid: the image (``image_height_px`` × ``image_width_px`` × 3, uint8) is cut into a
    ``grid_rows`` × ``grid_cols`` grid of patches, one token per patch (N = 32). Each CNN stage
    is a convolution whose kernel equals its stride (non-overlapping); entry i of
    ``cnn_patch_sizes`` is its side k (k × k cells of the previous map) or its (rows, cols). A
    token's patch is the product of the stages' shapes (``token_patch_px``): 8 × 8 pixels by
    default; ``grid_rows=1 grid_cols=32 cnn_patch_sizes=[[4,2],[8,1]]`` makes every token a
    full-height column strip of 32 × 2 pixels, one bearing of the view.
    """

    # Observation and action shapes (``UAVWorldEnv``: 32 × 64 image, 7-dim proprio, 3 actions).
    image_height_px: int = 32
    image_width_px: int = 64
    proprio_dim: int = 7
    action_dim: int = 3
    # Divisor applied to each proprio entry before the FiLM MLP, so that every input is O(1):
    # goal distance m (half the 200 m area), sin, cos, altitude m (z_max 40 m), v_f m/s (10),
    # v_z m/s (3), yaw rate rad/s (1).
    proprio_scale: tuple[float, ...] = (100.0, 1.0, 1.0, 40.0, 10.0, 3.0, 1.0)
    # Token grid: grid_rows × grid_cols = N semantic tokens per frame.
    grid_rows: int = 4
    grid_cols: int = 8
    # Token embedding dimension D (paper: 64).
    token_dim: int = 64
    # Codebook entries K; each token costs ceil(log2 K) bits at fixed length (paper: 8 bits).
    codebook_size: int = 256
    # Output channels and patch size (kernel = stride: a side, or (rows, cols)) of each CNN stage.
    cnn_channels: tuple[int, ...] = (32, 64)
    cnn_patch_sizes: tuple[int | tuple[int, int], ...] = (4, 2)
    # Width of every hidden layer (FiLM MLP, TD head, value head, decoder; paper: 128).
    hidden_dim: int = 128
    # Which encoder objective (see ``encoder_loss``); one of VARIANTS.
    variant: str = "td"
    # False: the codes are a function of the image patch alone, and the GPS/IMU reaches the
    # server in the packet header. True: the proprio vector modulates every token (scale-only
    # FiLM, z ← z·(1 + γ(p))), the design before issue "Vision that matters", kept for
    # comparison; measured there, it made every code of a frame depend on the goal bearing
    # (docs/tokens.md, ``benchmarks/probe_tokens.py``).
    proprio_film: bool = False
    # Context of a token, in grid cells each side: after the patch CNN, token (r, c) also reads
    # the cells within ``context_rows`` rows and ``context_cols`` columns of it (zero-padded),
    # through one residual layer. 0, 0 = non-overlapping patches. An obstacle's distance sits in
    # the row of its foot and its height in the row of its top, so a full-column context lets
    # any one token of a column say how near the obstacle at that bearing is
    # (docs/tokens.md, "Tokens with context").
    context_rows: int = 0
    context_cols: int = 0
    # β_g, weight of the geometry term (``losses.geometry_term``; 0 = the paper's L_enc): each
    # token predicts, for the image columns it covers, the range to the nearest obstacle that
    # blocks level flight and how far its top rises above the UAV, divided by
    # ``geometry_scale_m`` (the camera's view range and the world's ceiling) and clipped to
    # [0, 1]. Privileged geometry from the simulator, used only in stage 1's centralised
    # training (docs/tokens.md, "Geometry-supervised tokens").
    geometry_weight: float = 0.0
    geometry_scale_m: tuple[float, float] = (90.0, 40.0)
    # β_e, weight of the event term (``losses.event_term``; 0 = the paper's L_enc): a head on
    # the tokens predicts whether the episode crashes within ``event_horizon_slots``, with a
    # class-balanced BCE. Stage 1 only, like the value head (docs/tokens.md, "Reconstruction
    # codes and the event head").
    event_weight: float = 0.0
    event_horizon_slots: int = 4
    # β_χ, weight of the value term (Ω_χ(z_t) − G_t)² in L_enc; the paper requires (0, 1).
    value_weight: float = 0.5
    # γ_χ, the discount of the stage-1 value target G_t (None: the task's γ, the paper's choice).
    # Under stage 1's random exploration a γ = 0.99 return is mostly the future policy's noise,
    # which no frame can predict; a shorter horizon was meant to leave the part a frame does
    # tell, the obstacles ahead. Measured: it does not (docs/tokens.md, "Reconstruction codes
    # and the event head").
    value_gamma: float | None = None
    # β, weight of the VQ commitment term ‖z_e − sg(e)‖² (VQ-VAE default 0.25).
    commitment_weight: float = 0.25
    # λ, decay of the EMA codebook statistics per update (VQ-VAE-2 default 0.99).
    ema_decay: float = 0.99
    # ε of the Laplace smoothing of EMA cluster sizes; keeps e_k = m_k / N_k finite.
    ema_epsilon: float = 1e-5
    # A code whose EMA usage falls below this fraction of the uniform share (total usage / K) is
    # dead and is re-seeded from a recent encoder output.
    dead_code_fraction: float = 0.05

    def __post_init__(self) -> None:
        validate(self)

    @property
    def num_tokens(self) -> int:
        """N, tokens per frame."""
        return self.grid_rows * self.grid_cols

    @property
    def token_patch_px(self) -> tuple[int, int]:
        """(rows, cols) of the image patch one token covers: the product of the stage shapes."""
        shapes = [patch_shape(k) for k in self.cnn_patch_sizes]
        return math.prod(h for h, _ in shapes), math.prod(w for _, w in shapes)

    @property
    def code_bits(self) -> int:
        """Fixed-length bits per token, ceil(log2 K) (8 for K = 256)."""
        return math.ceil(math.log2(self.codebook_size))

    @property
    def trainable(self) -> bool:
        """False for the ``frozen`` ablation: f_ω stays at its random initialisation."""
        return self.variant != "frozen"


def patch_shape(k: int | Sequence[int]) -> tuple[int, int]:
    """A CNN stage's kernel (= stride) as (rows, cols): a side k is (k, k)."""
    if isinstance(k, int):
        return k, k
    rows, cols = k
    return int(rows), int(cols)


def _positive_ints(values: tuple) -> bool:
    return len(values) > 0 and all(isinstance(v, int) and v >= 1 for v in values)


def _patch_sizes_valid(values: tuple) -> bool:
    """Each entry a positive side, or a (rows, cols) pair of positive ints."""
    def ok(k: Any) -> bool:
        return _positive_ints((k,)) or (isinstance(k, tuple) and len(k) == 2 and _positive_ints(k))

    return len(values) > 0 and all(ok(k) for k in values)


def validate(p: EncoderParams) -> None:
    """Reject parameter sets that cannot describe an encoder; messages name the field."""
    patch = p.token_patch_px if _patch_sizes_valid(p.cnn_patch_sizes) else (0, 0)
    checks = [
        (p.variant in VARIANTS, f"encoder.variant must be one of {list(VARIANTS)}"),
        (p.image_height_px >= 1 and p.image_width_px >= 1, "encoder.image_*_px must be >= 1"),
        (p.proprio_dim >= 1, "encoder.proprio_dim must be >= 1"),
        (p.action_dim >= 1, "encoder.action_dim must be >= 1"),
        (len(p.proprio_scale) == p.proprio_dim, "encoder.proprio_scale needs proprio_dim entries"),
        (all(s > 0 for s in p.proprio_scale), "encoder.proprio_scale entries must be > 0"),
        (p.grid_rows >= 1 and p.grid_cols >= 1, "encoder.grid_rows/grid_cols must be >= 1"),
        (p.token_dim >= 2, "encoder.token_dim must be >= 2"),
        (p.codebook_size >= 2, "encoder.codebook_size must be >= 2"),
        (_positive_ints(p.cnn_channels), "encoder.cnn_channels must be positive ints"),
        (
            _patch_sizes_valid(p.cnn_patch_sizes),
            "encoder.cnn_patch_sizes entries must be positive ints or [rows, cols] pairs of them",
        ),
        (
            len(p.cnn_channels) == len(p.cnn_patch_sizes),
            "encoder.cnn_channels and encoder.cnn_patch_sizes must have the same length",
        ),
        (
            patch[0] * p.grid_rows == p.image_height_px
            and patch[1] * p.grid_cols == p.image_width_px,
            "encoder.cnn_patch_sizes must multiply to (image_height_px/grid_rows, "
            "image_width_px/grid_cols)",
        ),
        (p.hidden_dim >= 1, "encoder.hidden_dim must be >= 1"),
        (
            0 <= p.context_rows < p.grid_rows and 0 <= p.context_cols < p.grid_cols,
            "encoder.context_rows/context_cols must be in [0, grid_rows/grid_cols)",
        ),
        (0 < p.value_weight < 1, "encoder.value_weight (beta_chi) must be in (0, 1)"),
        (p.value_gamma is None or 0 < p.value_gamma <= 1,
         "encoder.value_gamma must be null (the task's gamma) or in (0, 1]"),
        (p.event_weight >= 0, "encoder.event_weight must be >= 0"),
        (p.event_horizon_slots >= 1, "encoder.event_horizon_slots must be >= 1"),
        (p.geometry_weight >= 0, "encoder.geometry_weight must be >= 0"),
        (
            len(p.geometry_scale_m) == 2 and all(v > 0 for v in p.geometry_scale_m),
            "encoder.geometry_scale_m must be two lengths > 0 (range, height)",
        ),
        (p.commitment_weight >= 0, "encoder.commitment_weight must be >= 0"),
        (0 < p.ema_decay < 1, "encoder.ema_decay must be in (0, 1)"),
        (p.ema_epsilon > 0, "encoder.ema_epsilon must be > 0"),
        (0 <= p.dead_code_fraction < 1, "encoder.dead_code_fraction must be in [0, 1)"),
    ]
    for ok, message in checks:
        if not ok:
            raise ValueError(message)


def _tuple_if_sequence(value: Any) -> Any:
    if isinstance(value, Sequence) and not isinstance(value, str):
        return tuple(_tuple_if_sequence(v) for v in value)
    return value


def encoder_params_from_dict(values: dict[str, Any]) -> EncoderParams:
    """Build EncoderParams from the ``encoder`` config; unknown keys raise ValueError.

    A ``name`` key (the Hydra group's own label) is ignored; sequences (lists, OmegaConf
    ListConfig) become tuples so that the frozen dataclass stays hashable.
    """
    names = {f.name for f in dataclasses.fields(EncoderParams)}
    values = {k: v for k, v in dict(values).items() if k != "name"}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(f"unknown EncoderParams field(s): {', '.join(unknown)}")
    kwargs = {k: _tuple_if_sequence(v) for k, v in values.items()}
    return EncoderParams(**kwargs)
