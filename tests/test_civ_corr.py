"""`wmcdt civ-corr`: the true-gain estimator on a world whose answer is known by construction,
the reduction of /civ logs, and the command end to end on a tiny trained run."""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest
import torch
import yaml
from test_cli import assert_one_line_error
from test_train import RUN, TINY, invoke, trained  # noqa: F401  (the module fixture)

from wmcdt_cli.analysis.civ import civ_table, load_civ
from wmcdt_cli.channel import make_channel
from wmcdt_cli.civ_corr import closed_loop_return, true_gains
from wmcdt_cli.methods.base import Packet
from wmcdt_cli.runlog import read_topics
from wmcdt_cli.world import UAVWorldEnv, WorldParams, world_params_from_dict


class KnownAgent:
    """Sends tokens 0 and 1; flies forward if token 0 arrived, backward otherwise; never
    reads token 1. So dropping token 0 at slot t changes the return, dropping token 1 cannot."""

    def lengths(self, codes):
        return np.full(32, 8)

    def reset(self, info, seed):
        return {}

    def packet(self, state, obs):
        mask = np.zeros(32, np.int8)
        mask[:2] = 1
        return state, Packet(mask, np.zeros(32, np.int64), 16)

    def act(self, state, obs, info, reception=None):
        forward = reception is not None and reception.received[0] == 1
        return state, np.array([1.0 if forward else -1.0, 0.0, 0.0], np.float32), {}


def _wmcdt_agent():
    from wmcdt_cli.methods import METHODS, MethodContext
    from wmcdt_cli.semantics import EncoderParams, SemanticEncoder
    from wmcdt_cli.world import WorldParams

    context = MethodContext(world={}, encoder={}, pretrain={}, selector={"name": "civ"},
                            budget=96, seed=0, gamma=0.99, runs_root=None)
    agent = METHODS["wmcdt"](WorldParams(), context)
    torch.manual_seed(0)
    agent.model = agent.new_model(SemanticEncoder(EncoderParams())).eval()
    return agent


def _env(channel: str) -> UAVWorldEnv:
    world = world_params_from_dict({"n_obstacles": 0, "goal_distance_m": 60.0})
    return UAVWorldEnv(world, channel=make_channel({"name": channel}, world))


def test_the_true_gain_is_zero_for_an_ignored_token_and_not_for_a_used_one():
    env, agent = _env("ideal"), KnownAgent()
    obs, info = env.reset(seed=3)
    _, packet = agent.packet({}, obs)
    before = env.snapshot()
    mean, se, gains = true_gains(env, agent, {}, obs, info, packet.mask, packet.codes,
                                 np.array([0, 1]), horizon=6, gamma=0.9, replicates=3, seed=0)
    assert gains.shape == (3, 2)
    assert np.all(gains[:, 1] == 0.0) and se[1] == 0.0  # token 1 provably cannot matter
    # token 0 decides the first slot's direction (forward or back along a random heading):
    # the rest of the flight is the same, displaced, so the return differs
    assert abs(mean[0]) > 0.5 and np.allclose(gains[:, 0], gains[0, 0])
    after = env.snapshot()  # the fork leaves the world where it was
    assert after.body == before.body and after.slot == before.slot


def test_closed_loop_return_matches_playing_the_slots_by_hand():
    env, agent = _env("ideal"), KnownAgent()
    obs, info = env.reset(seed=5)
    snap = env.snapshot()
    mask = np.zeros(32, np.int8)
    mask[:2] = 1
    got = closed_loop_return(env, agent, {}, obs, info, mask, np.zeros(32, np.int64),
                             np.full(32, 8), horizon=4, gamma=0.5)
    env.restore(snap)
    expected, discount = 0.0, 1.0
    for _ in range(4):
        _, reward, terminated, truncated, _ = env.step(np.array([1.0, 0.0, 0.0], np.float32))
        expected += discount * reward
        discount *= 0.5
        if terminated or truncated:
            break
    assert got == pytest.approx(expected)


def test_replicates_see_different_channel_futures_but_both_arms_the_same():
    env = _env("fixed_per")
    obs, info = env.reset(seed=1)
    snap = env.snapshot()
    mask, codes = np.ones(32, np.int8), np.zeros(32, np.int64)
    draws = []
    for seed in (11, 11, 12):
        env.restore(snap)
        env.reseed_channel(seed)
        draws.append([env.transmit(mask, codes, 256).received.sum() for _ in range(40)])
    assert draws[0] == draws[1] and draws[0] != draws[2]


