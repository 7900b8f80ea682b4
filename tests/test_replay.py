"""`wmcdt replay`: a logged oracle episode re-simulated, checked and rendered as a video."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from wmcdt_cli.cli import app
from wmcdt_cli.evaluate import evaluate
from wmcdt_cli.launch import compose_checked
from wmcdt_cli.replay import load_episode
from wmcdt_cli.replay_render import HEIGHT, LOST, RECEIVED, WIDTH, _token_view
from wmcdt_cli.runlog import McapSink, read_topics


@pytest.fixture(scope="module")
def eval_log(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("replay") / "run"
    (cfg,) = compose_checked("eval", ["world=easy", "method=oracle", "eval.episodes=2",
                                      "progress=false", f"runs_root={run_dir.parent}"])
    return evaluate(cfg, run_dir).log_path


def one_line_error(result, *needles):
    assert result.exit_code == 2, result.output
    lines = [line for line in result.stderr.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert "Traceback" not in result.output
    for needle in needles:
        assert needle in lines[0], lines[0]


def rewrite(source, target, edit_step=None, edit_episode=None):
    """A copy of ``source``'s /step and /episode records and metadata, with edits."""
    log = read_topics(source, ["/step", "/episode"])
    with McapSink(target, log.metadata) as sink:
        for summary in log.records["/episode"]:
            for step in log.records["/step"]:
                if step["episode"] == summary["episode"]:
                    sink.write("/step", edit_step(step) if edit_step else step)
            sink.write("/episode", edit_episode(summary) if edit_episode else summary)
    return target


def test_gif_has_a_frame_per_slot_and_the_start(runner, eval_log, tmp_path):
    out = tmp_path / "flight.gif"
    result = runner.invoke(app, ["replay", "--run", str(eval_log.parent), "--episode", "1",
                                 "--out", str(out), "--fps", "4"])
    assert result.exit_code == 0, result.output
    length = read_topics(eval_log, ["/episode"]).records["/episode"][1]["length"]
    with Image.open(out) as gif:
        assert gif.n_frames == length + 1
        assert gif.size == (WIDTH, HEIGHT)
        assert gif.info["duration"] == 250
    assert f"{length + 1} frames" in result.stdout


def test_mp4_has_a_frame_per_slot_and_the_start(runner, eval_log, tmp_path):
    imageio = pytest.importorskip("imageio.v2")
    out = tmp_path / "flight.mp4"
    result = runner.invoke(app, ["replay", "--log", str(eval_log), "--out", str(out)])
    assert result.exit_code == 0, result.output
    length = read_topics(eval_log, ["/episode"]).records["/episode"][0]["length"]
    with imageio.get_reader(out) as video:
        assert video.count_frames() == length + 1
        assert video.get_data(0).shape == (HEIGHT, WIDTH, 3)
        assert video.get_meta_data()["fps"] == 10


def test_tampered_pose_fails_with_one_line_and_writes_nothing(runner, eval_log, tmp_path):
    def moved(step):
        return {**step, "x": step["x"] + 0.5} if (step["episode"], step["t"]) == (0, 3) else step

    tampered = rewrite(eval_log, tmp_path / "eval-budget=96.mcap", edit_step=moved)
    out = tmp_path / "flight.gif"
    result = runner.invoke(app, ["replay", "--log", str(tampered), "--out", str(out)])
    one_line_error(result, "episode 0 slot 3", "another wmcdt version")
    assert not out.exists() and not list(tmp_path.glob("*.partial*"))


def test_default_episode_is_the_first_failed_one(eval_log, tmp_path):
    assert load_episode(eval_log).summary["episode"] == 0  # every oracle episode succeeds

    def failed(summary):
        return {**summary, "success": False} if summary["episode"] == 1 else summary

    copy = rewrite(eval_log, tmp_path / "copy.mcap", edit_episode=failed)
    assert load_episode(copy).summary["episode"] == 1


def test_bad_requests_fail_with_one_line(runner, eval_log, tmp_path):
    existing = tmp_path / "kept.gif"
    existing.write_bytes(b"keep me")
    cases = [
        (["--log", str(eval_log), "--out", str(existing)], "exists"),
        (["--log", str(eval_log), "--episode", "7"], "--episode 7 is not in"),
        (["--log", str(eval_log), "--out", str(tmp_path / "x.avi")], ".mp4 or a .gif"),
        (["--log", str(eval_log), "--fps", "0"], "--fps 0"),
        (["--run", str(tmp_path)], "holds no eval-budget"),
        (["method=oracle", f"runs_root={tmp_path / 'none'}"], "run `wmcdt eval` with these"),
        (["--log", str(tmp_path / "missing.mcap")], "--log"),
    ]
    for args, needle in cases:
        one_line_error(runner.invoke(app, ["replay", *args]), needle)
    assert existing.read_bytes() == b"keep me"


def test_token_grid_marks_received_lost_and_unsent_tokens():
    image = np.full((32, 64, 3), 128, np.uint8)
    flags = np.zeros(32, int)
    mask, received, lost = flags.copy(), flags.copy(), flags.copy()
    mask[[0, 9]] = 1
    received[0], lost[9] = 1, 1  # token 9: row 1, column 1
    view = np.asarray(_token_view(image, {"mask": mask, "received": received, "lost": lost}))
    cell = view.shape[1] // 8
    assert tuple(view[0, 0]) == RECEIVED  # border of token 0
    assert tuple(view[cell, cell]) == LOST  # border of token 9
    assert view[cell // 2, 3 * cell + cell // 2].max() < 128  # token 3, not sent: dimmed
    assert tuple(view[cell // 2, cell // 2]) == (128, 128, 128)  # inside token 0: untouched


def test_a_strip_encoders_tokens_are_drawn_as_columns():
    image = np.full((32, 64, 3), 128, np.uint8)
    mask, received, lost = np.zeros(32, int), np.zeros(32, int), np.zeros(32, int)
    mask[5] = received[5] = 1  # strip 5: image columns 10 and 11, the full height
    view = np.asarray(_token_view(image, {"mask": mask, "received": received, "lost": lost},
                                  (1, 32)))
    cell = view.shape[1] // 32
    assert tuple(view[view.shape[0] - 1, 5 * cell]) == RECEIVED  # its border reaches the bottom
    assert view[view.shape[0] // 2, 5 * cell + cell // 2].max() == 128  # inside: untouched
    assert view[view.shape[0] // 2, 7 * cell + cell // 2].max() < 128  # strip 7, not sent
