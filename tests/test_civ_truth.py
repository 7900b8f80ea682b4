"""civ-corr's measurement side: reliability statistics against closed forms, outcome flips,
the wind option, the protocols' packets, the placebo's nudge, common random numbers of the
stochastic policy, and the new civ keys' errors."""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest
import torch
from test_civ_corr import KnownAgent, _wmcdt_agent
from test_cli import assert_one_line_error
from test_train import TINY, invoke

from wmcdt_cli.analysis.civ import civ_table, reliability_table
from wmcdt_cli.analysis.civ_stats import (
    attenuation_ceiling,
    length_for,
    placebo_calibration,
    spearman_brown,
    spearman_difference_ci,
    split_half,
    within_slot_spearman,
)
from wmcdt_cli.channel import make_channel
from wmcdt_cli.civ_corr import CivCorrParams
from wmcdt_cli.civ_truth import (
    COLLISION,
    NEITHER,
    SUCCESS,
    Lane,
    act_with_noise,
    action_changes,
    fork_rollouts,
    lane_rollouts,
    outcome_flips,
    random_directions,
)
from wmcdt_cli.world import UAVWorldEnv, world_params_from_dict


# ---- reliability statistics against closed forms ------------------------------------------------
def test_split_half_reliability_matches_the_classical_closed_form():
    """x_ik = s_i + e_ik, Var s = 1, Var e = 4, K = 8: the mean's reliability is
    1 / (1 + 4/8) = 2/3, and a half's correlation is 1 / (1 + 4/4) = 1/2."""
    rng = np.random.default_rng(0)
    s = rng.normal(0.0, 1.0, 20_000)
    x = s[:, None] + rng.normal(0.0, 2.0, (20_000, 8))
    assert split_half(x) == pytest.approx(2 / 3, abs=0.01)
    assert spearman_brown(0.5) == pytest.approx(2 / 3)
    # and back: ρ = 2/3 at K = 8 needs K' = 8 · 0.6 · (1/3) / ((2/3) · 0.4) = 6 for ρ = 0.6
    assert length_for(2 / 3, 8, 0.6) == pytest.approx(6.0)
    assert math.isnan(split_half(x[:, :1]))  # one replicate: no halves


def test_the_attenuation_ceiling_is_what_two_noisy_measures_of_one_score_reach():
    """Two measures of the same true score with reliabilities 0.8 and 0.5 correlate
    √(0.8 · 0.5) ≈ 0.632, and the ceiling computed from their split halves says so."""
    rng = np.random.default_rng(1)
    s = rng.normal(0.0, 1.0, 20_000)
    # K = 4 draws, per-draw noise variance chosen so that the means' reliabilities are 0.8, 0.5
    a = s[:, None] + rng.normal(0.0, math.sqrt(4 * 0.25), (20_000, 4))
    b = s[:, None] + rng.normal(0.0, math.sqrt(4 * 1.0), (20_000, 4))
    rho_a, rho_b = split_half(a), split_half(b)
    assert (rho_a, rho_b) == pytest.approx((0.8, 0.5), abs=0.015)
    observed = np.corrcoef(a.mean(1), b.mean(1))[0, 1]
    assert attenuation_ceiling(rho_a, rho_b) == pytest.approx(observed, abs=0.015)
    assert attenuation_ceiling(0.64, 0.81) == pytest.approx(0.72)
    assert attenuation_ceiling(-0.2, 0.9) == 0.0 and math.isnan(attenuation_ceiling(math.nan, 1))


def test_placebo_calibration_counts_gains_beyond_the_placebo_range():
    placebo = np.linspace(-1.0, 1.0, 401)  # central 95 %: [-0.95, 0.95]
    gains = np.array([-3.0, -0.5, 0.0, 0.5, 2.0])
    out = placebo_calibration(gains, placebo)
    assert (out["placebo_low"], out["placebo_high"]) == pytest.approx((-0.95, 0.95))
    assert out["beyond_placebo"] == pytest.approx(2 / 5)
    assert out["placebo_sd"] == pytest.approx(placebo.std(ddof=1))


