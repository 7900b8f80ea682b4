"""Grid planning for the oracle: obstacle rasterisation, climb-aware earliest arrival, paths.

Pure functions over arrays. The UAV climbs at a fixed rate from its start altitude, so an obstacle
of height h becomes passable once the UAV is above h; a grid cell therefore "opens" at a time
``t_open`` (never, for obstacles above the cruise altitude, and for the boundary fence). Since
cells only ever open and hovering is allowed, the earliest-arrival problem is FIFO and a label-
setting Dijkstra solves it exactly on the 8-connected grid (Dreyfus 1969; Orda & Rom 1990).
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from numba import njit

from ..world.layout import Layout, signed_clearance_m

# 8-connected moves: unit steps then diagonals (the order only breaks ties, deterministically).
_DI = np.array([1, -1, 0, 0, 1, 1, -1, -1], dtype=np.int64)
_DJ = np.array([0, 0, 1, -1, 1, -1, 1, -1], dtype=np.int64)
_LEN = np.array([1.0] * 4 + [math.sqrt(2.0)] * 4)


def cell_centres_m(area_size_m: float, cell_m: float) -> np.ndarray:
    """Centres (n,) of the grid cells along one axis; cell (i, j) is centred at (c[i], c[j])."""
    return (np.arange(int(math.ceil(area_size_m / cell_m))) + 0.5) * cell_m


def cell_of(xy_m: np.ndarray, cell_m: float, n: int) -> tuple[int, int]:
    """Index (i, j) of the grid cell containing the point ``xy_m``, clipped into the n × n grid."""
    i, j = np.clip((np.asarray(xy_m) / cell_m).astype(np.int64), 0, n - 1)
    return int(i), int(j)


def height_map_m(layout: Layout, cell_m: float, inflate_m: float) -> np.ndarray:
    """Tallest obstacle whose footprint lies within ``inflate_m`` of each cell centre, (n, n).

    0 where no footprint is that close; +inf where the boundary fence is. Each obstacle is
    evaluated only on the cells of its bounding square, which keeps this ~100x cheaper than
    ``signed_clearance_m`` over the whole grid.
    """
    c = cell_centres_m(layout.area_size_m, cell_m)
    height = np.zeros((c.size, c.size))
    reach = layout.bound_m + inflate_m
    for k in range(layout.n):
        lo = np.searchsorted(c, layout.center_m[k] - reach[k])
        hi = np.searchsorted(c, layout.center_m[k] + reach[k], side="right")
        gx, gy = np.meshgrid(c[lo[0] : hi[0]], c[lo[1] : hi[1]], indexing="ij")
        clear = signed_clearance_m(
            _one_obstacle(layout, k), np.column_stack([gx.ravel(), gy.ravel()])
        )
        near = np.where(clear[:, 0] < inflate_m, layout.height_m[k], 0.0).reshape(gx.shape)
        block = height[lo[0] : hi[0], lo[1] : hi[1]]
        np.maximum(block, near, out=block)
    fence = (c < inflate_m) | (c > layout.area_size_m - inflate_m)
    height[fence, :] = np.inf
    height[:, fence] = np.inf
    return height


def _one_obstacle(layout: Layout, k: int) -> Layout:
    s = slice(k, k + 1)
    return Layout(
        layout.area_size_m,
        layout.start_xy_m,
        layout.goal_xy_m,
        layout.kind[s],
        layout.center_m[s],
        layout.half_x_m[s],
        layout.half_y_m[s],
        layout.angle_rad[s],
        layout.height_m[s],
    )


def open_time_s(
    height_m: np.ndarray,
    z0_m: float,
    cruise_m: float,
    climb_mps: float,
    climb_delay_s: float,
    clearance_m: float,
) -> np.ndarray:
    """Earliest time each cell may be entered when climbing from ``z0_m`` at ``climb_mps``.

    A cell needs altitude h + ``clearance_m`` (0 for free cells); the UAV is modelled at
    z(t) = min(cruise, z0 + climb·(t - delay)). Cells needing more than ``cruise_m`` never open.
    """
    need = np.where(height_m > 0, height_m + clearance_m, 0.0)
    t = np.maximum(0.0, (need - z0_m) / climb_mps) + np.where(need > z0_m, climb_delay_s, 0.0)
    return np.where(need > cruise_m, np.inf, t)


@njit(cache=True)
def earliest_arrival_s(t_open, start, goal, step_s, length_weight_s, di, dj, length):
    """Time-dependent Dijkstra: earliest arrival (s) at the settled cells, and their parents.

    ``t_open`` (n, n): when a cell may be entered; ``start``/``goal``: (i, j) cells; ``step_s``:
    time per unit grid step. Entering v from u at time t arrives at max(t + step·len, t_open[v])
    (hover until it opens). While climbing many paths arrive equally early, so labels are ranked
    by arrival + ``length_weight_s`` × path length (in steps): of those, the shortest wins.
    Stops once the goal is settled; parent -1 marks unreached cells.
    """
    n0, n1 = t_open.shape
    arrival = np.full(n0 * n1, np.inf)
    steps = np.zeros(n0 * n1)
    key = np.full(n0 * n1, np.inf)
    parent = np.full(n0 * n1, -1, dtype=np.int64)
    done = np.zeros(n0 * n1, dtype=np.bool_)
    s, g = start[0] * n1 + start[1], goal[0] * n1 + goal[1]
    arrival[s] = key[s] = 0.0
    heap = [(0.0, s)]
    while len(heap) > 0:
        _, u = heapq.heappop(heap)
        if done[u]:
            continue
        done[u] = True
        if u == g:
            break
        ui, uj = u // n1, u % n1
        for k in range(8):
            vi, vj = ui + di[k], uj + dj[k]
            if vi < 0 or vj < 0 or vi >= n0 or vj >= n1:
                continue
            v = vi * n1 + vj
            if done[v] or not np.isfinite(t_open[vi, vj]):
                continue
            tv = max(arrival[u] + step_s * length[k], t_open[vi, vj])
            kv = tv + length_weight_s * (steps[u] + length[k])
            if kv < key[v]:
                arrival[v], steps[v], key[v], parent[v] = tv, steps[u] + length[k], kv, u
                heapq.heappush(heap, (kv, v))
    return arrival, parent


def plan_cells(
    t_open: np.ndarray, start: tuple[int, int], goal: tuple[int, int], step_s: float,
    length_weight_s: float,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Cells (N, 2) of the earliest-arrival path from ``start`` to ``goal`` and their arrival
    times (N,) s, or None when the goal cannot be reached."""
    t_open = t_open.copy()
    t_open[start] = 0.0  # the UAV is already there, whatever the map says
    arrival, parent = earliest_arrival_s(
        t_open, np.array(start), np.array(goal), step_s, length_weight_s, _DI, _DJ, _LEN
    )
    n1 = t_open.shape[1]
    u = goal[0] * n1 + goal[1]
    if not np.isfinite(arrival[u]):
        return None
    chain = [u]
    while chain[-1] != start[0] * n1 + start[1]:
        chain.append(int(parent[chain[-1]]))
    chain = np.array(chain[::-1])
    return np.column_stack([chain // n1, chain % n1]), arrival[chain]


@njit(cache=True)
def _segment_open(t_open, a, b, t_a, t_b, cell_m, sample_m):
    """Whether every cell sampled along a→b (m) is open when passed at a uniform pace from
    time t_a to t_b; the pace may be slow, because the UAV can always hover or creep."""
    n = max(1, int(math.ceil(math.hypot(b[0] - a[0], b[1] - a[1]) / sample_m)))
    for k in range(n + 1):
        f = k / n
        i = int((a[0] + f * (b[0] - a[0])) / cell_m)
        j = int((a[1] + f * (b[1] - a[1])) / cell_m)
        if not t_open[i, j] <= t_a + f * (t_b - t_a):
            return False
    return True


@njit(cache=True)
def shortcut_vertices(t_open, points_m, times_s, cell_m, sample_m):
    """Indices of the grid path's vertices kept by greedy string pulling.

    From each kept vertex the path jumps to the farthest later vertex whose straight segment
    stays in open cells on the planned schedule (``_segment_open``); the result has long
    straight legs tangent to the inflated obstacles instead of 45° grid steps.
    """
    keep = [0]
    a, last = 0, len(points_m) - 1
    while a < last:
        b = last
        while b > a + 1 and not _segment_open(t_open, points_m[a], points_m[b], times_s[a],
                                              times_s[b], cell_m, sample_m):
            b -= 1
        keep.append(b)
        a = b
    return np.array(keep)


def resample_path_m(points_m: np.ndarray, spacing_m: float) -> np.ndarray:
    """Points (M, 2) every ``spacing_m`` of arc length along the polyline (N, 2), ends kept."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points_m, axis=0).T))])
    q = np.append(np.arange(0.0, s[-1], spacing_m), s[-1])
    return np.column_stack([np.interp(q, s, points_m[:, 0]), np.interp(q, s, points_m[:, 1])])


def sample_grid(grid: np.ndarray, points_m: np.ndarray, cell_m: float) -> np.ndarray:
    """Value of the cell containing each point (P, 2); points are clipped into the grid."""
    ij = np.clip((points_m / cell_m).astype(np.int64), 0, np.array(grid.shape) - 1)
    return grid[ij[:, 0], ij[:, 1]]


def curvature_per_m(points_m: np.ndarray, span: int) -> np.ndarray:
    """Menger curvature (1/m) of the circle through points i - span, i, i + span, shape (M,)."""
    m = len(points_m)
    idx = np.arange(m)
    a = points_m[np.clip(idx - span, 0, m - 1)]
    b = points_m
    c = points_m[np.clip(idx + span, 0, m - 1)]
    ab, bc, ca = b - a, c - b, a - c
    cross = np.abs(ab[:, 0] * bc[:, 1] - ab[:, 1] * bc[:, 0])
    norms = np.hypot(*ab.T) * np.hypot(*bc.T) * np.hypot(*ca.T)
    return np.where(norms > 1e-12, 2.0 * cross / np.maximum(norms, 1e-12), 0.0)
