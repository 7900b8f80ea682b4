"""The report's selectors part: one method's selectors, paired on the same evaluation episodes."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from wmcdt_cli.analysis.selectors import paired_difference, selector_frame, selector_table


def runs(selector: str, success: dict[int, list[int]], ret: float = 2.0, bits: float = 500.0,
         budget: int = 96, method: str = "wmcdt") -> list[dict]:
    """Final-evaluation episodes of one run per seed: episode i on env seed 1000 + i."""
    return [{"method": method, "selector": selector, "budget": budget, "seed": seed,
             "env_seed": 1000 + i, "success": bool(s), "discounted_return": ret,
             "discounted_bits": bits} for seed, outcomes in success.items()
            for i, s in enumerate(outcomes)]


def test_the_difference_is_taken_pair_by_pair_against_the_methods_own_selector():
    final = pl.DataFrame(
        runs("civ", {0: [1, 1, 1, 0], 1: [1, 0, 1, 1]}, ret=3.0, bits=600.0)
        + runs("random", {0: [1, 0, 1, 0], 1: [0, 0, 1, 1]}, ret=2.0, bits=500.0)
        + runs("random", {0: [1, 1, 1, 1]}, budget=64)  # no civ run at 64: no row
        + runs("civ", {2: [1, 1]}))  # seed 2 has no random partner: not paired
    frame = selector_frame(final, [], reps=200)
    assert frame.height == 1
    row = frame.to_dicts()[0]
    assert (row["reference"], row["selector"], row["seeds"], row["pairs"]) == ("civ", "random",
                                                                                2, 8)
    assert row["d_success"] == pytest.approx(100.0 * (6 - 4) / 8)
    assert row["d_eta"] == pytest.approx(3.0 / 0.6 - 2.0 / 0.5)  # ratios of means
    assert row["d_success_low"] <= row["d_success"] <= row["d_success_high"]
    cells = selector_table(frame, []).rows[0]
    assert cells[2:6] == ["civ", "random", "2", "8"] and cells[6].startswith("+25.0 [")


def test_identical_selectors_differ_by_exactly_nothing():
    outcomes = {0: [1, 0, 1, 1, 0], 1: [0, 0, 1, 1, 1], 2: [1, 1, 1, 0, 0]}
    frame = selector_frame(pl.DataFrame(runs("civ", outcomes) + runs("random", outcomes)), [],
                           reps=200)
    row = frame.to_dicts()[0]
    assert [row[k] for k in ("d_success", "d_success_low", "d_success_high")] == [0, 0, 0]
    assert row["p_better"] == 0.0


def test_the_seeds_own_variance_widens_the_interval_beyond_resampling_episodes():
    """Two seeds that disagree (+60 and −20 points): resampling seeds spans both, episodes
    alone (one pooled seed) would give a narrow interval around +20."""
    rng = np.random.default_rng(0)

    def seed_pairs(d_success: float) -> np.ndarray:
        ref = (rng.random(200) < 0.5 + d_success / 2).astype(float)
        other = (rng.random(200) < 0.5 - d_success / 2).astype(float)
        ones = np.ones(200)
        return np.stack([ref, ones, ones, other, ones, ones])

    a, b = seed_pairs(0.6), seed_pairs(-0.2)
    two = paired_difference([a, b], reps=500)
    pooled = paired_difference([np.concatenate([a, b], axis=1)], reps=500)
    assert two["d_success"] == pytest.approx(pooled["d_success"])
    assert two["d_success_high"] - two["d_success_low"] > \
        2 * (pooled["d_success_high"] - pooled["d_success_low"])
    assert two["d_success_low"] < 0 < pooled["d_success_low"]
