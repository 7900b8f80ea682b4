"""The RSSM digital twin: variants, set encoder, training masks, KL terms and filtering."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from wmcdt_cli.twin import (
    RSSM,
    VARIANTS,
    Gaussian,
    SetEncoder,
    TwinParams,
    TwinState,
    kl_terms,
    observe,
    training_masks,
    twin_loss,
    twin_params_from_dict,
)

B, T, N, D, A = 3, 5, 8, 8, 3


def _twin(variant: str = "rssm", seed: int = 0) -> RSSM:
    torch.manual_seed(seed)
    params = TwinParams(variant=variant, deter_dim=16, stoch_dim=4, hidden_dim=16)
    return RSSM(params, num_tokens=N, token_dim=D, action_dim=A)


def _batch(seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    full = torch.randn(B, T, N, D, generator=g)
    received = (torch.rand(B, T, N, generator=g) < 0.5).float()
    first = torch.zeros(B, T, dtype=torch.bool)
    first[:, 0] = True
    first[1, 3] = True  # a new episode inside a window
    cont = torch.ones(B, T)
    cont[1, 2] = 0.0  # the slot before the reset is terminal
    return {"tokens": full * received.unsqueeze(-1), "received": received, "full": full,
            "prev_action": torch.rand(B, T, A, generator=g) * 2 - 1,
            "reward_in": torch.randn(B, T, generator=g), "cont": cont, "first": first}


# ---- variants ----------------------------------------------------------------------------------

@pytest.mark.parametrize("variant", list(VARIANTS))
def test_every_variant_trains(variant):
    """twin_loss is a finite scalar whose backward reaches the set encoder and the heads, and the
    returned states have the advertised feature width."""
    twin = _twin(variant)
    loss, metrics, (states, before) = twin_loss(twin, _batch())
    assert loss.shape == () and torch.isfinite(loss)
    assert all(np.isfinite(v) for v in metrics.values())
    assert ("twin/kl" in metrics) == (twin.params.latent != "none")
    loss.backward()
    for module in (twin.set_encoder, twin.decoder, twin.reward_head, twin.continue_head):
        grads = [p.grad for p in module.parameters()]
        assert all(g is not None and torch.isfinite(g).all() for g in grads)
        assert sum(float(g.abs().sum()) for g in grads) > 0
    assert len(states) == T and len(before) == T
    assert states[0].features().shape == (B, twin.params.feature_dim)
    state, action = before[0]
    assert state.features().shape == (B, twin.params.feature_dim) and action.shape == (B, A)


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_feature_dim_matches_state_features(variant):
    """feature_dim = deter + stoch (deter alone without a latent), initial and imagined alike."""
    twin = _twin(variant)
    p = twin.params
    assert p.feature_dim == p.deter_dim + (0 if p.latent == "none" else p.stoch_dim)
    state = twin.imagine_step(twin.initial(2), torch.zeros(2, A))
    assert twin.initial(2).features().shape == (2, p.feature_dim)
    assert state.features().shape == (2, p.feature_dim)


def test_deterministic_latent_ignores_noise():
    """The deterministic variant's u_t is the posterior mean whatever the noise."""
    twin = _twin("deterministic")
    tokens, received = torch.randn(2, N, D), torch.ones(2, N)
    s1, _, post = twin.filter(twin.initial(2), torch.zeros(2, A), tokens, received,
                              torch.randn(2, 4))
    s2, _, _ = twin.filter(twin.initial(2), torch.zeros(2, A), tokens, received,
                           torch.randn(2, 4))
    torch.testing.assert_close(s1.u, s2.u)
    torch.testing.assert_close(s1.u, post.mean)


# ---- set encoder -------------------------------------------------------------------------------

def _encoder() -> SetEncoder:
    torch.manual_seed(1)
    return SetEncoder(D, 16)


def test_set_encoder_is_permutation_invariant():
    """Permuting token positions together with the mask leaves the embedding unchanged."""
    enc = _encoder()
    tokens, received = torch.randn(4, N, D), (torch.rand(4, N) < 0.6).float()
    received[0] = 1.0
    perm = torch.randperm(N)
    out = enc(tokens, received)
    torch.testing.assert_close(enc(tokens[:, perm], received[:, perm]), out)
    # a permutation of the tokens alone (mask fixed) does change it: the test can fail
    assert not torch.allclose(enc(tokens[:, perm], received), out)


def test_set_encoder_ignores_unreceived_values():
    """Values at positions whose mask is 0 do not affect the embedding."""
    enc = _encoder()
    tokens, received = torch.randn(4, N, D), (torch.rand(4, N) < 0.5).float()
    received[:, 0], received[:, 1] = 1.0, 0.0
    noisy = torch.where(received.unsqueeze(-1) > 0, tokens, 100 * torch.randn(4, N, D))
    torch.testing.assert_close(enc(noisy, received), enc(tokens, received))
    changed = tokens.clone()
    changed[:, 0] += 1.0  # a received position does matter
    assert not torch.allclose(enc(changed, received), enc(tokens, received))


