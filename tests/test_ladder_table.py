"""Student's t interval against its closed form, and benchmarks/ladder_table.py's table from
the ladders of several seeds (with their budgeted evaluation logs)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from wmcdt_cli.analysis import t_interval
from wmcdt_cli.runlog import McapSink

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import ladder_table  # noqa: E402


def test_t_interval_is_the_closed_form_for_three_seeds():
    # 0.6, 0.7, 0.8: mean 0.7, s = 0.1, t(0.975, 2) = 4.302653, so h = 4.302653 · 0.1 / √3
    mean, half = t_interval([0.6, 0.7, 0.8])
    assert mean == pytest.approx(0.7)
    assert half == pytest.approx(4.302652729749464 * 0.1 / math.sqrt(3))
    # a wider level widens it; two seeds use t(0.975, 1) = 12.706
    assert t_interval([0.6, 0.7, 0.8], level=0.99)[1] > half
    assert t_interval([0.0, 1.0])[1] == pytest.approx(12.706204736 * math.sqrt(0.5) / math.sqrt(2))


def test_t_interval_of_one_or_no_seed_and_a_bad_level():
    assert t_interval([0.4])[0] == 0.4 and math.isnan(t_interval([0.4])[1])
    assert all(math.isnan(v) for v in t_interval([]))
    with pytest.raises(ValueError, match="level"):
        t_interval([0.1, 0.2], level=1.5)


def test_t_interval_covers_the_mean_at_its_level():
    """Normal samples of 3: the 90 % interval covers the true mean in about 90 % of draws."""
    rng = np.random.default_rng(0)
    covered = [abs(m - 1.0) <= h for m, h in
               (t_interval(rng.normal(1.0, 2.0, 3), level=0.9) for _ in range(4000))]
    assert np.mean(covered) == pytest.approx(0.9, abs=0.015)


def ladder(values: list[float], floor: float = 0.33, ceiling: float = 1.0) -> dict:
    rungs = {f"{k} tokens": {"success": v, "collision": 1 - v, "discounted_return": 50 * v,
                             "bits_per_slot": 16 + 8 * k}
             for k, v in zip((0, 12, 32), values, strict=True)}
    return {**rungs, "goal_seeker": {"success": floor, "collision": 1 - floor,
                                     "discounted_return": 30.0, "bits_per_slot": 0.0},
            "oracle": {"success": ceiling, "collision": 0.0, "discounted_return": 67.0,
                       "bits_per_slot": 0.0}}


def write(tmp_path: Path, name: str, content: dict) -> Path:
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(content))
    return path


def eval_log(path: Path, successes: list[bool]) -> Path:
    with McapSink(path, {"config": {"yaml": ""}}) as sink:
        for i, ok in enumerate(successes):
            sink.write("/episode", {"episode": i, "mode": "eval", "success": ok,
                                    "collision": not ok, "discounted_return": 1.0})
    return path


def test_the_table_has_a_row_per_seed_the_t_interval_and_the_floor_and_ceiling(tmp_path, capsys):
    files = [write(tmp_path, f"seed{s}", ladder(v)) for s, v in
             enumerate([[0.4, 0.7, 0.8], [0.5, 0.8, 0.8], [0.6, 0.9, 0.8]])]
    logs = [eval_log(tmp_path / f"eval{s}.mcap", [True] * (6 + s) + [False] * (4 - s))
            for s in range(3)]
    ladder_table.main([*map(str, files), "--eval", *map(str, logs), "--out",
                       str(tmp_path / "t.md")])
    text = capsys.readouterr().out
    assert text == (tmp_path / "t.md").read_text()
    lines = text.splitlines()
    assert lines[0] == "| controller | 0 tokens | 12 tokens | 32 tokens | budgeted |"
    assert lines[2] == "| seed0 | 40.0 % | 70.0 % | 80.0 % | 60.0 % |"
    half = 100 * t_interval([0.4, 0.5, 0.6])[1]
    assert lines[5].startswith(f"| mean ± 95% t interval (3 seeds) | 50.0 ± {half:.1f} % | 80.0 ±")
    assert "80.0 ± 0.0 %" in lines[5]  # equal seeds: no spread
    assert lines[6] == "| `goal_seeker` | 33.0 % |  |  |  |"
    assert lines[7] == "| `oracle` | 100.0 % |  |  |  |"


def test_ladders_of_different_episodes_or_token_counts_are_refused(tmp_path):
    a = write(tmp_path, "a", ladder([0.4, 0.7, 0.8]))
    b = write(tmp_path, "b", ladder([0.4, 0.7, 0.8], floor=0.5))
    with pytest.raises(SystemExit, match="goal_seeker rows differ"):
        ladder_table.main([str(a), str(b)])
    short = {k: v for k, v in ladder([0.4, 0.7, 0.8]).items() if k != "12 tokens"}
    with pytest.raises(SystemExit, match="token counts differ"):
        ladder_table.main([str(a), str(write(tmp_path, "c", short))])
    with pytest.raises(SystemExit, match="one per ladder"):
        ladder_table.main([str(a), "--eval", str(tmp_path / "x.mcap"), str(tmp_path / "y")])
    with pytest.raises(SystemExit, match="does not exist"):
        ladder_table.main([str(tmp_path / "missing.json")])