def test_civ_table_on_pairs_with_known_correlations():
    gain = np.linspace(-1.0, 2.0, 30)
    pairs = pl.DataFrame({"true_gain": gain, "civ": gain, "myopic_voi": -3.0 * gain + 1.0,
                          "saliency": gain**3, "confidence": np.full(30, 0.5)})
    table = {r["metric"]: r for r in civ_table(pairs, reps=200).iter_rows(named=True)}
    assert table["civ"]["pearson"] == pytest.approx(1.0)
    assert (table["civ"]["slope"], table["civ"]["intercept"]) == pytest.approx((1.0, 0.0),
                                                                               abs=1e-9)
    assert table["myopic_voi"]["spearman"] == pytest.approx(-1.0)
    assert table["myopic_voi"]["slope"] == pytest.approx(-3.0)
    assert table["saliency"]["kendall"] == pytest.approx(1.0)  # monotone, not linear
    assert table["saliency"]["pearson"] < 1.0
    assert math.isnan(table["confidence"]["pearson"])  # a constant score says nothing
    assert table["civ"]["pearson_low"] <= 1.0 <= table["civ"]["pearson_high"] + 1e-12


def test_a_truncated_civ_log_is_named_and_skipped(tmp_path):
    from wmcdt_cli.runlog import McapSink, RunLog

    path = tmp_path / "civ-corr.mcap"
    log = RunLog([McapSink(path, {})])
    for i in range(50):
        log.write("/civ", {"sample": i, "token": 0, "civ": 0.1, "true_gain": 0.2})
    log.close()
    path.write_bytes(path.read_bytes()[:-200])
    pairs, problems = load_civ([path])
    assert pairs.height == 0 and len(problems) == 1 and str(path) in problems[0]


# ------------------------------------------------------------------------ the command
def test_civ_corr_command_writes_pairs_table_and_figure(trained):  # noqa: F811
    runner, root, _ = trained
    args = ["civ-corr", "--states", "2", "--replicates", "2", *TINY, "civ.horizon_slots=4",
            "civ.sample_prob=1.0", "civ.draws=4"]
    result = invoke(runner, *args)
    assert result.exit_code == 0, result.output
    run = root / RUN
    log = read_topics(run / "civ-corr.mcap", ["/civ"])
    assert log.complete and log.records["/civ"]
    record = log.records["/civ"][0]
    for key in ("civ", "myopic_voi", "saliency", "confidence", "true_gain", "true_gain_se",
                "token", "set_size", "episode", "t"):
        assert key in record, key
    assert {r["sample"] for r in log.records["/civ"]} == {0, 1}
    # both protocols, their per-replicate gains, flips and placebo; CIV̂ over M = 4 draws
    for protocol in ("closed_loop", "withhold_h"):
        for key in ("true_gain", "true_gain_se", "flips", "placebo_gain", "placebo_flips"):
            assert f"{key}_{protocol}" in record, (key, protocol)
        assert len(record[f"gains_{protocol}"]) == 2
        assert len(record[f"placebo_gains_{protocol}"]) == 2
        assert 0 <= record[f"flips_{protocol}"] <= 2
    assert record["true_gain"] == record["true_gain_closed_loop"]
    assert len(record["civ_draws"]) == 4 and len(record["civ_closed_loop_draws"]) == 4
    assert record["civ_closed_loop"] == pytest.approx(np.mean(record["civ_closed_loop_draws"]),
                                                      abs=1e-6)
    assert record["civ"] == pytest.approx(np.mean(record["civ_draws"]), abs=1e-6)
    assert record["policy"] == "stochastic" and record["nudge_norm"] >= 0.0
    for suffix in (".md", ".csv", ".tex", ".png", ".pdf"):
        assert (run / f"civ-corr{suffix}").stat().st_size > 0, suffix
    for suffix in (".md", ".csv", ".tex"):
        assert (run / f"civ-corr-reliability{suffix}").stat().st_size > 0, suffix
    assert "Pearson" in result.output and "ceiling" in result.output
    assert "withhold_h" in result.output and "placebo" in result.output
    again = invoke(runner, *args)
    assert_one_line_error(again, "civ-corr.mcap exists", "--force")
    # a killed measurement leaves its partial log: the next one keeps it aside and measures
    (run / "civ-corr.mcap.tmp").write_bytes(b"partial")
    forced = invoke(runner, *args, "--force")
    assert forced.exit_code == 0, forced.output
    assert (run / "civ-corr.mcap.tmp.stale-1").read_bytes() == b"partial"
    assert read_topics(run / "civ-corr.mcap", ["/civ"]).complete
    # --run DIR measures the run under its own settings (config.yaml), without TINY repeated
    adopted = invoke(runner, "civ-corr", "--run", str(run), *args[1:5], *args[-3:], "--force")
    assert adopted.exit_code == 0, adopted.output
    played = read_topics(run / "civ-corr.mcap", ["/civ"]).metadata["config"]["yaml"]
    stored = yaml.safe_load((run / "config.yaml").read_text())
    assert {k: yaml.safe_load(played)[k] for k in ("world", "method", "twin")} == \
        {k: stored[k] for k in ("world", "method", "twin")}


