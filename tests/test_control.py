"""Returns, the Dinkelbach price and the imagination actor-critic (paper Sec. IV-D)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from wmcdt_cli.control import (
    Actor,
    ControlParams,
    ImaginationAC,
    dinkelbach_price,
    discounted_return,
    gaussian_entropy,
    lambda_return,
    replay_lambda_return,
)
from wmcdt_cli.twin import RSSM, TwinParams

F64 = torch.float64


def t64(values) -> torch.Tensor:
    return torch.tensor(values, dtype=F64)


# ---- discounted_return -------------------------------------------------------------------------

def test_discounted_return_hand_example():
    """Σ γ^τ r_τ for r = (1, 2, 3), γ = 0.5: 1 + 1 + 0.75."""
    out = discounted_return(t64([1.0, 2.0, 3.0]), 0.5)
    assert out.shape == ()
    assert float(out) == pytest.approx(2.75)


def test_discounted_return_reduces_the_leading_axis_of_h_by_b():
    """(H, B) rewards give one return per column, each the scalar formula on that column."""
    rewards = t64([[1.0, 0.0, -1.0], [2.0, 1.0, 0.0], [4.0, 0.0, 3.0], [0.5, 2.0, 1.0]])
    gamma = 0.9
    out = discounted_return(rewards, gamma)
    assert out.shape == (3,)
    expected = [sum(gamma**k * float(rewards[k, b]) for k in range(4)) for b in range(3)]
    np.testing.assert_allclose(out.numpy(), expected, rtol=1e-12)


# ---- lambda_return -----------------------------------------------------------------------------

def test_lambda_one_is_the_bootstrapped_monte_carlo_return():
    """λ = 1, continues 1: R_τ = Σ_{k≥τ} γ^{k−τ} r_k + γ^{H−τ} V_H (the intermediate V unused)."""
    rewards, values, gamma = t64([1.0, -2.0, 3.0]), t64([9.0, 7.0, -5.0, 10.0]), 0.8
    out = lambda_return(rewards, values, torch.ones(3, dtype=F64), gamma, 1.0)
    h = 3
    expected = [sum(gamma ** (k - tau) * float(rewards[k]) for k in range(tau, h))
                + gamma ** (h - tau) * float(values[h]) for tau in range(h)]
    np.testing.assert_allclose(out.numpy(), expected, rtol=1e-12)
    assert float(out[0]) == pytest.approx(1 - 2 * 0.8 + 3 * 0.64 + 10 * 0.512)


def test_lambda_zero_is_the_one_step_td_target():
    """λ = 0: R_τ = r_τ + γ c_{τ+1} V(s_{τ+1})."""
    rewards, values = t64([1.0, 2.0, 3.0]), t64([0.0, 4.0, -1.0, 6.0])
    continues, gamma = t64([1.0, 0.5, 0.25]), 0.9
    out = lambda_return(rewards, values, continues, gamma, 0.0)
    expected = rewards + gamma * continues * values[1:]
    np.testing.assert_allclose(out.numpy(), expected.numpy(), rtol=1e-12)


def test_lambda_return_termination_cuts_the_bootstrap():
    """H = 2, c_1 = 0: R_0 = r_0 alone; R_1 = r_1 + γ c_2 V_2 (hand-computed)."""
    rewards, values = t64([1.0, 2.0]), t64([100.0, 50.0, 10.0])
    continues, gamma, lam = t64([0.0, 1.0]), 0.5, 0.7
    out = lambda_return(rewards, values, continues, gamma, lam)
    assert out.tolist() == pytest.approx([1.0, 2.0 + 0.5 * 10.0])
    # a terminal second step: R_1 = r_1, and R_0 = r_0 + γ((1−λ)V_1 + λ r_1)
    out = lambda_return(rewards, values, t64([1.0, 0.0]), gamma, lam)
    assert out.tolist() == pytest.approx([1.0 + 0.5 * (0.3 * 50.0 + 0.7 * 2.0), 2.0])


# ---- replay_lambda_return ----------------------------------------------------------------------

def test_replay_returns_inside_one_episode_are_the_imagined_recursion_on_real_slots():
    """No boundary in the window: R_t = lambda_return(r_{1..T−1}, V_{0..T−1}, c_{1..T−1})."""
    rewards, values = t64([0.0, 1.0, -2.0, 3.0]), t64([5.0, 4.0, -1.0, 6.0])
    continues, firsts, gamma, lam = t64([1.0, 1.0, 0.5, 1.0]), t64([1.0, 0, 0, 0]), 0.9, 0.7
    out, weight = replay_lambda_return(rewards, values, continues, firsts, gamma, lam)
    expected = lambda_return(rewards[1:], values, continues[1:], gamma, lam)
    np.testing.assert_allclose(out.numpy(), expected.numpy(), rtol=1e-12)
    assert weight.tolist() == [1.0, 1.0, 0.5]  # c_t: the first slot's f_0 does not matter


def test_replay_returns_stop_at_a_crash_and_restart_in_the_next_episode():
    """Slots 0–2 end in a crash at 2 (r = −10, c = 0); slot 3 opens the next episode.
    λ = 1 is the Monte-Carlo return inside the first episode; the terminal slot 2 carries no
    weight, and its R_2 = V_2 is never used: c_2 = 0 cuts the recursion before it."""
    rewards, values = t64([0.0, 1.0, -10.0, 0.0, 2.0]), t64([7.0, 7.0, 7.0, 3.0, 4.0])
    continues, firsts = t64([1.0, 1.0, 0.0, 1.0, 1.0]), t64([1.0, 0, 0, 1.0, 0])
    gamma = 0.5
    out, weight = replay_lambda_return(rewards, values, continues, firsts, gamma, 1.0)
    assert out.tolist() == pytest.approx([1.0 + 0.5 * -10.0, -10.0, 7.0, 2.0 + 0.5 * 4.0])
    assert weight.tolist() == [1.0, 1.0, 0.0, 1.0]


def test_replay_returns_bootstrap_a_time_limit_at_an_episode_boundary():
    """A truncated slot (c = 1) followed by a first slot: the slot before it bootstraps V."""
    rewards, values = t64([0.0, 1.0, 5.0]), t64([2.0, 8.0, 9.0])
    continues, firsts = t64([1.0, 1.0, 1.0]), t64([1.0, 0.0, 1.0])
    out, weight = replay_lambda_return(rewards, values, continues, firsts, 0.5, 0.3)
    assert out.tolist() == pytest.approx([1.0 + 0.5 * 8.0, 8.0])
    assert weight.tolist() == [1.0, 0.0]
    with pytest.raises(ValueError, match="one shape"):
        replay_lambda_return(rewards, values[:2], continues, firsts, 0.5, 0.3)


def test_lambda_return_rejects_wrong_lengths():
    """values must have H+1 entries and continues H."""
    rewards = torch.zeros(3)
    with pytest.raises(ValueError, match="H\\+1"):
        lambda_return(rewards, torch.zeros(3), torch.ones(3), 0.9, 0.95)
    with pytest.raises(ValueError):
        lambda_return(rewards, torch.zeros(4), torch.ones(4), 0.9, 0.95)
    with pytest.raises(ValueError):
        lambda_return(rewards, torch.zeros(5), torch.ones(3), 0.9, 0.95)


@settings(max_examples=100, deadline=None)
@given(h=st.integers(1, 6), batch=st.integers(1, 3), gamma=st.floats(0.0, 1.0),
       lam=st.floats(0.0, 1.0), seed=st.integers(0, 2**31 - 1))
def test_lambda_return_matches_the_forward_formula(h, batch, gamma, lam, seed):
    """Each R_τ satisfies r_τ + γ c_{τ+1}((1−λ)V_{τ+1} + λ R_{τ+1}), R_H = V_H, and equals the
    unrolled sum Σ_{k≥τ} (Π_{j=τ}^{k−1} γλc_{j+1}) (r_k + γ(1−λ)c_{k+1}V_{k+1}) + (Π γλc) V_H."""
    rng = np.random.default_rng(seed)
    r = rng.normal(size=(h, batch))
    v = rng.normal(size=(h + 1, batch))
    c = rng.uniform(0, 1, size=(h, batch))
    c[rng.random((h, batch)) < 0.2] = 0.0  # some terminations
    out = lambda_return(t64(r), t64(v), t64(c), gamma, lam).numpy()
    assert out.shape == (h, batch)
    nxt = np.concatenate([out[1:], v[-1:]])
    np.testing.assert_allclose(out, r + gamma * c * ((1 - lam) * v[1:] + lam * nxt), atol=1e-10)
    for tau in range(h):
        total, weight = np.zeros(batch), np.ones(batch)
        for k in range(tau, h):
            total += weight * (r[k] + gamma * (1 - lam) * c[k] * v[k + 1])
            weight = weight * gamma * lam * c[k]
        total += weight * v[h]
        np.testing.assert_allclose(out[tau], total, atol=1e-10)


# ---- dinkelbach_price --------------------------------------------------------------------------

def test_dinkelbach_price_is_mean_return_over_mean_bits():
    """α = max(0, mean R / (mean C + ε))."""
    price = dinkelbach_price([2.0, 4.0], [100.0, 300.0])
    assert price == pytest.approx(3.0 / (200.0 + 1e-6), rel=1e-12)
    assert dinkelbach_price([1.0], [0.0], eps=0.5) == pytest.approx(2.0)
    assert isinstance(price, float)


def test_dinkelbach_price_is_zero_for_negative_returns():
    """A negative mean return clamps the price to 0."""
    assert dinkelbach_price([-3.0, 1.0], [10.0, 20.0]) == 0.0
    assert dinkelbach_price(np.array([-0.1]), np.array([5.0])) == 0.0


def test_dinkelbach_price_needs_an_episode():
    with pytest.raises(ValueError, match="episode"):
        dinkelbach_price([], [])


# ---- Actor and entropy -------------------------------------------------------------------------

def _actor(feature_dim=12, action_dim=3):
    torch.manual_seed(0)
    return Actor(feature_dim, action_dim, ControlParams(hidden_dim=16))


def test_actor_actions_lie_in_the_open_unit_box():
    """a = tanh(μ + σε) ∈ (−1, 1) and σ ∈ [min_std, max_std]."""
    actor = _actor()
    feats = torch.randn(256, 12)
    action, std = actor.action(feats)
    assert action.shape == (256, 3) and std.shape == (256, 3)
    assert bool((action.abs() < 1).all())
    assert bool((std >= 0.1 - 1e-7).all()) and bool((std <= 1.0 + 1e-7).all())


def test_actor_deterministic_mode_is_tanh_of_the_mean():
    actor = _actor()
    feats = torch.randn(8, 12)
    mean, std = actor(feats)
    action, std_out = actor.action(feats, deterministic=True)
    torch.testing.assert_close(action, torch.tanh(mean))
    torch.testing.assert_close(std_out, std)


def test_actor_same_noise_gives_the_same_action():
    """Reparameterised: ε given → a = tanh(μ + σε) exactly; different ε → different action."""
    actor = _actor()
    feats = torch.randn(8, 12)
    noise = torch.randn(8, 3)
    a1, _ = actor.action(feats, noise)
    a2, _ = actor.action(feats, noise.clone())
    torch.testing.assert_close(a1, a2, rtol=0, atol=0)
    mean, std = actor(feats)
    torch.testing.assert_close(a1, torch.tanh(mean + std * noise))
    a3, _ = actor.action(feats, noise + 1.0)
    assert not torch.allclose(a1, a3)


def test_gaussian_entropy_closed_form():
    """Σ_d 0.5 log(2πe σ_d²), and the same as torch's Normal entropy."""
    std = torch.tensor([[0.1, 0.5, 2.0], [1.0, 1.0, 1.0]], dtype=F64)
    out = gaussian_entropy(std)
    expected = (0.5 * torch.log(2 * math.pi * math.e * std**2)).sum(-1)
    torch.testing.assert_close(out, expected)
    torch.testing.assert_close(out, torch.distributions.Normal(0.0, std).entropy().sum(-1))


