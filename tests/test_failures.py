"""analysis.failures and benchmarks/failure_modes.py: what each collision struck."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from wmcdt_cli.analysis.failures import (
    BORDER,
    CLIMBABLE,
    TALL,
    classify_collision,
    collision_rows,
    failure_summary,
    flight_profile,
    footprint_distance,
    obstacles_of,
)
from wmcdt_cli.cli import app
from wmcdt_cli.runlog import read_topics

LIMITS = {"uav_radius_m": 0.5, "z_max_m": 40.0, "max_forward_mps": 10.0,
          "max_vertical_mps": 3.0}


def prism(x, y, sx, sy, h, yaw=0.0):
    return {"pose": {"position": {"x": x, "y": y, "z": h / 2},
                     "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2),
                                     "w": math.cos(yaw / 2)}},
            "size": {"x": sx, "y": sy, "z": h}}


def scene(cubes=(), cylinders=()):
    return {"entities": [{"id": "ground", "cubes": [prism(0, 0, 200, 200, 0.1)], "cylinders": []},
                         {"id": "obstacles", "cubes": list(cubes), "cylinders": list(cylinders)}]}


def test_footprint_distance_of_a_rotated_box_and_a_circle_match_the_closed_form():
    obstacles = obstacles_of(scene(cubes=[prism(0, 0, 10, 2, 20, yaw=math.pi / 2)],
                                   cylinders=[prism(50, 0, 6, 6, 30)]))
    np.testing.assert_allclose(obstacles["yaw"], [math.pi / 2, 0.0], atol=1e-12)
    # Turned by 90°, the 10 × 2 box spans |x| ≤ 1, |y| ≤ 5.
    np.testing.assert_allclose(footprint_distance(np.array([4.0, 0.0]), obstacles)[0], 3.0)
    np.testing.assert_allclose(footprint_distance(np.array([0.0, 8.0]), obstacles)[0], 3.0)
    np.testing.assert_allclose(footprint_distance(np.array([4.0, 9.0]), obstacles)[0], 5.0)
    assert footprint_distance(np.array([0.5, 4.0]), obstacles)[0] == 0.0
    np.testing.assert_allclose(footprint_distance(np.array([50.0, 7.0]), obstacles)[1], 4.0)


def test_a_collision_is_classified_by_the_obstacle_it_touches_above_the_uav():
    obstacles = obstacles_of(scene(cubes=[prism(0, 0, 10, 10, 20)],
                                   cylinders=[prism(30, 0, 4, 4, 55)]))
    kind, above = classify_collision(5.4, 0.0, 12.0, obstacles, **_radius_ceiling())
    assert kind == CLIMBABLE and above == pytest.approx(8.0)
    assert classify_collision(27.6, 0.0, 30.0, obstacles, **_radius_ceiling())[0] == TALL
    # Above the low box nothing is struck there: the crash was the area's border.
    kind, above = classify_collision(5.4, 0.0, 25.0, obstacles, **_radius_ceiling())
    assert kind == BORDER and math.isnan(above)


def _radius_ceiling():
    return {"uav_radius_m": LIMITS["uav_radius_m"], "z_max_m": LIMITS["z_max_m"]}


def test_rows_summary_and_profile_of_a_hand_made_log():
    scenes = [scene(cubes=[prism(0, 0, 10, 10, 20)]), scene(cubes=[prism(0, 0, 10, 10, 20)])]
    steps = [{"episode": 0, "x": -20.0, "y": 0.0, "z": 10.0, "distance": 40.0,
              "action": [10.0, 3.0, 0.0]},
             {"episode": 0, "x": -5.3, "y": 0.0, "z": 11.5, "distance": 30.0,
              "action": [10.0, 3.0, 0.0]},
             {"episode": 1, "x": 60.0, "y": 0.0, "z": 10.0, "distance": 4.0,
              "action": [0.5, 0.0, 0.0]}]
    episodes = [{"episode": 0, "collision": True, "success": False},
                {"episode": 1, "collision": False, "success": True}]
    rows = collision_rows(scenes, steps, episodes, LIMITS)
    assert len(rows) == 1 and rows[0]["class"] == CLIMBABLE and rows[0]["slot"] == 2
    assert rows[0]["obstacle_above_m"] == pytest.approx(8.5)
    assert rows[0]["forward"] == 1.0 and rows[0]["vertical"] == 1.0
    summary = failure_summary(rows, len(episodes))
    assert summary["collisions"] == 1 and summary[CLIMBABLE] == 1 and summary[TALL] == 0
    profile = flight_profile(steps, 10.0, 3.0)
    assert profile["slots"] == 3 and profile["full_speed"] == pytest.approx(2 / 3)
    assert profile["near_stop"] == pytest.approx(1 / 3)


def _failure_modes():
    folder = Path(__file__).resolve().parents[1] / "benchmarks"
    if str(folder) not in sys.path:  # the script imports its sibling ladder_table
        sys.path.insert(0, str(folder))
    path = folder / "failure_modes.py"
    spec = importlib.util.spec_from_file_location("failure_modes", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_collision_of_the_blind_goal_seeker_is_against_an_obstacle(runner, runs_root,
                                                                         tmp_path, capsys):
    result = runner.invoke(app, ["eval", "--budget", "96", "--episodes", "12",
                                 "method=goal_seeker"])
    assert result.exit_code == 0, result.output
    log = runs_root / "default/goal_seeker/budget=96/seed=0/eval-budget=96.mcap"
    episodes = read_topics(log, ["/episode"]).records["/episode"]
    out = tmp_path / "fm.json"
    assert _failure_modes().main([f"blind={log}", "--out", str(out)]) == 0
    summary = json.loads(out.read_text())["blind"]["summary"]
    crashes = sum(bool(e["collision"]) for e in episodes)
    assert crashes > 0 and summary["collisions"] == crashes
    # It flies level at the start altitude: each crash is into an obstacle taller than that.
    assert summary[BORDER] == 0 and summary[TALL] + summary[CLIMBABLE] == crashes
    assert summary["median_z_m"] == pytest.approx(10.0) and summary["median_vertical"] == 0.0
    assert "| blind |" in capsys.readouterr().out


def test_a_bare_path_and_a_missing_log_are_named(tmp_path):
    log = tmp_path / "eval-budget=96.mcap"
    log.write_bytes(b"")
    with pytest.raises(SystemExit, match="LABEL=PATH"):
        _failure_modes().main([str(log)])
    with pytest.raises(SystemExit, match="no such log"):
        _failure_modes().main([f"x={tmp_path / 'missing.mcap'}"])