def test_civ_corr_refuses_other_methods_and_untrained_runs(runner, runs_root):
    assert_one_line_error(invoke(runner, "civ-corr", "method=ac", "world=easy"), "method=wmcdt")
    assert_one_line_error(invoke(runner, "civ-corr", *TINY), "no trained WM-CDT")
    assert_one_line_error(invoke(runner, "civ-corr", "--states", "0", *TINY), "--states 0")


def test_world_params_default_is_what_the_fixture_world_extends():
    assert WorldParams().max_slots >= 6  # the known-answer rollouts fit in an episode


def test_lockstep_lanes_give_the_gains_of_one_by_one_rollouts():
    env, agent = _env("fixed_per"), KnownAgent()
    obs, info = env.reset(seed=4)
    _, packet = agent.packet({}, obs)
    args = (agent, {}, obs, info, packet.mask, packet.codes, np.array([0, 1]))
    one = true_gains(env, *args, horizon=8, gamma=0.9, replicates=3, seed=5)
    # 3 replicates × 3 arms = 9 rollouts over 4 lanes: batches of 4, 4 and 1
    lanes = [_env("fixed_per") for _ in range(4)]
    many = true_gains(env, *args, horizon=8, gamma=0.9, replicates=3, seed=5, lanes=lanes)
    assert np.array_equal(one[2], many[2])


def test_wmcdt_batched_act_and_packet_match_one_loop_at_a_time():
    from wmcdt_cli.channel import Reception
    from wmcdt_cli.methods.base import act_many, packet_many

    agent = _wmcdt_agent()
    agent.explore = False
    env = _env("uav_fading")
    observations, states = [], []
    for seed in (1, 2, 3):
        obs, info = env.reset(seed=seed)
        observations.append(obs)
        states.append(agent.reset(info, seed))
    batch_states, packets = packet_many(agent, states, observations)
    singles = [agent.packet(s, o)[1] for s, o in zip(states, observations, strict=True)]
    for batched, single in zip(packets, singles, strict=True):
        assert np.array_equal(batched.mask, single.mask)
        assert np.array_equal(batched.codes, single.codes)
    receptions = [Reception(received=p.mask.copy(), codes=p.codes * p.mask, lost=0 * p.mask,
                            corrupted=0 * p.mask, snr_db=10.0, per=0.0, los=True)
                  for p in packets]
    new, actions = act_many(agent, batch_states, observations, [{}] * 3, receptions)
    for i in range(3):
        state, action, _ = agent.act(states[i], observations[i], {}, receptions[i])
        np.testing.assert_allclose(actions[i], action, atol=1e-5)
        np.testing.assert_allclose(new[i]["twin"].h, state["twin"].h, atol=1e-5)


def test_civ_estimates_read_the_header_in_both_arms(monkeypatch):
    """With ``tokens.header=gps`` the twin was trained on N + 1 positions: CIV̂'s rollouts
    must get the header at position N, sent in B_t and in every B_t ∖ {n}."""
    import torch

    import wmcdt_cli.civ_corr as civ_corr
    from wmcdt_cli.methods.base import MethodContext
    from wmcdt_cli.methods.wmcdt import WmcdtAgent, WmcdtModel
    from wmcdt_cli.semantics import EncoderParams, SemanticEncoder

    context = MethodContext(world={}, encoder={"proprio_film": False}, pretrain={},
                            selector={"name": "civ"}, budget=96, seed=0, gamma=0.99,
                            runs_root=None, header="gps")
    agent = WmcdtAgent(WorldParams(), context)
    agent.model = WmcdtModel(SemanticEncoder(EncoderParams(proprio_film=False)),
                             agent.twin_params, agent.params, 1).eval()
    env = UAVWorldEnv(WorldParams())
    obs, info = env.reset(seed=1)
    state, packet = agent.packet(agent.reset(info, 0), obs)
    members = np.flatnonzero(packet.mask)
    seen = {}
    original = civ_corr.twin_returns

    def spy(twin, actor, before, action, tokens, masks, *args, **kwargs):
        seen.setdefault("shapes", (tokens.shape, masks.shape, masks[..., -1].unique()))
        return original(twin, actor, before, action, tokens, masks, *args, **kwargs)

    monkeypatch.setattr(civ_corr, "twin_returns", spy)
    values = civ_corr.token_values(agent, state, obs, packet.mask, members, 0.99,
                                   torch.Generator().manual_seed(0), draws=2)
    tokens, masks, last = seen["shapes"]
    assert tokens[-2] == masks[-1] == 33 and last.tolist() == [1.0]
    assert values["civ"].shape == (len(members),) and np.isfinite(values["civ"]).all()
