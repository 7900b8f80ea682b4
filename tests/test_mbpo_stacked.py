"""MBPO's faster SAC update: the stacked critic ensemble computes the four critics the separate
networks did, old checkpoints (separate critics) load and resume, and the shortcuts (the lean
Adam step, the closed-form temperature gradient, the cost critics skipped at α = 0) give the
numbers of the long way."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from wmcdt_cli.control.compute import adam
from wmcdt_cli.control.sac import CriticEnsemble, temperature_grad
from wmcdt_cli.methods import MethodContext
from wmcdt_cli.methods.mbpo import MbpoAgent, MbpoModel, stack_old_critic_adam
from wmcdt_cli.semantics import EncoderParams, SemanticEncoder
from wmcdt_cli.world import WorldParams

OBS, ACT, HIDDEN = 129, 3, 32


def old_twin() -> nn.ModuleDict:
    """The layout before the stacking: ``TwinQ`` held two of these MLPs as q1, q2."""
    def q() -> nn.Sequential:
        return nn.Sequential(nn.Linear(OBS + ACT, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, HIDDEN),
                             nn.ReLU(), nn.Linear(HIDDEN, 1))
    return nn.ModuleDict({"q1": q(), "q2": q()})


def old_values(pairs, z, a) -> torch.Tensor:
    x = torch.cat([z, a], -1)
    return torch.stack([pair[q](x).squeeze(-1) for pair in pairs for q in ("q1", "q2")])


def mbpo_model() -> MbpoModel:
    context = MethodContext(world={}, encoder={}, pretrain={}, selector={"name": "policy"},
                            budget=96, seed=0, gamma=0.99, runs_root=Path("/nonexistent"))
    agent = MbpoAgent(WorldParams(), context, hidden_dim=HIDDEN)
    return MbpoModel(SemanticEncoder(EncoderParams()), agent.params)


def old_state(model: MbpoModel, critic, cost, critic_target, cost_target) -> dict:
    """A model state dict as the code before the stacking wrote it."""
    state = {k: v for k, v in model.state_dict().items() if not k.startswith("critics")}
    for name, module in (("critic", critic), ("cost_critic", cost),
                         ("critic_target", critic_target), ("cost_target", cost_target)):
        state.update({f"{name}.{k}": v for k, v in module.state_dict().items()})
    return state


def test_the_ensemble_members_are_the_separate_mlps():
    torch.manual_seed(0)
    pairs = [old_twin(), old_twin()]
    model = mbpo_model()
    model.load_state_dict(old_state(model, *pairs, *pairs))
    z, a = torch.randn(7, OBS), torch.randn(7, ACT)
    expected = old_values(pairs, z, a)
    torch.testing.assert_close(model.critics(z, a), expected)
    torch.testing.assert_close(model.critics_target(z, a), expected)
    torch.testing.assert_close(model.critics(z, a, frozen=True), expected)
    torch.testing.assert_close(model.critics(z, a, frozen=True, members=2), expected[:2])


def test_frozen_critics_pass_gradients_to_the_action_only():
    torch.manual_seed(0)
    critics = CriticEnsemble(4, OBS, ACT, HIDDEN)
    z, a = torch.randn(5, OBS), torch.randn(5, ACT, requires_grad=True)
    critics(z, a, frozen=True).sum().backward()
    assert a.grad is not None and all(p.grad is None for p in critics.parameters())
    reference = a.detach().clone().requires_grad_(True)
    critics(z, reference).sum().backward()  # the unfrozen path: the same ∂Q/∂a
    torch.testing.assert_close(a.grad, reference.grad)


@pytest.mark.parametrize("price", [0.0, 0.3])
def test_shaped_value_at_zero_price_is_the_full_expression(price):
    torch.manual_seed(1)
    model = mbpo_model()
    z = torch.randn(6, OBS)
    a = torch.randn(6, ACT, requires_grad=True)
    value = model.shaped_value(z, a, price)
    (grad,) = torch.autograd.grad(value.sum(), a)
    q = model.critics(z, a)
    full = torch.min(q[0], q[1]) - price * torch.max(q[2], q[3])
    (full_grad,) = torch.autograd.grad(full.sum(), a)
    torch.testing.assert_close(value, full)
    torch.testing.assert_close(grad, full_grad)


def test_temperature_grad_is_the_losss_gradient():
    log_prob = torch.randn(9)
    log_temperature = torch.tensor(-1.2, requires_grad=True)
    loss = -(log_temperature * (log_prob + -3.0)).mean()  # SAC v2's temperature loss
    loss.backward()
    torch.testing.assert_close(temperature_grad(log_prob, -3.0), log_temperature.grad)


def test_an_old_checkpoint_resumes_with_the_same_critic_steps():
    """Separate critics with their Adam state, one more step of each: the stacked ensemble
    loaded from that checkpoint takes the same step."""
    torch.manual_seed(3)
    pairs, targets = [old_twin(), old_twin()], [old_twin(), old_twin()]
    params = [p for pair in pairs for p in pair.parameters()]  # the old learner's order
    old_opt = adam(params, 1e-2)
    z, a, y = torch.randn(8, OBS), torch.randn(8, ACT), torch.randn(4, 8)

    def loss(values):
        return 0.5 * (values - y).pow(2).mean(-1).sum()

    for _ in range(2):
        old_opt.zero_grad()
        loss(old_values(pairs, z, a)).backward()
        old_opt.step()
    model = mbpo_model()
    model.load_state_dict(old_state(model, *pairs, *targets))
    new_opt = adam(model.critics.parameters(), 1e-2)
    new_opt.load_state_dict(stack_old_critic_adam(old_opt.state_dict()))
    torch.testing.assert_close(model.critics_target(z, a), old_values(targets, z, a))
    for opt, values in ((old_opt, lambda: old_values(pairs, z, a)),
                        (new_opt, lambda: model.critics(z, a))):
        opt.zero_grad()
        loss(values()).backward()
        opt.step()
    torch.testing.assert_close(model.critics(z, a), old_values(pairs, z, a))
    assert stack_old_critic_adam(new_opt.state_dict())["state"].keys() == set(range(6))


def test_counterfactual_rows_repool_the_image_part_only():
    from wmcdt_cli.methods.mbpo_learn import MbpoLearner

    context = MethodContext(world={}, encoder={}, pretrain={}, selector={"name": "policy"},
                            budget=96, seed=0, gamma=0.99, runs_root=Path("/nonexistent"))
    agent = MbpoAgent(WorldParams(), context, hidden_dim=HIDDEN, prefill_steps=0)
    torch.manual_seed(0)
    agent.model = agent.new_model(SemanticEncoder(EncoderParams()))
    learner = MbpoLearner(agent, 0.99, 0)
    rng, n = np.random.default_rng(0), 300
    learner.real.add(z=rng.normal(size=(n, OBS)).astype(np.float32),
                     action=rng.uniform(-1, 1, (n, ACT)).astype(np.float32),
                     reward=rng.normal(size=n).astype(np.float32),
                     next_bits=np.full(n, 48, np.float32),
                     next_z=rng.normal(size=(n, OBS)).astype(np.float32),
                     done=np.zeros(n, np.float32), codes=rng.integers(0, 256, (n, 32)))
    batch = learner._batch()
    p = agent.params
    assert len(batch["z"]) == p.batch_size + p.counterfactual_batch
    assert all(len(v) == len(batch["z"]) for v in batch.values())
    counts = batch["z"][p.batch_size:, learner.pooled_dim - 1] * 32  # |B| / N, re-drawn
    assert torch.all(counts == counts.round()) and torch.all(counts <= 12)
    assert learner._sac(log=True)["train/q_loss"] > 0 and learner._sac(log=False) == {}