def test_set_encoder_pools_over_the_received_tokens_only():
    """The embedding is out([masked mean, masked max, |B|/N]) of the per-token MLP: the max runs
    over the received tokens alone, even where all their features are negative."""
    enc = _encoder()
    tokens, received = torch.randn(6, N, D), (torch.rand(6, N) < 0.4).float()
    received[:, 0] = 1.0
    x = enc.token(tokens)
    rows = []
    for b in range(6):
        sent = x[b, received[b] > 0]
        rows.append(torch.cat([sent.mean(0), sent.amax(0), received[b].sum(0, keepdim=True) / N]))
    torch.testing.assert_close(enc(tokens, received), enc.out(torch.stack(rows)))


def test_set_encoder_accepts_the_empty_set():
    """No token received: a finite embedding, independent of the token values."""
    enc = _encoder()
    empty = torch.zeros(3, N)
    out = enc(torch.randn(3, N, D), empty)
    assert out.shape == (3, 16) and torch.isfinite(out).all()
    torch.testing.assert_close(out, enc(torch.randn(3, N, D), empty))


# ---- training masks ----------------------------------------------------------------------------

def test_training_masks_fraction_zero_is_identity():
    rng = np.random.default_rng(0)
    received = (rng.random((6, 4, N)) < 0.5).astype(np.int8)
    out = training_masks(received, np.random.default_rng(1), 0.0)
    assert out.shape == received.shape and out.dtype == received.dtype
    np.testing.assert_array_equal(out, received)


def test_training_masks_fraction_one_covers_all_subset_sizes():
    """Every mask is replaced by a 0/1 subset whose size ranges over 0..N across draws."""
    received = np.ones((50, 40, N), np.int8)
    out = training_masks(received, np.random.default_rng(2), 1.0)
    assert out.shape == received.shape and out.dtype == received.dtype
    assert set(np.unique(out)) <= {0, 1}
    sizes = out.sum(-1)
    assert set(np.unique(sizes)) == set(range(N + 1))
    # uniform on 0..N: every size near 1/(N+1) of the 2000 draws, and not all full sets
    counts = np.bincount(sizes.ravel(), minlength=N + 1)
    assert counts.min() > 2000 / (N + 1) * 0.6


def test_training_masks_partial_fraction_keeps_the_rest():
    """With 0 < fraction < 1 some masks are swapped and the others are exactly the input."""
    received = np.ones((4000, N), np.float32)
    out = training_masks(received, np.random.default_rng(3), 0.5)
    swapped = (out != received).any(-1)
    assert 0.3 < swapped.mean() < 0.5  # half are redrawn, 1/(N+1) of those redraw the full set


# ---- KL terms ----------------------------------------------------------------------------------

def test_kl_terms_equal_distributions():
    """KL(q‖p) = 0 is clamped to free_nats (stochastic); the deterministic error is exactly 0."""
    g = Gaussian(torch.randn(5, 4), torch.rand(5, 4) + 0.1)
    same = Gaussian(g.mean.clone(), g.std.clone())
    dyn, rep = kl_terms(g, same, 1.0, True)
    assert dyn.shape == (5,) and rep.shape == (5,)
    torch.testing.assert_close(dyn, torch.ones(5))
    torch.testing.assert_close(rep, torch.ones(5))
    dyn, rep = kl_terms(g, same, 1.0, False)
    assert torch.equal(dyn, torch.zeros(5)) and torch.equal(rep, torch.zeros(5))


def test_kl_terms_above_free_nats_are_the_closed_form():
    """Far-apart Gaussians: the unclamped sum of per-dimension KLs; dyn trains only the prior."""
    prior = Gaussian(torch.zeros(2, 3, requires_grad=True), torch.ones(2, 3))
    post = Gaussian(torch.full((2, 3), 3.0, requires_grad=True), torch.ones(2, 3))
    dyn, rep = kl_terms(prior, post, 1.0, True)
    torch.testing.assert_close(dyn, torch.full((2,), 3 * 4.5))
    torch.testing.assert_close(rep, torch.full((2,), 3 * 4.5))
    dyn.sum().backward()
    assert post.mean.grad is None and prior.mean.grad is not None


# ---- observe -----------------------------------------------------------------------------------

