"""pymunk side of the world: a static obstacle field and the UAV's dynamic circle body.

pymunk handles the horizontal motion and contacts; altitude is integrated beside it (the "half"
dimension). A contact with an obstacle counts, and is resolved, only while the UAV flies below the
obstacle's top; above it the contact is ignored, so flying over a low obstacle is legal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk

from .layout import CIRCLE, Layout

UAV_TYPE = 1  # collision types
OBSTACLE_TYPE = 2


@dataclass(frozen=True)
class BodyState:
    """Everything that evolves during an episode, in SI units (the snapshot of the physics)."""

    x_m: float
    y_m: float
    yaw_rad: float
    z_m: float
    v_forward_mps: float
    v_vertical_mps: float
    yaw_rate_radps: float


def lag_gain(dt_s: float, tau_s: float) -> float:
    """Exact discretisation of dv/dt = (v_cmd - v)/τ over dt: v += (v_cmd - v)·(1 - e^{-dt/τ})."""
    return 1.0 if tau_s <= 0 else 1.0 - math.exp(-dt_s / tau_s)


def _pre_solve(arbiter: pymunk.Arbiter, space: pymunk.Space, data: dict) -> None:
    # Module-level so that the space stays picklable. pre_solve runs on every substep of a
    # contact, so a UAV that descends while above an obstacle collides as soon as it is below.
    obstacle = (
        arbiter.shapes[1] if arbiter.shapes[0].collision_type == UAV_TYPE else arbiter.shapes[0]
    )
    if data["z_m"] < obstacle.height_m:
        data["collided"] = True
    else:
        arbiter.process_collision = False


class Physics:
    """The pymunk ``Space`` of one layout, stepped one control slot at a time."""

    def __init__(self, layout: Layout, uav_radius_m: float):
        self.layout = layout
        self.uav_radius_m = uav_radius_m
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        for i in range(layout.n):
            self.space.add(self._obstacle_shape(i))
        # The callback sees this dict unchanged: the UAV altitude goes in, the verdict comes out.
        self._data: dict = {"z_m": 0.0, "collided": False}
        self.space.on_collision(UAV_TYPE, OBSTACLE_TYPE, pre_solve=_pre_solve, data=self._data)
        self.body: pymunk.Body | None = None
        self.shape: pymunk.Circle | None = None

    def _obstacle_shape(self, i: int) -> pymunk.Shape:
        lay = self.layout
        cx, cy = (float(v) for v in lay.center_m[i])
        if lay.kind[i] == CIRCLE:
            shape = pymunk.Circle(self.space.static_body, float(lay.half_x_m[i]), (cx, cy))
        else:
            hx, hy, a = float(lay.half_x_m[i]), float(lay.half_y_m[i]), float(lay.angle_rad[i])
            c, s = math.cos(a), math.sin(a)
            corners = [(sx * hx, sy * hy) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            verts = [(cx + c * px - s * py, cy + s * px + c * py) for px, py in corners]
            shape = pymunk.Poly(self.space.static_body, verts)
        shape.collision_type = OBSTACLE_TYPE
        shape.height_m = float(lay.height_m[i])
        return shape

    def place(self, state: BodyState) -> None:
        """(Re)create the UAV body at ``state``.

        A fresh body and shape drop every cached contact of the old one, which is what makes two
        restores of one snapshot step bit-identically.
        """
        if self.body is not None:
            self.space.remove(self.body, self.shape)
        body = pymunk.Body(mass=1.0, moment=pymunk.moment_for_circle(1.0, 0.0, self.uav_radius_m))
        body.position = (state.x_m, state.y_m)
        body.angle = state.yaw_rad
        shape = pymunk.Circle(body, self.uav_radius_m)
        shape.collision_type = UAV_TYPE
        self.space.add(body, shape)
        self.body, self.shape = body, shape
        self._data["z_m"] = state.z_m
        self._data["collided"] = False

    def substep(self, state: BodyState, dt_s: float,
                wind_xy_mps=(0.0, 0.0)) -> tuple[BodyState, bool]:
        """Advance the body by ``dt_s`` at the velocities held in ``state`` plus the wind
        (ground velocity = airspeed + wind); report a collision."""
        body = self.body
        c, s = math.cos(state.yaw_rad), math.sin(state.yaw_rad)
        vx, vy = state.v_forward_mps * c, state.v_forward_mps * s
        if wind_xy_mps[0] or wind_xy_mps[1]:  # windless: the velocity exactly as before
            vx, vy = vx + float(wind_xy_mps[0]), vy + float(wind_xy_mps[1])
        body.velocity = (vx, vy)
        body.angular_velocity = state.yaw_rate_radps
        self._data["z_m"] = state.z_m
        self._data["collided"] = False
        self.space.step(dt_s)
        x, y = body.position
        new = BodyState(
            x_m=x,
            y_m=y,
            yaw_rad=body.angle,
            z_m=state.z_m,
            v_forward_mps=state.v_forward_mps,
            v_vertical_mps=state.v_vertical_mps,
            yaw_rate_radps=state.yaw_rate_radps,
        )
        return new, bool(self._data["collided"])


def out_of_area(x_m: float, y_m: float, radius_m: float, area_size_m: float) -> bool:
    """True when the UAV's circle touches or crosses the area's boundary fence."""
    return not (
        radius_m <= x_m <= area_size_m - radius_m and radius_m <= y_m <= area_size_m - radius_m
    )


def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """Map an angle to [-π, π)."""
    return (a + np.pi) % (2 * np.pi) - np.pi
