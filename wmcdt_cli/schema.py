"""Typed schema of the top-level config: Hydra rejects a mistyped override at composition.

Component slices (``world``, ``channel``, ``method``) stay untyped here: each component
validates its own slice when it is built (e.g. ``world_params_from_dict``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING


@dataclass
class TokensSchema:
    n: int = 32
    coding: str = "fixed"
    header: str = "gps"


@dataclass
class PretrainSchema:
    transitions: int = 50_000
    steps: int = 2_000
    batch_size: int = 128
    lr: float = 3e-4
    held_out_fraction: float = 0.1


@dataclass
class PlanSchema:  # control.planning.PlanParams
    samples: int = 0
    policy_samples: int = 16
    elites: int = 32
    iterations: int = 4
    temperature: float = 0.5
    init_std: float = 0.5
    min_std: float = 0.05


@dataclass
class EvalLoopSchema:
    episodes: int = 20
    seed_base: int = 1_000_000
    selector: str | None = None
    plan: PlanSchema = field(default_factory=PlanSchema)


@dataclass
class TrainLoopSchema:
    env_steps: int = 100_000
    eval_every: int = 10_000
    eval_episodes: int = 10
    checkpoint_every: int = 25_000
    threads: int = 1
    device: str = "cpu"
    precision: str = "fp32"
    final_eval: bool = False


@dataclass
class CivSchema:
    states: int = 30
    replicates: int = 8
    horizon_slots: int = 40
    sample_prob: float = 0.1
    max_episodes: int = 200
    batch: int = 64
    protocols: list[str] = field(default_factory=lambda: ["closed_loop", "withhold_h"])
    policy: str = "stochastic"
    draws: int = 16
    placebo: bool = True


@dataclass
class LogSchema:
    foxglove: str = "eval"
    images: bool = False
    image_stride: int = 10


@dataclass
class EvalSchema:
    experiment_name: str = MISSING
    scale_name: str = "default"
    budget: int = MISSING
    seed: int = MISSING
    gamma: float = MISSING
    tokens: TokensSchema = field(default_factory=TokensSchema)
    pretrain: PretrainSchema = field(default_factory=PretrainSchema)
    runs_root: str = MISSING
    run_dir: str = MISSING
    force: bool = False
    eval: EvalLoopSchema = field(default_factory=EvalLoopSchema)
    train: TrainLoopSchema = field(default_factory=TrainLoopSchema)
    civ: CivSchema = field(default_factory=CivSchema)
    log: LogSchema = field(default_factory=LogSchema)
    progress: bool = True
    threads: int = 1
    allocator: str = "retain"
    world: Any = MISSING
    channel: Any = MISSING
    method: Any = MISSING
    encoder: Any = MISSING
    selector: Any = MISSING
    twin: Any = MISSING


@dataclass
class ChannelMapSchema:
    seed: int = MISSING
    altitudes_m: list[float] = field(default_factory=lambda: [10.0, 25.0, 40.0])
    grid_m: float = 2.0
    payload_bits: int = 96
    samples: int = 200
    runs_root: str = MISSING
    out_dir: str = MISSING
    world: Any = MISSING
    channel: Any = MISSING


@dataclass
class ReportSchema:
    runs_root: str = MISSING
    out_dir: str = MISSING
    convergence_level: float = 1.0


def register() -> None:
    store = ConfigStore.instance()
    store.store(name="eval_schema", node=EvalSchema)
    store.store(name="report_schema", node=ReportSchema)
    store.store(name="channel_map_schema", node=ChannelMapSchema)
