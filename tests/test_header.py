"""The packet header: quantised GPS/IMU fields, counted in the budget, lost with the packet."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from wmcdt_cli.channel import make_channel
from wmcdt_cli.loop import send_packet
from wmcdt_cli.methods import MethodContext, Packet, WmcdtAgent
from wmcdt_cli.methods.base import fixed_token_lengths
from wmcdt_cli.methods.mbpo import MbpoAgent
from wmcdt_cli.selection import selector_from_dict
from wmcdt_cli.semantics import HEADERS, header_embedding, header_features, header_params
from wmcdt_cli.world import WorldParams


def proprio(distance, bearing, altitude):
    return np.array([distance, math.sin(bearing), math.cos(bearing), altitude, 5.0, 0.0, 0.0],
                    np.float32)


def test_default_header_is_16_bits_and_none_is_0():
    assert header_params("gps").bits == 16 and header_params("none").bits == 0
    with pytest.raises(ValueError, match="tokens.header must be one of"):
        header_params("imu")


@pytest.mark.parametrize("seed", range(5))
def test_quantisation_error_is_at_most_half_a_step(seed):
    p = HEADERS["gps"]
    rng = np.random.default_rng(seed)
    d, b, z = rng.uniform(0, 160, 200), rng.uniform(-math.pi, math.pi, 200), rng.uniform(0, 40, 200)
    f = header_features(np.stack([proprio(*x) for x in zip(d, b, z, strict=True)]), p)
    assert np.all(np.abs(f[:, 0] * 160 - d) <= 160 / 32 / 2 + 1e-4)
    bearing_error = np.angle(np.exp(1j * (np.arctan2(f[:, 1], f[:, 2]) - b)))
    assert np.all(np.abs(bearing_error) <= 2 * math.pi / 64 / 2 + 1e-4)
    assert np.all(np.abs(f[:, 3] * 40 - z) <= 40 / 32 / 2 + 1e-4)


def test_a_dropped_field_reads_zero_and_the_embedding_has_token_norm():
    f = header_features(proprio(50, 1.0, 10)[None], header_params("none"))
    assert np.all(f == 0)
    e = header_embedding(header_features(proprio(50, 1.0, 10)[None], HEADERS["gps"]), 64)
    assert e.shape == (1, 64)
    assert float(e.norm()) == pytest.approx(8.0, rel=1e-5)
    other = header_embedding(header_features(proprio(50, -1.0, 10)[None], HEADERS["gps"]), 64)
    assert not torch.allclose(e, other)


def context(budget=96, header="gps", selector="random"):
    return MethodContext(world={}, encoder={"proprio_film": False}, pretrain={},
                         selector={"name": selector}, budget=budget, seed=0, gamma=0.99,
                         runs_root=Path("/nonexistent"), header=header)


def test_budget_must_fit_the_header():
    selector = selector_from_dict({"name": "random"})
    assert fixed_token_lengths(context(16), selector).sum() == 32 * 8  # header only: 0 tokens
    with pytest.raises(ValueError, match="does not fit the 16-bit header; give at least 16"):
        fixed_token_lengths(context(15), selector)


def test_mbpo_state_holds_the_header_apart_from_the_pooled_tokens():
    import torch

    from wmcdt_cli.methods.mbpo import mbpo_state, pooled_embedding

    tokens, mask = torch.randn(2, 33, 64), torch.ones(2, 33)
    mask[1, 32] = 0  # the second packet's header was lost
    tokens[1, 32] = 0
    z = mbpo_state(tokens, mask, 32)
    assert z.shape == (2, 2 * 64 + 1 + 64 + 1)
    torch.testing.assert_close(z[:, :129], pooled_embedding(tokens[:, :32], mask[:, :32]))
    torch.testing.assert_close(z[0, 129:193], tokens[0, 32])
    assert z[0, -1] == 1 and z[1, -1] == 0 and not z[1, 129:].any()
    assert MbpoAgent(WorldParams(), context(selector="policy")).token_budget == 80


def test_packets_fit_the_budget_with_their_header():
    from wmcdt_cli.methods.wmcdt import WmcdtModel
    from wmcdt_cli.semantics import EncoderParams, SemanticEncoder

    agent = WmcdtAgent(WorldParams(), context(96))
    agent.model = WmcdtModel(SemanticEncoder(EncoderParams(proprio_film=False)),
                             agent.twin_params, agent.params, 1).eval()
    obs = {"image": np.zeros((32, 64, 3), np.uint8), "proprio": proprio(60, 0.5, 10)}
    _, packet = agent.packet(agent.reset({}, 0), obs)
    assert packet.bits == 16 + 8 * int(packet.mask.sum()) <= 96 and packet.mask.sum() == 10
    np.testing.assert_array_equal(packet.header, header_features(obs["proprio"][None],
                                                                 HEADERS["gps"])[0])


@pytest.mark.parametrize("per, arrives", [(0.0, True), (0.999999, False)])
def test_the_header_is_lost_with_the_packet(per, arrives):
    channel = make_channel({"name": "fixed_per", "per": per, "model": "iid", "loss": "packet",
                            "mean_burst_slots": 4.0, "bits_per_token": 8})
    channel.reseed(0)

    class Env:
        def transmit(self, mask, codes, bits):
            assert len(mask) == 33 and mask[-1] == 1  # the header rides as the last position
            return channel.transmit(mask, codes, bits)

    mask = np.zeros(32, np.int8)
    mask[:3] = 1
    header = header_features(proprio(60, 0.5, 10)[None], HEADERS["gps"])[0]
    r = send_packet(Env(), Packet(mask, np.arange(32), 40, None, header), {"link": {}}, 32)
    assert r.received.shape == (32,)
    assert (r.header is not None) == arrives
    assert int(r.received.sum()) == (3 if arrives else 0)
    # the header alone, no token: still sent, still lost with the packet
    r = send_packet(Env(), Packet(np.zeros(32, np.int8), np.zeros(32, np.int64), 16, None,
                                  header), {"link": {}}, 32)
    assert (r.header is not None) == arrives


def test_append_header_puts_an_arrived_header_at_position_n_and_masks_a_lost_one():
    import torch

    from wmcdt_cli.semantics import append_header

    tokens, mask = torch.randn(2, 32, 64), torch.ones(2, 32)
    features = header_features(np.stack([proprio(60, 0.5, 10), proprio(20, -1.0, 30)]),
                               HEADERS["gps"])
    out, out_mask = append_header(tokens, mask, features, np.array([True, False]))
    assert out.shape == (2, 33, 64) and torch.equal(out[:, :32], tokens)
    torch.testing.assert_close(out[0, 32], header_embedding(features[:1], 64)[0])
    assert not out[1, 32].any() and out_mask[:, 32].tolist() == [1.0, 0.0]


@pytest.mark.parametrize("selector, decoder", [("civ", "code"), ("civ", "vector"),
                                               ("random", "code")])
def test_imagined_slots_are_priced_at_what_the_gate_keeps_of_the_predicted_packet(selector,
                                                                                decoder):
    """ℓ of an imagined slot (``selector_bits``): the header's 16 bits plus 8 per token that the
    learned gate keeps (p > ½, at most the budget's 10) of the twin's predicted packet, the
    most probable code of each position with the code decoder; a fixed selector's count else."""
    from wmcdt_cli.methods.wmcdt import selector_bits
    from wmcdt_cli.semantics import EncoderParams, SemanticEncoder

    agent = WmcdtAgent(WorldParams(), MethodContext(
        world={}, encoder={"proprio_film": False}, pretrain={}, selector={"name": selector},
        budget=96, seed=0, gamma=0.99, runs_root=Path("/nonexistent"), header="gps",
        twin={"decoder": decoder}))
    torch.manual_seed(0)
    agent.model = agent.new_model(SemanticEncoder(EncoderParams())).eval()
    model, features = agent.model, torch.randn(3, 5, agent.model.twin.params.feature_dim)
    with torch.no_grad():
        bits = selector_bits(agent)(features)
        packet = model.twin.predicted_packet(features, model.encoder.codebook,
                                             model.encoder.position_embedding)[..., :32, :]
        if selector == "civ":
            kept = (torch.sigmoid(model.gate(packet)) > 0.5).sum(-1).clamp(max=10)
        else:
            kept = torch.full((3, 5), 10)
    assert bits.shape == (3, 5)
    torch.testing.assert_close(bits, (16 + 8 * kept).float())