# ---- ImaginationAC -----------------------------------------------------------------------------

def _setup():
    torch.manual_seed(0)
    twin = RSSM(TwinParams(deter_dim=16, stoch_dim=4, hidden_dim=16), num_tokens=8, token_dim=8,
                action_dim=3)
    ac = ImaginationAC(twin.params.feature_dim, 3, ControlParams(horizon=3, hidden_dim=16))
    batch = 5
    tokens, received = torch.randn(batch, 8, 8), (torch.rand(batch, 8) < 0.5).float()
    start, _, _ = twin.filter(twin.initial(batch), torch.zeros(batch, 3), tokens, received)
    return twin, ac, start, torch.ones(batch)


def _bits(features: torch.Tensor) -> torch.Tensor:
    return torch.full(features.shape[:-1], 5.0)


def test_imagination_losses_are_finite_and_train_the_actor():
    """Finite actor and critic losses; the actor loss reaches every actor parameter, the critic
    loss the critic and not the actor."""
    twin, ac, start, cont = _setup()
    actor_loss, critic_loss, metrics = ac.losses(twin, start, cont, 0.99, 0.01, _bits)
    assert actor_loss.shape == () and critic_loss.shape == ()
    assert torch.isfinite(actor_loss) and torch.isfinite(critic_loss)
    assert all(math.isfinite(v) for v in metrics.values())
    assert metrics["control/imagined_bits"] == pytest.approx(5.0)
    actor_loss.backward(retain_graph=True)
    grads = [p.grad for p in ac.actor.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert sum(float(g.abs().sum()) for g in grads) > 0
    assert all(p.grad is None for p in ac.slow_critic.parameters())
    ac.zero_grad(set_to_none=True)
    critic_loss.backward()
    assert all(p.grad is None for p in ac.actor.parameters())
    assert any(p.grad is not None and float(p.grad.abs().sum()) > 0
               for p in ac.critic.parameters())


def test_imagination_bit_price_lowers_the_lambda_return():
    """Same noise (seeded), α > 0 and constant ℓ: the λ-return of r̂ − αℓ is lower than with α = 0,
    by α ℓ times the discounted continuation mass (> 0); the imagined reward is unchanged."""
    twin, ac, start, cont = _setup()
    torch.manual_seed(123)
    _, _, free = ac.losses(twin, start, cont, 0.99, 0.0, _bits)
    torch.manual_seed(123)
    _, _, priced = ac.losses(twin, start, cont, 0.99, 0.1, _bits)
    assert priced["control/imagined_reward"] == pytest.approx(free["control/imagined_reward"])
    drop = free["control/lambda_return"] - priced["control/lambda_return"]
    assert 0.1 * 5.0 - 1e-5 <= drop <= 0.1 * 5.0 * 3 + 1e-5  # αℓ Σ_k (γλc)^k, 1..H terms
