"""The 2.5D UAV navigation world as a Gymnasium environment (id ``wmcdt/UAVWorld-v0``)."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .layout import Layout, sample_layout
from .params import WorldParams, validate, world_params_from_dict
from .physics import BodyState, Physics, lag_gain, out_of_area, wrap_angle
from .render import FirstPersonCamera, build_scene
from .topdown import draw_overlay, obstacle_map
from .wind import Gusts

PROPRIO_NAMES = (
    "goal_distance_m",
    "goal_bearing_sin",
    "goal_bearing_cos",
    "altitude_m",
    "forward_speed_mps",
    "vertical_speed_mps",
    "yaw_rate_radps",
)


@dataclass(frozen=True, eq=False)
class WorldSnapshot:
    """Complete simulation state; ``UAVWorldEnv.restore`` makes the world continue from it."""

    layout: Layout
    body: BodyState
    slot: int
    distance_m: float
    terminated: bool
    truncated: bool
    rng_state: dict
    trajectory: tuple[tuple[float, float], ...]
    channel: Any = None
    wind: Any = None


class UAVWorldEnv(gym.Env):
    """UAV navigation among obstacles in a 200 m × 200 m area (paper Sec. V-A), 2.5D.

    ## Description
    A UAV starts at the centre of the area at altitude ``z_start_m`` with a uniformly random
    heading; the goal lies uniformly on the ``goal_distance_m`` = 70 m circle around it. Obstacles
    are vertical prisms (circles and rotated boxes, heights ``height_range_m``) placed uniformly
    with a ``clear_radius_m`` clear zone around start and goal. The UAV can fly over an obstacle
    lower than itself; obstacles taller than ``z_max_m`` can only be flown around. Horizontal
    motion and contacts are simulated by pymunk, altitude beside it.

    ## Action space
    ``Box(-1, 1, (3,), float32)``, scaled to physical commands and tracked with a first-order
    response of time constant ``response_time_s`` (0.25 s):

    | index | command | scaling | range |
    |---|---|---|---|
    | 0 | forward speed v_f | (a+1)/2 · ``max_forward_mps`` | [0, 10] m/s |
    | 1 | vertical speed v_z | a · ``max_vertical_mps`` | [-3, 3] m/s |
    | 2 | yaw rate ω | a · ``max_yaw_rate_radps`` | [-1, 1] rad/s |

    ## Observation space
    ``Dict(image=Box(0, 255, (H, W, 3), uint8), proprio=Box((7,), float32))``. ``image`` is the
    first-person 2.5D camera (default 32 × 64, 90° horizontal field of view, 90 m range, pitch 0,
    the goal as a red beacon). ``proprio`` is the GPS/IMU vector:

    | index | name | unit | range |
    |---|---|---|---|
    | 0 | goal distance (horizontal) | m | [0, area·√2] |
    | 1, 2 | sin, cos of goal bearing relative to heading | – | [-1, 1] |
    | 3 | altitude z | m | [z_min_m, z_max_m] = [2, 40] |
    | 4 | forward speed | m/s | [0, 10] |
    | 5 | vertical speed | m/s | [-3, 3] |
    | 6 | yaw rate | rad/s | [-1, 1] |

    ## Rewards
    r_t = (d_{t-1} - d_t) + ``success_reward`` · 1[success] - ``collision_penalty`` · 1[collision]
    - ``step_penalty``, with d the horizontal distance to the goal in metres (10, 10, 0.01).

    ## Episode end
    Each step is one control slot of ``slot_s`` = 0.5 s, simulated in ``substeps`` = 5 physics
    substeps; success and collision are checked after every substep, collision first.
    *Terminated* on success (d <= ``success_radius_m`` = 5 m) or collision (UAV circle of radius
    0.5 m touching an obstacle while below its top, or touching the area's boundary).
    *Truncated* after ``max_slots`` = 200 slots.

    ## Arguments
    ``params``: a ``WorldParams`` or a dict of its fields (the ``world`` config);
    ``render_mode``: ``None`` or ``"rgb_array"`` (top-down map, ``map_size_px`` pixels square);
    ``observe_image``: False leaves the image all zeros and skips the renderer (benchmarks,
    proprio-only agents); ``channel``: an uplink (``wmcdt_cli.channel.make_channel``) whose
    state follows the UAV and is part of the snapshot; ``transmit()`` sends a packet over it and
    ``info["link"]`` holds its SNR and LoS state at the new pose. ``reset(options=...)``
    accepts ``layout`` (a Layout or its dict, for hand-built scenes: they are used as given,
    without the clear zones of sampled ones), ``start_yaw_rad`` and ``start_z_m``.

    ``snapshot()`` / ``restore(snapshot)`` save and reload the whole state (body, altitude,
    slot, layout, trajectory, RNG); two restores of one snapshot fed the same actions give
    bit-identical trajectories.

    ## Version history
    v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(
        self,
        params: WorldParams | dict | None = None,
        render_mode: str | None = None,
        observe_image: bool = True,
        map_size_px: int = 400,
        channel=None,
    ):
        if isinstance(params, dict):
            params = world_params_from_dict(params)
        self.params = params or WorldParams()
        validate(self.params)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.channel = channel
        self.observe_image = observe_image
        self.map_size_px = map_size_px
        p, cam = self.params, self.params.camera
        self.metadata = {**self.metadata, "render_fps": round(1 / p.slot_s)}
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        lo = [0.0, -1.0, -1.0, p.z_min_m, 0.0, -p.max_vertical_mps, -p.max_yaw_rate_radps]
        hi = [
            p.area_size_m * math.sqrt(2),
            1.0,
            1.0,
            p.z_max_m,
            p.max_forward_mps,
            p.max_vertical_mps,
            p.max_yaw_rate_radps,
        ]
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0, 255, (cam.height_px, cam.width_px, 3), np.uint8),
                "proprio": spaces.Box(np.array(lo, np.float32), np.array(hi, np.float32)),
            }
        )
        self.camera = FirstPersonCamera(cam)
        self._blank = np.zeros((cam.height_px, cam.width_px, 3), np.uint8)
        self._scale = np.array([p.max_forward_mps, p.max_vertical_mps, p.max_yaw_rate_radps])
        self._gain = lag_gain(p.slot_s / p.substeps, p.response_time_s)
        self._wind = Gusts(p.wind, p.slot_s)
        self.layout: Layout | None = None
        self._map: np.ndarray | None = None

    # ---------------------------------------------------------------- episode lifecycle
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        p = self.params
        layout = options.get("layout")
        if layout is None:
            layout = self._sample_layout()
        elif isinstance(layout, dict):
            layout = Layout.from_dict(layout)
        yaw = options.get("start_yaw_rad")
        if yaw is None:
            yaw = float(self.np_random.uniform(-np.pi, np.pi)) if p.random_start_yaw else 0.0
        x0, y0 = (float(v) for v in layout.start_xy_m)
        z0 = float(options.get("start_z_m", p.z_start_m))
        self._load_layout(layout)
        self._body = BodyState(x0, y0, float(yaw), z0, 0.0, 0.0, 0.0)
        self.physics.place(self._body)
        # Drawn after the layout in every case, so the worlds do not depend on the channel.
        channel_seed = int(self.np_random.integers(2**63))
        if self.channel is not None:
            self.channel.reset(layout, channel_seed, x0, y0, z0)
        if self._wind.enabled:  # seeded from the channel's seed: np_random is not touched
            seed_seq = np.random.SeedSequence([channel_seed, 0x57D])
            self._wind.reset(int(seed_seq.generate_state(1)[0]))
        self._slot = 0
        self._distance = self._goal_distance(self._body)
        self._terminated = self._truncated = False
        self._trajectory = [(x0, y0)]
        info = self._info(success=False, collision=False)
        info["layout"] = layout.as_dict()
        return self._observation(), info

    def _sample_layout(self) -> Layout:
        p = self.params
        centre = np.full(2, p.area_size_m / 2)
        angle = self.np_random.uniform(0.0, 2 * np.pi)
        goal = centre + p.goal_distance_m * np.array([np.cos(angle), np.sin(angle)])
        return sample_layout(self.np_random, p.layout, p.area_size_m, centre, goal)

    def _load_layout(self, layout: Layout) -> None:
        if layout is self.layout:
            return
        self.layout = layout
        self.physics = Physics(layout, self.params.uav_radius_m)
        self.scene = build_scene(layout, self.params.camera)
        self._goal = (float(layout.goal_xy_m[0]), float(layout.goal_xy_m[1]))
        self._map = None

    def step(self, action):
        if self._terminated or self._truncated:
            raise RuntimeError("step() called after the episode ended; call reset() first")
        p = self.params
        command = self.scale_action(action).tolist()  # Python floats: info stays JSON-plain
        dt = p.slot_s / p.substeps
        body, collision, success = self._body, False, False
        for _ in range(p.substeps):
            body = self._advance(body, command, dt)
            body, collision = self.physics.substep(body, dt, self._wind.gust)
            collision = collision or out_of_area(body.x_m, body.y_m, p.uav_radius_m, p.area_size_m)
            success = not collision and self._goal_distance(body) <= p.success_radius_m
            if collision or success:
                break
        self._body = body
        self._slot += 1
        if self._wind.enabled:
            self._wind.advance()
        distance = self._goal_distance(body)
        w = p.reward
        reward = (
            (self._distance - distance)
            + w.success_reward * success
            - w.collision_penalty * collision
            - w.step_penalty
        )
        self._distance = distance
        self._terminated = collision or success
        self._truncated = not self._terminated and self._slot >= p.max_slots
        self._trajectory.append((body.x_m, body.y_m))
        if self.channel is not None:
            speed = math.hypot(body.v_forward_mps, body.v_vertical_mps)
            self.channel.advance(body.x_m, body.y_m, body.z_m, speed, p.slot_s)
        info = self._info(success=success, collision=collision)
        return self._observation(), float(reward), self._terminated, self._truncated, info

    def scale_action(self, action) -> np.ndarray:
        """[-1, 1]^3 → [v_f (m/s), v_z (m/s), ω (rad/s)]; out-of-range actions are clipped."""
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(3), -1.0, 1.0)
        return np.array([(a[0] + 1.0) / 2.0, a[1], a[2]]) * self._scale

    def _advance(self, body: BodyState, command: list[float], dt: float) -> BodyState:
        g, p = self._gain, self.params
        v_f = body.v_forward_mps + (command[0] - body.v_forward_mps) * g
        v_z = body.v_vertical_mps + (command[1] - body.v_vertical_mps) * g
        w = body.yaw_rate_radps + (command[2] - body.yaw_rate_radps) * g
        z = body.z_m + v_z * dt
        if not p.z_min_m < z < p.z_max_m:
            # The autopilot holds the altitude limit: the vertical speed there is zero.
            z, v_z = min(p.z_max_m, max(p.z_min_m, z)), 0.0
        return replace(body, z_m=z, v_forward_mps=v_f, v_vertical_mps=v_z, yaw_rate_radps=w)

    # ---------------------------------------------------------------- observations
    def _goal_distance(self, body: BodyState) -> float:
        return math.hypot(self._goal[0] - body.x_m, self._goal[1] - body.y_m)

    def _observation(self) -> dict[str, np.ndarray]:
        b = self._body
        bearing = math.atan2(self._goal[1] - b.y_m, self._goal[0] - b.x_m) - b.yaw_rad
        proprio = np.array(
            [
                self._distance,
                math.sin(bearing),
                math.cos(bearing),
                b.z_m,
                b.v_forward_mps,
                b.v_vertical_mps,
                b.yaw_rate_radps,
            ],
            dtype=np.float32,
        )
        image = (
            self.camera.render(self.scene, b.x_m, b.y_m, b.z_m, b.yaw_rad)
            if self.observe_image
            else self._blank.copy()
        )
        return {"image": image, "proprio": proprio}

    def column_obstacles(self) -> np.ndarray:
        """(W, 2): per image column, the range (m) to the nearest obstacle blocking level
        flight and its top above the UAV (m) (``FirstPersonCamera.obstacles``); privileged
        geometry for centralised training, not part of the observation."""
        b = self._body
        return self.camera.obstacles(self.scene, b.x_m, b.y_m, b.z_m, b.yaw_rad)

    def _info(self, success: bool, collision: bool) -> dict[str, Any]:
        b = self._body
        return {
            "pose": {"x": b.x_m, "y": b.y_m, "z": b.z_m, "yaw": float(wrap_angle(b.yaw_rad))},
            "command": {"v_f": b.v_forward_mps, "v_z": b.v_vertical_mps, "w": b.yaw_rate_radps},
            "slot": self._slot,
            "distance": self._distance,
            "success": success,
            "collision": collision,
            "link": self.link(),
        }

    def link(self) -> dict[str, Any]:
        """The uplink at the current pose: ``snr_db`` and ``los``, None without a channel."""
        snr_db, los = self.channel.link() if self.channel is not None else (None, None)
        return {"snr_db": snr_db, "los": los}

    def transmit(self, mask, codes, bits: int):
        """Send this slot's packet (``mask`` of selected token positions, their ``codes``,
        ``bits`` long) over the uplink; returns the channel's ``Reception``."""
        if self.channel is None:
            raise RuntimeError("this world has no uplink: construct it with channel=...")
        return self.channel.transmit(mask, codes, bits)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        if self._map is None:
            self._map = obstacle_map(self.layout, self.map_size_px, self.params.z_max_m)
        b = self._body
        return draw_overlay(
            self._map,
            self.layout.area_size_m,
            np.array(self._trajectory),
            (b.x_m, b.y_m, b.yaw_rad),
            self.layout.goal_xy_m,
            self.params.success_radius_m,
        )

    def first_person(self, height_px: int | None = None, width_px: int | None = None) -> np.ndarray:
        """The current first-person view at another resolution (documentation figures)."""
        cam = replace(
            self.params.camera,
            height_px=height_px or self.params.camera.height_px,
            width_px=width_px or self.params.camera.width_px,
        )
        b = self._body
        return FirstPersonCamera(cam).render(self.scene, b.x_m, b.y_m, b.z_m, b.yaw_rad)

    # ---------------------------------------------------------------- snapshot / restore
    def snapshot(self) -> WorldSnapshot:
        """The complete simulation state (immutable; cheap: the layout is shared)."""
        return WorldSnapshot(
            layout=self.layout,
            body=self._body,
            slot=self._slot,
            distance_m=self._distance,
            terminated=self._terminated,
            truncated=self._truncated,
            rng_state=copy.deepcopy(self.np_random.bit_generator.state),
            trajectory=tuple(self._trajectory),
            channel=self.channel.snapshot() if self.channel is not None else None,
            wind=self._wind.snapshot(),
        )

    def restore(self, snap: WorldSnapshot) -> None:
        """Continue from ``snap``; the physics body is rebuilt so no contact cache survives."""
        self._load_layout(snap.layout)
        self._body = snap.body
        self.physics.place(snap.body)
        self._slot = snap.slot
        self._distance = snap.distance_m
        self._terminated, self._truncated = snap.terminated, snap.truncated
        self.np_random.bit_generator.state = copy.deepcopy(snap.rng_state)
        self._trajectory = list(snap.trajectory)
        if self.channel is not None:
            self.channel.restore(snap.channel)
        self._wind.restore(snap.wind)

    def reseed_channel(self, seed: int) -> None:
        """Give the uplink a fresh random future from ``seed`` (e.g. after ``restore``, so that
        forks of one state see different channel futures); its current state is kept."""
        if self.channel is not None:
            self.channel.reseed(seed)

    def reseed_wind(self, seed: int) -> None:
        """Give the wind gusts a fresh random future from ``seed`` (no-op without wind)."""
        if self._wind.enabled:
            self._wind.reseed(seed)

    def observation(self) -> dict[str, np.ndarray]:
        """The observation of the current state (e.g. right after ``restore``)."""
        return self._observation()
