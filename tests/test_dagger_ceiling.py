"""DAgger's teacher (``methods.oracle.ReplanningOracle``) recovers from where a learner flew,
and each view of benchmarks/dagger_ceiling.py shows the server what it claims to (the token
count, the header, nothing else)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from wmcdt_cli.methods.oracle import ReplanningOracle
from wmcdt_cli.semantics import SemanticEncoder, encoder_params_from_dict, header_params
from wmcdt_cli.world import UAVWorldEnv, WorldParams

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import dagger_ceiling  # noqa: E402


def test_the_replanning_labeller_reaches_the_goal_after_being_pushed_off_its_path():
    """Fly 8 random slots first (the learner's mistakes), then only the labels: the oracle,
    replanned from that pose, still arrives."""
    world = WorldParams()
    env, labeller = UAVWorldEnv(world), ReplanningOracle(world)
    rng = np.random.default_rng(0)
    arrived = 0
    for seed in range(10):
        _, info = env.reset(seed=seed)
        labeller.reset(info)
        done, t = False, 0
        while not done:
            label = labeller.label(info)
            action = rng.uniform(-1, 1, 3) if t < 8 else label
            _, _, terminated, truncated, info = env.step(action.astype(np.float32))
            done, t = terminated or truncated, t + 1
        arrived += bool(info["success"])
    assert arrived >= 9  # 10 of 10 when measured


@pytest.mark.parametrize("name, sent", [("codes", 32), ("codes12", 12), ("codes5@fixed_topk", 5)])
def test_a_code_view_sends_exactly_its_token_count_and_zeroes_the_rest(name, sent):
    torch.manual_seed(0)
    encoder = SemanticEncoder(encoder_params_from_dict({"proprio_film": False})).eval()
    view = dagger_ceiling.View(name, encoder, header_params("gps"), seed=0)
    env = UAVWorldEnv(WorldParams())
    obs, _ = env.reset(seed=3)
    images = np.stack([obs["image"]] * 4)
    proprio = np.stack([obs["proprio"]] * 4).astype(np.float32)
    seen, side = view(images, proprio, np.zeros((4, 3), np.float32))
    mask = seen[..., -1]
    assert mask.shape == (4, 32) and (mask.sum(1) == sent).all()
    assert np.all(seen[..., :-1][mask == 0] == 0)
    assert side.shape == (4, 7)  # the header's 4 features and the previous command


def test_the_header_view_sees_no_image():
    view = dagger_ceiling.View("header", None, header_params("gps"), seed=0)
    image = np.random.default_rng(0).integers(0, 255, (2, 32, 64, 3), dtype=np.uint8)
    proprio = np.tile(np.array([[50, 0, 1, 10, 0, 0, 0]], np.float32), (2, 1))
    seen, side = view(image, proprio, np.zeros((2, 3), np.float32))
    assert seen is None
    assert np.allclose(side[0], side[1])


def test_a_memory_view_adds_the_previous_slots_codes_and_zeroes_them_at_the_start():
    torch.manual_seed(0)
    encoder = SemanticEncoder(encoder_params_from_dict({"proprio_film": False})).eval()
    view = dagger_ceiling.View("codes5@fixed_topk+mem", encoder, header_params("gps"), seed=0)
    plain = dagger_ceiling.View("codes5@fixed_topk", encoder, header_params("gps"), seed=0)
    env = UAVWorldEnv(WorldParams())
    first, _ = env.reset(seed=3)
    second = env.step(np.array([1.0, 0.5, 0.3], np.float32))[0]
    images = np.stack([first["image"], second["image"]])
    proprio = np.stack([first["proprio"], second["proprio"]]).astype(np.float32)
    before = (images[[0, 0]], proprio[[0, 0]], np.array([0.0, 1.0], np.float32))
    seen, _ = view(images, proprio, np.zeros((2, 3), np.float32), before)
    now, _ = plain(images, proprio, np.zeros((2, 3), np.float32))
    assert seen.shape == (2, 64, 65)
    np.testing.assert_array_equal(seen[:, :32], now)
    assert np.all(seen[0, 32:] == 0)  # the first slot has no past
    np.testing.assert_array_equal(seen[1, 32:], now[0])  # the second sees the first
    policy = dagger_ceiling.Policy("codes5@fixed_topk+mem", 64)
    assert policy(torch.from_numpy(seen), torch.zeros(2, 7)).shape == (2, 3)
    with pytest.raises(ValueError, match=r"\+mem"):
        dagger_ceiling.View("raw+mem", encoder, header_params("gps"), seed=0)
