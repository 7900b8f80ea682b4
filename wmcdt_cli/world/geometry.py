"""Ray and segment queries against the obstacle prisms, compiled with numba.

Shared by the first-person renderer (one ray per image column) and the uplink's geometric
line-of-sight test (the UAV → base-station segment), so both see exactly the same obstacles.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .layout import CIRCLE, Layout

# Columns of a prism table, one row per prism (metres; cos/sin of the box angle).
CX, CY, HX, HY, COS, SIN, HEIGHT = range(7)


def prism_table(layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """``(kind, geom)``: int64 (K,) and float64 (K, 7) arrays of the layout's prisms.

    Circles store their radius as both half sides.
    """
    geom = np.column_stack([layout.center_m, layout.half_x_m, layout.half_y_m,
                            np.cos(layout.angle_rad), np.sin(layout.angle_rad), layout.height_m])
    return layout.kind.astype(np.int64), np.ascontiguousarray(geom.reshape(-1, 7))


@njit(cache=True)
def ray_hit(kind, g, x, y, ux, uy):
    """(near, far) distances along the ray from (x, y) with unit direction (ux, uy) through the
    footprint of prism ``g``; (inf, inf) on a miss. ``near`` < 0 when (x, y) is inside."""
    if kind == CIRCLE:
        rx, ry = g[CX] - x, g[CY] - y
        b = ux * rx + uy * ry
        disc = g[HX] * g[HX] - (rx * rx + ry * ry - b * b)
        if disc < 0.0:
            return np.inf, np.inf
        root = math.sqrt(disc)
        if b + root <= 0.0:
            return np.inf, np.inf
        return b - root, b + root
    # Rotated box: slab test in the box frame.
    c, s = g[COS], g[SIN]
    ox = (x - g[CX]) * c + (y - g[CY]) * s
    oy = -(x - g[CX]) * s + (y - g[CY]) * c
    dx = ux * c + uy * s
    dy = -ux * s + uy * c
    lo, hi = -np.inf, np.inf
    for o, d, h in ((ox, dx, g[HX]), (oy, dy, g[HY])):
        if abs(d) < 1e-12:
            if abs(o) > h:
                return np.inf, np.inf
        else:
            t1, t2 = (-h - o) / d, (h - o) / d
            lo, hi = max(lo, min(t1, t2)), min(hi, max(t1, t2))
    if lo > hi or hi <= 0.0:
        return np.inf, np.inf
    return lo, hi


@njit(cache=True)
def segment_blockers(kind, geom, x0, y0, z0, x1, y1, z1):
    """Number of prisms that cut the 3D segment (x0, y0, z0) → (x1, y1, z1).

    The segment's height is linear along its horizontal projection, so over a footprint it is
    lowest at the entry or exit point: the prism blocks when that height is below its top.
    """
    dx, dy = x1 - x0, y1 - y0
    length = math.hypot(dx, dy)
    if length < 1e-9:
        return 0
    ux, uy = dx / length, dy / length
    count = 0
    for k in range(kind.shape[0]):
        near, far = ray_hit(kind[k], geom[k], x0, y0, ux, uy)
        if near >= length or far <= 0.0:
            continue
        s_in, s_out = max(near, 0.0), min(far, length)
        lowest = min(z0 + (z1 - z0) * s_in / length, z0 + (z1 - z0) * s_out / length)
        if lowest < geom[k, HEIGHT]:
            count += 1
    return count


@njit(cache=True)
def blockers_to(kind, geom, xs, ys, z, x1, y1, z1):
    """``segment_blockers`` from each point (xs[i], ys[i], z) to (x1, y1, z1); int64 (P,)."""
    out = np.empty(xs.shape[0], np.int64)
    for i in range(xs.shape[0]):
        out[i] = segment_blockers(kind, geom, xs[i], ys[i], z, x1, y1, z1)
    return out
