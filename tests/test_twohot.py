"""Symlog two-hot regression (``twin.twohot``) and the twin's ``reward_head=twohot``."""

from __future__ import annotations

import pytest
import torch

from wmcdt_cli.twin import RSSM, TwinParams, twin_loss
from wmcdt_cli.twin.twohot import (
    symexp,
    symlog,
    symlog_bins,
    two_hot,
    two_hot_loss,
    two_hot_mean,
)

BINS = symlog_bins(41, 3.0)


def test_symlog_and_symexp_are_inverse_and_odd():
    x = torch.tensor([-50.0, -10.0, -1.0, -0.01, 0.0, 0.3, 10.0, 1e3], dtype=torch.float64)
    assert torch.allclose(symexp(symlog(x)), x, rtol=1e-12)
    assert torch.equal(symlog(-x), -symlog(x))
    assert symlog(torch.tensor(10.0)).item() == pytest.approx(2.397895, abs=1e-6)  # ln 11


def test_bins_are_symmetric_evenly_spaced_in_symlog_and_hold_zero():
    assert torch.equal(BINS, -BINS.flip(0)) and BINS[20].item() == 0.0
    steps = symlog(BINS.double()).diff()
    assert torch.allclose(steps, torch.full_like(steps, 6.0 / 40), atol=1e-6)
    assert BINS[-1].item() == pytest.approx(symexp(torch.tensor(3.0)).item(), rel=1e-6)


def test_two_hot_puts_the_target_on_its_two_neighbours_with_the_right_mean():
    y = torch.tensor([-10.0, -0.3, 0.0, 0.05, 1.7, 10.0])
    weights = two_hot(y, BINS)
    assert torch.allclose(weights.sum(-1), torch.ones(6))
    assert ((weights > 0).sum(-1) <= 2).all()
    assert torch.allclose(weights @ BINS, y, atol=1e-5)  # Σ w_k b_k = y inside the bins
    assert weights[2, 20].item() == 1.0  # a target on a bin is one-hot


def test_targets_outside_the_bins_go_to_the_end_bins():
    weights = two_hot(torch.tensor([-100.0, 100.0]), BINS)
    assert weights[0, 0].item() == 1.0 and weights[1, -1].item() == 1.0


def test_the_loss_is_least_at_the_two_hot_and_its_mean_is_the_target():
    y = torch.tensor([3.3])
    target = two_hot(y, BINS)
    best = target.clamp(min=1e-12).log()  # logits whose softmax is the two-hot itself
    assert two_hot_mean(best, BINS).item() == pytest.approx(3.3, abs=1e-4)
    entropy = -(target * target.clamp(min=1e-12).log()).sum()
    assert two_hot_loss(best, y, BINS).item() == pytest.approx(entropy.item(), abs=1e-5)
    for other in (torch.zeros(1, 41), torch.randn(1, 41)):
        assert two_hot_loss(other, y, BINS).item() > two_hot_loss(best, y, BINS).item()


def test_the_twins_two_hot_head_starts_at_zero_and_learns_a_rare_event():
    """A head that sees a −10 event in 2 % of its rows predicts it there after training: the
    cross-entropy gives the event row the weight of any other row."""
    torch.manual_seed(0)
    params = TwinParams(deter_dim=16, stoch_dim=4, hidden_dim=32, reward_head="twohot")
    twin = RSSM(params, num_tokens=4, token_dim=8, action_dim=3)
    features = torch.randn(500, params.feature_dim)
    event = torch.zeros(500, dtype=torch.bool)
    event[::50] = True
    target = torch.where(event, torch.tensor(-10.0), 0.1 * features[:, 0].tanh())
    assert twin.reward(features).abs().max() < 1e-5  # uniform over symmetric bins
    optimizer = torch.optim.Adam(twin.reward_head.parameters(), lr=3e-3)
    for _ in range(400):
        loss = twin.reward_loss(features, target).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        predicted = twin.reward(features)
    assert (predicted[event] < -8).all() and (predicted[~event].abs() < 1).all()


