"""Frozen parameter sets of the UAV world, with units in the field names.

The defaults are the paper's setting (Sec. V-A, Table II) where the paper states a value, and
documented choices (docs/world.md) where it does not.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

SHAPES = ("circle", "box")


@dataclass(frozen=True)
class RewardParams:
    """Weights of r_t = d_{t-1} - d_t + R_succ·1[succ] - R_col·1[col] - β_r (paper Sec. V-B)."""

    success_reward: float = 10.0
    collision_penalty: float = 10.0
    step_penalty: float = 0.01


@dataclass(frozen=True)
class LayoutParams:
    """Random obstacle field: footprints (circles, rotated boxes) extruded to a height."""

    n_obstacles: int = 60
    shapes: tuple[str, ...] = SHAPES
    circle_radius_range_m: tuple[float, float] = (2.0, 7.0)
    box_side_range_m: tuple[float, float] = (3.0, 14.0)
    height_range_m: tuple[float, float] = (4.0, 60.0)
    # No obstacle footprint comes closer than this to the start or to the goal.
    clear_radius_m: float = 10.0
    # Obstacles stay this far inside the boundary so that the fence is never blocked.
    border_margin_m: float = 2.0


@dataclass(frozen=True)
class CameraParams:
    """First-person pinhole camera: one ray per image column, pitch zero."""

    height_px: int = 32
    width_px: int = 64
    fov_deg: float = 90.0
    view_range_m: float = 90.0
    # Exponential haze length; makes distance readable in the image.
    fog_m: float = 100.0
    beacon_radius_m: float = 1.5
    beacon_height_m: float = 80.0


@dataclass(frozen=True)
class WindParams:
    """Horizontal wind gusts added to the UAV's ground velocity (docs/world.md, "Wind").

    Per axis, an Ornstein-Uhlenbeck process sampled once per slot and held over its substeps:
    g_{k+1} = φ g_k + gust_mps·√(1 − φ²)·ε_k, φ = exp(−slot_s / correlation_s), so that
    gust_mps is the stationary standard deviation. gust_mps = 0 turns wind off: the world is
    then the windless one, bit for bit.
    """

    gust_mps: float = 0.0
    correlation_s: float = 2.0


@dataclass(frozen=True)
class WorldParams:
    """Area, episode, vehicle and control bounds of the 2.5D world."""

    area_size_m: float = 200.0
    goal_distance_m: float = 70.0
    success_radius_m: float = 5.0
    max_slots: int = 200
    slot_s: float = 0.5
    # Physics substeps per slot; keeps the per-substep displacement <= 1 m at full speed so that
    # thin obstacles cannot be tunnelled through and the 5 m goal disc cannot be skipped.
    substeps: int = 5
    uav_radius_m: float = 0.5
    max_forward_mps: float = 10.0
    max_vertical_mps: float = 3.0
    max_yaw_rate_radps: float = 1.0
    # First-order response of the autopilot to the commanded [v_f, v_z, ω].
    response_time_s: float = 0.25
    z_min_m: float = 2.0
    z_max_m: float = 40.0
    z_start_m: float = 10.0
    random_start_yaw: bool = True
    reward: RewardParams = field(default_factory=RewardParams)
    layout: LayoutParams = field(default_factory=LayoutParams)
    camera: CameraParams = field(default_factory=CameraParams)
    wind: WindParams = field(default_factory=WindParams)


def _build(cls: type, values: dict[str, Any]) -> Any:
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ValueError(f"unknown {cls.__name__} field(s): {', '.join(unknown)}")
    kwargs: dict[str, Any] = {}
    for key, value in values.items():
        sub = _NESTED.get((cls, key))
        if sub is not None:
            kwargs[key] = _build(sub, dict(value))
        elif isinstance(value, list):
            kwargs[key] = tuple(value)
        else:
            kwargs[key] = value
    return cls(**kwargs)


_NESTED = {
    (WorldParams, "reward"): RewardParams,
    (WorldParams, "layout"): LayoutParams,
    (WorldParams, "camera"): CameraParams,
    (WorldParams, "wind"): WindParams,
}


LAYOUT_FIELDS = frozenset(f.name for f in dataclasses.fields(LayoutParams))


def world_params_from_dict(values: dict[str, Any]) -> WorldParams:
    """Build WorldParams from the flat ``world`` config; unknown keys raise ValueError.

    The obstacle fields (``n_obstacles``, ``height_range_m``, ...) sit at the top of the config
    (``world.n_obstacles=60``) and are gathered into ``WorldParams.layout`` here.
    """
    top = {k: v for k, v in values.items() if k != "name" and k not in LAYOUT_FIELDS}
    top["layout"] = {k: v for k, v in values.items() if k in LAYOUT_FIELDS}
    params = _build(WorldParams, top)
    validate(params)
    return params


def validate(p: WorldParams) -> None:
    """Reject parameter sets that cannot describe a world; messages name the field."""
    checks = [
        (p.area_size_m > 0, "world.area_size_m must be > 0"),
        (0 < p.goal_distance_m < p.area_size_m / 2, "world.goal_distance_m must be in (0, area/2)"),
        (p.success_radius_m > 0, "world.success_radius_m must be > 0"),
        (p.max_slots >= 1, "world.max_slots must be >= 1"),
        (p.slot_s > 0 and p.substeps >= 1, "world.slot_s must be > 0 and world.substeps >= 1"),
        (p.z_min_m < p.z_max_m, "world.z_min_m must be below world.z_max_m"),
        (p.z_min_m <= p.z_start_m <= p.z_max_m, "world.z_start_m must lie in [z_min_m, z_max_m]"),
        (p.layout.n_obstacles >= 0, "world.n_obstacles must be >= 0"),
        (
            set(p.layout.shapes) <= set(SHAPES) and len(p.layout.shapes) > 0,
            f"world.shapes must be a non-empty subset of {list(SHAPES)}",
        ),
        (p.camera.height_px >= 4 and p.camera.width_px >= 4, "world.camera image must be >= 4x4"),
        (0 < p.camera.fov_deg < 180, "world.camera.fov_deg must be in (0, 180)"),
        (p.wind.gust_mps >= 0, "world.wind.gust_mps must be >= 0 (0: no wind)"),
        (p.wind.correlation_s > 0, "world.wind.correlation_s must be > 0"),
    ]
    for ok, message in checks:
        if not ok:
            raise ValueError(message)
    for lo_hi, name in [
        (p.layout.circle_radius_range_m, "circle_radius_range_m"),
        (p.layout.box_side_range_m, "box_side_range_m"),
        (p.layout.height_range_m, "height_range_m"),
    ]:
        if len(lo_hi) != 2 or not 0 < lo_hi[0] <= lo_hi[1]:
            raise ValueError(f"world.{name} must be [lo, hi] with 0 < lo <= hi")
