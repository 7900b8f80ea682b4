"""benchmarks/probe_twin.py's scoring: the rung-2 figures from collected per-slot arrays."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import probe_twin  # noqa: E402


def _collected(n: int, seed: int, informative: bool) -> dict:
    rng = np.random.default_rng(seed)
    classes = np.zeros(n, np.int64)
    classes[rng.choice(n, n // 20, replace=False)] = 1  # 5 % collisions
    crash = (classes == 1).astype(np.float32)[:, None]
    noise = rng.normal(size=(n, 6)).astype(np.float32)
    state = noise + (3.0 * crash if informative else 0.0)
    reward = np.where(classes == 1, -10.0, 0.1).astype(np.float32)
    return {"reward": reward, "r_hat": -reward, "ahead": np.zeros(n, np.float32),
            "classes": classes, "inside": np.ones(n, bool), "hits_1": np.full(n, 0.25),
            "hits_4": np.full(n, 0.125), "p_crash": np.full(n, np.nan),
            "p_crash_ahead": np.full(n, np.nan), "blind_4": noise, "tokens_4": noise,
            "filtered_4": state, "imagined_4": state}


def test_score_reads_the_heads_and_the_state_probes_from_the_collected_slots():
    train, test = _collected(2000, 0, True), _collected(1000, 1, True)
    out = probe_twin.score(test, train, seed=0)
    assert out["collisions"] == 50 and out["slots"] == 1000
    assert out["reward at collision"] == pytest.approx(10.0)  # r̂ = −r here
    assert out["collision AUC k=0"] == 0.0  # −r̂ ranks every crash last
    assert out["collision AUC k=4"] == 0.5  # a constant: ties count half
    assert out["code accuracy k=1"] == 0.25 and out["code accuracy k=4"] == 0.125
    assert out["event head AUC k=0"] is None  # no event head
    assert out["state probe AUC filtered_4"] > 0.9  # the state carries the crash …
    assert abs(out["state probe AUC blind_4"] - 0.5) < 0.15  # … the blind inputs do not


def test_a_state_that_carries_nothing_probes_at_chance():
    train, test = _collected(2000, 2, False), _collected(1000, 3, False)
    assert abs(probe_twin.state_probe(train, test, "filtered_4", 0) - 0.5) < 0.15
