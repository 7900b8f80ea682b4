"""2.5D first-person renderer: one ray per image column, painted by occlusion intervals.

Each column's ray is intersected with every footprint in range and field of view (circles and
rotated boxes, the goal beacon and the boundary fence). A prism hit at perpendicular distance d_n
(near face) and d_f (far face) with height h covers the image rows between

    top = c_y - f (h - z) / (d_n if h > z else d_f)      (wall top, or far roof edge from above)
    bot = c_y + f z / d_n                                 (its foot on the ground)

Taken nearest first, hit k is visible from ``top_k`` down to ``min(bot_k, min_{j<k} top_j)``:
every nearer prism reaches the ground below hit k's foot, so what it hides is one interval, and a
column is finished once its occluded span reaches the top row. Pixels are shaded by the height
at which the camera ray meets the wall relative to the prism's height (dark foot, bright top,
flat roof) and hazed with distance; the ground is hazed with its distance along the ray.

The per-column loops are compiled with numba (cached on disk): the same algorithm in NumPy
costs ~10x more per frame, and the render dominates a world step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .geometry import CX, CY, HEIGHT, HX, HY, prism_table, ray_hit
from .layout import CIRCLE, Layout
from .params import CameraParams

SKY_TOP = np.array([70.0, 120.0, 200.0])
SKY_HORIZON = np.array([175.0, 200.0, 230.0])
GROUND_NEAR = np.array([95.0, 120.0, 70.0])
HAZE = np.array([185.0, 195.0, 205.0])
CIRCLE_COLOR = np.array([120.0, 130.0, 165.0])
BOX_COLOR = np.array([170.0, 135.0, 100.0])
BEACON_COLOR = np.array([240.0, 50.0, 40.0])
FENCE_COLOR = np.array([60.0, 60.0, 70.0])
ROOF_SHADE = 1.05


# Entries of FirstPersonCamera.consts.
FOCAL, CENTER_ROW, RANGE, FOG, HALF_FOV = range(5)


@dataclass(frozen=True, eq=False)
class Scene:
    """Render-side arrays of one layout; the goal beacon is the last (circular) prism.

    ``kind`` and ``geom`` are a ``geometry.prism_table``; ``rgb`` is (K, 3).
    """

    kind: np.ndarray
    geom: np.ndarray
    rgb: np.ndarray
    area_size_m: float


def build_scene(layout: Layout, cam: CameraParams) -> Scene:
    """Precompute the per-layout arrays the renderer needs."""
    circles = layout.kind == CIRCLE
    # A per-obstacle tint keeps neighbouring prisms distinguishable without encoding height.
    tint = 0.85 + 0.3 * ((np.arange(layout.n) * 0.618034) % 1.0)
    rgb = np.where(circles[:, None], CIRCLE_COLOR, BOX_COLOR) * tint[:, None]
    kind, prisms = prism_table(layout)
    gx, gy = layout.goal_xy_m
    beacon = [gx, gy, cam.beacon_radius_m, cam.beacon_radius_m, 1.0, 0.0, cam.beacon_height_m]
    return Scene(kind=np.append(kind, CIRCLE), geom=np.vstack([prisms, beacon]),
                 rgb=np.vstack([rgb, BEACON_COLOR]), area_size_m=float(layout.area_size_m))


class FirstPersonCamera:
    """Renders uint8 (H, W, 3) images of a Scene; holds only per-camera constants."""

    def __init__(self, cam: CameraParams):
        self.cam = cam
        h, w = cam.height_px, cam.width_px
        focal = (w / 2) / math.tan(math.radians(cam.fov_deg) / 2)
        self.consts = np.array([focal, h / 2, cam.view_range_m, cam.fog_m,
                                math.radians(cam.fov_deg) / 2])
        # Column c looks at yaw + offset; the left of the image is counter-clockwise.
        self.col_offset = -np.arctan(((np.arange(w) + 0.5) - w / 2) / focal)
        rows = np.arange(h) + 0.5
        self.row_slope = (rows - h / 2) / focal  # tan of the depression angle of each row
        sky_t = np.clip(rows / (h / 2), 0, 1)[:, None]
        self.sky = SKY_TOP * (1 - sky_t) + SKY_HORIZON * sky_t
        self.colors = np.vstack([GROUND_NEAR, HAZE, FENCE_COLOR])

    def render(self, scene: Scene, x: float, y: float, z: float, yaw: float) -> np.ndarray:
        """Image seen from (x, y, z) in metres with heading ``yaw`` in radians."""
        image = np.empty((self.cam.height_px, self.cam.width_px, 3), np.uint8)
        pose = np.array([x, y, z, yaw], dtype=np.float64)
        _render(image, pose, self.consts, self.col_offset, self.row_slope, self.sky,
                self.colors, scene.kind, scene.geom, scene.rgb, scene.area_size_m)
        return image

    def obstacles(self, scene: Scene, x: float, y: float, z: float, yaw: float) -> np.ndarray:
        """(W, 2) float64: for each image column, the range in metres to the nearest obstacle
        that blocks level flight from (x, y, z) along the column's ray (the view range if
        none), and that obstacle's top above the camera in metres (0 if none, inf for the
        area's fence). The geometry the frame shows, for stage-1 targets; never observed."""
        out = np.empty((self.cam.width_px, 2))
        pose = np.array([x, y, z, yaw], dtype=np.float64)
        _column_obstacles(pose, self.consts, self.col_offset, scene.kind, scene.geom,
                          scene.area_size_m, out)
        return out


