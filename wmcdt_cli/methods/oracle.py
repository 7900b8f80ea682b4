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


def slot_lag_fraction(slot_s: float, substeps: int, response_time_s: float) -> float:
    """λ with mean_slot(x) = (1 - λ)·x_cmd + λ·x_0 for the env's lagged command tracking.

    Each substep moves x by a fraction g = 1 - exp(-dt/τ) towards the command and then holds it
    for dt, so the slot mean of x is that of x_k = x_cmd + (x_0 - x_cmd)(1 - g)^k, k = 1..n.
    """
    dt = slot_s / substeps
    keep = 0.0 if response_time_s <= 0 else math.exp(-dt / response_time_s)
    return float(sum(keep**k for k in range(1, substeps + 1)) / substeps)


def command_for_mean(mean: float, current: float, lag_fraction: float) -> float:
    """The held command whose lagged response averages ``mean`` over the coming slot."""
    return (mean - lag_fraction * current) / (1.0 - lag_fraction)


@dataclass(frozen=True)
class OracleParams:
    """Tunables of the oracle. With the defaults: 2000 / 2000 successes on the default world
    (env seeds 0..1999), mean episode 17.9 slots; tests/test_oracle.py measures 100 seeds."""

    # 1 m resolves the narrowest useful gaps (footprints are >= 3 m across) within the time budget.
    cell_m: float = 1.0
    # Horizontal clearance beyond the UAV radius, tried in order until a path exists: the first
    # absorbs corner cutting and tracking error, the later ones open narrow gaps as a last resort.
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
    # many paths arrive equally early; this picks the shortest of them.
    length_weight_s_per_m: float = 0.01
    # Sampling step of the string-pulling segment checks; well below a cell so none is skipped.
    shortcut_sample_m: float = 0.25
    # Spacing of the followed path's points.
    path_spacing_m: float = 0.5
    # Arc length either side over which path curvature is measured (rounds the polyline corners).
    curvature_span_m: float = 2.0
    # Fraction of the yaw-rate limit that the curvature speed cap may use (rest corrects errors).
    turn_rate_fraction: float = 0.7
    # Pure-pursuit look-ahead: base plus a speed-proportional part (steadier when fast).
    lookahead_m: float = 2.5
    lookahead_per_mps_s: float = 0.5
    # How fast the speed cap may rise with distance to a slow point: a decision holds for a
    # 0.5 s slot and the speed lags by 0.25 s, so braking needs ~0.75 s of warning.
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
    selector_name = "none"

    def __init__(self, world: WorldParams, context=None, **params: Any):
        known = {f.name for f in dataclasses.fields(OracleParams)}
        unknown = sorted(set(params) - known)
        if unknown:
            raise ValueError(f"unknown oracle parameter(s): {', '.join(unknown)}")
        params = {k: tuple(v) if isinstance(v, list) else v for k, v in params.items()}
        self.world = world
        self.params = OracleParams(**params)
        self._lag = slot_lag_fraction(world.slot_s, world.substeps, world.response_time_s)

    # ---------------------------------------------------------------- planning
    def reset(self, info: dict[str, Any], seed: int) -> OracleState:
        """Plan the episode from the reset ``info`` (layout and pose); ``seed`` is unused."""
        if "layout" not in info or "pose" not in info:
            raise ValueError("the oracle plans from the reset info: it needs info['layout'] and "
                             "info['pose'] (privileged state)")
        layout = Layout.from_dict(info["layout"])
        pose = info["pose"]
        return OracleState(self.plan(layout, (pose["x"], pose["y"]), pose["z"]), 0)

    def plan(self, layout: Layout, start_xy_m, z0_m: float) -> Plan:
        """The path from ``start_xy_m`` at altitude ``z0_m`` to the layout's goal.

        Margins are tried from the safest down; with no path at any margin the plan is the
        straight line (the layout is then infeasible for this UAV, e.g. a closed ring of walls).
        """
        w, p = self.world, self.params
        cruise = max(z0_m, min(w.z_max_m, w.z_max_m - p.cruise_below_ceiling_m))
        start = np.asarray(start_xy_m, dtype=np.float64)
        goal = np.asarray(layout.goal_xy_m, dtype=np.float64)
        for margin in p.margins_m:
            height = planner.height_map_m(layout, p.cell_m, w.uav_radius_m + margin)
            t_open = planner.open_time_s(height, z0_m, cruise - p.cruise_settle_m,
                                         w.max_vertical_mps, p.climb_delay_s,
                                         p.vertical_clearance_m)
            polyline = self._polyline(t_open, start, goal)
            if polyline is not None:
                return self._profile(polyline, height, cruise, True)
        return self._profile(np.stack([start, goal]), np.zeros((1, 1)), cruise, False)

    def _polyline(self, t_open, start, goal) -> np.ndarray | None:
        """Earliest-arrival grid path, string-pulled into straight legs; vertices (N, 2) m."""
        w, p = self.world, self.params
        n = t_open.shape[0]
        found = planner.plan_cells(t_open, planner.cell_of(start, p.cell_m, n),
                                   planner.cell_of(goal, p.cell_m, n),
                                   p.cell_m / w.max_forward_mps, p.length_weight_s_per_m * p.cell_m)
        if found is None:
            return None
        cells, times = found
        points = (cells + 0.5) * p.cell_m
        points[0], points[-1] = start, goal
        keep = planner.shortcut_vertices(t_open, points, times, p.cell_m, p.shortcut_sample_m)
        return points[keep]

    def _profile(self, polyline_m, height_m, cruise_m: float, found: bool) -> Plan:
        """Resample the path; attach altitude needs and curvature speed caps."""
        w, p = self.world, self.params
        path = planner.resample_path_m(polyline_m, p.path_spacing_m)
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        height = planner.sample_grid(height_m, path, p.cell_m)
        # A point can land in a never-open cell that the segment checks only grazed: it is still
        # clear horizontally by about the margin, so it must not stall the UAV.
        need = np.where(height > 0, np.minimum(height + p.vertical_clearance_m,
                                               cruise_m - p.cruise_settle_m), 0.0)
        kappa = planner.curvature_per_m(path, max(1, round(p.curvature_span_m / p.path_spacing_m)))
        v_curve = np.minimum(w.max_forward_mps,
                             p.turn_rate_fraction * w.max_yaw_rate_radps / np.maximum(kappa, 1e-6))
        return Plan(path, s, need, v_curve, cruise_m, found)

    # ---------------------------------------------------------------- control
    def prepare(self, log=None) -> None:
        """The oracle plans per episode; nothing to load."""

    def packet(self, state: OracleState, obs: dict):
        """The oracle reads the true state: it sends nothing."""
        return state, None

    def act(self, state: OracleState, obs: dict, info: dict[str, Any], reception=None):
        """Pure pursuit on the planned path; returns (state, action in [-1, 1]^3, metrics).

        Commands are chosen for their slot mean: the env tracks them with a lag, and a decision
        is held for a whole slot, so the current rates (``info["command"]``) are compensated.
        """
        w, p, plan, lag = self.world, self.params, state.plan, self._lag
        pose, now = info["pose"], info["command"]
        x, y, z, yaw = pose["x"], pose["y"], pose["z"], pose["yaw"]
        speed = max(0.0, now["v_f"])
        index = self._progress(plan, state.index, x, y)
        look = p.lookahead_m + p.lookahead_per_mps_s * speed
        j = min(int(np.searchsorted(plan.s_m, plan.s_m[index] + look)), len(plan.s_m) - 1)
        tx, ty = plan.path_m[j]
        err = (math.atan2(ty - y, tx - x) - yaw + math.pi) % (2 * math.pi) - math.pi
        v = min(self._turn_cap(err, look), self._path_cap(plan, index, z))
        # Pure pursuit turns by 2·err along the arc to the target; over one slot that arc is
        # covered in part (at least: face the target, which also turns in place when v = 0).
        v_mean = (1.0 - lag) * v + lag * speed
        turn = err * min(2.0, max(1.0, 2.0 * v_mean * w.slot_s / look))
        omega = command_for_mean(turn / w.slot_s, now["w"], lag)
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