def test_observe_first_resets_the_state():
    """The posterior at a slot with first=True (and after it) does not depend on earlier slots;
    without the reset it does."""
    twin = _twin("rssm")
    batch = _batch(5)
    first = torch.zeros(B, T, dtype=torch.bool)
    first[:, 0] = True
    first[:, 2] = True
    noise = torch.randn(B, T, 4)
    changed = {k: v.clone() for k, v in batch.items()}
    changed["tokens"][:, :2] = torch.randn(B, 2, N, D)
    changed["received"][:, :2] = 1.0
    changed["prev_action"][:, :3] = torch.rand(B, 3, A)  # a_{t-1} at the reset slot is dropped

    def run(b, f):
        return observe(twin, b["tokens"], b["received"], b["prev_action"], f, noise)

    states, _, posts, before = run(batch, first)
    states2, _, posts2, before2 = run(changed, first)
    for t in (2, 3, 4):
        torch.testing.assert_close(posts[t].mean, posts2[t].mean)
        torch.testing.assert_close(posts[t].std, posts2[t].std)
        torch.testing.assert_close(states[t].features(), states2[t].features())
    state, action = before[2]
    assert torch.equal(state.h, torch.zeros_like(state.h)) and torch.equal(action,
                                                                           torch.zeros(B, A))
    assert not torch.allclose(posts[1].mean, posts2[1].mean)
    no_reset = first.clone()
    no_reset[:, 2] = False
    _, _, posts3, _ = run(batch, no_reset)
    _, _, posts4, _ = run(changed, no_reset)
    assert not torch.allclose(posts3[2].mean, posts4[2].mean)


# ---- params ------------------------------------------------------------------------------------

def test_twin_params_from_dict():
    """Unknown keys and unknown variants are rejected; ``name`` selects the variant."""
    params = twin_params_from_dict({"name": "deterministic", "deter_dim": 8})
    assert params.variant == "deterministic" and params.deter_dim == 8
    assert twin_params_from_dict({"name": "twin", "variant": "one_step"}).sequence_length == 2
    with pytest.raises(ValueError, match="no parameter"):
        twin_params_from_dict({"deter_dim": 8, "width": 3})
    with pytest.raises(ValueError, match="variant"):
        twin_params_from_dict({"variant": "transformer"})
    with pytest.raises(ValueError, match="variant"):
        twin_params_from_dict({"name": "transformer"})


def test_overshooting_fits_the_reward_head_on_imagined_states_inside_one_episode():
    """K = 1: the reward head's squared error on the state imagined one prior step from each
    posterior state with the replayed action, against the next slot's reward; a pair that
    crosses an episode start is left out, and the gradient reaches the dynamics."""
    from wmcdt_cli.twin.losses import overshoot_loss

    twin, batch = _twin("deterministic"), _batch()  # a deterministic prior: no sampling noise
    states, *_ = observe(twin, batch["tokens"], batch["received"], batch["prev_action"],
                         batch["first"])
    expected, count = 0.0, 0
    for b in range(B):
        for t in range(T - 1):
            if batch["first"][b, t + 1]:
                continue  # slot t + 1 starts an episode: no imagined step into it
            state = TwinState(states[t].h[b:b + 1], states[t].u[b:b + 1])
            ahead = twin.imagine_step(state, batch["prev_action"][b:b + 1, t + 1])
            error = twin.reward(ahead.features()).detach() - batch["reward_in"][b, t + 1]
            expected += float(error.pow(2))
            count += 1
    loss = overshoot_loss(twin, states, batch, 1)
    assert loss.item() == pytest.approx(expected / count, rel=1e-5)
    changed = {**batch, "reward_in": batch["reward_in"].clone()}
    changed["reward_in"][1, 3] = 1e3  # the start of sequence 1's second episode
    assert overshoot_loss(twin, states, changed, 1).item() == pytest.approx(loss.item())
    loss.backward()
    assert twin.step_in[0].weight.grad.abs().sum() > 0


def test_the_twin_loss_adds_the_overshooting_term_only_when_asked():
    torch.manual_seed(0)
    params = TwinParams(deter_dim=16, stoch_dim=4, hidden_dim=16, overshoot=3)
    twin = RSSM(params, num_tokens=N, token_dim=D, action_dim=A)
    _, metrics, _ = twin_loss(twin, _batch())
    assert metrics["twin/overshoot"] > 0
    _, metrics, _ = twin_loss(_twin(), _batch())
    assert "twin/overshoot" not in metrics
    with pytest.raises(ValueError, match="overshoot"):
        TwinParams(overshoot=-1)


def test_the_predicted_packet_is_the_most_probable_code_per_position_and_the_header():
    import torch

    from wmcdt_cli.twin import RSSM, TwinParams

    torch.manual_seed(0)
    twin = RSSM(TwinParams(deter_dim=16, stoch_dim=4, hidden_dim=16, decoder="code"),
                num_tokens=33, token_dim=8, action_dim=3, codebook_size=16, image_tokens=32)
    codebook, positions = torch.randn(16, 8), torch.randn(32, 8)
    features = torch.randn(5, twin.params.feature_dim)
    packet = twin.predicted_packet(features, codebook, positions)
    best = twin.code_logits(features).argmax(-1)
    torch.testing.assert_close(packet[:, :32], codebook[best] + positions, rtol=0, atol=0)
    torch.testing.assert_close(packet[:, 32:], twin.decode(features, codebook, positions)[:, 32:])
