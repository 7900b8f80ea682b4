"""A training process killed with SIGKILL resumes from its last checkpoint with the same command:
no episode lost or duplicated in what `wmcdt report` reads, counters continuing; `--force`
starts over and keeps the old run aside (slow)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from itertools import pairwise

import pytest
import torch
from test_train import RUN, TINY, invoke

from wmcdt_cli.analysis import find_logs, load_logs
from wmcdt_cli.cli import app
from wmcdt_cli.runlog import read_topics

STEPS = ["train.env_steps=240", "train.checkpoint_every=120", "train.final_eval=true",
         "eval.episodes=2"]

# Runs `wmcdt train` in this process and SIGKILLs it at one moment, chosen exactly by patching
# the code at that point (an outside poll could miss the checkpoint's rename by milliseconds):
#   before: mid-episode in train-part=000, before any checkpoint exists;
#   during: checkpoint.pt.tmp written in full, not yet renamed (the first checkpoint);
#   after:  mid-episode in train-part=001, after the first checkpoint;
#   final:  mid-episode in the final evaluation (train.final_eval), after the last checkpoint.
KILLER = """
import os, signal, sys
import wmcdt_cli.train as train
from wmcdt_cli.runlog import McapSink

moment = sys.argv.pop(1)
kill = lambda: os.kill(os.getpid(), signal.SIGKILL)
write, replace, episodes = McapSink.write, os.replace, {}

def killing_write(self, topic, record):
    part = self.path.name
    if topic == "/step" and episodes.get(part, 0) >= 1 and part == moment:
        kill()
    write(self, topic, record)
    if topic == "/episode" and (record["mode"] == "train" or part.startswith("eval")):
        episodes[part] = episodes.get(part, 0) + 1

def killing_replace(src, dst):
    if os.path.basename(dst) == "checkpoint.pt":
        kill()
    replace(src, dst)

if moment == "during":
    train.os.replace = killing_replace
else:
    moment = {"before": "train-part=000.mcap", "after": "train-part=001.mcap",
              "final": "eval-budget=96.mcap"}[moment]
    McapSink.write = killing_write
sys.argv[0] = "wmcdt"
from wmcdt_cli.cli import main
main()
"""


def _killed(runs_root, moment: str) -> None:
    """Run `wmcdt train` until it is SIGKILLed at ``moment`` (see KILLER)."""
    proc = subprocess.run([sys.executable, "-c", KILLER, moment, "train", *TINY, *STEPS],
                          env={**os.environ, "WMCDT_RUNS_ROOT": str(runs_root)},
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                          timeout=600)
    assert proc.returncode == -signal.SIGKILL, proc.stderr


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """The same run, never interrupted."""
    from typer.testing import CliRunner

    root = tmp_path_factory.mktemp("straight") / "runs"
    once = CliRunner().invoke(app, ["train", *TINY, *STEPS], env={"WMCDT_RUNS_ROOT": str(root)})
    assert once.exit_code == 0, once.output
    return root / RUN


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


def _final_eval(run) -> list[dict]:
    log = read_topics(run / "eval-budget=96.mcap", ["/episode"])
    assert log.complete, log.problem
    return log.records["/episode"]


@pytest.mark.slow
@pytest.mark.parametrize("moment", ["before", "during", "after", "final"])
def test_sigkill_at_any_moment_then_the_same_command_finishes_the_run_exactly(
        runner, runs_root, straight, moment):
    _killed(runs_root, moment)
    run = runs_root / RUN
    assert (run / "eval-budget=96.mcap").exists() == (moment == "final")
    if moment == "during":
        assert (run / "checkpoint.pt.tmp").stat().st_size > 0
        assert not (run / "checkpoint.pt").exists()
    again = invoke(runner, "train", *TINY, *STEPS)
    assert again.exit_code == 0, again.output
    assert ("resuming from" in again.output) == (moment == "after")
    # what the killed run wrote after its checkpoint (all of it, without one) is kept aside
    stale = {"before": "train-part=000", "during": "train-part=000", "after": "train-part=001",
             "final": "eval-budget=96"}
    assert (run / f"{stale[moment]}.mcap.stale-1").is_file()
    # every training episode once, env steps contiguous, and all of it as one process logs it
    episodes = _training_episodes(run)
    final = torch.load(run / "checkpoint.pt", weights_only=False)
    assert [e["episode"] for e in episodes] == list(range(final["episodes"]))
    ends = [0] + [e["env_steps"] for e in episodes]
    assert [e["length"] for e in episodes] == [b - a for a, b in pairwise(ends)]
    assert ends[-1] == final["env_steps"] >= 240
    assert _untimed(episodes) == _untimed(_training_episodes(straight))
    assert _untimed(_train_records(run)) == _untimed(_train_records(straight))
    assert _untimed(_final_eval(run)) == _untimed(_final_eval(straight))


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


def test_parts_set_aside_by_two_resumes_from_one_checkpoint_are_both_kept(tmp_path):
    from types import SimpleNamespace

    from wmcdt_cli.train import Trainer

    (tmp_path / "train-part=000.mcap").write_text("before the checkpoint")
    trainer = SimpleNamespace(run_dir=tmp_path, segment=1)  # the checkpoint closed part 000
    for text in ("first resume", "second resume"):
        (tmp_path / "train-part=001.mcap").write_text(f"killed after the {text}")
        Trainer._set_aside_stale_parts(trainer)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "train-part=000.mcap", "train-part=001.mcap.stale-1", "train-part=001.mcap.stale-2"]
    assert (tmp_path / "train-part=001.mcap.stale-1").read_text().endswith("first resume")
    assert (tmp_path / "train-part=001.mcap.stale-2").read_text().endswith("second resume")


@pytest.mark.slow  # the `straight` fixture trains a run
def test_a_continued_run_evaluates_its_new_weights_and_keeps_the_old_evaluation(straight,
                                                                              tmp_path):
    """`--steps N` on a finished run with `train.final_eval`: the final evaluation of the
    older weights is kept aside (`.superseded-1`), not refused and not overwritten."""
    from typer.testing import CliRunner

    root = tmp_path / "runs"
    shutil.copytree(straight.parents[3], root)
    run = root / RUN
    old = (run / "eval-budget=96.mcap").read_bytes()
    more = CliRunner().invoke(app, ["train", *TINY, *STEPS, "--steps", "300"],
                              env={"WMCDT_RUNS_ROOT": str(root)})
    assert more.exit_code == 0, more.output
    assert (run / "eval-budget=96.mcap.superseded-1").read_bytes() == old
    episodes = _final_eval(run)
    assert len(episodes) == 2 and all(e["env_steps"] >= 300 for e in episodes)
