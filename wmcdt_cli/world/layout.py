"""Obstacle layouts: immutable arrays of footprints and heights, and their random sampler."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import LayoutParams

CIRCLE, BOX = 0, 1


@dataclass(frozen=True, eq=False)
class Layout:
    """One episode's static scene; all lengths in metres, angles in radians.

    Obstacle i is a vertical prism of height ``height_m[i]`` over its footprint: a circle of radius
    ``half_x_m[i]`` (``kind == CIRCLE``) or a box with half-sides ``half_x_m, half_y_m`` rotated by
    ``angle_rad`` (``kind == BOX``). ``bound_m`` is the radius of a circle enclosing the footprint.
    """

    area_size_m: float
    start_xy_m: np.ndarray
    goal_xy_m: np.ndarray
    kind: np.ndarray
    center_m: np.ndarray  # (K, 2)
    half_x_m: np.ndarray
    half_y_m: np.ndarray
    angle_rad: np.ndarray
    height_m: np.ndarray

    @property
    def n(self) -> int:
        return int(self.kind.shape[0])

    @property
    def bound_m(self) -> np.ndarray:
        return np.where(self.kind == CIRCLE, self.half_x_m, np.hypot(self.half_x_m, self.half_y_m))

    def as_dict(self) -> dict[str, np.ndarray | float]:
        """Plain arrays, e.g. for an ``info`` dict or a log record."""
        return {
            "area_size_m": self.area_size_m,
            "start_xy_m": self.start_xy_m,
            "goal_xy_m": self.goal_xy_m,
            "kind": self.kind,
            "center_m": self.center_m,
            "half_x_m": self.half_x_m,
            "half_y_m": self.half_y_m,
            "angle_rad": self.angle_rad,
            "height_m": self.height_m,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Layout:
        arrays = {k: np.asarray(v) for k, v in d.items() if k != "area_size_m"}
        return make_layout(area_size_m=float(d["area_size_m"]), **arrays)


def make_layout(**fields) -> Layout:
    """Build a Layout with read-only, correctly typed arrays."""
    typed = {
        "kind": np.asarray(fields.pop("kind"), dtype=np.int8),
        **{k: np.asarray(v, dtype=np.float64) for k, v in fields.items() if k != "area_size_m"},
    }
    typed["center_m"] = typed["center_m"].reshape(-1, 2)
    for array in typed.values():
        array.setflags(write=False)
    return Layout(area_size_m=float(fields["area_size_m"]), **typed)


def signed_clearance_m(layout: Layout, xy: np.ndarray) -> np.ndarray:
    """Signed horizontal distance from points ``xy`` (P, 2) to every footprint, shape (P, K).

    Negative inside a footprint. Exact for circles and for rotated boxes.
    """
    rel = xy[:, None, :] - layout.center_m[None, :, :]
    circle = np.hypot(rel[..., 0], rel[..., 1]) - layout.half_x_m
    c, s = np.cos(layout.angle_rad), np.sin(layout.angle_rad)
    local_x = np.abs(rel[..., 0] * c + rel[..., 1] * s) - layout.half_x_m
    local_y = np.abs(-rel[..., 0] * s + rel[..., 1] * c) - layout.half_y_m
    outside = np.hypot(np.maximum(local_x, 0.0), np.maximum(local_y, 0.0))
    box = outside + np.minimum(np.maximum(local_x, local_y), 0.0)
    return np.where(layout.kind == CIRCLE, circle, box)


def sample_layout(
    rng: np.random.Generator,
    params: LayoutParams,
    area_size_m: float,
    start_xy_m: np.ndarray,
    goal_xy_m: np.ndarray,
) -> Layout:
    """Draw ``params.n_obstacles`` obstacles uniformly over the area, by rejection.

    Footprints keep ``clear_radius_m`` from start and goal and ``border_margin_m`` from the
    boundary; they may overlap each other (overlaps make walls and corridors).
    """
    shapes = np.array([{"circle": CIRCLE, "box": BOX}[s] for s in params.shapes], dtype=np.int8)
    kept: list[np.ndarray] = []
    count = 0
    for _ in range(100):
        batch = _candidates(rng, params, shapes, area_size_m, 2 * params.n_obstacles + 16)
        bound = np.where(batch[:, 0] == CIRCLE, batch[:, 3], np.hypot(batch[:, 3], batch[:, 4]))
        xy = batch[:, 1:3]
        lo, hi = params.border_margin_m + bound, area_size_m - params.border_margin_m - bound
        ok = np.all((xy >= lo[:, None]) & (xy <= hi[:, None]), axis=1)
        for anchor in (start_xy_m, goal_xy_m):
            ok &= np.hypot(*(xy - anchor).T) - bound >= params.clear_radius_m
        kept.append(batch[ok])
        count += int(ok.sum())
        if count >= params.n_obstacles:
            break
    rows = np.concatenate(kept)[: params.n_obstacles] if kept else np.zeros((0, 7))
    return make_layout(
        area_size_m=area_size_m,
        start_xy_m=start_xy_m,
        goal_xy_m=goal_xy_m,
        kind=rows[:, 0],
        center_m=rows[:, 1:3],
        half_x_m=rows[:, 3],
        half_y_m=rows[:, 4],
        angle_rad=rows[:, 5],
        height_m=rows[:, 6],
    )


def _candidates(rng, params: LayoutParams, shapes, area_size_m: float, n: int) -> np.ndarray:
    """Rows [kind, x, y, half_x, half_y, angle, height] drawn from the layout distribution."""
    kind = shapes[rng.integers(0, len(shapes), size=n)]
    xy = rng.uniform(0.0, area_size_m, size=(n, 2))
    radius = rng.uniform(*params.circle_radius_range_m, size=n)
    sides = rng.uniform(*params.box_side_range_m, size=(n, 2)) / 2.0
    angle = rng.uniform(0.0, np.pi, size=n)
    height = rng.uniform(*params.height_range_m, size=n)
    is_circle = kind == CIRCLE
    half_x = np.where(is_circle, radius, sides[:, 0])
    half_y = np.where(is_circle, radius, sides[:, 1])
    angle = np.where(is_circle, 0.0, angle)
    return np.column_stack([kind, xy, half_x, half_y, angle, height])
