"""CLI behaviour through typer's CliRunner: eval → MCAP → report, sweeps, and bad input."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from wmcdt_cli.cli import app
from wmcdt_cli.runlog import read_topics

RUN = Path("default/oracle/budget=96/seed=0")


def invoke(runner, *args):
    return runner.invoke(app, list(args))


def assert_one_line_error(result, *needles):
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = [line for line in result.stderr.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_help_lists_the_commands_of_this_release(runner):
    result = invoke(runner, "--help")
    assert result.exit_code == 0
    commands = {line.split()[1] for line in result.output.splitlines()
                if line.startswith("│ ") and len(line.split()) > 1}
    assert {"eval", "train", "civ-corr", "report", "channel-map", "pretrain-encoder"} <= commands


def test_eval_writes_config_and_log_and_prints_summary(runner, runs_root):
    result = invoke(runner, "eval", "--budget", "96", "--episodes", "2", "method=oracle")
    assert result.exit_code == 0, result.output
    run_dir = runs_root / RUN
    assert (run_dir / "config.yaml").is_file()
    log = read_topics(run_dir / "eval-budget=96.mcap", ["/step", "/episode"])
    assert log.complete and log.problem is None
    episodes, steps = log.records["/episode"], log.records["/step"]
    assert [e["episode"] for e in episodes] == [0, 1]
    assert len(steps) == sum(e["length"] for e in episodes)
    assert all(e["env_steps"] == 0 for e in episodes)  # eval: the steps the policy trained for
    assert all(s["mask"] == [0] * 32 and s["per"] is None and s["bits"] == 0 for s in steps)
    assert {e["env_seed"] for e in episodes} == {1_000_000, 1_000_001}
    assert "success rate" in result.output and "return per kbit" in result.output
    assert "—" in result.output  # the oracle sends no bits: no return-per-kbit
    assert "config" in log.metadata and "versions" in log.metadata


def test_eval_keeps_the_run_directory_config(runner, runs_root):
    """config.yaml records the run; a later evaluation's settings stay in its own log only."""
    assert invoke(runner, "eval", "--episodes", "2", "method=oracle").exit_code == 0
    path = runs_root / RUN / "config.yaml"
    before = path.read_text()
    result = invoke(runner, "eval", "--episodes", "3", "--force", "method=oracle")
    assert result.exit_code == 0, result.output
    assert path.read_text() == before and "episodes: 2" in before
    log = read_topics(runs_root / RUN / "eval-budget=96.mcap", ["/episode"])
    assert len(log.records["/episode"]) == 3 and "episodes: 3" in log.metadata["config"]["yaml"]


def test_logged_returns_match_the_steps(runner, runs_root):
    assert invoke(runner, "eval", "--episodes", "2", "method=random").exit_code == 0
    log = read_topics(runs_root / "default/random/budget=96/seed=0/eval-budget=96.mcap")
    for ep in log.records["/episode"]:
        rewards = np.array([s["reward"] for s in log.records["/step"]
                            if s["episode"] == ep["episode"]])
        assert ep["return"] == pytest.approx(rewards.sum())
        assert ep["discounted_return"] == pytest.approx(
            np.sum(0.99 ** np.arange(len(rewards)) * rewards))


def test_same_config_and_seed_log_identical_numbers(runner, tmp_path):
    logs = []
    for name in ("a", "b"):
        result = invoke(runner, "eval", "--episodes", "2", "method=random", "seed=4",
                        f"runs_root={tmp_path / name}")
        assert result.exit_code == 0, result.output
        path = tmp_path / name / "default/random/budget=96/seed=4/eval-budget=96.mcap"
        logs.append(read_topics(path, ["/step", "/episode"]).records)
    assert logs[0] == logs[1]


def test_cfg_job_prints_the_config_and_writes_nothing(runner, runs_root):
    result = invoke(runner, "eval", "--budget", "64", "method=random", "--cfg", "job")
    assert result.exit_code == 0, result.output
    assert "budget: 64" in result.output and "name: random" in result.output
    assert not runs_root.exists()


def test_overrides_reach_the_config(runner, runs_root):
    result = invoke(runner, "eval", "--episodes", "1", "method=random", "world.n_obstacles=5",
                    "seed=3")
    assert result.exit_code == 0, result.output
    text = (runs_root / "default/random/budget=96/seed=3/config.yaml").read_text()
    assert "n_obstacles: 5" in text


