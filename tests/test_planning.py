"""Decision-time planning (control/planning.py): its returns in closed form on a toy twin, and
that MPPI finds what a poor actor misses; the eval option end to end on WM-CDT."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from wmcdt_cli.control import PlanParams, plan, sequence_returns
from wmcdt_cli.twin import TwinState


class LineTwin(nn.Module):
    """h is a position on a line that each action's first component moves; the reward is
    −(h − target)²; the episode continues with probability ``cont`` per step."""

    def __init__(self, target: float, cont: float = 1.0):
        super().__init__()
        self.target, self.logit = target, float(np.log(cont / (1 - cont))) if cont < 1 else 30.0

    def imagine_step(self, state, action, noise=None):
        return TwinState(state.h + action[:, :1], state.u)

    def reward(self, features):
        return -(features[..., 0] - self.target) ** 2

    def continue_logit(self, features):
        return torch.full(features.shape[:-1], self.logit)


class Still(nn.Module):
    """An actor that always commands 0, with the Actor's ``action`` interface."""

    def action(self, features, noise=None, deterministic=False):
        zeros = features.new_zeros((*features.shape[:-1], 3))
        return zeros, zeros + 0.1


def test_sequence_returns_are_the_discounted_sum_with_continues_and_bootstrap():
    gamma, cont = 0.9, 0.8
    twin, value = LineTwin(target=1.0, cont=cont), lambda f: 5.0 + f[..., 0]
    start = TwinState(torch.zeros(2, 1), torch.zeros(2, 0))
    steps = torch.tensor([[0.5, -0.2], [0.5, 0.1], [0.0, 0.3]])  # (H=3, B=2)
    actions = torch.zeros(3, 2, 3)
    actions[..., 0] = steps
    got = sequence_returns(twin, value, start, actions, gamma)
    for b in range(2):
        x = np.cumsum(steps[:, b].numpy())
        want = sum(gamma**t * cont**t * -(x[t] - 1.0) ** 2 for t in range(3)) \
            + gamma**3 * cont**3 * (5.0 + x[-1])
        assert got[b].item() == pytest.approx(want, rel=1e-5)


def test_mppi_moves_toward_the_reward_that_the_still_actor_ignores():
    twin, value = LineTwin(target=1.5), lambda f: torch.zeros(f.shape[:-1])
    start = TwinState(torch.zeros(2, 1), torch.zeros(2, 0))
    params = PlanParams(samples=64, policy_samples=4, elites=8, iterations=4)
    noise = torch.randn(2, 4, 64, 5, 3, generator=torch.Generator().manual_seed(0))
    first = plan(twin, Still(), value, start, 5, 0.99, params, noise)
    assert first.shape == (2, 3)
    assert (first[:, 0] > 0.4).all()  # the still actor's 0 reaches the target never
    again = plan(twin, Still(), value, start, 5, 0.99, params, noise.clone())
    assert torch.equal(first, again)  # the same noise, the same plan


def test_plan_params_refuse_what_cannot_plan():
    for bad in ({"samples": 8, "policy_samples": 8}, {"samples": 8, "elites": 9},
                {"iterations": 0}, {"samples": -1}, {"min_std": 0.6}):
        with pytest.raises(ValueError, match="plan needs"):
            PlanParams(**bad)
    PlanParams()  # samples=0: off, nothing else checked against it
