"""Semantic encoder (wmcdt_cli.semantics): VQ, L_enc on real world data, scores, coding."""

from __future__ import annotations

import heapq

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from wmcdt_cli.semantics import (
    EncoderParams,
    SemanticEncoder,
    VectorQuantizer,
    collect_exploration_data,
    confidence,
    encoder_loss,
    encoder_params_from_dict,
    entropy_bits,
    entropy_code_lengths,
    evaluate_encoder,
    expected_length,
    load_encoder,
    make_batch,
    monte_carlo_returns,
    nearest_codes,
    saliency,
    save_encoder,
    smoothed_probabilities,
    split_by_episode,
    token_bits,
    train_encoder,
)
from wmcdt_cli.world import UAVWorldEnv

# A tiny encoder (4 × 8 image, 1 × 2 tokens of 4 dims) for exact gradient checks.
TINY = dict(
    image_height_px=4,
    image_width_px=8,
    grid_rows=1,
    grid_cols=2,
    cnn_channels=(6,),
    cnn_patch_sizes=(4,),
    token_dim=4,
    codebook_size=4,
    hidden_dim=8,
)


def random_obs(batch: int, params: EncoderParams, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    shape = (batch, params.image_height_px, params.image_width_px, 3)
    image = torch.randint(0, 256, shape, generator=g, dtype=torch.uint8)
    return image, torch.randn(batch, params.proprio_dim, generator=g) * 5


@pytest.fixture(scope="module")
def world_data():
    """~2,500 exploration transitions of the real world, split by episode (train, held-out)."""
    data = collect_exploration_data(UAVWorldEnv(), 2500, seed=0)
    return split_by_episode(data, held_out_fraction=0.2, seed=0)


# ---- parameters --------------------------------------------------------------------------------


def test_params_validate_and_name_the_field():
    p = EncoderParams()
    assert (p.num_tokens, p.token_dim, p.code_bits) == (32, 64, 8)
    for bad, field in [
        ({"value_weight": 1.0}, "value_weight"),
        ({"variant": "vae"}, "variant"),
        ({"cnn_patch_sizes": (4, 4)}, "cnn_patch_sizes"),
        ({"proprio_scale": (1.0,)}, "proprio_scale"),
        ({"ema_decay": 1.0}, "ema_decay"),
    ]:
        with pytest.raises(ValueError, match=field):
            EncoderParams(**bad)


def test_params_from_dict_rejects_unknown_keys_and_tuples_lists():
    p = encoder_params_from_dict({"name": "td", "cnn_channels": [16, 64], "variant": "no_td"})
    assert p.cnn_channels == (16, 64) and p.variant == "no_td"
    with pytest.raises(ValueError, match="bogus.*tokens|tokens.*bogus"):
        encoder_params_from_dict({"bogus": 1, "tokens": 3})


# ---- encoder and quantiser -------------------------------------------------------------------


def test_shapes_codes_and_bounded_tokens():
    torch.manual_seed(0)
    model = SemanticEncoder().eval()
    image, proprio = random_obs(5, model.params)
    z_e = model.encode(image, proprio)
    q = model(image, proprio)
    assert z_e.shape == q.z_q.shape == (5, 32, 64)
    assert q.codes.shape == (5, 32) and q.codes.dtype == torch.int64
    assert int(q.codes.min()) >= 0 and int(q.codes.max()) <= 255
    # LayerNorm without affine: every token has zero mean and norm √D (LayerNorm's ε = 1e-5
    # shortens tokens of small pre-norm variance by a few thousandths).
    torch.testing.assert_close(z_e.norm(dim=-1), torch.full((5, 32), 8.0), atol=1e-2, rtol=0)
    torch.testing.assert_close(z_e.mean(dim=-1), torch.zeros(5, 32), atol=1e-5, rtol=0)
    codes, vectors = model.agent_tokens(image, proprio)
    assert torch.equal(codes, q.codes) and torch.equal(vectors, model.codebook[codes])
    torch.testing.assert_close(q.z_q, model.codebook[q.codes])


def test_straight_through_gradient_reaches_the_encoder():
    torch.manual_seed(0)
    model = SemanticEncoder(EncoderParams(proprio_film=True)).eval()
    image, proprio = random_obs(3, model.params)
    params = [model.stages[0].weight, model.token_proj.weight, model.film[0].weight]
    target = torch.randn(3, 32, 64)

    def loss_of(z):
        return ((z - target) ** 2 * torch.linspace(0, 1, 64)).sum()

    z_e = model.encode(image, proprio)
    q = model.quantizer(z_e)
    through_q = torch.autograd.grad(loss_of(q.z_q), params, retain_graph=True)
    # The same upstream gradient, taken at the quantised value, pushed down the z_e path.
    z_leaf = q.z_q.detach().requires_grad_(True)
    (upstream,) = torch.autograd.grad(loss_of(z_leaf), z_leaf)
    through_e = torch.autograd.grad(z_e, params, grad_outputs=upstream)
    for a, b in zip(through_q, through_e, strict=True):
        assert a.abs().sum() > 0
        torch.testing.assert_close(a, b)


def test_ema_moves_used_codes_and_eval_mode_leaves_them():
    vq = VectorQuantizer(num_codes=4, dim=2, decay=0.7, epsilon=1e-5, dead_fraction=0.0)
    corners = torch.tensor([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0]])
    vq.seed_codebook(corners)  # the codes are the corners, in a random order
    before = vq.codebook.clone()
    near = [int((before - c).norm(dim=-1).argmin()) for c in corners]
    points = torch.tensor([[1.0, 1.0], [2.0, 0.0], [9.0, 1.0]]).reshape(1, 3, 2)
    vq.eval()
    vq(points)
    assert torch.equal(vq.codebook, before)
    vq.train()
    for _ in range(15):
        q = vq(points)
    assert q.codes.tolist() == [[near[0], near[0], near[1]]]
    # Each used code converges to the mean of the outputs assigned to it.
    torch.testing.assert_close(vq.codebook[near[0]], torch.tensor([1.5, 0.5]), atol=0.05, rtol=0)
    torch.testing.assert_close(vq.codebook[near[1]], torch.tensor([9.0, 1.0]), atol=0.05, rtol=0)
    # Unused codes stay put while restarts are off: m_k and N_k decay together (until N_k ~ ε).
    unused = near[2:]
    torch.testing.assert_close(vq.codebook[unused], before[unused], atol=0.05, rtol=0)


