"""benchmarks/vision_ladder.py plays the actor, whatever eval settings the run stored last."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import vision_ladder  # noqa: E402


def test_every_variant_flies_the_actor_even_after_a_planned_evaluation():
    stored = {"budget": 96, "eval": {"episodes": 100, "plan": {"samples": 256, "elites": 32}},
              "channel": {"name": "uav_fading"}}
    cfg = vision_ladder.variant(stored, **{"channel": {"name": "ideal"}, "budget": 40})
    assert cfg.eval.plan.samples == 0 and cfg.eval.plan.elites == 32
    assert cfg.channel.name == "ideal" and cfg.budget == 40 and cfg.eval.episodes == 100
    assert stored["eval"]["plan"]["samples"] == 256  # the stored config is not touched
    older = vision_ladder.variant({"budget": 96})  # a config from before eval.plan existed
    assert older.eval.plan.samples == 0