def test_twin_loss_trains_with_the_two_hot_head():
    torch.manual_seed(0)
    params = TwinParams(deter_dim=16, stoch_dim=4, hidden_dim=16, reward_head="twohot")
    twin = RSSM(params, num_tokens=4, token_dim=8, action_dim=3)
    b, t = 2, 5
    full = torch.randn(b, t, 4, 8)
    first = torch.zeros(b, t, dtype=torch.bool)
    first[:, 0] = True
    batch = {"tokens": full, "received": torch.ones(b, t, 4), "full": full,
             "prev_action": torch.zeros(b, t, 3), "reward_in": torch.tensor([[0.0, 0.1, 0.2, 0.0,
                                                                               -10.0]] * b),
             "cont": torch.ones(b, t), "first": first}
    loss, metrics, _ = twin_loss(twin, batch)
    assert torch.isfinite(loss)
    assert metrics["twin/reward"] == pytest.approx(torch.log(torch.tensor(41.0)).item(), rel=1e-5)
    loss.backward()
    assert twin.reward_head[-1].weight.grad.abs().sum() > 0


def test_bad_reward_head_settings_are_refused():
    with pytest.raises(ValueError, match="reward_head"):
        TwinParams(reward_head="l1")
    with pytest.raises(ValueError, match="reward_bins"):
        TwinParams(reward_bins=2)


# ---- the terminal-event head (twin.events) ------------------------------------------------------

def test_event_classes_and_the_balanced_loss_weigh_each_present_class_alike():
    from wmcdt_cli.twin.events import balanced_cross_entropy, event_classes

    reward = torch.tensor([0.1, -10.0, 0.0, 10.5, -0.5, 0.2])
    assert event_classes(reward).tolist() == [0, 1, 0, 2, 0, 0]
    logits = torch.randn(6, 3)
    valid = torch.tensor([True, True, True, True, True, False])
    per = torch.nn.functional.cross_entropy(logits, event_classes(reward), reduction="none")
    expected = (per[[0, 2, 4]].mean() + per[1] + per[3]) / 3  # slot 5 is not valid
    assert balanced_cross_entropy(logits, event_classes(reward), valid).item() == \
        pytest.approx(expected.item())


def test_the_mixture_undoes_the_balanced_prior_and_uses_the_event_means():
    from wmcdt_cli.twin.events import EventHead

    head = EventHead(torch.nn.Identity())
    head.frequency.copy_(torch.tensor([0.9, 0.05, 0.05]))
    logits = torch.zeros(1, 3)  # balanced softmax uniform: p(e | s) is the prior itself
    assert torch.allclose(head.probabilities(logits), head.frequency[None])
    plain = torch.tensor([1.0])
    expected = 0.9 * 1.0 + 0.05 * -10.0 + 0.05 * 10.0
    assert head.mixture(logits, plain).item() == pytest.approx(expected)
    head.track(torch.tensor([-12.0, 0.0, 0.0, 0.0]), torch.ones(4, dtype=torch.bool))
    assert head.mean_reward[1].item() == pytest.approx(0.99 * -10.0 + 0.01 * -12.0)
    assert head.mean_reward[2].item() == 10.0  # no success seen: unchanged
    assert head.frequency.tolist() == pytest.approx([0.99 * 0.9 + 0.01 * 0.75,
                                                     0.99 * 0.05 + 0.01 * 0.25, 0.99 * 0.05])


def test_twin_loss_with_the_event_head_fits_the_reward_head_on_event_free_slots():
    torch.manual_seed(0)
    params = TwinParams(deter_dim=16, stoch_dim=4, hidden_dim=16, event_head=True)
    twin = RSSM(params, num_tokens=4, token_dim=8, action_dim=3)
    full = torch.randn(2, 5, 4, 8)
    first = torch.zeros(2, 5, dtype=torch.bool)
    first[:, 0] = True
    reward = torch.tensor([[0.0, 0.1, 0.2, 0.0, -10.0]] * 2)
    batch = {"tokens": full, "received": torch.ones(2, 5, 4), "full": full,
             "prev_action": torch.zeros(2, 5, 3), "reward_in": reward,
             "cont": torch.ones(2, 5), "first": first}
    loss, metrics, (states, _) = twin_loss(twin, batch)
    feats = torch.stack([s.features() for s in states], 1)
    fitted = (twin.reward_head(feats).squeeze(-1) - reward).pow(2)[:, 1:4].mean()
    assert metrics["twin/reward"] == pytest.approx(fitted.item(), rel=1e-5)  # −10 left out
    assert "twin/events" in metrics
    loss.backward()
    assert twin.event_head.net[-1].weight.grad.abs().sum() > 0
