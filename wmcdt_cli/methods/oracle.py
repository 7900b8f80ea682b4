"""The oracle: a privileged, non-learning planner that flies to the goal around or over obstacles.

It reads the true obstacle layout (reset info), the true pose (step info) and the goal, and
transmits nothing: the ceiling row of every report. At reset it plans once (``planner``): the
obstacle footprints are rasterised on a grid, inflated by the UAV radius plus a margin; the UAV
climbs at full rate towards its cruise altitude, so each cell opens once the UAV can be above its
obstacle, and a climb-aware earliest-arrival Dijkstra finds the path. Every slot it follows that
path by pure pursuit, with the forward speed capped so that turns stay within the yaw-rate limit
and so that the UAV is high enough before it reaches a low obstacle that it overflies.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from ..world.layout import Layout
from ..world.params import WorldParams
from . import planner


@dataclass(frozen=True)
class OracleParams:
    """Tunables of the oracle; the defaults give >= 95 % success on the default world."""

    # 1 m resolves the narrowest useful gaps (footprints are >= 3 m across) within the time budget.
    cell_m: float = 1.0
    # Horizontal clearance beyond the UAV radius, tried in order until a path exists: the first
    # absorbs pure-pursuit corner cutting, the later ones open narrow gaps as a last resort.
    margins_m: tuple[float, ...] = (1.5, 1.0, 0.6)
    # Altitude kept above an overflown obstacle's top (the first-order climb lags the command).
    vertical_clearance_m: float = 1.0
    # Cruise altitude below the ceiling z_max; 0 flies at the ceiling, overflying the most.
    cruise_below_ceiling_m: float = 0.0
    # The altitude loop settles exponentially; the last metres below cruise come slowly.
    cruise_settle_m: float = 0.5
    # Time constant of the altitude loop (with τ = 0.25 s gives damping ≈ 0.7).
    altitude_time_constant_s: float = 0.5
    # Climb-rate lag charged by the planner before the climb reaches full rate.
    climb_delay_s: float = 0.5
    # Planner tie-break: seconds of arrival one metre of path is worth. While the UAV climbs
    # many paths arrive equally early; this picks the shortest of them, not a zigzag.
    length_weight_s_per_m: float = 0.01
    # Path resampling and smoothing: removes the 45° zigzag of 8-connected grid paths.
    path_spacing_m: float = 0.5
    smooth_half_window_m: float = 1.5
    # Arc length either side over which path curvature is measured.
    curvature_span_m: float = 2.0
    # Fraction of the yaw-rate limit that the curvature speed cap may use (rest corrects errors).
    turn_rate_fraction: float = 0.7
    # Pure-pursuit look-ahead: base plus a speed-proportional part (steadier when fast).
    lookahead_m: float = 2.5
    lookahead_per_mps_s: float = 0.25
    # Yaw-rate command per radian of heading error.
    yaw_gain_per_s: float = 2.0
    # How fast the speed cap may rise with distance to a slow point (≈ 1/τ keeps braking feasible).
    brake_gain_per_s: float = 1.5
    # Arc length looked ahead for curvature caps; beyond it the UAV can always brake in time.
    brake_horizon_m: float = 15.0
    # Stop this far before an obstacle that is still above the UAV (covers the speed lag).
    altitude_buffer_m: float = 1.5
    # How far along the path the progress search looks, from the last matched point.
    progress_window_m: float = 6.0


class Plan(NamedTuple):
    """One episode's path: points (M, 2) m, arc length (M,) m, altitude needed (M,) m and speed
    cap from curvature (M,) m/s; ``found`` is False when no path exists (then: straight line)."""

    path_m: np.ndarray
    s_m: np.ndarray
    need_m: np.ndarray
    v_curve_mps: np.ndarray
    cruise_m: float
    found: bool


class OracleState(NamedTuple):
    plan: Plan
    index: int  # path point last matched to the UAV; only moves forward


class OracleAgent:
    """Privileged planner + pure-pursuit follower (see module docstring)."""

    name = "oracle"
    transmits = False

    def __init__(self, world: WorldParams, **params: Any):
        known = {f.name for f in dataclasses.fields(OracleParams)}
        unknown = sorted(set(params) - known)
        if unknown:
            raise ValueError(f"unknown oracle parameter(s): {', '.join(unknown)}")
        params = {k: tuple(v) if isinstance(v, list) else v for k, v in params.items()}
        self.world = world
        self.params = OracleParams(**params)

    # ---------------------------------------------------------------- planning
    def reset(self, info: dict[str, Any], seed: int) -> OracleState:
        """Plan the episode from the reset ``info`` (layout and pose); ``seed`` is unused."""
        layout = Layout.from_dict(info["layout"])
        pose = info["pose"]
        return OracleState(self.plan(layout, (pose["x"], pose["y"]), pose["z"]), 0)

    def plan(self, layout: Layout, start_xy_m, z0_m: float) -> Plan:
        """The path from ``start_xy_m`` at altitude ``z0_m`` to the layout's goal."""
        w, p = self.world, self.params
        cruise = max(z0_m, min(w.z_max_m, w.z_max_m - p.cruise_below_ceiling_m))
        start = np.asarray(start_xy_m, dtype=np.float64)
        goal = np.asarray(layout.goal_xy_m, dtype=np.float64)
        n = planner.cell_centres_m(layout.area_size_m, p.cell_m).size
        to_cell = lambda xy: tuple(np.clip((xy / p.cell_m).astype(int), 0, n - 1))  # noqa: E731
        for margin in p.margins_m:
            height = planner.height_map_m(layout, p.cell_m, w.uav_radius_m + margin)
            t_open = planner.open_time_s(height, z0_m, cruise - p.cruise_settle_m,
                                         w.max_vertical_mps, p.climb_delay_s,
                                         p.vertical_clearance_m)
            cells = planner.plan_cells(t_open, to_cell(start), to_cell(goal),
                                       p.cell_m / w.max_forward_mps,
                                       p.length_weight_s_per_m * p.cell_m)
            if cells is not None:
                points = (cells + 0.5) * p.cell_m
                points[0], points[-1] = start, goal
                height_on_path = height[cells[:, 0], cells[:, 1]]
                need = np.where(height_on_path > 0, height_on_path + p.vertical_clearance_m, 0.0)
                return self._profile(points, need, cruise, True)
        return self._profile(np.stack([start, goal]), np.zeros(2), cruise, False)

    def _profile(self, points_m, need_m, cruise_m: float, found: bool) -> Plan:
        """Resample and smooth the path; attach altitude needs and curvature speed caps."""
        w, p = self.world, self.params
        half = round(p.smooth_half_window_m / p.path_spacing_m)
        path, need = planner.resample_path_m(points_m, need_m, p.path_spacing_m)
        # Smoothing moves a point by up to the window: widen each need over it as well.
        path, need = planner.smooth_path_m(path, half), planner.running_max(need, half)
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        kappa = planner.curvature_per_m(path, max(1, round(p.curvature_span_m / p.path_spacing_m)))
        v_curve = np.minimum(w.max_forward_mps,
                             p.turn_rate_fraction * w.max_yaw_rate_radps / np.maximum(kappa, 1e-6))
        return Plan(path, s, need, v_curve, cruise_m, found)

    # ---------------------------------------------------------------- control
    def act(self, state: OracleState, obs: dict, info: dict[str, Any]):
        """Pure pursuit on the planned path; returns (state, action in [-1, 1]^3, metrics)."""
        w, p, plan = self.world, self.params, state.plan
        pose, speed = info["pose"], max(0.0, info["command"]["v_f"])
        x, y, z, yaw = pose["x"], pose["y"], pose["z"], pose["yaw"]
        index = self._progress(plan, state.index, x, y)
        look = p.lookahead_m + p.lookahead_per_mps_s * speed
        j = min(int(np.searchsorted(plan.s_m, plan.s_m[index] + look)), len(plan.s_m) - 1)
        tx, ty = plan.path_m[j]
        err = (math.atan2(ty - y, tx - x) - yaw + math.pi) % (2 * math.pi) - math.pi
        omega = float(np.clip(p.yaw_gain_per_s * err, -w.max_yaw_rate_radps, w.max_yaw_rate_radps))
        v = min(self._turn_cap(err, look), self._path_cap(plan, index, z))
        v_z = (plan.cruise_m - z) / p.altitude_time_constant_s
        action = np.array([2.0 * v / w.max_forward_mps - 1.0, v_z / w.max_vertical_mps,
                           omega / w.max_yaw_rate_radps])
        return state._replace(index=index), np.clip(action, -1.0, 1.0).astype(np.float32), {}

    def _progress(self, plan: Plan, index: int, x: float, y: float) -> int:
        """Nearest path point within the progress window ahead of the last match."""
        end = int(np.searchsorted(plan.s_m, plan.s_m[index] + self.params.progress_window_m))
        window = plan.path_m[index:end + 1]
        d2 = (window[:, 0] - x) ** 2 + (window[:, 1] - y) ** 2
        return index + int(np.argmin(d2))

    def _turn_cap(self, err: float, look_m: float) -> float:
        """Speed at which the pure-pursuit arc to the look-ahead point fits the yaw-rate limit."""
        w = self.world
        if abs(err) >= math.pi / 2:
            return 0.0  # turn in place towards a target behind the UAV
        sin = abs(math.sin(err))
        return w.max_forward_mps if sin < 1e-9 else min(
            w.max_forward_mps, w.max_yaw_rate_radps * look_m / (2.0 * sin))

    def _path_cap(self, plan: Plan, index: int, z: float) -> float:
        """Speed cap from the curvature ahead and from low obstacles still above the UAV."""
        w, p = self.world, self.params
        ahead = plan.s_m[index:] - plan.s_m[index]
        near = ahead <= p.brake_horizon_m
        cap = np.min(plan.v_curve_mps[index:][near] + p.brake_gain_per_s * ahead[near])
        climb = plan.need_m[index:] - z
        high = climb > 0
        if high.any():
            room = np.maximum(ahead[high] - p.altitude_buffer_m, 0.0)
            cap = min(cap, float(np.min(w.max_vertical_mps * room / climb[high])))
        return float(min(cap, w.max_forward_mps))
