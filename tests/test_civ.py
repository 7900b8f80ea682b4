"""CIV-guided reverse pruning, the gate, twin returns, the civ selector and the episode replay."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from wmcdt_cli.control import Actor, ControlParams
from wmcdt_cli.methods.replay import EpisodeReplay
from wmcdt_cli.selection import Gate, Selector, gate_priority, packet_bits, reverse_prune
from wmcdt_cli.selection.civ import twin_returns
from wmcdt_cli.semantics import monte_carlo_returns
from wmcdt_cli.twin import RSSM, TwinParams, TwinState

N = 8
V = np.array([3.0, -1.0, 0.5, 0.0, 2.0, -0.2, 0.05, 1.0])  # token values of an additive Q
BIG = 10_000


def additive(values: np.ndarray):
    """Q(B) = Σ_{n∈B} v_n for (K, N) values, as reverse_prune calls it: rows (R,) and
    (R, S, N) subsets → (R, S)."""
    values = np.atleast_2d(values)

    def q(rows: np.ndarray, masks: np.ndarray) -> np.ndarray:
        assert masks.ndim == 3 and masks.shape[0] == len(rows)
        return (masks * values[rows, None, :]).sum(-1)

    return q


def redundant(values: np.ndarray):
    """Q(B) = max(0, max_{n∈B} v_n): tokens that carry the same information are redundant."""
    values = np.atleast_2d(values)

    def q(rows: np.ndarray, masks: np.ndarray) -> np.ndarray:
        return np.where(masks > 0, values[rows, None, :], 0.0).max(-1)

    return q


def prune(values, alpha=0.0, lengths=None, budget=BIG, initial=None, **kw):
    values = np.atleast_2d(values)
    lengths = np.full(values.shape, 8) if lengths is None else np.atleast_2d(lengths)
    initial = np.ones(values.shape, np.int8) if initial is None else np.atleast_2d(initial)
    return reverse_prune(additive(values), initial, lengths, alpha, budget, **kw)[:2]


# ---- reverse_prune with an additive Q ----------------------------------------------------------

def test_unpriced_pruning_keeps_exactly_the_positive_tokens():
    """α = 0: every token with v ≤ 0 is dropped and every token with v > 0 kept."""
    final, _ = prune(V, alpha=0.0)
    assert final.shape == (1, N)
    np.testing.assert_array_equal(final[0], (V > 0).astype(np.int8))


def test_price_removes_tokens_worth_less_than_their_bits():
    """Γ = v − αℓ: with αℓ = 0.08 the v = 0.05 token goes too; with αℓ = 0.8 also v = 0.5."""
    final, _ = prune(V, alpha=0.01)
    np.testing.assert_array_equal(final[0], (V > 0.08).astype(np.int8))
    assert final[0, 6] == 0 and final[0, 2] == 1
    final, _ = prune(V, alpha=0.1)
    np.testing.assert_array_equal(final[0], (V > 0.8).astype(np.int8))


def test_price_uses_each_tokens_own_length():
    """The same value survives a short code and not a long one."""
    values = np.full(N, 0.5)
    lengths = np.array([1, 2, 4, 8, 16, 32, 64, 100])
    final, _ = prune(values, alpha=0.02, lengths=lengths)
    np.testing.assert_array_equal(final[0], (0.02 * lengths < 0.5).astype(np.int8))


def test_first_pass_civ_is_the_token_value_on_the_initial_set():
    """CIV̂(B⁽⁰⁾) = Q(B⁽⁰⁾) − Q(B⁽⁰⁾∖{n}) = v_n on B⁽⁰⁾, NaN elsewhere."""
    initial = np.array([1, 1, 0, 1, 1, 0, 1, 1], np.int8)
    final, civ = prune(V, alpha=0.01, initial=initial)
    np.testing.assert_allclose(civ[0, initial == 1], V[initial == 1], atol=1e-12)
    assert np.isnan(civ[0, initial == 0]).all()
    assert not (final[0] & (1 - initial)).any()  # nothing outside B⁽⁰⁾ is ever added


def test_unpriced_ignores_alpha():
    """priced=False ranks by CIV̂ alone, whatever α."""
    free, civ_free = prune(V, alpha=0.0)
    for alpha in (0.01, 0.1, 10.0):
        final, civ = prune(V, alpha=alpha, priced=False)
        np.testing.assert_array_equal(final, free)
        np.testing.assert_array_equal(civ, civ_free)


@pytest.mark.parametrize("alpha", [0.0, 0.01, 0.1])
@pytest.mark.parametrize("priced", [True, False])
def test_one_pass_equals_iterative_for_additive_q(alpha, priced):
    """CIV̂ of an additive Q does not change as tokens go: one pass removes the same set."""
    a, civ_a = prune(V, alpha=alpha, priced=priced)
    b, civ_b = prune(V, alpha=alpha, priced=priced, iterative=False)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(civ_a, civ_b)


@pytest.mark.parametrize("iterative", [True, False])
def test_budget_removes_the_lowest_gamma_until_it_fits(iterative):
    """Equal lengths, budget of 3 tokens: the three largest positive Γ remain."""
    final, _ = prune(V, alpha=0.01, budget=24, iterative=iterative)
    assert set(np.flatnonzero(final[0])) == {0, 4, 7}  # v = 3, 2, 1


def _greedy_reference(values, lengths, alpha, budget):
    """Drop the lowest Γ = v − αℓ while some Γ ≤ 0 or the bits exceed the budget."""
    active = list(range(len(values)))
    while active:
        gamma = [values[n] - alpha * lengths[n] for n in active]
        worst = int(np.argmin(gamma))
        if gamma[worst] > 0 and sum(lengths[n] for n in active) <= budget:
            break
        active.pop(worst)
    return set(active)


@settings(max_examples=60, deadline=None)
@given(values=st.lists(st.integers(-8, 16).map(lambda x: x / 4), min_size=N, max_size=N),
       lengths=st.lists(st.integers(1, 24), min_size=N, max_size=N),
       alpha=st.sampled_from([0.0, 0.0625, 0.25]), budget=st.integers(0, 120))
def test_iterative_budget_matches_greedy_lowest_gamma(values, lengths, alpha, budget):
    """Additive Q, variable lengths: the result fits the budget, keeps only Γ > 0 and equals the
    greedy drop-the-lowest-Γ reference (values and prices exact in binary, so ties agree)."""
    values, lengths = np.array(values), np.array(lengths)
    final, _ = prune(values, alpha=alpha, lengths=lengths, budget=budget)
    kept = set(np.flatnonzero(final[0]))
    assert int((final[0] * lengths).sum()) <= budget
    assert all(values[n] - alpha * lengths[n] > 0 for n in kept)
    assert kept == _greedy_reference(values, lengths, alpha, budget)


def test_one_pass_budget_fit_ranks_by_gamma_with_variable_lengths():
    """v = (3, 5), ℓ = (1, 30), α = 0.1, budget 29: Γ = (2.9, 2.0), so token 1 goes and token 0
    fits; iterative and one-pass pruning should agree for an additive Q."""
    values, lengths = np.array([3.0, 5.0]), np.array([1, 30])
    iterative, _ = prune(values, alpha=0.1, lengths=lengths, budget=29)
    assert set(np.flatnonzero(iterative[0])) == {0}
    one_pass, _ = prune(values, alpha=0.1, lengths=lengths, budget=29, iterative=False)
    np.testing.assert_array_equal(one_pass, iterative)


def test_rows_are_pruned_independently():
    """K slots at once give the same masks and CIV̂ as each slot alone."""
    rng = np.random.default_rng(4)
    values = rng.normal(0.3, 1.0, size=(4, N))
    lengths = rng.integers(1, 16, size=(4, N))
    initial = (rng.random((4, N)) < 0.8).astype(np.int8)
    initial[3] = 0  # an empty B⁽⁰⁾ among them
    budgets = 40
    both, civ = reverse_prune(additive(values), initial, lengths, 0.02, budgets)[:2]
    for k in range(4):
        alone, civ_k = reverse_prune(additive(values[k]), initial[k:k + 1], lengths[k:k + 1],
                                     0.02, budgets)[:2]
        np.testing.assert_array_equal(both[k], alone[0])
        np.testing.assert_array_equal(civ[k], civ_k[0])
    assert not both[3].any() and np.isnan(civ[3]).all()


# ---- reverse_prune with a redundant (non-additive) Q -------------------------------------------

def test_iterative_pruning_keeps_the_single_best_of_redundant_tokens():
    """Q = max: only the best token has CIV̂ > 0 at the end, so exactly it remains."""
    values = np.array([1.0, 3.0, 2.0, 2.5, 0.5, 2.9, 0.1, 1.5])
    final, civ = reverse_prune(redundant(values), np.ones((1, N), np.int8), np.full((1, N), 8),
                               0.001, BIG)[:2]
    assert list(np.flatnonzero(final[0])) == [1]
    np.testing.assert_allclose(civ[0], np.where(np.arange(N) == 1, 3.0 - 2.9, 0.0))


def test_iterative_pruning_keeps_one_of_two_duplicates():
    """Two identical best tokens each have CIV̂ = 0 in the first pass: one pass drops both, the
    iterative pass drops one and then finds the other worth its bits."""
    values = np.array([3.0, 1.0, 3.0, 0.5, 0.0, 0.0, 0.0, 0.0])
    args = (np.ones((1, N), np.int8), np.full((1, N), 8), 0.001, BIG)
    final = reverse_prune(redundant(values), *args).masks
    kept = np.flatnonzero(final[0])
    assert len(kept) == 1 and kept[0] in (0, 2)
    one_pass = reverse_prune(redundant(values), *args, iterative=False).masks
    assert not one_pass.any()


# ---- gate --------------------------------------------------------------------------------------

def test_gate_priority_excludes_p_at_most_one_half():
    p = np.array([0.0, 0.2, 0.5, 0.5000001, 0.7, 1.0])
    out = gate_priority(p)
    assert np.isneginf(out[:3]).all()
    np.testing.assert_array_equal(out[3:], p[3:])


def test_gate_starts_by_keeping_every_token():
    """The initial logit makes p > ½ everywhere; the output has one logit per token."""
    torch.manual_seed(0)
    gate = Gate(token_dim=8, hidden=16)
    tokens = torch.randn(5, 3, N, 8)
    logits = gate(tokens)
    assert logits.shape == (5, 3, N)
    assert bool((torch.sigmoid(logits) > 0.5).all())
    assert gate(tokens[0, 0]).shape == (N,)
    closed = Gate(token_dim=8, hidden=16, initial_logit=-4.0)
    assert bool((torch.sigmoid(closed(tokens)) < 0.5).all())


# ---- twin returns ------------------------------------------------------------------------------

K, S, D, A = 2, 4, 8, 3


def _twin_and_actor():
    torch.manual_seed(0)
    twin = RSSM(TwinParams(deter_dim=16, stoch_dim=4, hidden_dim=16), num_tokens=N, token_dim=D,
                action_dim=A)
    actor = Actor(twin.params.feature_dim, A, ControlParams(hidden_dim=16))
    g = torch.Generator().manual_seed(1)
    before = TwinState(torch.randn(K, 16, generator=g), torch.randn(K, 4, generator=g))
    prev = torch.rand(K, A, generator=g) * 2 - 1
    full = torch.randn(K, N, D, generator=g)
    return twin, actor, before, prev, full


def _masks() -> torch.Tensor:
    masks = torch.zeros(K, S, N, dtype=torch.int8)
    masks[:, 0] = 1
    masks[:, 1] = 1  # same as column 0
    masks[:, 2, :4] = 1
    return masks  # column 3: the empty set


@pytest.mark.parametrize("horizon", [1, 3])
def test_twin_returns_shape_and_common_random_numbers(horizon):
    """(K, S) returns; identical subsets in one row get identical Q̂ (shared noise), different
    subsets differ; a seeded generator reproduces them."""
    twin, actor, before, prev, full = _twin_and_actor()
    q = twin_returns(twin, actor, before, prev, full, _masks(), horizon, 0.9,
                     torch.Generator().manual_seed(7))
    assert q.shape == (K, S) and torch.isfinite(q).all()
    torch.testing.assert_close(q[:, 0], q[:, 1], rtol=1e-6, atol=1e-6)
    assert not torch.allclose(q[:, 0], q[:, 2])
    assert not torch.allclose(q[:, 0], q[:, 3])
    again = twin_returns(twin, actor, before, prev, full, _masks(), horizon, 0.9,
                         torch.Generator().manual_seed(7))
    torch.testing.assert_close(q, again)


def test_twin_returns_horizon_one_is_the_first_imagined_reward():
    """H = 1: Q̂(B) = r̂(s_1), the reward of one prior step under π² from the re-filtered state."""
    twin, actor, before, prev, full = _twin_and_actor()
    masks = torch.ones(K, 1, N, dtype=torch.int8)
    q = twin_returns(twin, actor, before, prev, full, masks, 1, 0.5,
                     torch.Generator().manual_seed(3))
    g = torch.Generator().manual_seed(3)
    post_noise = torch.randn(1, K, 1, 4, generator=g)[0, :, 0]
    action_noise = torch.randn(1, K, 1, A, generator=g)[0, :, 0]
    state_noise = torch.randn(1, K, 1, 4, generator=g)[0, :, 0]
    with torch.no_grad():
        start, _, _ = twin.filter(before, prev, full, torch.ones(K, N), post_noise)
        action, _ = actor.action(start.features(), action_noise)
        after = twin.imagine_step(start, action, state_noise)
        expected = twin.reward(after.features())
    torch.testing.assert_close(q[:, 0], expected, rtol=1e-5, atol=1e-6)


# ---- the civ selector --------------------------------------------------------------------------

@settings(max_examples=150, deadline=None)
@given(p=st.lists(st.floats(0, 1), min_size=N, max_size=N).map(np.array),
       lengths=st.lists(st.integers(1, 24), min_size=N, max_size=N).map(np.array),
       budget=st.integers(0, 200))
def test_civ_selector_sends_only_open_gates_within_budget(p, lengths, budget):
    mask = Selector(kind="civ").select(lengths, budget, np.random.default_rng(0), scores=p)
    assert set(np.unique(mask)) <= {0, 1}
    assert not mask[p <= 0.5].any()
    assert packet_bits(mask, lengths) <= budget


def test_civ_selector_takes_the_most_probable_open_gates():
    p = np.array([0.9, 0.1, 0.6, 0.5, 0.99, 0.7, 0.2, 0.55])
    lengths = np.full(N, 8)
    mask = Selector(kind="civ").select(lengths, BIG, None, scores=p)
    np.testing.assert_array_equal(mask, (p > 0.5).astype(np.int8))
    mask = Selector(kind="civ").select(lengths, 24, None, scores=p)
    assert set(np.flatnonzero(mask)) == {4, 0, 5}


def test_civ_selector_needs_scores():
    with pytest.raises(ValueError, match="gate"):
        Selector(kind="civ").select(np.full(N, 8), 64, np.random.default_rng(0))


# ---- episode replay ----------------------------------------------------------------------------

GAMMA = 0.9


def _replay(capacity: int) -> EpisodeReplay:
    return EpisodeReplay(capacity, (2, 2, 3), 2, 4, 3, GAMMA)


def _add_episode(replay: EpisodeReplay, rewards, start_id: int) -> None:
    """An episode of len(rewards) actions: len + 1 entries; entry i carries its id in proprio[0]
    and r_{i−1} in reward_in (0 at the first entry)."""
    for i in range(len(rewards) + 1):
        replay.add(np.full((2, 2, 3), i, np.uint8), np.array([start_id + i, 0.0]),
                   np.ones(4), np.full(3, 0.1 * i), 0.0 if i == 0 else rewards[i - 1],
                   i < len(rewards), i == 0)
    replay.end_episode()


def test_replay_returns_are_the_discounted_future_rewards():
    """ret_t = Σ_k γ^k r_{t+k} with r_t the next entry's reward_in; 0 at the final entry."""
    replay = _replay(20)
    rewards = [1.0, 0.0, 2.0, -1.0, 0.5]
    _add_episode(replay, rewards, 0)
    ret = replay.data["ret"][: len(rewards) + 1]
    expected = [sum(GAMMA**k * r for k, r in enumerate(rewards[t:])) for t in range(6)]
    np.testing.assert_allclose(ret, expected, rtol=1e-6)
    np.testing.assert_allclose(ret[:-1], monte_carlo_returns(np.array(rewards), GAMMA),
                               rtol=1e-6)
    assert replay.data["ret_known"][:6].all() and not replay.data["ret_known"][6:].any()
    assert replay.size == 6 and replay.head == 6 and replay.open == []