@pytest.mark.slow
@pytest.mark.parametrize("launcher", [
    ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"],
    # submitit runs each job in a process of its own, as on a cluster node
    ["hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10"],
])
def test_multirun_sweep_with_a_real_launcher(launcher, runner, runs_root, monkeypatch):
    sweep = ["eval", "--episodes", "1", "method=random", "-m", "budget=64,96", *launcher]
    result = invoke(runner, *sweep)
    assert result.exit_code == 0, result.output
    for budget in (64, 96):
        log = runs_root / f"default/random/budget={budget}/seed=0/eval-budget={budget}.mcap"
        assert read_topics(log).complete
    again = invoke(runner, *sweep)
    assert again.exit_code == 0, again.output  # a re-run finds the finished jobs
    if "joblib" not in launcher[0]:  # submitit starts a fresh process for every job
        return
    # joblib's workers outlive a sweep, with the environment they started with: a sweep from
    # the same process after WMCDT_RUNS_ROOT changed must still write where it says
    other = runs_root.parent / "other-runs"
    monkeypatch.setenv("WMCDT_RUNS_ROOT", str(other))
    moved = invoke(runner, *[("budget=32" if a == "budget=64,96" else a) for a in sweep])
    assert moved.exit_code == 0, moved.output
    assert (other / "default/random/budget=32/seed=0/eval-budget=32.mcap").is_file()
    assert not (runs_root / "default/random/budget=32").exists()


def test_a_sweep_pins_the_runs_root_of_the_command_that_launched_it():
    from wmcdt_cli.launch import pin_environment

    env = {"WMCDT_RUNS_ROOT": "/x"}
    assert pin_environment(["-m", "seed=0,1"], env) == ["-m", "seed=0,1", "runs_root='/x'"]
    assert pin_environment(["seed=0"], env) == ["seed=0"]  # one job: it runs in this process
    assert pin_environment(["-m", "runs_root=/y"], env) == ["-m", "runs_root=/y"]
    assert pin_environment(["--multirun", "seed=0,1"], {}) == ["--multirun", "seed=0,1"]
    # a path with a comma, a space, brackets and a quote stays one value
    from hydra.core.override_parser.overrides_parser import OverridesParser

    odd = "/tmp/a, b [c] it's"
    (parsed,) = OverridesParser.create().parse_overrides(
        pin_environment(["-m"], {"WMCDT_RUNS_ROOT": odd})[1:])
    assert parsed.value() == odd


def test_report_reduces_the_eval_logs(runner, runs_root, tmp_path):
    for method in ("oracle", "random"):
        assert invoke(runner, "eval", "--episodes", "2", f"method={method}").exit_code == 0
    out = tmp_path / "rep"
    result = invoke(runner, "report", str(runs_root), "--out", str(out))
    assert result.exit_code == 0, result.output
    md = (out / "report.md").read_text()
    assert "oracle" in md and "random" in md and (out / "report.csv").is_file()
    assert "oracle" in result.output


def test_report_names_a_truncated_file_and_reduces_the_rest(runner, runs_root, tmp_path):
    assert invoke(runner, "eval", "--episodes", "2", "method=random").exit_code == 0
    bad = runs_root / "default/broken/budget=96/seed=0"
    bad.mkdir(parents=True)
    good = runs_root / "default/random/budget=96/seed=0/eval-budget=96.mcap"
    (bad / "eval-budget=96.mcap").write_bytes(good.read_bytes()[:200])
    result = invoke(runner, "report", str(runs_root), "--out", str(tmp_path / "rep"))
    assert result.exit_code == 0, result.output
    assert "broken" in result.output and "random" in (tmp_path / "rep/report.md").read_text()


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (["method=nope"], ["method", "oracle"]),
        (["foo=1"], ["foo"]),
        (["--budget", "-8"], ["budget"]),
        (["--episodes", "0"], ["episodes"]),
        (["--run", "does/not/exist"], ["does/not/exist"]),
        (["world.z_min_m=100"], ["z_min_m"]),
        (["seed=abc"], ["seed"]),
        (["channel.bandwidth_hz=-1"], ["bandwidth_hz"]),
        (["channel.rician_k=-1"], ["rician_k"]),
        (["channel.bs_xy_m=[100,100]"], ["bs_xy_m"]),
        (["channel=fixed_per", "channel.per=1.5"], ["per"]),
        (["channel=nope"], ["channel", "uav_fading"]),
    ],
)
def test_bad_input_is_one_line_and_exit_2(runner, runs_root, args, needles):
    assert_one_line_error(invoke(runner, "eval", *args), *needles)
    assert not runs_root.exists()


