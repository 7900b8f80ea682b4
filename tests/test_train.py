"""`wmcdt train` end to end on a tiny preset: logs, checkpoints, resume, eval, bad input."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import yaml
from test_cli import assert_one_line_error

from wmcdt_cli.cli import app
from wmcdt_cli.runlog import read_topics

# A few hundred env steps on the easy world with a toy-sized stage 1: the machinery, not skill.
TINY = ["world=easy", "pretrain.transitions=600", "pretrain.steps=10", "train.env_steps=240",
        "train.eval_every=120", "train.eval_episodes=1", "train.checkpoint_every=120",
        "method.prefill_steps=64", "method.sequence_length=16", "method.batch_size=4",
        "method.train_every=16", "method.imagine_starts=16", "method.gate_batch=2",
        "method.gate_every=1", "method.gate_start_steps=0", "method.encoder_every=1",
        "method.encoder_batch=8",
        "progress=false"]
RUN = Path("default/wmcdt-civ/budget=96/seed=0")


def invoke(runner, *args):
    return runner.invoke(app, list(args))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """One tiny training run shared by the tests that only read it."""
    from typer.testing import CliRunner

    root = tmp_path_factory.mktemp("train") / "runs"
    runner = CliRunner(env={"COLUMNS": "200", "NO_COLOR": "1", "WMCDT_RUNS_ROOT": str(root)})
    result = invoke(runner, "train", *TINY)
    assert result.exit_code == 0, result.output
    return runner, root, result


def test_train_writes_logs_checkpoints_and_the_final_summary(trained):
    _, root, result = trained
    run = root / RUN
    assert (run / "checkpoint.pt").is_file() and (run / "model.pt").is_file()
    parts = sorted(run.glob("train-part=*.mcap"))
    assert len(parts) >= 2  # a new part after each intermediate checkpoint
    records = {"/episode": [], "/train": []}
    for part in parts:
        log = read_topics(part, ["/episode", "/train"])
        assert log.complete, log.problem
        for topic in records:
            records[topic] += log.records[topic]
    train = [e for e in records["/episode"] if e["mode"] == "train"]
    evals = [e for e in records["/episode"] if e["mode"] == "eval"]
    assert train and evals and records["/train"]
    assert train[-1]["env_steps"] >= 240
    assert {e["env_steps"] for e in evals} >= {0}  # the untrained policy is evaluated first
    assert all(e["method"] == "wmcdt" and e["selector"] == "civ" for e in train)
    first = records["/train"][0]
    for key in ("twin/loss", "twin/kl", "control/actor", "control/critic", "train/alpha",
                "train/ratio", "train/update_ms", "selector/bce", "encoder/loss"):
        assert key in first or any(key in r for r in records["/train"]), key
    # one cost record per periodic evaluation; the first comes before any training
    costs = [r for r in records["/train"] if "cost/parameters" in r]
    assert [r["env_steps"] for r in costs] == sorted({e["env_steps"] for e in evals})
    assert costs[0]["cost/train_step_ms"] is None and costs[-1]["cost/train_step_ms"] > 0
    assert all(r["cost/latency_slot_ms"] > 0 and r["cost/parameters"] > 10_000 for r in costs)
    assert "eval after" in result.output and "checkpoint:" in result.output


def test_the_learning_curve_is_printed_from_the_logs(trained):
    from wmcdt_cli.analysis.convergence import run_curve

    _, root, result = trained
    curve = run_curve(root / RUN)
    assert curve["env_steps"].to_list() == sorted(curve["env_steps"].to_list())
    assert curve["env_steps"][0] == 0 and curve.height >= 3  # 0, 120 and 240 env steps
    assert curve["episodes"].to_list() == [1] * curve.height
    assert "learning curve" in result.output
    lines = result.output.splitlines()
    for steps in curve["env_steps"].to_list():
        assert any(line.split("│")[1:2] == [f" {steps:,} ".rjust(len(line.split("│")[1]))]
                   for line in lines if line.count("│") >= 5), steps


def test_a_finished_run_is_not_trained_again_and_more_steps_resume_it(trained):
    runner, root, _ = trained
    again = invoke(runner, "train", *TINY)
    assert again.exit_code == 0 and "already holds this run" in again.output
    assert "resuming" not in again.output  # a finished run is not resumed, only reported
    more = invoke(runner, "train", *TINY, "--steps", "300")
    assert more.exit_code == 0, more.output
    state = torch.load(root / RUN / "checkpoint.pt", weights_only=False)
    assert state["env_steps"] >= 300


def test_eval_uses_the_trained_weights(trained):
    runner, root, _ = trained
    result = invoke(runner, "eval", "--budget", "96", "--episodes", "2", "method=wmcdt",
                    *[o for o in TINY if not o.startswith("progress")], "progress=false")
    assert result.exit_code == 0, result.output
    log = read_topics(root / RUN / "eval-budget=96.mcap", ["/episode", "/step"])
    episodes = log.records["/episode"]
    assert len(episodes) == 2 and all(e["env_steps"] >= 240 for e in episodes)
    assert all(s["bits"] <= 96 for s in log.records["/step"])
    swapped = invoke(runner, "eval", "--budget", "96", "--episodes", "1", "method=wmcdt",
                     *TINY, "eval.selector=random")
    assert swapped.exit_code == 0, swapped.output
    log = read_topics(root / RUN / "eval-budget=96-selector=random.mcap", ["/episode"])
    assert log.records["/episode"][0]["selector"] == "random"


def test_eval_with_planning_writes_its_own_log_and_repeats_itself(trained):
    """``eval.plan.samples=N``: the trained WM-CDT acts by MPPI over its twin, into
    eval-budget=96-plan=N.mcap beside the actor's log; the same command plays the same
    episodes again; a method without a twin is refused in one line."""
    runner, root, _ = trained
    plan = ["eval.plan.samples=16", "eval.plan.policy_samples=2", "eval.plan.elites=4",
            "eval.plan.iterations=2"]
    logs = []
    for force in ([], ["--force"]):
        result = invoke(runner, "eval", "--budget", "96", "--episodes", "2", *force,
                        "method=wmcdt", *TINY, *plan)
        assert result.exit_code == 0, result.output
        log = read_topics(root / RUN / "eval-budget=96-plan=16.mcap", ["/episode", "/step"])
        logs.append([(s["action"], s["bits"]) for s in log.records["/step"]])
    assert logs[0] == logs[1] and logs[0]
    assert invoke(runner, "eval", "--budget", "96", "--episodes", "2", "method=wmcdt",
                  *TINY).exit_code == 0  # the actor's own (a no-op where already played)
    actor = read_topics(root / RUN / "eval-budget=96.mcap", ["/step"]).records["/step"]
    assert [s["action"] for s in actor[:3]] != [a for a, _ in logs[0][:3]]
    assert_one_line_error(invoke(runner, "eval", "--budget", "96", "method=goal_seeker",
                                 "eval.plan.samples=16"), "only method=wmcdt plans")


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_training_is_deterministic(tmp_path, runner, monkeypatch, precision):
    """Same config and seed → the same logs, with every update path (twin, imagination, gate
    reverse pruning, encoder) on the schedule, in either precision."""
    outputs = []
    for name in ("a", "b"):
        monkeypatch.setenv("WMCDT_RUNS_ROOT", str(tmp_path / name))
        result = invoke(runner, "train", *TINY, "train.env_steps=100", "method.prefill_steps=48",
                        f"train.precision={precision}")
        assert result.exit_code == 0, result.output
        run = tmp_path / name / RUN
        records = []
        for part in sorted(run.glob("train-part=*.mcap")):
            log = read_topics(part, ["/episode", "/train"])
            records.append(log.records["/episode"])
            records.append([{k: v for k, v in r.items() if not k.endswith("_ms")}
                            for r in log.records["/train"]])
        outputs.append(records)
    assert outputs[0] == outputs[1]


@pytest.mark.parametrize("args, needles", [
    (["--budget", "4"], ["budget=4", "does not fit the 16-bit header"]),
    (["--budget", "4", "tokens.header=none"], ["budget=4", "fits no token"]),
    (["twin.variant=gru"], ["twin.variant"]),
    (["method.price_mode=sometimes"], ["price_mode"]),
    (["train.env_steps=0"], ["train.env_steps"]),
    (["train.device=tpu"], ["train.device='tpu'", "auto, cpu, cuda"]),
    (["train.precision=fp16"], ["train.precision='fp16'", "fp32, bf16"]),
])
def test_bad_training_input_is_one_line(runner, runs_root, args, needles):
    assert_one_line_error(invoke(runner, "train", *TINY, *args), *needles)
    assert not runs_root.exists() or not any(runs_root.rglob("*.mcap"))


def test_only_wmcdt_trains_off_the_cpu_or_in_bf16(runner, runs_root):
    assert_one_line_error(invoke(runner, "train", "method=ac", "world=easy",
                                 "train.precision=bf16"), "only method=wmcdt",
                          "train.precision=fp32")
    assert not runs_root.exists() or not any(runs_root.rglob("*.mcap"))


def test_a_method_that_does_not_learn_cannot_be_trained(runner, runs_root):
    assert_one_line_error(invoke(runner, "train", "method=oracle", "world=easy"),
                          "not trained by `wmcdt train`")


def test_eval_without_a_trained_model_says_so(runner, runs_root):
    result = invoke(runner, "eval", "--budget", "96", "method=wmcdt", *TINY)
    assert_one_line_error(result, "no trained WM-CDT", "wmcdt train")


def test_corrupt_checkpoint_and_changed_config_are_refused(runner, runs_root):
    run = runs_root / RUN
    run.mkdir(parents=True)
    (run / "checkpoint.pt").write_bytes(b"not a checkpoint")
    assert_one_line_error(invoke(runner, "train", *TINY), "checkpoint", "unreadable")
    assert (run / "checkpoint.pt").read_bytes() == b"not a checkpoint"  # nothing overwritten
    (run / "checkpoint.pt").unlink()
    (run / "config.yaml").write_text("seed: 0\nbudget: 64\n")
    assert_one_line_error(invoke(runner, "train", *TINY), "different configuration")


def test_measurement_settings_do_not_change_what_a_run_directory_is(tmp_path):
    from omegaconf import OmegaConf

    from wmcdt_cli.errors import UserError
    from wmcdt_cli.runs import check_run_dir, same_evaluation

    (tmp_path / "config.yaml").write_text(
        "seed: 0\nworld: {n_obstacles: 40}\nciv: {replicates: 8}\neval: {episodes: 20}\n")
    measured = OmegaConf.create({"seed": 0, "world": {"n_obstacles": 40},
                                 "civ": {"replicates": 128}, "eval": {"episodes": 100}})
    check_run_dir(tmp_path, measured, force=False)  # civ-corr and eval settings: the same run
    assert same_evaluation({"seed": 0, "civ": {"replicates": 8}},
                           {"seed": 0, "civ": {"replicates": 128}})
    assert not same_evaluation({"seed": 0, "budget": 64}, {"seed": 0, "budget": 96})
    other = OmegaConf.create({"seed": 0, "world": {"n_obstacles": 60}, "civ": {"replicates": 8}})
    with pytest.raises(UserError, match="different configuration"):
        check_run_dir(tmp_path, other, force=False)


def test_a_run_stored_before_a_key_was_added_matches_only_the_value_of_the_older_code(
        tmp_path):
    """An older config.yaml lacking ``method.replay_value_weight`` is the same run as one that
    holds 0 (the code before the key), and a different one at any other weight."""
    from omegaconf import OmegaConf

    from wmcdt_cli.errors import UserError
    from wmcdt_cli.launch import compose_checked
    from wmcdt_cli.runs import ADDED_KEYS, check_run_dir

    (tmp_path / "config.yaml").write_text("seed: 0\nmethod: {name: wmcdt, lr: 0.001}\n")
    old = {"seed": 0, "method": {"name": "wmcdt", "lr": 0.001}}
    check_run_dir(tmp_path, OmegaConf.create(
        {**old, "method": {**old["method"], "replay_value_weight": 0.0}}), force=False)
    with pytest.raises(UserError, match=r"method.replay_value_weight: 0.0 -> 0.3"):
        check_run_dir(tmp_path, OmegaConf.create(
            {**old, "method": {**old["method"], "replay_value_weight": 0.3}}), force=False)
    cfg = compose_checked("eval", ["method=wmcdt"])[0]
    for key, before in ADDED_KEYS.items():  # each names a key the configuration has
        assert OmegaConf.select(cfg, key, default="<absent>") != "<absent>", key
        assert OmegaConf.select(cfg, key) == before, key  # whose default is the older code


def test_a_run_of_the_film_interface_is_not_reused_by_the_honest_one(runner, runs_root):
    """A run directory trained on the FiLM interface is refused, not evaluated or resumed, by
    the same command on the honest interface (image-only codes, a GPS header)."""
    from wmcdt_cli.launch import compose_checked
    from wmcdt_cli.runs import claim_run_dir

    film = ["encoder.proprio_film=true", "tokens.header=none"]
    honest = ["encoder.proprio_film=false", "tokens.header=gps"]
    run = runs_root / RUN
    claim_run_dir(run, compose_checked("eval", ["method=wmcdt", *TINY, *film])[0], force=False)
    (run / "model.pt").write_bytes(b"the older run's weights")
    for command in (["train"], ["eval", "--budget", "96"]):
        assert_one_line_error(invoke(runner, *command, "method=wmcdt", *TINY, *honest),
                              "different configuration", "experiment_name")
    assert not any(run.glob("*.mcap"))
    assert (run / "model.pt").read_bytes() == b"the older run's weights"  # nothing overwritten


def test_a_nan_loss_stops_with_one_line_and_keeps_the_last_checkpoint(runner, runs_root,
                                                                       monkeypatch):
    from wmcdt_cli.methods import wmcdt_learn

    real, calls = wmcdt_learn.twin_loss, []

    def poisoned(twin, batch):
        loss, metrics, states = real(twin, batch)
        calls.append(1)
        return (loss * float("nan") if len(calls) > 12 else loss), metrics, states

    monkeypatch.setattr(wmcdt_learn, "twin_loss", poisoned)
    result = invoke(runner, "train", *TINY, "train.env_steps=400")  # NaN at env step 256
    assert result.exit_code == 2 and "Traceback" not in result.output
    errors = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and result.stderr.strip().splitlines()[-1] == errors[0]
    assert "twin loss is nan" in errors[0] and "last good checkpoint" in errors[0]
    state = torch.load(runs_root / RUN / "checkpoint.pt", weights_only=False)
    assert 120 <= state["env_steps"] < 256


@pytest.mark.slow
def test_sigterm_finishes_the_episode_checkpoints_and_the_run_resumes(runner, runs_root):
    import os
    import signal
    import subprocess
    import sys
    import time

    args = [sys.executable, "-m", "wmcdt_cli", "train", *TINY, "train.env_steps=100000"]
    proc = subprocess.Popen(args, env={**os.environ, "WMCDT_RUNS_ROOT": str(runs_root)},
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    part = runs_root / RUN / "train-part=000.mcap"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and (not part.exists() or part.stat().st_size < 60_000):
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    assert "stopping after this episode" in stderr
    state = torch.load(runs_root / RUN / "checkpoint.pt", weights_only=False)
    steps = state["env_steps"]
    assert 0 < steps < 100_000
    episodes = [e for part in sorted((runs_root / RUN).glob("train-part=*.mcap"))
                for e in read_topics(part, ["/episode"]).records["/episode"]
                if e["mode"] == "train"]
    assert episodes[-1]["env_steps"] == steps  # the checkpoint closes the last whole episode
    resumed = invoke(runner, "train", *TINY, f"train.env_steps={steps + 50}")
    assert resumed.exit_code == 0, resumed.output
    assert torch.load(runs_root / RUN / "checkpoint.pt", weights_only=False)["env_steps"] > steps


def test_eval_run_plays_a_trained_run_without_its_overrides(trained, tmp_path):
    """`wmcdt eval --run DIR` on a copy of the tiny run: its config.yaml gives the world, the
    twin and the method's sizes, so none of TINY is repeated."""
    runner, root, _ = trained
    copy = tmp_path / "copy"
    copy.mkdir()
    for name in ("config.yaml", "model.pt"):
        (copy / name).write_bytes((root / RUN / name).read_bytes())
    result = invoke(runner, "eval", "--run", str(copy), "--episodes", "2", "progress=false")
    assert result.exit_code == 0, result.output
    played = read_topics(copy / "eval-budget=96.mcap", ["/episode"])
    cfg = yaml.safe_load(played.metadata["config"]["yaml"])
    stored = yaml.safe_load((copy / "config.yaml").read_text())
    assert cfg["world"] == stored["world"] and cfg["method"] == stored["method"]
    assert len(played.records["/episode"]) == 2
