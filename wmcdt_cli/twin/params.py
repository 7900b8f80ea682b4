"""Shapes, variant and loss weights of the digital twin (DESIGN 3.4, paper eq. rssm)."""

from __future__ import annotations

from dataclasses import dataclass, fields

# variant → (latent, recurrent, posterior reads h_t, training sequence length override)
# latent: "stochastic" (Gaussian u_t), "deterministic" (u_t is the posterior mean, the prior
# regresses it) or "none" (no u_t: the received tokens enter the GRU input directly).
VARIANTS: dict[str, tuple[str, bool, bool, int | None]] = {
    "rssm": ("stochastic", True, True, None),
    "deterministic": ("deterministic", True, True, None),
    "no_stochastic": ("none", True, True, None),
    "no_recurrent": ("stochastic", False, True, None),
    "one_step": ("stochastic", True, True, 2),
    "mbpo_latent": ("deterministic", False, False, None),
}


@dataclass(frozen=True)
class TwinParams:
    """The RSSM digital twin; the defaults are the CPU preset (paper hidden width 128).

    ``free_nats``, ``kl_dynamics`` and ``kl_representation`` are DreamerV3's free bits and KL
    balancing: KL(sg(q) ‖ p) trains the prior, KL(q ‖ sg(p)) regularises the posterior, each
    clipped below at ``free_nats`` (summed over the latent dimensions). ``submask_fraction`` of
    the training slots replace the received mask by a uniformly random subset of the full token
    set (uniform size 0..N), so that counterfactual posteriors q(u | h, B) are in-distribution.
    ``reward_head``: ``mse`` (a scalar, squared error) or ``twohot`` (``reward_bins`` bins evenly
    spaced in symlog space over ±``reward_symlog_limit``, cross-entropy; ``twin.twohot``).
    ``event_head``: a none / collision / success classifier with a class-balanced loss
    (weight ``event_weight``), whose calibrated mixture is r̂ (``twin.events``).
    ``overshoot``: the reward (and event) heads are also fitted on states imagined 1..K prior
    steps ahead of every posterior state along the replayed actions (PlaNet's latent
    overshooting, applied to the heads imagination reads), weight ``overshoot_weight``; 0 off.
    ``decoder``: ``vector`` regresses every position's token vector e_k + p_n (squared error);
    ``code`` predicts each image position's code as a categorical over the codebook
    (cross-entropy; the decoded vector is the expected one), and regresses the header's. The
    run config's default is ``code`` (conf/twin/default.yaml, docs/results.md); the dataclass
    keeps ``vector``, which needs no codebook, for an RSSM built on its own.
    ``code_rank``: with ``decoder=code``, 0 gives every image position its own K logits from
    the last hidden layer (a hidden × N·K product, the largest in the twin); r > 0 gives each
    position an r-dimensional vector instead, mapped to the K logits by one matrix shared by
    the positions plus a per-position bias (N·r + r·K products: docs/performance.md).
    """

    variant: str = "rssm"
    deter_dim: int = 128
    stoch_dim: int = 32
    hidden_dim: int = 128
    min_std: float = 0.1
    free_nats: float = 1.0
    kl_dynamics: float = 0.5
    kl_representation: float = 0.1
    decoder_weight: float = 1.0
    reward_weight: float = 1.0
    continue_weight: float = 1.0
    submask_fraction: float = 0.5
    reward_head: str = "mse"
    reward_bins: int = 41
    reward_symlog_limit: float = 3.0  # symexp(3) ≈ 19: the ±10 events and the shaping inside
    event_head: bool = False
    event_weight: float = 1.0
    decoder: str = "vector"
    code_rank: int = 0
    overshoot: int = 0
    overshoot_weight: float = 1.0

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"twin.variant must be one of {list(VARIANTS)}, got {self.variant!r}")
        if min(self.deter_dim, self.stoch_dim, self.hidden_dim) < 1 or self.min_std <= 0:
            raise ValueError("twin needs deter_dim, stoch_dim, hidden_dim >= 1 and min_std > 0")
        if not 0 <= self.submask_fraction <= 1:
            raise ValueError("twin.submask_fraction must lie in [0, 1]")
        if self.reward_head not in ("mse", "twohot"):
            raise ValueError(f"twin.reward_head must be mse or twohot, got {self.reward_head!r}")
        if self.decoder not in ("vector", "code"):
            raise ValueError(f"twin.decoder must be vector or code, got {self.decoder!r}")
        if self.code_rank < 0:
            raise ValueError(f"twin.code_rank must be >= 0 (0: a full head), got {self.code_rank}")
        if self.overshoot < 0 or self.overshoot_weight < 0:
            raise ValueError("twin.overshoot and twin.overshoot_weight must be >= 0")
        if self.reward_bins < 3 or self.reward_symlog_limit <= 0:
            raise ValueError("twin needs reward_bins >= 3 and reward_symlog_limit > 0")

    @property
    def latent(self) -> str:
        return VARIANTS[self.variant][0]

    @property
    def recurrent(self) -> bool:
        return VARIANTS[self.variant][1]

    @property
    def posterior_reads_state(self) -> bool:
        return VARIANTS[self.variant][2]

    @property
    def sequence_length(self) -> int | None:
        return VARIANTS[self.variant][3]

    @property
    def feature_dim(self) -> int:
        return self.deter_dim + (0 if self.latent == "none" else self.stoch_dim)


def twin_params_from_dict(values: dict) -> TwinParams:
    names = {f.name for f in fields(TwinParams)}
    unknown = sorted(set(values) - names - {"name"})
    if unknown:
        raise ValueError(f"twin has no parameter(s) {unknown}")
    params = {k: v for k, v in values.items() if k in names}
    if "name" in values and "variant" not in values:
        params["variant"] = values["name"]
    return TwinParams(**params)