def test_paired_spearman_difference_excludes_zero_for_a_better_metric():
    rng = np.random.default_rng(2)
    gain = rng.normal(size=300)
    good, bad = gain + rng.normal(0, 0.3, 300), rng.normal(size=300)
    point, low, high = spearman_difference_ci(good, bad, gain, np.arange(300) // 3, reps=300)
    assert 0.0 < low <= point <= high
    point, low, high = spearman_difference_ci(good, good, gain, reps=100)
    assert point == low == high == 0.0


def test_within_slot_spearman_ranks_tokens_of_a_slot_not_slots():
    # within each of 10 slots the metric orders the tokens as the gain does, but the slots
    # with the larger gains get the smaller metric: pooled ρ < 0, within-slot ρ = 1
    slot = np.repeat(np.arange(10), 5)
    rank = np.tile(np.arange(5.0), 10)
    gain, metric = 10.0 * slot + rank, -10.0 * slot + rank
    assert civ_table(pl.DataFrame({"sample": slot, "true_gain": gain, "civ": metric}),
                     reps=50).row(0, named=True)["spearman"] < 0
    assert within_slot_spearman(metric, gain, slot, reps=100) == (1.0, 1.0, 1.0)
    point, low, high = within_slot_spearman(-metric, gain, slot, reps=100)
    assert point == low == high == -1.0
    constant = within_slot_spearman(np.zeros(50), gain, slot, reps=10)
    assert all(math.isnan(x) for x in constant)  # a constant metric ranks nothing


def test_slots_of_two_logs_with_the_same_sample_index_stay_apart():
    # sample 0 of log a ranks its tokens right, sample 0 of log b backwards: two slots
    # (ρ = 1 and −1, mean 0), not one slot of six tokens (ρ ≈ 0.83)
    pairs = pl.DataFrame({"file": ["a"] * 3 + ["b"] * 3, "sample": [0] * 6,
                          "true_gain": [0.0, 1.0, 2.0, 10.0, 11.0, 12.0],
                          "civ": [0.0, 1.0, 2.0, 12.0, 11.0, 10.0]})
    assert civ_table(pairs, reps=50).row(0, named=True)["within_slot"] == pytest.approx(0.0)


def test_outcome_flips_count_replicates_that_end_differently():
    outcomes = np.array([[SUCCESS, SUCCESS, COLLISION, NEITHER],
                         [COLLISION, COLLISION, COLLISION, SUCCESS],
                         [NEITHER, SUCCESS, NEITHER, NEITHER]])
    np.testing.assert_array_equal(outcome_flips(outcomes, 0, [1, 2, 3]), [1, 1, 2])


def test_reliability_table_from_records_with_replicates_and_placebo():
    rng = np.random.default_rng(3)
    s = rng.normal(0, 1, 400)
    gains = s[:, None] + rng.normal(0, 1, (400, 4))
    pairs = pl.DataFrame({
        "sample": np.arange(400) // 4, "true_gain_closed_loop": gains.mean(1),
        "gains_closed_loop": gains.tolist(), "flips_closed_loop": np.ones(400, int),
        "placebo_gain_closed_loop": rng.normal(0, 0.1, 400),
        "placebo_flips_closed_loop": np.zeros(400, int),
        "civ": s, "civ_draws": (s[:, None] + rng.normal(0, 2, (400, 4))).tolist()})
    rel = reliability_table(pairs).row(0, named=True)
    assert rel["protocol"] == "closed_loop" and rel["replicates"] == 4
    assert rel["rho_true"] == pytest.approx(0.8, abs=0.06)  # 1 / (1 + 1/4)
    assert rel["rho_civ"] == pytest.approx(0.5, abs=0.1)  # 1 / (1 + 4/4)
    assert rel["flips_rate"] == pytest.approx(0.25) and rel["placebo_flips_rate"] == 0.0
    assert rel["beyond_placebo"] > 0.5
    row = civ_table(pairs, reps=50).row(0, named=True)
    assert row["ceiling"] == pytest.approx(math.sqrt(rel["rho_true"] * rel["rho_civ"]))


# ---- the wind -----------------------------------------------------------------------------------
def _fly(env, seed: int, steps: int = 40, reseed: int | None = None):
    env.reset(seed=seed)
    if reseed is not None:
        env.reseed_wind(reseed)
    rng, out = np.random.default_rng(3), []
    for _ in range(steps):
        _, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 3))
        out.append((info["pose"]["x"], info["pose"]["y"], info["pose"]["yaw"], reward))
        if terminated or truncated:
            break
    return out