def test_dead_codes_are_restarted_from_recent_outputs():
    vq = VectorQuantizer(num_codes=8, dim=3, decay=0.5, epsilon=1e-5, dead_fraction=0.05)
    g = torch.Generator().manual_seed(0)
    vq.train()
    vq(torch.randn(1, 64, 3, generator=g) * 10, g)  # seeds all 8 codes from this batch
    # Then only data near the origin: codes far from it fall out of use.
    batch = torch.randn(1, 64, 3, generator=g) * 0.1
    restarted = sum(vq(batch, g).restarted for _ in range(12))
    assert restarted > 0
    # Every code now sits near the data (restarted codes were set to rows of recent batches).
    assert float(vq.codebook.norm(dim=-1).max()) < 1.0
    assert len(set(vq(batch).codes.flatten().tolist())) > 2


def test_server_tokens_are_codebook_plus_position_at_received_positions():
    torch.manual_seed(0)
    model = SemanticEncoder().eval()
    codes = torch.randint(0, 256, (2, 32))
    received = torch.rand(2, 32) < 0.5
    codes_sent = torch.where(received, codes, torch.full_like(codes, -1))
    tokens = model.server_tokens(codes_sent, received)
    expected = model.codebook[codes] + model.position_embedding
    torch.testing.assert_close(tokens[received], expected[received])
    assert torch.all(tokens[~received] == 0)


# ---- L_enc and training ---------------------------------------------------------------------


@pytest.mark.parametrize("variant", ["td", "reconstruction", "no_td", "no_action_cond"])
def test_every_trainable_variant_gives_gradients_and_its_metrics(variant, world_data):
    torch.manual_seed(0)
    model = SemanticEncoder(EncoderParams(variant=variant))
    batch = make_batch(world_data[0], np.arange(8))
    loss, metrics = encoder_loss(model, batch)
    loss.backward()
    assert model.stages[0].weight.grad.abs().sum() > 0
    assert all(key.startswith("encoder/") for key in metrics)
    assert ("encoder/td" in metrics) == (variant in ("td", "no_action_cond"))
    assert ("encoder/recon" in metrics) == (variant == "reconstruction")


def test_no_action_cond_ignores_the_action():
    torch.manual_seed(0)
    model = SemanticEncoder(EncoderParams(variant="no_action_cond"))
    z = torch.randn(2, 32, 64)
    torch.testing.assert_close(
        model.predict_next(z, torch.zeros(2, 3)), model.predict_next(z, torch.ones(2, 3))
    )


