"""The oracle reference controller: planner math, hand-built scenes, determinism, success rates."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import wmcdt_cli  # noqa: F401  (registers wmcdt/UAVWorld-v0)
from wmcdt_cli.methods import planner
from wmcdt_cli.methods.oracle import OracleAgent, slot_lag_fraction
from wmcdt_cli.world import (
    BOX,
    CIRCLE,
    ENV_ID,
    LayoutParams,
    UAVWorldEnv,
    WorldParams,
    make_layout,
    sample_layout,
    signed_clearance_m,
)

WORLD = WorldParams()
START, GOAL = (100.0, 100.0), (170.0, 100.0)


def scene(*obstacles: tuple) -> dict:
    """Layout dict from (kind, cx, cy, half_x, half_y, angle, height) rows, start → east goal."""
    rows = np.array(obstacles, dtype=float).reshape(-1, 7)
    return make_layout(area_size_m=200.0, start_xy_m=START, goal_xy_m=GOAL, kind=rows[:, 0],
                       center_m=rows[:, 1:3], half_x_m=rows[:, 3], half_y_m=rows[:, 4],
                       angle_rad=rows[:, 5], height_m=rows[:, 6])


def fly(env, agent, seed: int, layout=None) -> dict:
    """One episode; returns its outcome, the (T, 3) poses and the (T, 3) actions."""
    options = None if layout is None else {"layout": layout, "start_yaw_rad": 0.0}
    obs, info = env.reset(seed=seed, options=options)
    state = agent.reset(info, seed)
    poses, actions, done = [], [], False
    while not done:
        state, action, _ = agent.act(state, obs, info)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        poses.append([info["pose"][k] for k in ("x", "y", "z")])
        actions.append(action)
    return {"success": info["success"], "collision": info["collision"], "truncated": truncated,
            "length": len(actions), "poses": np.array(poses), "actions": np.array(actions),
            "state": state}


@pytest.fixture(scope="module")
def env():
    return UAVWorldEnv(WORLD, observe_image=False)


# ---------------------------------------------------------------- planner math
def test_height_map_matches_the_whole_grid_evaluation():
    rng = np.random.default_rng(3)
    layout = sample_layout(rng, LayoutParams(), 200.0, np.full(2, 100.0), np.array([30.0, 100.0]))
    inflate = 2.0
    fast = planner.height_map_m(layout, 1.0, inflate)
    c = planner.cell_centres_m(200.0, 1.0)
    xy = np.stack(np.meshgrid(c, c, indexing="ij"), -1).reshape(-1, 2)
    near = signed_clearance_m(layout, xy) < inflate
    slow = np.where(near, layout.height_m, 0.0).max(axis=1).reshape(fast.shape)
    inner = slice(3, -3)  # the fence band is +inf by design
    np.testing.assert_array_equal(fast[inner, inner], slow[inner, inner])
    assert np.isinf(fast[0]).all() and np.isinf(fast[:, -1]).all()


def test_earliest_arrival_is_octile_distance_on_an_open_grid_and_waits_for_a_cell():
    t_open = np.zeros((20, 20))
    cells, times = planner.plan_cells(t_open, (2, 3), (12, 7), 0.1, 0.0)
    assert times[-1] == pytest.approx(0.1 * (6 + 4 * np.sqrt(2)))
    assert (np.abs(np.diff(cells, axis=0)) <= 1).all()
    corridor = np.full((1, 10), 0.0)
    corridor[0, 5] = 7.0  # opens at t = 7 s: the path hovers in front of it
    _, times = planner.plan_cells(corridor, (0, 0), (0, 9), 0.1, 0.0)
    assert times[-1] == pytest.approx(7.0 + 0.4)
    blocked = corridor.copy()
    blocked[0, 5] = np.inf
    assert planner.plan_cells(blocked, (0, 0), (0, 9), 0.1, 0.0) is None


def test_slot_lag_fraction_predicts_the_env_heading_change():
    env = UAVWorldEnv(WorldParams(layout=LayoutParams(n_obstacles=0)), observe_image=False)
    _, info = env.reset(seed=0, options={"start_yaw_rad": 0.0})
    lag = slot_lag_fraction(WORLD.slot_s, WORLD.substeps, WORLD.response_time_s)
    for command in (0.625, -0.25):  # exact in float32
        before, rate = info["pose"]["yaw"], info["command"]["w"]
        _, _, _, _, info = env.step(np.array([-1.0, 0.0, command], np.float32))
        predicted = WORLD.slot_s * ((1 - lag) * command + lag * rate)
        assert info["pose"]["yaw"] - before == pytest.approx(predicted, abs=1e-9)


# ---------------------------------------------------------------- hand-built scenes
def test_goes_around_a_tall_wall(env):
    wall = (BOX, 135.0, 100.0, 1.5, 30.0, 0.0, 60.0)  # taller than z_max: cannot be overflown
    out = fly(env, OracleAgent(WORLD), 0, scene(wall))
    assert out["success"] and not out["collision"]
    x, y = out["poses"][:, 0], out["poses"][:, 1]
    crossing = np.abs(x - 135.0) < 2.0
    assert crossing.any() and (np.abs(y[crossing] - 100.0) > 30.0).all()


@pytest.mark.parametrize("wall_x_m, height_m", [(135.0, 20.0), (116.0, 34.0)])
def test_overflies_a_low_wide_wall(env, wall_x_m, height_m):
    # 170 m long: going around would cost far more than climbing, even right after the start
    # (the second wall begins 11 m from the start, so the UAV must slow down to climb first).
    # 10 m deep, so that the once-per-slot poses (<= 5 m apart) land on it.
    wall = (BOX, wall_x_m, 100.0, 5.0, 85.0, 0.0, height_m)
    layout = scene(wall)
    out = fly(env, OracleAgent(WORLD), 0, layout)
    assert out["success"] and not out["collision"]
    xy, z = out["poses"][:, :2], out["poses"][:, 2]
    assert np.abs(xy[:, 1] - 100.0).max() < 10.0  # straight over, not around
    over = signed_clearance_m(layout, xy)[:, 0] < WORLD.uav_radius_m
    assert over.any() and (z[over] > height_m).all()


def test_infeasible_layout_still_gives_valid_actions(env):
    ring = [(BOX, 170.0 + dx, 100.0 + dy, hx, hy, 0.0, 60.0)
            for dx, dy, hx, hy in [(-9, 0, 1, 10), (9, 0, 1, 10), (0, -9, 10, 1), (0, 9, 10, 1)]]
    obs, info = env.reset(seed=0, options={"layout": scene(*ring)})
    agent = OracleAgent(WORLD)
    state = agent.reset(info, 0)
    assert not state.plan.found
    state, action, _ = agent.act(state, obs, info)
    assert action.shape == (3,) and np.all(np.abs(action) <= 1.0)


# ---------------------------------------------------------------- contract
def test_contract(env):
    # its act time is measured, not asserted: docs/performance.md (the oracle eval figures)
    agent = OracleAgent(WORLD)
    assert agent.name == "oracle" and agent.transmits is False
    obs, info = env.reset(seed=5)
    state = agent.reset(info, 5)
    done = False
    while not done:
        state, action, metrics = agent.act(state, obs, info)
        assert action.dtype == np.float32 and action.shape == (3,) and metrics == {}
        assert np.all(np.abs(action) <= 1.0)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated


def test_config_slice_is_validated():
    with pytest.raises(ValueError, match="bogus_m, typo"):
        OracleAgent(WORLD, typo=1, bogus_m=2.0)
    assert OracleAgent(WORLD, margins_m=[1.0, 0.5]).params.margins_m == (1.0, 0.5)
    with pytest.raises(ValueError, match="layout"):
        OracleAgent(WORLD).reset({"pose": {}}, 0)


def test_same_seed_same_actions():
    runs = []
    for _ in range(2):
        env = gym.make(ENV_ID, observe_image=False)
        runs.append(fly(env, OracleAgent(env.unwrapped.params), 1_000_007)["actions"])
    np.testing.assert_array_equal(runs[0], runs[1])


def test_circle_obstacle_on_the_line_is_passed(env):
    pillar = (CIRCLE, 135.0, 100.0, 6.0, 6.0, 0.0, 55.0)
    out = fly(env, OracleAgent(WORLD), 0, scene(pillar))
    assert out["success"] and not out["collision"]


# ---------------------------------------------------------------- measured success rates
def success_rate(world: WorldParams, seeds: range) -> tuple[float, list[dict]]:
    env = UAVWorldEnv(world, observe_image=False)
    agent = OracleAgent(world)
    outs = [fly(env, agent, seed) for seed in seeds]
    return float(np.mean([o["success"] for o in outs])), outs


@pytest.mark.slow
def test_success_rate_default_world():
    # Measured: 100 / 100 (no collision, no truncation, mean 18.1 slots); 2000 / 2000 on 0..1999.
    rate, outs = success_rate(WORLD, range(1_000_000, 1_000_100))
    assert rate >= 0.95, [(o["collision"], o["truncated"]) for o in outs if not o["success"]]


@pytest.mark.slow
def test_success_rate_easy_world():
    world = WorldParams(goal_distance_m=40.0, max_slots=100, layout=LayoutParams(n_obstacles=15))
    rate, _ = success_rate(world, range(1_000_000, 1_000_100))
    assert rate >= 0.98