@njit(cache=True)
def _column_obstacles(pose, consts, col_offset, kind, geom, area, out):
    """Per image column: the distance along its ray to the nearest prism whose top is above
    the camera (it blocks level flight; the fence always does), and that prism's height above
    the camera (the fence: inf). No block within range: (view range, 0). The goal beacon, the
    last prism, is not an obstacle."""
    x, y, z = pose[0], pose[1], pose[2]
    visible = _cull(pose, consts, kind, geom)
    for col in range(out.shape[0]):
        angle = pose[3] + col_offset[col]
        ux, uy = math.cos(angle), math.sin(angle)
        best, above = consts[RANGE], 0.0
        t_fence = _fence(area, x, y, ux, uy)
        if t_fence < best:
            best, above = t_fence, np.inf
        for k in visible:
            if k == kind.shape[0] - 1 or geom[k, HEIGHT] <= z:
                continue
            tn, _ = ray_hit(kind[k], geom[k], x, y, ux, uy)
            if max(tn, 0.0) < best:
                best, above = max(tn, 0.0), geom[k, HEIGHT] - z
        out[col, 0], out[col, 1] = best, above


@njit(cache=True)
def _cull(pose, consts, kind, geom):
    """Indices of prisms that may be seen: within range and within the field of view."""
    x, y, yaw = pose[0], pose[1], pose[3]
    keep = np.empty(kind.shape[0], np.int64)
    n = 0
    for k in range(kind.shape[0]):
        rx, ry = geom[k, CX] - x, geom[k, CY] - y
        bound = geom[k, HX] if kind[k] == CIRCLE else math.hypot(geom[k, HX], geom[k, HY])
        dist = math.hypot(rx, ry)
        if dist - bound >= consts[RANGE]:
            continue
        if dist > bound:
            bearing = abs((math.atan2(ry, rx) - yaw + math.pi) % (2 * math.pi) - math.pi)
            if bearing >= consts[HALF_FOV] + math.asin(min(1.0, bound / dist)):
                continue
        keep[n] = k
        n += 1
    return keep[:n]


@njit(cache=True)
def _fence(area, x, y, ux, uy):
    """Distance along the ray to the square boundary [0, area]^2 from inside it."""
    tx = (area - x) / ux if ux > 0 else (-x / ux if ux < 0 else np.inf)
    ty = (area - y) / uy if uy > 0 else (-y / uy if uy < 0 else np.inf)
    return max(min(tx, ty), 1e-3)


