"""`wmcdt eval --run DIR` evaluates the run as it was trained: DIR's config.yaml supplies every
setting the command line leaves at its default (runs.adopt_stored, launch.adopt_run_config)."""

from __future__ import annotations

import yaml
from test_cli import assert_one_line_error, invoke

from wmcdt_cli.runlog import read_topics
from wmcdt_cli.runs import ADDED_KEYS, adopt_stored


def _played(log) -> tuple[dict, int]:
    read = read_topics(log, ["/episode"])
    return yaml.safe_load(read.metadata["config"]["yaml"]), len(read.records["/episode"])


def test_stored_settings_win_unless_the_command_line_chose_them():
    defaults = {"world": {"n_obstacles": 40, "size_m": 100}, "budget": 96, "eval": {"episodes": 20},
                "channel": {"name": "uav_fading", "snr_db": 10}, "train": {"env_steps": 100000}}
    stored = {"world": {"n_obstacles": 3, "size_m": 100}, "budget": 64, "eval": {"episodes": 100},
              "channel": {"name": "ideal"}, "train": {"env_steps": 40000}}
    composed = {**defaults, "eval": {"episodes": 2}}
    out = adopt_stored(stored, composed, defaults, chosen=["eval.episodes"])
    # the run from DIR (another component whole: no fading keys leak into `ideal`; its training
    # loop too), the evaluation's own settings from the command line
    assert out == {"world": {"n_obstacles": 3, "size_m": 100}, "budget": 64,
                   "channel": {"name": "ideal"}, "eval": {"episodes": 2},
                   "train": {"env_steps": 40000}}
    # a value the user named wins even when it equals the default; so does a changed default
    chosen = {**composed, "budget": 96, "world": {"n_obstacles": 40, "size_m": 50}}
    out = adopt_stored(stored, chosen, defaults, chosen=["budget"])
    assert out["budget"] == 96 and out["world"] == {"n_obstacles": 3, "size_m": 50}
    # a group the user named is taken whole from the command line
    out = adopt_stored(stored, composed, defaults, chosen=["channel"])
    assert out["channel"] == defaults["channel"]


def test_a_key_added_since_the_run_was_stored_takes_the_value_that_reproduces_it():
    key = next(iter(ADDED_KEYS))
    group, leaf = key.split(".", 1)
    defaults = {group: {"name": "x", leaf: "new default"}}
    out = adopt_stored({group: {"name": "x"}}, defaults, defaults, chosen=[])
    assert out[group][leaf] == ADDED_KEYS[key]


def test_eval_run_replays_a_run_stored_with_overrides(runner, runs_root):
    assert invoke(runner, "eval", "--episodes", "1", "--budget", "64", "method=random",
                  "world.n_obstacles=3", "seed=4", "train.env_steps=500").exit_code == 0
    run = runs_root / "default/random/budget=64/seed=4"
    again = invoke(runner, "eval", "--episodes", "1", "--run", str(run))  # the same evaluation
    assert again.exit_code == 0 and "already holds this evaluation" in again.output
    (run / "eval-budget=64.mcap").rename(run / "first.mcap")
    result = invoke(runner, "eval", "--episodes", "2", "--run", str(run))
    assert result.exit_code == 0, result.output
    cfg, episodes = _played(run / "eval-budget=64.mcap")
    assert (cfg["method"]["name"], cfg["world"]["n_obstacles"], cfg["seed"], cfg["budget"],
            episodes) == ("random", 3, 4, 64, 2)
    first, _ = _played(run / "first.mcap")
    assert {k: v for k, v in first.items() if k != "eval"} == \
        {k: v for k, v in cfg.items() if k != "eval"}


def test_eval_run_refuses_an_override_that_contradicts_the_run(runner, runs_root):
    assert invoke(runner, "eval", "--episodes", "1", "--budget", "64",
                  "method=random").exit_code == 0
    run = runs_root / "default/random/budget=64/seed=0"
    before = (run / "eval-budget=64.mcap").read_bytes()
    # --budget 96 is the default, yet named on the command line: refused, not silently 64
    assert_one_line_error(invoke(runner, "eval", "--episodes", "1", "--run", str(run),
                                 "--budget", "96"), "budget: 64 -> 96", "leave that override out")
    assert (run / "eval-budget=64.mcap").read_bytes() == before
    assert sorted(p.name for p in run.iterdir()) == ["config.yaml", "eval-budget=64.mcap"]


def test_eval_run_with_an_unreadable_config_is_one_line(runner, runs_root, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text("just a string\n")
    assert_one_line_error(invoke(runner, "eval", "--episodes", "1", "--run", str(run)),
                          "holds no configuration")