def test_no_wind_is_bitwise_the_world_before_the_wind_option():
    # the last slot of this flight as the world before the wind option gave it (commit 58a6868)
    for extra in ({}, {"wind": {"gust_mps": 0.0}}):
        env = UAVWorldEnv({"n_obstacles": 20, **extra}, observe_image=False)
        flight = _fly(env, seed=7)
        assert len(flight) == 31
        assert flight[-1] == (57.14412970855049, 168.8904733503382, 1.26271101559494,
                              -11.242753768112545)


def test_wind_is_deterministic_given_the_seed_and_reseedable():
    windy = {"n_obstacles": 0, "wind": {"gust_mps": 2.0, "correlation_s": 2.0}}
    env = UAVWorldEnv(windy, observe_image=False)
    calm = _fly(UAVWorldEnv({"n_obstacles": 0}, observe_image=False), seed=5, steps=20)
    first, again = _fly(env, seed=5, steps=20), _fly(env, seed=5, steps=20)
    assert first == again and first != calm
    assert _fly(env, seed=5, steps=20, reseed=9) == _fly(env, seed=5, steps=20, reseed=9)
    assert _fly(env, seed=5, steps=20, reseed=9) != _fly(env, seed=5, steps=20, reseed=10)
    env.reset(seed=5)
    snap = env.snapshot()
    runs = []
    for _ in range(2):
        env.restore(snap)
        runs.append([env.step(np.zeros(3))[4]["pose"]["x"] for _ in range(10)])
    assert runs[0] == runs[1]


def test_bad_wind_values_are_one_line_errors(runner, runs_root):
    assert_one_line_error(invoke(runner, "eval", "method=oracle", "+world.wind.gust_mps=-1"),
                          "world.wind.gust_mps")
    with pytest.raises(ValueError, match="correlation_s"):
        world_params_from_dict({"wind": {"gust_mps": 1.0, "correlation_s": 0.0}})