@pytest.mark.slow
def test_td_loss_on_world_data_halves_within_100_updates(world_data):
    train, _ = world_data
    torch.manual_seed(0)
    model = SemanticEncoder()
    history = train_encoder(model, train, steps=100, batch_size=64, seed=0, log_every=10)
    td = [h["encoder/td"] for h in history]
    print("TD term every 10 updates:", [round(v) for v in td])
    assert np.mean(td[-2:]) < 0.5 * td[0], td


@pytest.mark.slow
def test_reconstruction_beats_the_mean_frame_on_held_out_frames(world_data):
    train, held_out = world_data
    torch.manual_seed(0)
    model = SemanticEncoder(EncoderParams(variant="reconstruction"))
    train_encoder(model, train, steps=150, batch_size=64, seed=0, log_every=50)
    mean_frame = train["image"].astype(np.float64).mean(0) / 255
    rows = np.flatnonzero(held_out["next_index"] >= 0)
    mean_mse = float(((held_out["image"][rows] / 255 - mean_frame) ** 2).mean())
    recon_mse = evaluate_encoder(model, held_out)["encoder/recon_mse"]
    print(f"held-out MSE per pixel: reconstruction {recon_mse:.4f}, mean frame {mean_mse:.4f}")
    assert recon_mse < 0.7 * mean_mse, (recon_mse, mean_mse)


def test_frozen_encoder_is_not_trained_but_gets_a_codebook(world_data):
    torch.manual_seed(0)
    model = SemanticEncoder(EncoderParams(variant="frozen"))
    assert not model.trainable and not any(t.requires_grad for t in model.parameters())
    weights = {k: v.clone() for k, v in model.named_parameters()}
    assert train_encoder(model, world_data[0], steps=5, batch_size=32, seed=0) == []
    assert all(torch.equal(v, dict(model.named_parameters())[k]) for k, v in weights.items())
    assert model.quantizer.fitted
    codebook = model.codebook.clone()
    encoder_loss(model.train(), make_batch(world_data[0], np.arange(16)))
    assert torch.equal(model.codebook, codebook)  # train mode does not move a frozen codebook


def test_same_seed_same_history_and_another_seed_differs(world_data):
    def run(seed):
        torch.manual_seed(0)
        model = SemanticEncoder()
        return train_encoder(model, world_data[0], steps=4, batch_size=16, seed=seed, log_every=1)

    first = run(3)
    assert first == run(3)
    assert first != run(4)


