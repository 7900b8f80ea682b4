"""``train.device`` and ``train.precision``: resolving the names, the learner's mirror of the
agent's model, and (where a GPU is visible) WM-CDT updates on CUDA."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
import torch

from wmcdt_cli.control.compute import CPU, Compute, learner_model, resolve_compute, sync


def test_resolve_compute_names_every_bad_choice():
    assert resolve_compute("cpu", "fp32") == CPU
    assert resolve_compute("auto").device.type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(ValueError, match="train.device='gpu'"):
        resolve_compute("gpu")
    with pytest.raises(ValueError, match="train.precision='fp16'"):
        resolve_compute("cpu", "fp16")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no CUDA GPU"):
            resolve_compute("cuda")


def test_cpu_learner_trains_the_agents_own_model_and_a_mirror_syncs_both_ways():
    model = torch.nn.Linear(3, 2)
    assert learner_model(model, CPU) is model
    mirror = torch.nn.Linear(3, 2)
    sync(model, mirror)
    assert torch.equal(mirror.weight, model.weight)
    with torch.no_grad():
        mirror.weight.add_(1.0)
    sync(mirror, model)
    assert torch.equal(model.weight, mirror.weight)


def test_bf16_autocast_runs_the_matrix_products_in_bf16_on_the_cpu():
    x = torch.randn(4, 8)
    with Compute(precision="bf16").autocast():
        y = torch.nn.functional.linear(x, torch.randn(2, 8))
    with CPU.autocast():
        z = torch.nn.functional.linear(x, torch.randn(2, 8))
    assert y.dtype == torch.bfloat16 and z.dtype == torch.float32


def _learner(compute: Compute):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import bench_methods

    from wmcdt_cli.methods.wmcdt_learn import WmcdtLearner

    agent = bench_methods.make_agent("wmcdt")
    agent.params = dataclasses.replace(agent.params, encoder_every=4)  # the encoder step too
    learner = WmcdtLearner(agent, 0.99, 0, compute)
    rng = np.random.default_rng(0)
    enc = agent.model.encoder.params
    slots = learner.replay.data["received"].shape[1]  # the tokens and the goal header's slot
    for _ in range(3):  # three short episodes of random frames and actions
        learner.replay.add(rng.integers(0, 255, (enc.image_height_px, enc.image_width_px, 3),
                                        dtype=np.uint8), np.zeros(enc.proprio_dim, np.float32),
                           np.ones(slots), np.zeros(enc.action_dim, np.float32), 0.0,
                           True, True)
        for t in range(40):
            learner.replay.add(rng.integers(0, 255, (enc.image_height_px, enc.image_width_px, 3),
                                            dtype=np.uint8),
                               rng.normal(size=enc.proprio_dim).astype(np.float32),
                               rng.integers(0, 2, slots),
                               rng.uniform(-1, 1, enc.action_dim).astype(np.float32),
                               float(rng.normal()), t < 39, False)
        learner.replay.end_episode()
    agent.model.env_steps.fill_(10**6)  # the gate trains too
    learner.model.alpha.fill_(1e-3)  # and ℓ of imagined slots is computed
    return agent, learner


@pytest.mark.slow
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
def test_wmcdt_updates_on_cuda_and_the_acting_model_gets_the_weights():
    agent, learner = _learner(resolve_compute("cuda"))
    assert next(learner.model.parameters()).is_cuda
    assert not next(agent.model.parameters()).is_cuda
    before = agent.model.twin.decoder[0].weight.clone()
    for _ in range(2):
        metrics = learner.update()
        assert all(np.isfinite(v) for v in metrics.values())
    assert "selector/bce" in metrics and "control/imagined_bits" in metrics
    sync(learner.model, agent.model)
    assert not torch.equal(before, agent.model.twin.decoder[0].weight)
    assert torch.equal(agent.model.twin.decoder[0].weight.cuda(),
                       learner.model.twin.decoder[0].weight)


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_wmcdt_update_on_the_cpu_in_either_precision(precision):
    """Every part of an update (twin, imagination with ℓ, gate, encoder) runs and is finite."""
    torch.set_num_threads(1)
    agent, learner = _learner(resolve_compute("cpu", precision))
    assert learner.model is agent.model
    metrics = {}
    for _ in range(2):
        metrics.update(learner.update())
    assert all(np.isfinite(v) for v in metrics.values()), metrics
    assert {"selector/bce", "control/imagined_bits", "encoder/loss"} <= set(metrics)


def test_the_replay_value_loss_trains_the_critic_on_real_slots_and_is_off_by_default():
    """Two copies of one learner take one update, with and without the replay value loss:
    only the critic differs afterwards (the twin and the actor step before it)."""
    torch.set_num_threads(1)
    agent, learner = _learner(resolve_compute("cpu", "fp32"))
    assert learner.p.replay_value_weight == 0.0
    assert "control/replay_value" not in learner.update()
    other = copy.deepcopy(learner)
    learner.p = dataclasses.replace(learner.p, replay_value_weight=0.3)
    torch.manual_seed(1)  # the same sampling noise in both (torch's global generator)
    metrics = learner.update()
    torch.manual_seed(1)
    assert "control/replay_value" not in other.update()
    assert np.isfinite(metrics["control/replay_value"]) and metrics["control/replay_value"] > 0
    assert np.isfinite(metrics["control/replay_return"])
    def same(a, b):
        return all(torch.equal(x, y) for x, y in zip(a.parameters(), b.parameters(), strict=True))
    assert same(learner.model.twin, other.model.twin)
    assert same(learner.model.ac.actor, other.model.ac.actor)
    assert not same(learner.model.ac.critic, other.model.ac.critic)
