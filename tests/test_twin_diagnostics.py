"""The twin's event diagnostics: rank AUC, episode masks, code recovery, figures on a batch."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from wmcdt_cli.twin import RSSM, TwinParams, event_diagnostics, observe, rank_auc
from wmcdt_cli.twin.diagnostics import _codes, _inside


def test_rank_auc_is_the_mann_whitney_probability():
    assert rank_auc(np.array([0.1, 0.2, 0.9, 0.8]), np.array([0, 0, 1, 1])) == 1.0
    assert rank_auc(np.array([0.9, 0.8, 0.1, 0.2]), np.array([0, 0, 1, 1])) == 0.0
    assert rank_auc(np.ones(4), np.array([0, 1, 0, 1])) == 0.5
    assert math.isnan(rank_auc(np.ones(3), np.zeros(3)))
    rng = np.random.default_rng(0)
    scores, labels = rng.random(500), rng.random(500) < 0.3
    pairs = np.mean([s > t for s in scores[labels] for t in scores[~labels]])
    assert rank_auc(scores, labels) == pytest.approx(pairs)


def test_inside_marks_windows_without_an_episode_start():
    first = torch.tensor([[True, False, False, True, False]])
    np.testing.assert_array_equal(_inside(first, 1).numpy(), [[True, True, False, True]])
    np.testing.assert_array_equal(_inside(first, 2).numpy(), [[True, False, False]])


def test_codes_recover_the_observed_entries():
    torch.manual_seed(0)
    codebook, positions = torch.randn(256, 64), torch.randn(32, 64)
    codes = torch.randint(0, 256, (3, 5, 32))
    assert torch.equal(_codes(codebook[codes] + positions, codebook, positions), codes)


def test_figures_on_a_batch_with_a_crash():
    torch.manual_seed(0)
    twin = RSSM(TwinParams(), 33, 64, 3)
    b, t = 4, 20
    codebook, positions = torch.randn(256, 64), torch.randn(32, 64)
    codes = torch.randint(0, 256, (b, t, 32))
    full = torch.cat([codebook[codes] + positions, torch.randn(b, t, 1, 64)], dim=2)
    reward = torch.full((b, t), 0.3)
    reward[0, 10] = -10.0  # a collision at slot 10 of sequence 0, a new episode from 11
    first = torch.zeros(b, t, dtype=torch.bool)
    first[:, 0], first[0, 11] = True, True
    batch = {"tokens": full, "received": torch.ones(b, t, 33), "full": full,
             "prev_action": torch.zeros(b, t, 3), "reward_in": reward, "first": first}
    states, *_ = observe(twin, full, batch["received"], batch["prev_action"], first)
    out = event_diagnostics(twin, batch, states, codebook, positions)
    assert out["twin/reward_event_mse"] > out["twin/reward_plain_mse"]
    # the mean r̂ at the one collision slot; no success in the batch, so none is logged
    feats = torch.stack([s.features() for s in states], 1)
    with torch.no_grad():
        expected = float(twin.reward(feats)[0, 10])
    assert out["twin/reward_at_collision"] == pytest.approx(expected)
    assert "twin/reward_at_success" not in out
    for k in (1, 4, 16):
        assert 0.0 <= out[f"twin/code_accuracy_{k}"] <= 1.0
    assert 0.0 <= out["twin/collision_auc_1"] <= 1.0 and 0.0 <= out["twin/collision_auc_4"] <= 1
    # the crash at slot 10 is not 16 slots after any filtered slot of its episode: left out
    assert "twin/collision_auc_16" not in out


def test_code_persistence_is_the_share_of_codes_that_stay():
    """A view that never changes persists fully at every k; one whose every code changes each
    slot persists not at all; the posterior decode is scored too."""
    torch.manual_seed(0)
    twin = RSSM(TwinParams(), 32, 64, 3)
    b, t = 2, 20
    codebook, positions = torch.randn(256, 64), torch.randn(32, 64)
    batch = {"received": torch.ones(b, t, 32), "prev_action": torch.zeros(b, t, 3),
             "reward_in": torch.zeros(b, t), "first": torch.zeros(b, t, dtype=torch.bool)}
    batch["first"][:, 0] = True
    for codes, expected in [(torch.randint(0, 256, (b, 1, 32)).expand(b, t, 32), 1.0),
                            ((torch.arange(t)[None, :, None] + torch.zeros(b, 1, 32,
                                                                          dtype=torch.int64)),
                             0.0)]:
        full = codebook[codes] + positions
        states, *_ = observe(twin, full, batch["received"], batch["prev_action"],
                             batch["first"])
        out = event_diagnostics(twin, {**batch, "tokens": full, "full": full}, states,
                                codebook, positions)
        for k in (1, 4, 16):
            assert out[f"twin/code_persistence_{k}"] == expected
        assert 0.0 <= out["twin/code_accuracy_0"] <= 1.0
