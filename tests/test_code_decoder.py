"""The twin's categorical code decoder (``twin.decoder=code``): its loss, its decoded vectors,
and that it learns what was sent."""

from __future__ import annotations

import math

import pytest
import torch

from wmcdt_cli.twin import RSSM, TwinParams, observe, twin_loss

N_IMAGE, K, D, A = 6, 16, 8, 3


def _twin(decoder: str = "code", header: int = 1, rank: int = 0) -> RSSM:
    torch.manual_seed(0)
    params = TwinParams(deter_dim=16, stoch_dim=4, hidden_dim=32, decoder=decoder,
                        code_rank=rank)
    return RSSM(params, N_IMAGE + header, D, A, codebook_size=K, image_tokens=N_IMAGE)


def _batch(codes: torch.Tensor, codebook: torch.Tensor, positions: torch.Tensor) -> dict:
    b, t = codes.shape[:2]
    header = torch.linspace(-1, 1, D).expand(b, t, 1, D)
    full = torch.cat([codebook[codes] + positions, header], dim=2)
    first = torch.zeros(b, t, dtype=torch.bool)
    first[:, 0] = True
    return {"tokens": full, "received": torch.ones(b, t, N_IMAGE + 1), "full": full,
            "codes": codes, "prev_action": torch.zeros(b, t, A), "reward_in": torch.zeros(b, t),
            "cont": torch.ones(b, t), "first": first}


@pytest.mark.parametrize("rank", [0, 4])
def test_uniform_logits_cost_log_k_per_image_position_and_decode_the_mean_entry(rank):
    """−log p of a slot's tokens is summed over its positions, as the ELBO's likelihood is
    (rank 4: the factorised head, whose per-position bias starts at 0)."""
    twin = _twin(rank=rank)
    torch.nn.init.zeros_(twin.decoder[-1].weight)
    torch.nn.init.zeros_(twin.decoder[-1].bias)  # every logit and the header's vector are 0
    codebook, positions = torch.randn(K, D), torch.randn(N_IMAGE, D)
    codes = torch.randint(0, K, (2, 3, N_IMAGE))
    batch = _batch(codes, codebook, positions)
    features = torch.randn(2, 3, twin.params.feature_dim)
    header_error = batch["full"][..., N_IMAGE:, :].pow(2).sum((-2, -1)).mean()
    expected = N_IMAGE * math.log(K) + header_error.item()  # the slot's −log-likelihood
    assert twin.decoder_loss(features, batch["full"], codes).item() == pytest.approx(expected)
    decoded = twin.decode(features, codebook, positions)
    assert decoded.shape == (2, 3, N_IMAGE + 1, D)
    assert torch.allclose(decoded[..., :N_IMAGE, :], codebook.mean(0) + positions, atol=1e-6)
    assert torch.equal(decoded[..., N_IMAGE:, :], torch.zeros(2, 3, 1, D))


@pytest.mark.parametrize("rank", [0, 4])
def test_the_code_decoder_learns_the_codes_that_were_sent(rank):
    """Each position's code is a function of the previous action: after training, the most
    probable code is the sent one at almost every position, with the full head and with the
    factorised one (rank 4 < K = 16)."""
    g = torch.Generator().manual_seed(1)
    codebook, positions = torch.randn(K, D, generator=g), torch.randn(N_IMAGE, D, generator=g)
    table = torch.randint(0, K, (2, N_IMAGE), generator=g)
    twin = _twin(rank=rank)
    optimizer = torch.optim.Adam(twin.parameters(), lr=3e-3)
    for _ in range(150):
        sign = torch.randint(0, 2, (8, 6), generator=g)
        batch = _batch(table[sign], codebook, positions)
        batch["prev_action"][..., 0] = sign.float() * 2 - 1
        loss, metrics, _ = twin_loss(twin, batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    states, *_ = observe(twin, batch["tokens"], batch["received"], batch["prev_action"],
                         batch["first"])
    features = torch.stack([s.features() for s in states], 1)
    with torch.no_grad():
        predicted = twin.predicted_codes(features, codebook, positions)
    assert (predicted == batch["codes"]).float().mean() > 0.95
    assert metrics["twin/decoder"] < 0.5 * N_IMAGE * math.log(K)


def test_the_factorised_head_has_n_r_plus_r_k_outputs_and_a_rank_of_0_or_more():
    """code_rank r: the last layer emits N·r numbers (not N·K), one r → K matrix is shared by
    the positions, and the logits keep their (…, N, K) shape for the loss and the packet."""
    full, low = _twin(), _twin(rank=4)
    assert full.decoder[-1].out_features == N_IMAGE * K + D
    assert low.decoder[-1].out_features == N_IMAGE * 4 + D
    assert tuple(low.code_out.weight.shape) == (K, 4)
    features = torch.randn(5, low.params.feature_dim)
    logits, header = low._split(low.decoder(features))
    assert logits.shape == (5, N_IMAGE, K) and header.shape == (5, 1, D)
    codebook, positions = torch.randn(K, D), torch.randn(N_IMAGE, D)
    codes = low.predicted_codes(features, codebook, positions)
    assert torch.equal(codes, logits.argmax(-1))
    with pytest.raises(ValueError, match="code_rank"):
        TwinParams(decoder="code", code_rank=-1)


def test_the_code_decoder_needs_codes_and_a_codebook():
    with pytest.raises(ValueError, match="decoder"):
        TwinParams(decoder="pixels")
    with pytest.raises(ValueError, match="codebook size"):
        RSSM(TwinParams(decoder="code"), 4, D, A)
    twin = _twin()
    features = torch.randn(1, twin.params.feature_dim)
    with pytest.raises(ValueError, match="codebook"):
        twin.decode(features)
    with pytest.raises(ValueError, match="codes"):
        twin.decoder_loss(features, torch.zeros(1, N_IMAGE + 1, D), None)


def test_the_vector_decoder_is_unchanged_by_the_codebook_arguments():
    twin = _twin("vector")
    features = torch.randn(2, twin.params.feature_dim)
    codebook, positions = torch.randn(K, D), torch.randn(N_IMAGE, D)
    assert torch.equal(twin.decode(features), twin.decode(features, codebook, positions))
    assert twin.codebook_size == 0


def test_a_wmcdt_learner_update_trains_the_code_decoder_on_the_replayed_codes():
    import dataclasses
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import bench_wmcdt
    from test_code_cache import _filled

    # no goal header: the decoder term is then the image positions' cross-entropy alone
    agent = bench_wmcdt.make_agent("civ", twin={"decoder": "code"}, header="none")
    agent.params = dataclasses.replace(agent.params, gate_start_steps=0)
    _, learner = _filled(encoder_every=0, slots=80, agent=agent)
    learner.updates = 50  # the update that also logs the diagnostics
    metrics = learner.update()
    assert metrics["twin/decoder"] == pytest.approx(32 * math.log(256), rel=0.1)  # ~uniform
    assert 0.0 <= metrics["twin/code_accuracy_0"] <= 1.0
    assert math.isfinite(metrics["twin/open_loop_1"])
    assert learner.model.twin.codebook_size == 256