# ---- the rollouts -------------------------------------------------------------------------------
class Recording(UAVWorldEnv):
    """Records the slot of every uplink, what arrived and every action flown."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.sent, self.flown, self.received = [], [], []

    def transmit(self, mask, codes, bits):
        self.sent.append((self._slot, int(np.sum(mask))))
        reception = super().transmit(mask, codes, bits)
        self.received.append(np.asarray(reception.received).copy())
        return reception

    def step(self, action):
        self.flown.append(np.asarray(action, np.float64))
        return super().step(action)


def _env(cls=UAVWorldEnv, channel: str = "ideal", **world):
    params = world_params_from_dict({"n_obstacles": 0, "goal_distance_m": 60.0, **world})
    return cls(params, channel=make_channel({"name": channel}, params))


def test_withhold_h_sends_no_packet_for_h_slots_then_resumes():
    env, agent = _env(Recording), KnownAgent()
    obs, info = env.reset(seed=3)
    mask = agent.packet({}, obs)[1].mask
    lane_rollouts([env], agent, {}, obs, info, [Lane(mask, withhold_slots=3)],
                  np.zeros(32, np.int64), np.full(32, 8), horizon=7, gamma=0.9)
    assert [slot for slot, _ in env.sent] == [0, 4, 5, 6]  # slots t+1..t+3 sent nothing
    # nothing arrived in the withheld slots, so the agent flew backward there
    assert [a[0] for a in env.flown] == [1.0, -1.0, -1.0, -1.0, 1.0, 1.0, 1.0]
    env.reset(seed=3)
    env.sent.clear()
    lane_rollouts([env], agent, {}, obs, info, [Lane(mask)], np.zeros(32, np.int64),
                  np.full(32, 8), horizon=7, gamma=0.9)
    assert [slot for slot, _ in env.sent] == list(range(7))  # closed loop: every slot


def test_the_placebo_nudge_has_the_norm_of_the_token_removals_action_change():
    env, agent = _env(Recording), KnownAgent()
    obs, info = env.reset(seed=2)
    _, packet = agent.packet({}, obs)
    norms = action_changes(agent, {}, obs, info, packet.mask, packet.codes, np.array([0, 1]))
    np.testing.assert_allclose(norms, [2.0, 0.0])  # forward → backward; token 1 is unread
    directions = random_directions(np.random.default_rng(0), 5)
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0)
    nudge = np.array([-0.18, 0.24, 0.0])  # norm 0.3, inside [-1, 1]³ from [1, 0, 0]
    lane_rollouts([env], agent, {}, obs, info, [Lane(packet.mask, nudge=nudge)], packet.codes,
                  np.full(32, 8), horizon=3, gamma=0.9)
    np.testing.assert_allclose(env.flown[0], [0.82, 0.24, 0.0], atol=1e-6)
    assert np.linalg.norm(env.flown[0] - [1.0, 0.0, 0.0]) == pytest.approx(0.3, abs=1e-6)
    np.testing.assert_array_equal(env.flown[1], [1.0, 0.0, 0.0])  # only slot t is nudged


def test_a_tokens_placebo_nudges_only_where_the_channel_delivers_that_token():
    """Where token n is erased, removing it changes nothing; its placebo must not nudge then."""
    params = world_params_from_dict({"n_obstacles": 0, "goal_distance_m": 60.0})
    channel = make_channel({"name": "fixed_per", "per": 0.5, "loss": "token"}, params)
    env, agent = Recording(params, channel=channel), KnownAgent()
    obs, info = env.reset(seed=2)
    snap, (_, packet) = env.snapshot(), agent.packet({}, obs)
    nudge = np.array([-0.18, 0.24, 0.0])

    def first_action(lane: Lane, seed: int) -> tuple[np.ndarray, bool]:
        env.restore(snap)
        env.reseed_channel(seed)
        env.flown.clear(), env.received.clear()
        lane_rollouts([env], agent, {}, obs, info, [lane], packet.codes, np.full(32, 8),
                      horizon=1, gamma=0.9)
        return env.flown[0], bool(env.received[0][0])

    delivered = []
    for seed in range(12):
        plain, arrived = first_action(Lane(packet.mask), seed)
        gated, arrived_too = first_action(Lane(packet.mask, nudge=nudge, nudge_token=0), seed)
        ungated, _ = first_action(Lane(packet.mask, nudge=nudge), seed)
        assert arrived == arrived_too  # one channel seed, one future
        assert np.allclose(gated, plain) != arrived
        assert not np.allclose(ungated, plain)
        delivered.append(arrived)
    assert 0 < sum(delivered) < len(delivered)  # both cases were seen


def test_per_lane_noise_is_the_agents_own_sampling_and_shared_by_equal_seeds():
    agent, env = _wmcdt_agent(), _env(channel="uav_fading")
    obs, info = env.reset(seed=1)
    state, packet = agent.packet(agent.reset(info, 1), obs)
    reception = env.transmit(packet.mask, packet.codes, packet.bits)
    agent.explore, agent.generator = True, torch.Generator().manual_seed(42)
    _, (own,) = agent.act_many([state], [obs], [info], [reception])
    agent.explore = False
    gens = [torch.Generator().manual_seed(s) for s in (42, 7, 42)]
    _, actions = act_with_noise(agent, [state] * 3, [obs] * 3, [info] * 3, [reception] * 3, gens)
    np.testing.assert_allclose(actions[0], own, atol=1e-6)
    # equal seeds, equal noise: equal up to the rounding of a batched product, which may
    # differ from row to row of one batch on some CPUs (seen on AMD EPYC at 6e-8)
    np.testing.assert_allclose(actions[0], actions[2], rtol=0, atol=1e-6)
    assert not np.allclose(actions[0], actions[1], atol=1e-3)


def test_identical_arms_have_zero_gain_under_every_random_future():
    """Stochastic policy, wind and a fading channel: two lanes with the same intervention
    share every random number of a replicate, so their returns are equal replicate by
    replicate, while replicates differ."""
    agent = _wmcdt_agent()
    env = _env(channel="uav_fading", wind={"gust_mps": 1.5})
    pool = [_env(channel="uav_fading", wind={"gust_mps": 1.5}) for _ in range(3)]
    obs, info = env.reset(seed=4)
    state, packet = agent.packet(agent.reset(info, 4), obs)
    lanes = [Lane(packet.mask), Lane(packet.mask), Lane(packet.mask, withhold_slots=2)]
    returns, outcomes = fork_rollouts(env, agent, state, obs, info, lanes, packet.codes,
                                      horizon=12, gamma=0.99, replicates=3, seed=5, pool=pool,
                                      policy="stochastic")
    # equal up to a batched product's row-to-row rounding (1e-6 over 12 slots on AMD EPYC);
    # a different random number would differ by far more (the replicates below)
    np.testing.assert_allclose(returns[:, 0], returns[:, 1], rtol=0, atol=1e-4)
    np.testing.assert_array_equal(outcomes[:, 0], outcomes[:, 1])
    assert np.ptp(returns[:, 0]) > 0.1  # the replicates are different futures


# ---- the civ keys -------------------------------------------------------------------------------
@pytest.mark.parametrize(("override", "needle"), [
    ("civ.policy=greedy", "civ.policy"), ("civ.protocols=[closed_loop,bogus]", "civ.protocols"),
    ("civ.protocols=[]", "civ.protocols"), ("civ.draws=0", "civ.draws"),
    ("--draws=0", "--draws 0"),
])
def test_bad_civ_values_are_one_line_errors(runner, runs_root, override, needle):
    assert_one_line_error(invoke(runner, "civ-corr", *TINY, override), needle)


def test_civ_params_defaults_measure_both_protocols_with_the_stochastic_policy():
    p = CivCorrParams()
    assert p.protocols == ("closed_loop", "withhold_h") and p.policy == "stochastic"
    assert p.replicates % 2 == 0 and p.draws % 2 == 0  # two equal halves for the reliability


def test_weighted_spearman_is_spearman_on_the_repeated_pairs():
    """A cluster bootstrap replicate, as multiplicities, gives the ρ of the rows it repeats."""
    from wmcdt_cli.analysis.civ_stats import weighted_spearman_rows
    from wmcdt_cli.analysis.robust import spearman

    rng = np.random.default_rng(2)
    for n in (3, 8, 60):
        x, y = rng.integers(0, 4, n).astype(float), rng.normal(size=n)
        weights = rng.integers(0, 3, (20, n)).astype(float)
        weights[:, 0] += 1
        weights[0] = 0
        weights[0, :2] = [1, 5]  # two pairs; constant x there when they tie
        got = weighted_spearman_rows(x, y, weights)
        for r in range(len(weights)):
            rows = np.repeat(np.arange(n), weights[r].astype(int))
            want = spearman(x[rows], y[rows])
            assert (math.isnan(want) and math.isnan(got[r])) or got[r] == pytest.approx(
                want, abs=1e-12), (n, r)
