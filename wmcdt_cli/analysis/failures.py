"""How evaluation episodes fail: what each collision struck, and how the UAV was flying.

A success rate says how often a controller fails, not why. This reduction reads an evaluation
log's ``/scene`` (the obstacles of each episode), ``/step`` (pose, action and distance to the
goal after every slot) and ``/episode`` records, and classifies every collision by what the
UAV's last position touches:

- ``border``: it left the area (no obstacle footprint within reach);
- ``tall``: an obstacle at least the world's ceiling ``z_max_m`` high, which only a turn avoids;
- ``climbable``: a lower one, which a climb started early enough would also have cleared.

With the class come the slot of the crash, the altitude and the obstacle's height above it,
the distance left to the goal, and the commanded forward and vertical speeds of the last slot
as fractions of their limits. ``flight_profile`` gives the same speeds over every slot of every
episode, to set a controller's flying beside the oracle's on the same episodes.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable

import numpy as np

BORDER, TALL, CLIMBABLE = "border", "tall", "climbable"
CLASSES = (BORDER, TALL, CLIMBABLE)
# The physics stops the slot at the contact, so the logged position is within the UAV's radius
# of the struck footprint; the margin covers the scene's millimetre rounding and float error.
CONTACT_TOLERANCE_M = 0.25


def obstacles_of(scene: dict) -> dict[str, np.ndarray]:
    """The obstacle prisms of one ``/scene`` record as arrays: centre (n, 2), half extents
    (n, 2; a circle's radius twice), yaw (n,), height (n,) and is_circle (n,)."""
    entity = next((e for e in scene["entities"] if e["id"] == "obstacles"), None)
    prims = [] if entity is None else \
        [(c, False) for c in entity["cubes"]] + [(c, True) for c in entity["cylinders"]]
    centre = np.array([[c["pose"]["position"]["x"], c["pose"]["position"]["y"]]
                       for c, _ in prims], dtype=float).reshape(-1, 2)
    half = np.array([[c["size"]["x"] / 2, c["size"]["y"] / 2] for c, _ in prims],
                    dtype=float).reshape(-1, 2)
    q = np.array([[c["pose"]["orientation"]["z"], c["pose"]["orientation"]["w"]]
                  for c, _ in prims], dtype=float).reshape(-1, 2)
    return {"centre": centre, "half": half, "yaw": 2 * np.arctan2(q[:, 0], q[:, 1]),
            "height": np.array([c["size"]["z"] for c, _ in prims], dtype=float),
            "circle": np.array([circle for _, circle in prims], dtype=bool)}


def footprint_distance(point: np.ndarray, obstacles: dict[str, np.ndarray]) -> np.ndarray:
    """Distance (m) from a 2-D ``point`` to each obstacle's footprint; 0 inside it.

    A box is rotated by its yaw, so the point is taken into the box's frame, where the distance
    to an axis-aligned rectangle of half extents (a, b) is |max(|p| − (a, b), 0)|.
    """
    offset = np.asarray(point, dtype=float)[None, :] - obstacles["centre"]
    cos, sin = np.cos(obstacles["yaw"]), np.sin(obstacles["yaw"])
    local = np.stack([cos * offset[:, 0] + sin * offset[:, 1],
                      -sin * offset[:, 0] + cos * offset[:, 1]], axis=1)
    box = np.linalg.norm(np.maximum(np.abs(local) - obstacles["half"], 0.0), axis=1)
    circle = np.maximum(np.linalg.norm(offset, axis=1) - obstacles["half"][:, 0], 0.0)
    return np.where(obstacles["circle"], circle, box)


def classify_collision(x_m: float, y_m: float, z_m: float, obstacles: dict[str, np.ndarray],
                       uav_radius_m: float, z_max_m: float) -> tuple[str, float]:
    """(class, height of the struck obstacle above the UAV in m; NaN for the border).

    The struck obstacle is the nearest footprint within the UAV's radius (plus the contact
    tolerance) among those taller than the UAV's altitude.
    """
    distance = footprint_distance(np.array([x_m, y_m]), obstacles)
    reach = (distance <= uav_radius_m + CONTACT_TOLERANCE_M) & (obstacles["height"] > z_m)
    if not reach.any():
        return BORDER, float("nan")
    height = float(obstacles["height"][np.flatnonzero(reach)[np.argmin(distance[reach])]])
    return (TALL if height >= z_max_m else CLIMBABLE), height - z_m


def collision_rows(scenes: list[dict], steps: list[dict], episodes: list[dict],
                   limits: dict[str, float]) -> list[dict]:
    """One row per collision episode. ``scenes`` are in episode order (one per episode);
    ``limits`` holds uav_radius_m, z_max_m, max_forward_mps and max_vertical_mps."""
    by_episode: dict[int, list[dict]] = defaultdict(list)
    for step in steps:
        by_episode[step["episode"]].append(step)
    rows = []
    for i, episode in enumerate(episodes):
        trace = by_episode.get(episode["episode"])
        if not episode.get("collision") or not trace:
            continue
        last = trace[-1]
        kind, above = classify_collision(last["x"], last["y"], last["z"], obstacles_of(scenes[i]),
                                         limits["uav_radius_m"], limits["z_max_m"])
        rows.append({"episode": episode["episode"], "env_seed": episode.get("env_seed"),
                     "class": kind, "slot": len(trace), "z_m": last["z"],
                     "obstacle_above_m": above, "goal_distance_m": last["distance"],
                     "forward": last["action"][0] / limits["max_forward_mps"],
                     "vertical": last["action"][1] / limits["max_vertical_mps"]})
    return rows


def flight_profile(steps: Iterable[dict], max_forward_mps: float,
                   max_vertical_mps: float) -> dict[str, float]:
    """Over all slots: the median forward and vertical command as fractions of their limits,
    and the fractions of slots flown at ≥ 95 % of the forward limit and at ≤ 10 % of it."""
    actions = np.array([s["action"][:2] for s in steps], dtype=float).reshape(-1, 2)
    if actions.shape[0] == 0:
        return {"slots": 0}
    forward = actions[:, 0] / max_forward_mps
    return {"slots": int(actions.shape[0]), "forward_median": float(np.median(forward)),
            "vertical_median": float(np.median(actions[:, 1] / max_vertical_mps)),
            "full_speed": float(np.mean(forward >= 0.95)),
            "near_stop": float(np.mean(forward <= 0.10))}


def failure_summary(rows: list[dict], episodes: int) -> dict[str, float]:
    """Counts of each class (of ``episodes``) and the medians of the collision rows."""
    out: dict[str, float] = {"episodes": episodes, "collisions": len(rows)}
    for kind in CLASSES:
        out[kind] = sum(r["class"] == kind for r in rows)
    for key in ("slot", "z_m", "obstacle_above_m", "goal_distance_m", "forward", "vertical"):
        values = [r[key] for r in rows if np.isfinite(r[key])]
        out[f"median_{key}"] = float(np.median(values)) if values else float("nan")
    return out


__all__ = ["CLASSES", "classify_collision", "collision_rows", "failure_summary",
           "flight_profile", "footprint_distance", "obstacles_of"]