def test_unwritable_runs_root(runner, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    result = invoke(runner, "eval", "--episodes", "1", f"runs_root={blocker / 'runs'}")
    assert_one_line_error(result, "runs_root")


@pytest.mark.parametrize("command", ["eval", "civ-corr"])
def test_run_naming_a_file_says_it_is_a_file(runner, runs_root, tmp_path, command):
    file = tmp_path / "model.pt"
    file.write_text("")
    result = invoke(runner, command, "--run", str(file))
    assert_one_line_error(result, f"--run {file} is a file, not a directory")
    assert "does not exist" not in result.stderr


def test_report_out_that_cannot_be_written_names_out(runner, runs_root, tmp_path,
                                                     monkeypatch):
    assert invoke(runner, "eval", "--episodes", "1", "method=random").exit_code == 0
    file = tmp_path / "report.md"
    file.write_text("")
    result = invoke(runner, "report", "--out", str(file))
    assert_one_line_error(result, "is a file, not a directory", "--out DIR")
    assert "runs_root" not in result.stderr and file.read_text() == ""
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    if os.access(locked, os.W_OK):  # root writes anywhere: make the check see what others do
        access = os.access
        monkeypatch.setattr(os, "access", lambda path, mode: access(path, mode) and not (
            mode == os.W_OK and Path(path) == locked))
    result = invoke(runner, "report", "--out", str(locked))
    assert_one_line_error(result, f"{locked} is not writable", "--out DIR")


def test_existing_log_is_never_overwritten_without_force(runner, runs_root):
    assert invoke(runner, "eval", "--episodes", "1", "method=random").exit_code == 0
    log = runs_root / "default/random/budget=96/seed=0/eval-budget=96.mcap"
    before = log.read_bytes()
    again = invoke(runner, "eval", "--episodes", "1", "method=random")  # same evaluation: reused
    assert again.exit_code == 0 and "already holds" in again.output
    assert_one_line_error(invoke(runner, "eval", "--episodes", "2", "method=random"), "--force")
    log.write_bytes(before[: len(before) // 2])  # a killed evaluation
    truncated = log.read_bytes()
    assert_one_line_error(invoke(runner, "eval", "--episodes", "1", "method=random"), "incomplete")
    assert log.read_bytes() == truncated
    log.write_bytes(before)
    assert log.read_bytes() == before
    assert invoke(runner, "eval", "--episodes", "2", "method=random", "--force").exit_code == 0
    assert len(read_topics(log).records["/episode"]) == 2


def test_run_dir_of_another_config_is_refused(runner, runs_root):
    assert invoke(runner, "eval", "--episodes", "1", "method=random").exit_code == 0
    run = runs_root / "default/random/budget=96/seed=0"
    (run / "eval-budget=96.mcap").rename(run / "old.mcap")
    result = invoke(runner, "eval", "--episodes", "1", "--run", str(run), "method=random",
                    "world.n_obstacles=3")
    assert_one_line_error(result, "n_obstacles")


def test_report_bad_inputs(runner, tmp_path):
    assert_one_line_error(invoke(runner, "report", str(tmp_path / "missing")), "missing")
    empty = tmp_path / "empty"
    empty.mkdir()
    assert_one_line_error(invoke(runner, "report", str(empty), "--out", str(tmp_path / "o")),
                          "wmcdt eval")


def test_python_dash_m_entry_point(tmp_path):
    result = subprocess.run([sys.executable, "-m", "wmcdt_cli", "--help"], cwd=tmp_path,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and "eval" in result.stdout


@pytest.mark.slow
def test_killed_eval_leaves_a_truncated_log_that_report_names_and_skips(runner, runs_root,
                                                                        tmp_path):
    assert invoke(runner, "eval", "--episodes", "2", "method=oracle").exit_code == 0
    log = runs_root / "default/random/budget=96/seed=0/eval-budget=96.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "wmcdt_cli", "eval", "--episodes", "100000", "method=random"],
        env={**os.environ, "WMCDT_RUNS_ROOT": str(runs_root)},
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 100_000):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    recovered = read_topics(log)
    assert not recovered.complete and len(recovered.records["/episode"]) >= 5
    result = invoke(runner, "report", str(runs_root), "--out", str(tmp_path / "rep"))
    assert result.exit_code == 0, result.output
    assert "truncated" in result.output and "eval-budget=96.mcap" in result.output
    assert "skipped" in result.output
    methods = pl.read_csv(tmp_path / "rep/report.csv")["method"].to_list()
    assert methods == ["oracle"]  # the killed run's recovered episodes are not mixed in
    assert_one_line_error(invoke(runner, "eval", "--episodes", "100000", "method=random"),
                          "incomplete")


def test_channel_map_writes_png_and_csv(runner, runs_root):
    result = invoke(runner, "channel-map", "altitudes_m=[10,40]", "grid_m=10", "samples=20")
    assert result.exit_code == 0, result.output
    out = runs_root / "channel-map/default/seed=1000000"
    assert (out / "channel-map.png").stat().st_size > 0
    rows = (out / "channel-map.csv").read_text().splitlines()
    assert rows[0] == "x_m,y_m,z_m,los,median_snr_db,mean_per"
    assert 300 < len(rows) <= 1 + 2 * 20 * 20  # two altitudes of a 20 x 20 grid, obstacles out
    assert "median SNR" in result.output


def test_channel_map_bad_input(runner, runs_root):
    assert_one_line_error(invoke(runner, "channel-map", "channel=fixed_per"), "uav_fading")
    assert_one_line_error(invoke(runner, "channel-map", "grid_m=0"), "grid_m")
    assert not runs_root.exists()


def test_eval_logs_the_link_along_the_flight(runner, runs_root):
    assert invoke(runner, "eval", "--episodes", "1", "method=oracle").exit_code == 0
    log = read_topics(runs_root / RUN / "eval-budget=96.mcap", ["/step"])
    steps = log.records["/step"]
    assert all(isinstance(s["snr_db"], float) and isinstance(s["los"], bool) for s in steps)
    assert all(s["per"] is None for s in steps)  # the oracle sends nothing