@njit(cache=True)
def _background(z, row_slope, sky, colors, fog_m):
    """Per-row colour without prisms: sky above the horizon, hazed ground below."""
    out = np.empty((row_slope.shape[0], 3))
    for r in range(row_slope.shape[0]):
        if row_slope[r] > 0:
            g_fog = math.exp(-z / row_slope[r] / fog_m)
            out[r] = colors[0] * g_fog + colors[1] * (1 - g_fog)
        else:
            out[r] = sky[r]
    return out


@njit(cache=True)
def _render(image, pose, consts, col_offset, row_slope, sky, colors, kind, geom, rgb, area):
    background = _background(pose[2], row_slope, sky, colors, consts[FOG])
    visible = _cull(pose, consts, kind, geom)
    near = np.empty(visible.shape[0] + 1)
    far = np.empty(visible.shape[0] + 1)
    which = np.empty(visible.shape[0] + 1, np.int64)
    for col in range(image.shape[1]):
        angle = pose[3] + col_offset[col]
        ux, uy = math.cos(angle), math.sin(angle)
        n = _column_hits(visible, kind, geom, area, pose, ux, uy, consts[RANGE], near, far, which)
        for r in range(image.shape[0]):
            image[r, col] = background[r]
        _paint_column(image, col, n, near, far, which, pose[2], math.cos(col_offset[col]),
                      row_slope, consts, geom, rgb, colors)


@njit(cache=True)
def _column_hits(visible, kind, geom, area, pose, ux, uy, view_range, near, far, which):
    """Hits of one column's ray sorted by near distance (insertion sort: K is small after
    culling); the fence is prism -1. Returns their count."""
    x, y = pose[0], pose[1]
    n = 0
    for k in visible:
        tn, tf = ray_hit(kind[k], geom[k], x, y, ux, uy)
        if tn < view_range:
            n = _insert(near, far, which, n, max(tn, 1e-3), max(tf, 1e-3), k)
    t_fence = _fence(area, x, y, ux, uy)
    if t_fence < view_range:
        n = _insert(near, far, which, n, t_fence, t_fence, -1)
    return n


@njit(cache=True)
def _insert(near, far, which, n, tn, tf, k):
    i = n
    while i > 0 and near[i - 1] > tn:
        near[i], far[i], which[i] = near[i - 1], far[i - 1], which[i - 1]
        i -= 1
    near[i], far[i], which[i] = tn, tf, k
    return n + 1


@njit(cache=True)
def _paint_column(image, col, n, near, far, which, z, cos_col, row_slope, consts, geom, rgb,
                  colors):
    n_rows, focal, cy, fog_m = image.shape[0], consts[FOCAL], consts[CENTER_ROW], consts[FOG]
    hidden = np.inf  # rows at or below this are covered by a nearer prism
    for j in range(n):
        k = which[j]
        h = geom[k, HEIGHT] if k >= 0 else 1e6  # the fence is never overflown in the picture
        color = rgb[k] if k >= 0 else colors[2]
        dn, df = near[j] * cos_col, far[j] * cos_col
        top = cy - focal * (h - z) / (dn if h > z else df)
        end = min(cy + focal * z / dn, hidden)
        r0 = max(0, int(math.ceil(top - 0.5)))
        r1 = min(n_rows, int(math.ceil(min(end, n_rows + 1.0) - 0.5)))
        fog = math.exp(-near[j] / fog_m)
        for r in range(r0, r1):
            frac = (z - row_slope[r] * dn) / h
            shade = ROOF_SHADE if frac > 1.0 + 1e-9 else 0.35 + 0.55 * max(0.0, min(1.0, frac))
            for ch in range(3):
                image[r, col, ch] = min(255.0, color[ch] * shade * fog + colors[1, ch] * (1 - fog))
        hidden = min(hidden, top)
        if hidden <= 0.5:
            break
