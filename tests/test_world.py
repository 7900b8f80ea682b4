"""The world's contract: reward formula, episode ends, determinism, snapshot/restore, render."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import wmcdt_cli  # noqa: F401 - registers the env id
from wmcdt_cli.world import BOX, CIRCLE, ENV_ID, UAVWorldEnv, WorldParams, make_layout
from wmcdt_cli.world.params import CameraParams, world_params_from_dict

FULL_AHEAD = np.array([1.0, 0.0, 0.0], np.float32)
HOVER = np.array([-1.0, 0.0, 0.0], np.float32)


def scene(obstacles=(), goal=(130.0, 100.0), start=(100.0, 100.0)):
    """A hand-built layout; obstacles are (kind, cx, cy, half_x, half_y, angle, height)."""
    rows = np.array(obstacles, dtype=float).reshape(-1, 7)
    return make_layout(area_size_m=200.0, start_xy_m=start, goal_xy_m=goal, kind=rows[:, 0],
                       center_m=rows[:, 1:3], half_x_m=rows[:, 3], half_y_m=rows[:, 4],
                       angle_rad=rows[:, 5], height_m=rows[:, 6])


def fly(env, action, max_steps=400):
    rewards, infos = [], []
    for _ in range(max_steps):
        _, r, terminated, truncated, info = env.step(action)
        rewards.append(r)
        infos.append(info)
        if terminated or truncated:
            return rewards, infos, terminated, truncated
    raise AssertionError("episode did not end")


def test_registered_id_makes_the_env():
    env = gym.make(ENV_ID)
    assert isinstance(env.unwrapped, UAVWorldEnv)
    obs, _ = env.reset(seed=0)
    assert obs["image"].shape == (32, 64, 3) and obs["image"].dtype == np.uint8
    assert obs["proprio"].shape == (7,) and obs["proprio"].dtype == np.float32


def test_passes_gymnasium_env_checker():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning is a failure
        check_env(UAVWorldEnv(), skip_render_check=True)
        # through gymnasium.make, so that the env has a spec and its other render modes are
        # checked too (a bare instance makes the checker warn that it cannot)
        check_env(gym.make(ENV_ID, render_mode="rgb_array", disable_env_checker=True).unwrapped)


def test_default_episode_matches_paper_setting():
    env = UAVWorldEnv()
    obs, info = env.reset(seed=7)
    lay = env.layout
    assert np.allclose(lay.start_xy_m, [100, 100])
    assert math.isclose(np.hypot(*(lay.goal_xy_m - lay.start_xy_m)), 70.0)
    assert math.isclose(obs["proprio"][0], 70.0, rel_tol=1e-6)
    assert lay.n == 60 and set(np.unique(lay.kind)) <= {CIRCLE, BOX}
    from wmcdt_cli.world import signed_clearance_m

    clear = signed_clearance_m(lay, np.stack([lay.start_xy_m, lay.goal_xy_m]))
    assert clear.min() >= 10.0 - 1e-9


def test_scripted_collision_reward_and_termination():
    wall = (BOX, 115.0, 100.0, 1.0, 20.0, 0.0, 30.0)
    env = UAVWorldEnv()
    env.reset(options={"layout": scene([wall]), "start_yaw_rad": 0.0})
    rewards, infos, terminated, truncated = fly(env, FULL_AHEAD)
    last = infos[-1]
    assert terminated and not truncated and last["collision"] and not last["success"]
    # Detected in the first substep (<= 1 m of travel) whose end pose overlaps the face x = 114.
    assert 114.0 - 0.5 <= last["pose"]["x"] < 114.0 - 0.5 + 1.0
    d_prev = infos[-2]["distance"] if len(infos) > 1 else 30.0
    assert rewards[-1] == pytest.approx(d_prev - last["distance"] - 10.0 - 0.01, abs=1e-12)


def test_scripted_success_return_telescopes():
    env = UAVWorldEnv()
    env.reset(options={"layout": scene(), "start_yaw_rad": 0.0})
    rewards, infos, terminated, _ = fly(env, FULL_AHEAD)
    assert terminated and infos[-1]["success"] and infos[-1]["distance"] <= 5.0
    # Σ (d_{t-1} - d_t) telescopes: return = d_0 - d_T + 10 - 0.01 T.
    expected = 30.0 - infos[-1]["distance"] + 10.0 - 0.01 * len(rewards)
    assert sum(rewards) == pytest.approx(expected, abs=1e-9)


def test_flying_over_a_low_obstacle_is_not_a_collision():
    low_wall = (BOX, 115.0, 100.0, 1.0, 20.0, 0.0, 5.0)
    env = UAVWorldEnv()
    env.reset(options={"layout": scene([low_wall]), "start_yaw_rad": 0.0, "start_z_m": 10.0})
    _, infos, terminated, _ = fly(env, FULL_AHEAD)
    assert terminated and infos[-1]["success"]
    assert all(not i["collision"] for i in infos)


def test_descending_onto_an_obstacle_below_is_a_collision():
    roof = (BOX, 100.0, 100.0, 15.0, 15.0, 0.0, 8.0)  # the UAV starts above it
    env = UAVWorldEnv()
    env.reset(options={"layout": scene([roof], goal=(170.0, 100.0)), "start_z_m": 12.0})
    _, infos, terminated, _ = fly(env, np.array([-1.0, -1.0, 0.0], np.float32))
    assert terminated and infos[-1]["collision"]
    assert infos[-1]["pose"]["z"] < 8.0 and infos[-2]["pose"]["z"] >= 8.0 - 1.5


def test_boundary_is_a_collision():
    env = UAVWorldEnv()
    env.reset(options={"layout": scene(start=(190.0, 100.0), goal=(100.0, 100.0)),
                       "start_yaw_rad": 0.0})
    _, infos, terminated, _ = fly(env, FULL_AHEAD)
    assert terminated and infos[-1]["collision"] and infos[-1]["pose"]["x"] >= 199.0


def test_truncation_and_step_penalty_when_hovering():
    env = UAVWorldEnv(WorldParams(max_slots=12))
    env.reset(options={"layout": scene()})
    rewards, infos, terminated, truncated = fly(env, HOVER)
    assert truncated and not terminated and len(rewards) == 12
    assert rewards == [pytest.approx(-0.01, abs=1e-12)] * 12


def test_reward_weights_are_configurable():
    params = world_params_from_dict({"reward": {"success_reward": 3.0, "step_penalty": 0.5}})
    env = UAVWorldEnv(params)
    env.reset(options={"layout": scene(), "start_yaw_rad": 0.0})
    rewards, infos, _, _ = fly(env, FULL_AHEAD)
    assert sum(rewards) == pytest.approx(30.0 - infos[-1]["distance"] + 3.0 - 0.5 * len(rewards))


def test_flat_world_config_routes_obstacle_fields():
    params = world_params_from_dict({"name": "x", "n_obstacles": 7, "height_range_m": [1, 2]})
    assert params.layout.n_obstacles == 7 and params.layout.height_range_m == (1, 2)
    with pytest.raises(ValueError, match="unknown WorldParams field"):
        world_params_from_dict({"n_obstacle": 7})
    with pytest.raises(ValueError, match="z_min_m"):
        world_params_from_dict({"z_min_m": 50.0})


def rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    trace = [obs["image"].tobytes(), obs["proprio"].tobytes()]
    for a in actions:
        obs, r, te, tr, info = env.step(a)
        trace += [obs["image"].tobytes(), obs["proprio"].tobytes(), r, te, tr, info["pose"]]
        if te or tr:
            break
    return trace


def test_same_seed_same_episode():
    actions = np.random.default_rng(1).uniform(-1, 1, (200, 3)).astype(np.float32)
    for seed in (0, 1, 2):
        assert rollout(UAVWorldEnv(), seed, actions) == rollout(UAVWorldEnv(), seed, actions)
    assert rollout(UAVWorldEnv(), 0, actions) != rollout(UAVWorldEnv(), 1, actions)


def continue_from(env, snap, actions):
    env.restore(snap)
    trace = []
    for a in actions:
        obs, r, te, tr, info = env.step(a)
        trace.append((obs["image"].tobytes(), obs["proprio"].tobytes(), r, te, tr, info["pose"]))
        if te or tr:
            break
    return trace


@pytest.mark.parametrize("seed", range(6))
def test_two_restores_of_one_snapshot_are_bit_identical(seed):
    rng = np.random.default_rng(seed)
    env = UAVWorldEnv()
    env.reset(seed=seed)
    for _ in range(4):  # stays inside the 10 m clear zone around the start
        env.step(np.array([0.0, 0.3, rng.uniform(-1, 1)], np.float32))
    snap = env.snapshot()
    actions = np.column_stack([rng.uniform(0, 1, 150), rng.uniform(-1, 1, 150),
                               rng.uniform(-1, 1, 150)]).astype(np.float32)
    first = continue_from(env, snap, actions)
    second = continue_from(env, snap, actions)
    assert first == second
    other = UAVWorldEnv()  # a different env instance restored from the same snapshot
    other.reset(seed=seed + 100)
    assert continue_from(other, snap, actions) == first
    assert env.np_random.bit_generator.state != snap.rng_state or len(first) > 0


def test_restore_rewinds_the_rng_streams():
    env = UAVWorldEnv()
    env.reset(seed=3)
    snap = env.snapshot()
    draw = env.np_random.uniform(size=4)
    env.restore(snap)
    assert np.array_equal(env.np_random.uniform(size=4), draw)


# ---------------------------------------------------------------- first-person render
def pinhole(cam: CameraParams):
    focal = (cam.width_px / 2) / math.tan(math.radians(cam.fov_deg) / 2)
    return focal, cam.height_px / 2


def render_at(obstacles, z=10.0, yaw=0.0, goal=(100.0, 190.0), cam=None):
    cam = cam or CameraParams(height_px=64, width_px=64, fog_m=1e9)
    env = UAVWorldEnv(WorldParams(camera=cam, z_start_m=z))
    obs, _ = env.reset(options={"layout": scene(obstacles, goal=goal), "start_yaw_rad": yaw})
    empty = UAVWorldEnv(WorldParams(camera=cam, z_start_m=z))
    bg, _ = empty.reset(options={"layout": scene([], goal=goal), "start_yaw_rad": yaw})
    return obs["image"], bg["image"], cam


def test_wall_ahead_spans_the_projected_rows():
    d, h, z = 20.0, 30.0, 10.0
    wall = (BOX, 100.0 + d + 1.0, 100.0, 1.0, 40.0, 0.0, h)
    img, bg, cam = render_at([wall], z=z)
    focal, cy = pinhole(cam)
    col = cam.width_px // 2
    changed = np.flatnonzero(np.any(img[:, col] != bg[:, col], axis=1))
    top, bottom = cy - focal * (h - z) / d, cy + focal * z / d
    assert changed.min() == pytest.approx(max(0, top), abs=1.0)
    assert changed.max() + 1 == pytest.approx(min(cam.height_px, bottom), abs=1.0)


def test_far_tall_prism_is_seen_above_a_near_low_one():
    near_low = (BOX, 115.0, 100.0, 1.0, 40.0, 0.0, 12.0)
    far_tall = (BOX, 141.0, 100.0, 1.0, 40.0, 0.0, 60.0)
    img, _, cam = render_at([near_low, far_tall], z=10.0)
    only_near, _, _ = render_at([near_low], z=10.0)
    col = cam.width_px // 2
    focal, cy = pinhole(cam)
    near_top = cy - focal * (12.0 - 10.0) / 14.0
    above = slice(max(0, int(cy - focal * 50 / 40)) + 1, int(near_top) - 1)
    assert np.any(img[above, col] != only_near[above, col])  # the far prism shows above
    below = slice(int(near_top) + 2, int(cy + focal * 10 / 14) - 1)
    assert np.array_equal(img[below, col], only_near[below, col])  # and is hidden below


def test_goal_beacon_is_visible_ahead():
    img, _, cam = render_at([], yaw=math.pi / 2, goal=(100.0, 160.0))
    red = (img[..., 0] > 150) & (img[..., 1] < 90) & (img[..., 2] < 90)
    cols = np.flatnonzero(red.any(axis=0))
    assert cols.size > 0 and abs(cols.mean() - (cam.width_px - 1) / 2) < 2


def test_top_down_map_shows_obstacles_and_trajectory():
    env = UAVWorldEnv(render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(5):
        env.step(FULL_AHEAD)
    frame = env.render()
    assert frame.shape == (400, 400, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 4


def test_altitude_limit_holds_with_zero_vertical_speed():
    env = UAVWorldEnv(WorldParams(max_slots=40))
    env.reset(options={"layout": scene()})
    for _ in range(30):
        obs, *_, info = env.step(np.array([-1.0, 1.0, 0.0], np.float32))
    assert info["pose"]["z"] == 40.0 and obs["proprio"][5] == 0.0
    assert all(type(v) is float for v in (*info["pose"].values(), *info["command"].values()))


def test_column_obstacles_see_a_blocking_wall_and_ignore_a_low_one_and_the_beacon():
    """A 30 m wall 14 m ahead (its face at x = 114): the centre columns report that range and
    its top above the UAV. Lowered under the UAV it blocks nothing, and the goal beacon behind
    it is not an obstacle."""
    wall = (BOX, 115.0, 100.0, 1.0, 4.0, 0.0, 30.0)
    env = UAVWorldEnv()
    env.reset(options={"layout": scene([wall]), "start_yaw_rad": 0.0})
    geometry = env.column_obstacles()  # (W, 2)
    w = geometry.shape[0]
    centre = geometry[w // 2 - 1:w // 2 + 1]
    np.testing.assert_allclose(centre[:, 0], 14.0 / np.cos(env.camera.col_offset[w // 2]),
                               rtol=1e-6)
    z_m = float(env.observation()["proprio"][3])
    np.testing.assert_allclose(centre[:, 1], 30.0 - z_m, rtol=1e-9)
    # Lowered to 5 m, under the UAV, the wall blocks nothing: past it lie the goal beacon (not an
    # obstacle) and the fence 100 m away, beyond the 90 m view range.
    env.reset(options={"layout": scene([(*wall[:6], 5.0)]), "start_yaw_rad": 0.0})
    np.testing.assert_array_equal(env.column_obstacles()[w // 2 - 1:w // 2 + 1],
                                  [[90.0, 0.0], [90.0, 0.0]])
    assert geometry.shape == (env.params.camera.width_px, 2) and np.all(geometry[:, 0] > 0)
