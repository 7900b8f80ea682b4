"""Top-down map (``render_mode="rgb_array"``): obstacles by height, UAV, trajectory and goal."""

from __future__ import annotations

import numpy as np

from .layout import Layout, signed_clearance_m

BACKGROUND = np.array([235, 238, 228], dtype=np.uint8)
LOW = np.array([150.0, 200.0, 160.0])  # obstacles the UAV can fly over at its ceiling
HIGH = np.array([60.0, 70.0, 110.0])
TRAJECTORY = np.array([30, 110, 220], dtype=np.uint8)
UAV = np.array([20, 20, 20], dtype=np.uint8)
GOAL = np.array([220, 40, 40], dtype=np.uint8)


def obstacle_map(layout: Layout, size_px: int, ceiling_m: float) -> np.ndarray:
    """Raster of the layout: each footprint filled with a colour that darkens with height.

    Obstacles at or above ``ceiling_m`` (the UAV's altitude limit) are drawn in the darkest tone.
    """
    image = np.broadcast_to(BACKGROUND, (size_px, size_px, 3)).copy()
    scale = size_px / layout.area_size_m
    for i in range(layout.n):
        cx, cy = layout.center_m[i]
        b = layout.bound_m[i]
        c0, c1 = int(max(0, (cx - b) * scale)), int(min(size_px, (cx + b) * scale + 1))
        r0, r1 = int(max(0, (cy - b) * scale)), int(min(size_px, (cy + b) * scale + 1))
        if c1 <= c0 or r1 <= r0:
            continue
        gx, gy = np.meshgrid((np.arange(c0, c1) + 0.5) / scale, (np.arange(r0, r1) + 0.5) / scale)
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        inside = (signed_clearance_m(_single(layout, i), pts)[:, 0] <= 0).reshape(gx.shape)
        frac = min(1.0, layout.height_m[i] / ceiling_m)
        color = (LOW * (1 - frac) + HIGH * frac).astype(np.uint8)
        window = image[r0:r1, c0:c1]
        window[inside] = color
    return image[::-1].copy()  # row 0 is the northern edge (y = area)


def draw_overlay(
    base: np.ndarray,
    area_size_m: float,
    trajectory_xy: np.ndarray,
    pose_xy_yaw: tuple[float, float, float],
    goal_xy: np.ndarray,
    success_radius_m: float,
) -> np.ndarray:
    """Copy of ``base`` with the goal disc, the flown trajectory and the UAV with its heading."""
    image = base.copy()
    size = image.shape[0]
    scale = size / area_size_m

    def plot(xy: np.ndarray, color: np.ndarray, radius_px: int = 0) -> None:
        cols = np.round(xy[:, 0] * scale - 0.5).astype(int)
        rows = np.round(size - xy[:, 1] * scale - 0.5).astype(int)
        for dr in range(-radius_px, radius_px + 1):
            for dc in range(-radius_px, radius_px + 1):
                if dr * dr + dc * dc <= radius_px * radius_px:
                    r, c = rows + dr, cols + dc
                    ok = (r >= 0) & (r < size) & (c >= 0) & (c < size)
                    image[r[ok], c[ok]] = color

    ring = np.linspace(0, 2 * np.pi, 180)
    plot(goal_xy + success_radius_m * np.column_stack([np.cos(ring), np.sin(ring)]), GOAL)
    plot(goal_xy[None, :], GOAL, radius_px=2)
    if len(trajectory_xy) > 1:
        seg = np.diff(trajectory_xy, axis=0)
        steps = np.maximum(1, np.ceil(np.hypot(*seg.T) * scale * 2)).astype(int)
        pairs = zip(trajectory_xy[:-1], seg, steps, strict=True)
        pts = np.concatenate([p + s * np.linspace(0, 1, n)[:, None] for p, s, n in pairs])
        plot(pts, TRAJECTORY)
    x, y, yaw = pose_xy_yaw
    heading = np.array([x, y]) + np.outer(np.linspace(0, 6, 12), [np.cos(yaw), np.sin(yaw)])
    plot(heading, UAV)
    plot(np.array([[x, y]]), UAV, radius_px=2)
    return image


def _single(layout: Layout, i: int) -> Layout:
    sl = slice(i, i + 1)
    return type(layout)(
        area_size_m=layout.area_size_m,
        start_xy_m=layout.start_xy_m,
        goal_xy_m=layout.goal_xy_m,
        kind=layout.kind[sl],
        center_m=layout.center_m[sl],
        half_x_m=layout.half_x_m[sl],
        half_y_m=layout.half_y_m[sl],
        angle_rad=layout.angle_rad[sl],
        height_m=layout.height_m[sl],
    )