def test_save_load_round_trip_gives_identical_outputs(tmp_path, world_data):
    torch.manual_seed(0)
    model = SemanticEncoder(EncoderParams(variant="reconstruction", cnn_channels=(16, 64)))
    train_encoder(model, world_data[0], steps=3, batch_size=16, seed=0)
    save_encoder(model, tmp_path / "enc.pt", meta={"steps": 3, "data": "world seed 0"})
    loaded, meta = load_encoder(tmp_path / "enc.pt")
    assert meta == {"steps": 3, "data": "world seed 0"} and loaded.params == model.params
    model.eval()
    image, proprio = random_obs(4, model.params)
    a, b = model(image, proprio), loaded(image, proprio)
    assert torch.equal(a.codes, b.codes) and torch.equal(a.z_q, b.z_q)
    assert torch.equal(model.value(a.z_q), loaded.value(b.z_q))
    assert torch.equal(model.reconstruct(a.z_q), loaded.reconstruct(b.z_q))
    torch.save({"not": "an encoder"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a semantic encoder checkpoint"):
        load_encoder(tmp_path / "other.pt")


# ---- data ------------------------------------------------------------------------------------


def test_monte_carlo_returns_match_the_discounted_sum():
    rewards = np.array([1.0, -2.0, 0.5, 3.0])
    expected = [sum(0.9**k * r for k, r in enumerate(rewards[t:])) for t in range(4)]
    np.testing.assert_allclose(monte_carlo_returns(rewards, 0.9), expected)


def test_exploration_data_layout_and_episode_split():
    data = collect_exploration_data(UAVWorldEnv(), 300, seed=1, gamma=0.99)
    rows = np.flatnonzero(data["next_index"] >= 0)
    assert len(rows) == 300
    assert np.all(data["next_index"][rows] == rows + 1)
    assert np.all(data["episode"][rows] == data["episode"][rows + 1])
    for ep in np.unique(data["episode"]):
        steps = rows[data["episode"][rows] == ep]
        np.testing.assert_allclose(
            data["ret"][steps], monte_carlo_returns(data["reward"][steps], 0.99), atol=1e-4
        )
    train, held = split_by_episode(data, 0.3, seed=0)
    for part in (train, held):
        r = np.flatnonzero(part["next_index"] >= 0)
        assert np.all(part["episode"][r] == part["episode"][part["next_index"][r]])
        assert np.all(part["next_index"][r] == r + 1)


# ---- token-importance scores -------------------------------------------------------------------


def test_saliency_equals_finite_differences_on_a_tiny_model():
    torch.manual_seed(0)
    model = SemanticEncoder(EncoderParams(**TINY)).double()
    z = torch.randn(3, 2, 4, dtype=torch.float64)
    scores = saliency(model, z)
    assert scores.shape == (3, 2)
    h = 1e-6
    grad = torch.zeros_like(z)
    with torch.no_grad():
        for index in np.ndindex(*z.shape):
            step = torch.zeros_like(z)
            step[index] = h
            grad[index] = ((model.value(z + step) - model.value(z - step)) / (2 * h))[index[0]]
    torch.testing.assert_close(scores, grad.norm(dim=-1), atol=1e-7, rtol=1e-6)


def test_nearest_codes_is_the_first_nearest_code_even_with_duplicates():
    g = torch.Generator().manual_seed(0)
    codebook = torch.randn(256, 64, generator=g)
    codebook[200] = codebook[7]  # a duplicate: both are nearest, the lower index wins
    z = torch.randn(8, 32, 64, generator=g)
    z[0, :3] = codebook[torch.tensor([3, 7, 200])]
    codes = nearest_codes(z, codebook)
    brute = ((z[..., None, :] - codebook) ** 2).sum(-1).argmin(-1)
    assert codes.tolist()[0][:3] == [3, 7, 7]
    assert (codes == brute).float().mean() > 0.99  # the expanded form may round a near-tie


def test_confidence_range_and_exact_code():
    g = torch.Generator().manual_seed(0)
    codebook = torch.randn(256, 64, generator=g)
    z = torch.randn(4, 32, 64, generator=g)
    c = confidence(z, codebook, temperature=50.0)
    assert c.shape == (4, 32)
    assert torch.all(c > 1 / 256) and torch.all(c <= 1)
    on_code = codebook[torch.tensor([[3, 7, 200]])]
    torch.testing.assert_close(confidence(on_code, codebook, 0.01), torch.ones(1, 3))
    # A huge temperature flattens the soft assignment towards uniform.
    assert float(confidence(z, codebook, 1e9).max()) < 1 / 256 + 1e-6
    with pytest.raises(ValueError, match="temperature"):
        confidence(z, codebook, 0.0)


# ---- entropy-coded token lengths --------------------------------------------------------------


def huffman_expected_length(p: np.ndarray) -> float:
    """Reference: Σ of merged weights of a heap Huffman build = Σ p_k ℓ_k."""
    heap = list(p.astype(np.float64))
    heapq.heapify(heap)
    total = 0.0
    while len(heap) > 1:
        merged = heapq.heappop(heap) + heapq.heappop(heap)
        total += merged
        heapq.heappush(heap, merged)
    return total


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 5000), min_size=2, max_size=64))
def test_code_lengths_are_optimal_prefix_codes(counts):
    counts = np.array(counts)
    lengths = entropy_code_lengths(counts, max_bits=64)
    p = smoothed_probabilities(counts)
    assert lengths.dtype == np.int64 and np.all(lengths >= 1)
    assert abs(float(np.sum(2.0 ** -lengths.astype(float))) - 1) < 1e-12  # Kraft, complete
    mean = expected_length(counts, lengths)
    assert entropy_bits(p) - 1e-9 <= mean < entropy_bits(p) + 1
    assert abs(mean - huffman_expected_length(p)) < 1e-9


def test_length_limit_binds_and_frequent_codes_are_cheaper():
    counts = np.round(1e6 * 0.7 ** np.arange(256)).astype(np.int64)
    free = entropy_code_lengths(counts, max_bits=64)
    limited = entropy_code_lengths(counts, max_bits=10)
    assert free.max() > 10 and limited.max() == 10
    assert np.sum(2.0 ** -limited.astype(float)) <= 1
    assert expected_length(counts, limited) >= expected_length(counts, free) - 1e-12
    assert limited[0] <= limited[100] and expected_length(counts, limited) < 8
    assert np.all(entropy_code_lengths(np.zeros(256), max_bits=16) == 8)
    np.testing.assert_array_equal(
        token_bits(np.array([[0, 255]]), limited), [[limited[0], limited[255]]]
    )
    with pytest.raises(ValueError, match="max_bits"):
        entropy_code_lengths(counts, max_bits=7)