def test_replay_returns_survive_an_episode_longer_than_the_buffer():
    """The rows still held after wrapping inside one episode get that episode's true returns."""
    replay = _replay(4)
    rewards = [1.0, 2.0, 3.0, 4.0, 5.0]  # 6 entries in 4 rows
    _add_episode(replay, rewards, 0)
    ids = replay.data["proprio"][:, 0].astype(int)
    expected = [sum(GAMMA**k * r for k, r in enumerate(rewards[t:])) for t in range(6)]
    np.testing.assert_allclose(replay.data["ret"], [expected[i] for i in ids], rtol=1e-6)


def test_replay_windows_are_consecutive_and_never_straddle_the_head():
    """After wrapping, every window is consecutive in arrival order (ids increase by one), so it
    never joins the newest slot to the oldest; first[:, 0] is set without touching the buffer."""
    replay = _replay(10)
    next_id = 0
    for rewards in ([1.0, 2.0, 3.0], [0.5] * 6, [2.0] * 4, [1.0, 1.0]):
        _add_episode(replay, rewards, next_id)
        next_id += len(rewards) + 1
    assert replay.size == 10 and replay.head == next_id % 10
    stored_first = replay.data["first"].copy()
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(20):
        out = replay.sample(rng, 8, 4)
        assert out["image"].shape == (8, 4, 2, 2, 3) and out["action"].shape == (8, 4, 3)
        ids = out["proprio"][..., 0].astype(int)
        assert (np.diff(ids, axis=1) == 1).all()
        assert ids.min() >= next_id - 10 and ids.max() < next_id
        assert out["first"][:, 0].all()
        seen.update(ids[:, 0].tolist())
    np.testing.assert_array_equal(replay.data["first"], stored_first)
    assert seen == set(range(next_id - 10, next_id - 4 + 1))  # every valid start occurs
    with pytest.raises(ValueError):
        replay.sample(rng, 1, 11)


def test_replay_state_dict_round_trips():
    """A loaded replay holds the same data, counters and open episode, and samples identically."""
    for capacity, episodes in ((30, 2), (8, 3)):  # partly filled, and wrapped
        replay = _replay(capacity)
        next_id = 0
        for e in range(episodes):
            _add_episode(replay, [float(e)] * 3, next_id)
            next_id += 4
        replay.add(np.zeros((2, 2, 3), np.uint8), np.array([99.0, 0.0]), np.ones(4),
                   np.zeros(3), 0.0, True, True)  # an episode still open
        copy = _replay(capacity)
        copy.load_state_dict(replay.state_dict())
        assert (copy.size, copy.head, copy.open) == (replay.size, replay.head, replay.open)
        for key, value in replay.data.items():
            np.testing.assert_array_equal(copy.data[key], value)
        a = replay.sample(np.random.default_rng(5), 4, 3)
        b = copy.sample(np.random.default_rng(5), 4, 3)
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
