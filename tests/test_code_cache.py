"""The replay's code cache: under a frozen encoder WM-CDT's learner keeps the codes the agent
sent and skips re-encoding 16 × 32 frames per update; a moving encoder keeps re-encoding."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import torch

from wmcdt_cli.channel import make_channel
from wmcdt_cli.loop import EpisodeSpec, run_episode
from wmcdt_cli.methods.replay import EpisodeReplay
from wmcdt_cli.methods.wmcdt_learn import WmcdtLearner
from wmcdt_cli.runlog import MemorySink, RunLog
from wmcdt_cli.semantics import nearest_codes
from wmcdt_cli.world import UAVWorldEnv, WorldParams

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_methods  # noqa: E402


def _filled(encoder_every: int, slots: int = 200, agent=None):
    agent = agent or bench_methods.make_agent("wmcdt")
    agent.params = dataclasses.replace(agent.params, encoder_every=encoder_every)
    learner = WmcdtLearner(agent, 0.99, 0)
    world = WorldParams()
    env = UAVWorldEnv(world, channel=make_channel({"name": "uav_fading"}, world))
    agent.explore, episode = True, 0
    while learner.replay.size < slots:
        spec = EpisodeSpec(episode, episode, episode, "train", "wmcdt", "civ", 96, 0, 0.99, 32)
        run_episode(env, agent, RunLog([MemorySink()]), spec, 0, learner.record)
        episode += 1
    return agent, learner


def _encoded(encoder, images, proprio) -> np.ndarray:
    with torch.no_grad():
        return nearest_codes(encoder.encode(torch.as_tensor(images), torch.as_tensor(proprio)),
                             encoder.codebook).numpy()


def test_a_frozen_encoders_replay_keeps_the_codes_the_frames_encode_to():
    agent, learner = _filled(encoder_every=0)
    data, n = learner.replay.data, learner.replay.size
    assert learner.cached and (data["codes"][:n] >= 0).all()  # every slot, episode ends too
    assert np.array_equal(data["codes"][:n],
                          _encoded(agent.model.encoder, data["image"][:n], data["proprio"][:n]))
    # and a batch built from the cache is the batch that re-encoding builds
    learner.rng = np.random.default_rng(5)
    cached = learner.batch()
    learner.rng = np.random.default_rng(5)
    data["codes"][:n] = (data["codes"][:n] + 1) % 256  # wrong codes, and one row unknown …
    data["codes"][: n // 2] = -1
    assert torch.equal(cached["full"], learner.batch()["full"])  # … so the batch re-encodes
    learner.cached, learner.rng = False, np.random.default_rng(5)
    assert torch.equal(cached["full"], learner.batch()["full"])


def test_a_moving_encoder_re_encodes_and_keeps_no_codes():
    _, learner = _filled(encoder_every=4, slots=40)
    assert not learner.cached and "codes" not in learner.replay.data


def test_rows_without_codes_are_re_encoded_and_old_replays_load():
    replay = EpisodeReplay(10, (2, 2, 3), 2, 4, 3, 0.99, n_codes=4)
    image = np.zeros((2, 2, 3), np.uint8)
    replay.add(image, np.zeros(2), np.ones(4), np.zeros(3), 0.0, True, True,
               codes=np.array([1, 2, 3, 4]))
    replay.add(image, np.zeros(2), np.ones(4), np.zeros(3), 0.0, True, False)  # no codes given
    assert replay.data["codes"][:2].tolist() == [[1, 2, 3, 4], [-1, -1, -1, -1]]
    old = EpisodeReplay(10, (2, 2, 3), 2, 4, 3, 0.99)  # saved before the field existed
    old.add(image, np.zeros(2), np.ones(4), np.zeros(3), 0.0, True, True)
    replay.load_state_dict(old.state_dict())
    assert replay.size == 1 and (replay.data["codes"] == -1).all()  # unknown: re-encoded
    old.load_state_dict(replay.state_dict())  # and codes are dropped by a replay without them
    assert "codes" not in old.data
