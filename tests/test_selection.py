"""Budget enforcement (property-based) and the non-learned selectors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wmcdt_cli.selection import (
    Selector,
    fit_budget,
    fit_budget_many,
    max_tokens,
    packet_bits,
    sample_selection,
    sample_selections,
)

N = 32
lengths_st = st.lists(st.integers(1, 24), min_size=N, max_size=N).map(np.array)
priority_st = st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=N, max_size=N).map(
    np.array)


@settings(max_examples=300, deadline=None)
@given(priority=priority_st, lengths=lengths_st, budget=st.integers(0, 400),
       header=st.integers(0, 16))
def test_fit_budget_never_exceeds_the_budget(priority, lengths, budget, header):
    mask = fit_budget(priority, lengths, budget, header)
    assert set(np.unique(mask)) <= {0, 1}
    assert packet_bits(mask, lengths, header) <= budget


@settings(max_examples=200, deadline=None)
@given(priority=priority_st, lengths=lengths_st, budget=st.integers(0, 400))
def test_fit_budget_is_greedy_by_priority(priority, lengths, budget):
    mask = fit_budget(priority, lengths, budget)
    room = budget
    for n in np.lexsort((np.arange(N), -priority)):
        fits = lengths[n] <= room
        assert bool(mask[n]) == fits  # taken exactly when it fits at its turn
        room -= lengths[n] * fits


rows_st = st.integers(1, 6)


@settings(max_examples=200, deadline=None)
@given(rows=rows_st, seed=st.integers(0, 2**31), budget=st.integers(-8, 400),
       header=st.integers(0, 16), equal=st.booleans())
def test_fit_budget_many_equals_fit_budget_row_by_row(rows, seed, budget, header, equal):
    rng = np.random.default_rng(seed)
    priority = rng.choice([-np.inf, 0.5, 0.25], (rows, N)) if seed % 3 == 0 else \
        np.where(rng.random((rows, N)) < 0.3, -np.inf, rng.random((rows, N)))  # ties, −inf
    lengths = np.full(N, 8) if equal else rng.integers(1, 24, N)
    budgets = budget + rng.integers(0, 50, rows)  # a budget per row
    many = fit_budget_many(priority, lengths, budgets, header)
    single = np.stack([fit_budget(p, lengths, int(b), header)
                       for p, b in zip(priority, budgets, strict=True)])
    np.testing.assert_array_equal(many, single)
    np.testing.assert_array_equal(fit_budget_many(priority, lengths, budget, header),
                                  np.stack([fit_budget(p, lengths, budget, header)
                                            for p in priority]))


@settings(max_examples=100, deadline=None)
@given(rows=rows_st, seed=st.integers(0, 2**31), budget=st.integers(0, 300))
def test_sample_selections_draw_what_row_by_row_sampling_draws(rows, seed, budget):
    probs = np.random.default_rng(seed).random((rows, N))
    lengths = np.full(N, 8)
    one, many = np.random.default_rng(seed + 1), np.random.default_rng(seed + 1)
    pairs = [sample_selection(p, lengths, budget, one) for p in probs]
    sampled, masks = sample_selections(probs, lengths, budget, many)
    np.testing.assert_array_equal(sampled, np.stack([s for s, _ in pairs]))
    np.testing.assert_array_equal(masks, np.stack([m for _, m in pairs]))
    assert one.random() == many.random()  # and the stream continues in the same place


@settings(max_examples=200, deadline=None)
@given(priority=priority_st, bits=st.integers(1, 16), budget=st.integers(0, 600))
def test_equal_lengths_send_top_m_tokens(priority, bits, budget):
    lengths = np.full(N, bits)
    mask = fit_budget(priority, lengths, budget)
    m = max_tokens(lengths, budget)
    assert m == min(N, budget // bits) and mask.sum() == m
    if 0 < m < N:  # TopM: every sent token ranks at or above every unsent one
        assert priority[mask == 1].min() >= priority[mask == 0].max()


@settings(max_examples=200, deadline=None)
@given(lengths=lengths_st, budget=st.integers(0, 400), seed=st.integers(0, 2**32 - 1),
       kind=st.sampled_from(["random", "fixed_topk", "saliency_topk", "confidence_topk"]))
def test_no_selector_exceeds_the_budget(lengths, budget, seed, kind):
    rng = np.random.default_rng(seed)
    mask = Selector(kind).select(lengths, budget, rng, scores=rng.normal(size=N))
    assert packet_bits(mask, lengths) <= budget


def test_paper_budgets_send_budget_over_eight_tokens():
    lengths = np.full(N, 8)
    for budget in (64, 96, 128, 160, 192):
        mask = Selector("random").select(lengths, budget, np.random.default_rng(0))
        assert mask.sum() == budget // 8 and packet_bits(mask, lengths) == budget


def test_fixed_topk_takes_its_positions_in_order():
    lengths = np.full(N, 8)
    mask = Selector("fixed_topk", positions=(5, 3, 9, 1)).select(lengths, 24, None)
    assert list(np.flatnonzero(mask)) == [3, 5, 9]
    centre = Selector("fixed_topk").select(lengths, 32, None)
    assert set(np.flatnonzero(centre)) == {11, 12, 19, 20}  # the 4 patches around the centre


def test_fixed_topk_follows_the_encoders_grid_unless_told_otherwise():
    from wmcdt_cli.methods.base import token_grid
    from wmcdt_cli.selection import selector_from_dict

    strips = selector_from_dict({"name": "fixed_topk"}, token_grid({"grid_rows": 1,
                                                                    "grid_cols": 32}))
    centre = strips.select(np.full(N, 8), 32, None)
    assert set(np.flatnonzero(centre)) == {14, 15, 16, 17}  # the 4 strips around the centre
    own = selector_from_dict({"name": "fixed_topk", "grid_rows": 4, "grid_cols": 8}, (1, 32))
    assert (own.grid_rows, own.grid_cols) == (4, 8)
    assert (selector_from_dict({"name": "random"}, token_grid({})).grid_rows) == 4


def test_score_selectors_take_the_highest_scores():
    scores = np.arange(N, dtype=float)
    mask = Selector("saliency_topk").select(np.full(N, 8), 40, None, scores=scores)
    assert set(np.flatnonzero(mask)) == {27, 28, 29, 30, 31}
    with pytest.raises(ValueError, match="saliency"):
        Selector("saliency_topk").select(np.full(N, 8), 40, None)
    event = Selector("event_topk")
    assert event.needs == "event"
    assert set(np.flatnonzero(event.select(np.full(N, 8), 24, None, scores=-scores))) == {0, 1, 2}


def test_all_ignores_the_budget_and_says_so():
    sel = Selector("all")
    assert sel.ignores_budget and sel.select(np.full(N, 8), 64, None).sum() == N


def test_bad_selector_configs():
    with pytest.raises(ValueError, match="kind"):
        Selector("best")
    with pytest.raises(ValueError, match="positions"):
        Selector("fixed_topk", positions=(1, 1))