class ReplanningOracle:
    """The oracle as a teacher for states it did not fly itself (DAgger labels).

    Its plan from the episode's start assumes its own climb from there; a learner that flew
    elsewhere, or lower, would be pursued back along a path whose timing no longer holds. So
    the plan is redone from the current pose when the UAV is off it by more than
    ``off_path_m``, and at least every ``every_slots`` slots. ``label(info)`` is the action
    the oracle would take in the slot that ``info`` (the env's step or reset info) begins.
    """

    def __init__(self, world: WorldParams, off_path_m: float = 1.0, every_slots: int = 4):
        self.oracle, self.off_path_m, self.every_slots = OracleAgent(world), off_path_m, every_slots

    def reset(self, info: dict[str, Any]) -> None:
        self.layout = Layout.from_dict(info["layout"])
        self.state, self.age = self.oracle.reset(info, 0), 0

    def label(self, info: dict[str, Any]) -> np.ndarray:
        pose, path = info["pose"], self.state.plan.path_m
        off = float(np.min(np.hypot(path[:, 0] - pose["x"], path[:, 1] - pose["y"])))
        if off > self.off_path_m or self.age >= self.every_slots:
            plan = self.oracle.plan(self.layout, (pose["x"], pose["y"]), pose["z"])
            self.state, self.age = OracleState(plan, 0), 0
        self.age += 1
        self.state, action, _ = self.oracle.act(self.state, None, info)
        return action
