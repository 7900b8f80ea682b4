"""A training process killed with SIGKILL resumes from its last checkpoint with the same command:
no episode lost or duplicated in what `wmcdt report` reads, counters continuing; `--force`
starts over and keeps the old run aside (slow)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
import torch
from test_train import RUN, TINY, invoke

from wmcdt_cli.analysis import find_logs, load_logs
from wmcdt_cli.cli import app
from wmcdt_cli.runlog import read_topics

STEPS = ["train.env_steps=480", "train.checkpoint_every=120"]


def _kill_after_first_checkpoint(runs_root) -> dict:
    """Start `wmcdt train`, SIGKILL it once it has checkpointed and logged past the checkpoint;
    return the checkpoint it left."""
    args = [sys.executable, "-m", "wmcdt_cli", "train", *TINY, *STEPS]
    proc = subprocess.Popen(args, env={**os.environ, "WMCDT_RUNS_ROOT": str(runs_root)},
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    run = runs_root / RUN
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and proc.poll() is None:
        part = run / "train-part=001.mcap"
        if (run / "checkpoint.pt").exists() and part.exists() and part.stat().st_size > 20_000:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()[1]
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    return torch.load(run / "checkpoint.pt", weights_only=False)


def _training_episodes(run) -> list[dict]:
    logs = load_logs(find_logs([run]))
    assert logs.problems == [], logs.problems
    rows = logs.episodes.filter(logs.episodes["mode"] == "train").sort("episode")
    return rows.to_dicts()


def _train_records(run) -> list[dict]:
    return [r for part in sorted(run.glob("train-part=*.mcap"))
            for r in read_topics(part, ["/train"]).records["/train"]]


def _untimed(records: list[dict]) -> list[dict]:
    """The records without wall-clock figures (update and step times, cost records) and the
    file they were read from."""
    return [{k: v for k, v in r.items()
             if not (k.endswith("_ms") or k.startswith("cost/") or k == "file")}
            for r in records]


@pytest.mark.slow
def test_sigkill_then_the_same_command_resumes_and_every_episode_is_counted_once(runner,
                                                                                 runs_root):
    saved = _kill_after_first_checkpoint(runs_root)
    run = runs_root / RUN
    killed = run / f"train-part={saved['segment']:03d}.mcap"
    assert not read_topics(killed, ["/episode"]).complete  # the killed part, cut mid-write
    resumed = invoke(runner, "train", *TINY, *STEPS)
    assert resumed.exit_code == 0, resumed.output
    assert "resuming from" in resumed.output
    final = torch.load(run / "checkpoint.pt", weights_only=False)
    assert final["env_steps"] >= 480 and final["episodes"] > saved["episodes"]
    # the killed part is kept beside the logs, renamed, and read by nobody
    assert (run / (killed.name + ".stale")).is_file()
    episodes = _training_episodes(run)
    assert [e["episode"] for e in episodes] == list(range(final["episodes"]))
    steps = [e["env_steps"] for e in episodes]
    assert steps == sorted(set(steps)) and steps[-1] == final["env_steps"]
    # counters continue from the checkpoint: the first episode after it ends past it
    after = [e for e in episodes if e["episode"] == saved["episodes"]]
    assert after and after[0]["env_steps"] > saved["env_steps"]
    # and nothing else was lost: model, optimisers, replay, RNG streams and price came back,
    # so the resumed run logs what one uninterrupted process logs
    straight = runs_root.with_name("straight")
    once = runner.invoke(app, ["train", *TINY, *STEPS], env={"WMCDT_RUNS_ROOT": str(straight)})
    assert once.exit_code == 0, once.output
    assert _untimed(episodes) == _untimed(_training_episodes(straight / RUN))
    assert _untimed(_train_records(run)) == _untimed(_train_records(straight / RUN))


@pytest.mark.slow
def test_force_starts_over_and_keeps_the_old_run_aside(runner, runs_root):
    first = invoke(runner, "train", *TINY)
    assert first.exit_code == 0, first.output
    run = runs_root / RUN
    old = sorted(p.name for p in run.iterdir())
    again = invoke(runner, "train", *TINY, "--force")
    assert again.exit_code == 0, again.output
    assert "previous run moved to" in again.output
    aside = run.with_name(f".{run.name}.replaced-1")
    assert sorted(p.name for p in aside.iterdir()) == old
    assert (run / "checkpoint.pt").is_file()
    # the report reads the new run only
    assert {f.parent for f in find_logs([runs_root])} == {run}
    assert [e["episode"] for e in _training_episodes(run)] == list(
        range(torch.load(run / "checkpoint.pt", weights_only=False)["episodes"]))
