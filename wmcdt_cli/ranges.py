"""The valid range of every numeric config key, checked once a config is composed.

Hydra's schema types the top-level keys but not their values, and the component slices
(``world``, ``channel``, ``method``, ``encoder``, ``twin``) are untyped until built; a value
that makes no sense (``gamma=1.5``, a negative learning rate) would otherwise run silently or
fail deep inside a run. ``RANGES`` lists each key by its dotted path (``fnmatch`` patterns for
families such as ``method.*lr``); a list value is checked entry by entry. A component's own
checks (cross-field ones such as ``world.z_min_m < world.z_max_m``) still run when it is built.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fnmatch import fnmatchcase
from typing import Any

from omegaconf import DictConfig, OmegaConf

from .errors import UserError


@dataclass(frozen=True)
class Range:
    """An interval of numbers, optionally of integers only, optionally allowing null."""

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False
    integer: bool = False
    nullable: bool = False

    def admits(self, value: Any) -> bool:
        if value is None:
            return self.nullable
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False
        if not math.isfinite(value) or (self.integer and value != int(value)):
            return False
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return above and below

    def __str__(self) -> str:
        kind = "an integer" if self.integer else "a number"
        if math.isinf(self.low) and math.isinf(self.high):
            text = "any finite number"
        elif math.isinf(self.high):
            text = f"{kind} {'>' if self.low_open else '>='} {self.low:g}"
        else:
            text = (f"{kind} in {'(' if self.low_open else '['}{self.low:g}, "
                    f"{self.high:g}{')' if self.high_open else ']'}")
        return text + (" or null" if self.nullable else "")


def at_least(n: int) -> Range:
    return Range(low=n, integer=True)


COUNT, COUNT0 = at_least(1), at_least(0)  # sizes and counts; counts where 0 means "none"
POSITIVE, NONNEG, REAL = Range(0, low_open=True), Range(0), Range()
PROBABILITY = Range(0, 1)  # probabilities, fractions, λ-returns
FRACTION = Range(0, 1, high_open=True)  # a fraction that must leave something (loss rates)
DISCOUNT = Range(0, 1, low_open=True)  # discount factors, soft-update rates

RANGES: dict[str, Range] = {
    # the run
    "budget": COUNT0, "seed": COUNT0, "gamma": DISCOUNT, "tokens.n": COUNT, "threads": COUNT,
    "pretrain.transitions": at_least(2), "pretrain.steps": COUNT0,
    "pretrain.batch_size": COUNT, "pretrain.lr": POSITIVE,
    "pretrain.held_out_fraction": Range(0, 1, low_open=True, high_open=True),
    "eval.episodes": COUNT, "eval.seed_base": COUNT0, "eval.plan.samples": COUNT0,
    "eval.plan.policy_samples": COUNT0, "eval.plan.elites": COUNT, "eval.plan.iterations": COUNT,
    "eval.plan.temperature": NONNEG, "eval.plan.init_std": POSITIVE,
    "eval.plan.min_std": POSITIVE,
    "train.env_steps": COUNT, "train.eval_every": COUNT, "train.eval_episodes": COUNT0,
    "train.checkpoint_every": COUNT, "train.threads": COUNT, "log.image_stride": COUNT,
    "civ.states": COUNT, "civ.replicates": COUNT, "civ.horizon_slots": COUNT,
    "civ.sample_prob": DISCOUNT, "civ.max_episodes": COUNT, "civ.batch": COUNT,
    "civ.draws": COUNT,
    # channel-map and report
    "altitudes_m": POSITIVE, "grid_m": POSITIVE, "payload_bits": COUNT, "samples": COUNT,
    "convergence_level": REAL,
    # world
    "world.max_slots": COUNT, "world.substeps": COUNT, "world.n_obstacles": COUNT0,
    "world.response_time_s": NONNEG,  # 0: the commanded velocity at once
    "world.z_min_m": NONNEG, "world.z_start_m": NONNEG, "world.clear_radius_m": NONNEG,
    "world.border_margin_m": NONNEG, "world.reward.success_reward": REAL,
    "world.reward.*_penalty": NONNEG, "world.camera.*_px": at_least(4),
    "world.camera.fov_deg": Range(0, 180, low_open=True, high_open=True),
    "world.wind.gust_mps": NONNEG,  # 0: no wind
    "world.*": POSITIVE,  # lengths, speeds, times, radii
    # channel
    "channel.bs_xy_m": REAL, "channel.tx_power_dbm": REAL, "channel.*_gain_dbi": REAL,
    "channel.noise_figure_db": NONNEG, "channel.coding_gap_db": NONNEG,
    "channel.blockage_db_per_obstacle": NONNEG, "channel.crc_bits": COUNT0,
    "channel.sos_terms": COUNT, "channel.bits_per_token": COUNT,
    "channel.rician_k": NONNEG, "channel.k0": NONNEG, "channel.k90": NONNEG,
    "channel.per": FRACTION, "channel.mean_burst_slots": Range(1),
    "channel.coding_gap_sqrt_db": NONNEG,  # 0: the constant margin coding_gap_db
    "channel.bit_error_fraction": Range(0, 1, low_open=True),
    "channel.*": POSITIVE,  # heights, frequencies, bandwidths, rates
    # methods
    "method.*lr": POSITIVE, "method.sequence_length": at_least(2),
    "method.demo_transitions": at_least(2), "method.gate_samples": at_least(2),
    "method.dagger_rounds": COUNT0, "method.dagger_episodes": COUNT, "method.dagger_steps": COUNT0,
    "method.prefill_steps": COUNT0,
    "method.gate_start_steps": Range(0, integer=True, nullable=True),  # null: the fraction
    "method.gate_start_fraction": PROBABILITY, "method.civ_explore": PROBABILITY,
    "method.civ_ucb_z": NONNEG,  # 0: prune on Γ̂ ≤ 0 alone, as with one draw
    "method.encoder_every": COUNT0,  # 0: the encoder stays frozen after stage 1
    "method.train_steps": COUNT0, "method.counterfactual_batch": COUNT0,
    "method.rollout_schedule": COUNT0,
    "method.lam": PROBABILITY, "method.gae_lambda": PROBABILITY,
    "method.real_ratio": PROBABILITY, "method.tau": DISCOUNT,
    "method.holdout_fraction": FRACTION, "method.packet_loss": FRACTION,
    "method.*_coef": NONNEG, "method.*_weight": NONNEG, "method.entropy": NONNEG,
    "method.action_noise": NONNEG,
    "method.price_value": NONNEG, "method.init_log_std": REAL,
    "method.vertical_clearance_m": NONNEG, "method.cruise_below_ceiling_m": NONNEG,
    "method.value_clip": Range(0, low_open=True, nullable=True),
    "method.target_kl": Range(0, low_open=True, nullable=True),
    "method.clip*": POSITIVE, "method.max_grad_norm": POSITIVE, "method.grad_clip": POSITIVE,
    "method.initial_temperature": POSITIVE, "method.confidence_temperature": POSITIVE,
    "method.cell_m": POSITIVE, "method.margins_m": POSITIVE,
    "method.yaw_gain_per_rad": POSITIVE, "method.climb_fraction": Range(-1, 1),
    "method.slow_beyond_rad": Range(0, math.pi, low_open=True),
    "method.*": COUNT,  # batch sizes, widths, horizons, periods, capacities
    # stage 1 encoder, twin, selector
    "encoder.proprio_scale": POSITIVE, "encoder.token_dim": at_least(2),
    "encoder.codebook_size": at_least(2), "encoder.*_weight": NONNEG,
    "encoder.ema_decay": FRACTION, "encoder.ema_epsilon": POSITIVE,
    "encoder.dead_code_fraction": PROBABILITY, "encoder.context_*": COUNT0,
    "encoder.value_gamma": Range(0, 1, low_open=True, nullable=True), "encoder.*": COUNT,
    "twin.min_std": POSITIVE, "twin.free_nats": NONNEG, "twin.kl_*": NONNEG,
    "twin.*_weight": NONNEG, "twin.submask_fraction": PROBABILITY,
    "twin.reward_symlog_limit": POSITIVE, "twin.reward_bins": at_least(3),
    "twin.overshoot": COUNT0, "twin.code_rank": COUNT0, "twin.*": COUNT,
    "selector.positions": COUNT0,
}


def range_of(key: str) -> Range | None:
    """The range of the dotted ``key``: its first matching entry of ``RANGES``."""
    return next((r for pattern, r in RANGES.items() if fnmatchcase(key, pattern)), None)


def numeric_keys(cfg: DictConfig) -> dict[str, Any]:
    """Every key of ``cfg`` whose value is a number or a list holding one."""
    return {k: v for k, v in _leaves(OmegaConf.to_container(cfg, resolve=True)) if v is not None}


def check_ranges(cfg: DictConfig) -> None:
    """Raise one UserError naming the first key whose value lies outside its range. Keys of
    ``RANGES`` absent from ``cfg`` are skipped, and so are strings and booleans: a component
    rejects a mistyped value when it is built."""
    for key, value in _leaves(OmegaConf.to_container(cfg, resolve=True)):
        found = range_of(key)
        entries = value if isinstance(value, list) else [value]
        if found is not None and not all(found.admits(v) for v in entries):
            what = f"every entry of {key}" if isinstance(value, list) else key
            shown = "null" if value is None else value
            raise UserError(f"{key}={shown} is out of range; give {what} {found}")


def _leaves(node: Any, prefix: str = ""):
    """(dotted key, value) of every number, null and list holding a number."""
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _leaves(value, f"{prefix}{key}.")
    elif node is None or _number(node) or isinstance(node, list) and any(map(_number, node)):
        yield prefix[:-1], node


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)
