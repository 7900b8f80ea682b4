"""A small learning run: WM-CDT learns the easy world from the tokens it selects (slow).

The acceptance bound of docs/results.md: at 96 bits/slot on ``world=easy``, ``wmcdt train``
for ENV_STEPS env steps (stage 1 included, a few minutes on 2 cores) gives a controller that
``wmcdt eval`` measures at >= 90 % success over 20 fixed eval episodes.
"""

from __future__ import annotations

import pytest

from wmcdt_cli.cli import app
from wmcdt_cli.runlog import read_topics

ENV_STEPS = 10000
SETTINGS = ["world=easy", "budget=96", "seed=0", "pretrain.transitions=10000",
            "pretrain.steps=600", f"train.env_steps={ENV_STEPS}", "train.eval_every=3000",
            "train.eval_episodes=5", "train.checkpoint_every=100000", "method.prefill_steps=1000",
            "method.gate_start_steps=6000", "progress=false"]


@pytest.mark.slow
def test_wmcdt_reaches_90_percent_success_on_the_easy_world(runner, runs_root):
    trained = runner.invoke(app, ["train", *SETTINGS])
    assert trained.exit_code == 0, trained.output
    evaluated = runner.invoke(app, ["eval", "--episodes", "20", "method=wmcdt", *SETTINGS])
    assert evaluated.exit_code == 0, evaluated.output
    log = read_topics(runs_root / "default/wmcdt-civ/budget=96/seed=0/eval-budget=96.mcap",
                      ["/episode", "/step"])
    episodes = log.records["/episode"]
    success = sum(e["success"] for e in episodes) / len(episodes)
    assert success >= 0.9, [(e["success"], e["collision"], e["length"]) for e in episodes]
    assert all(s["bits"] <= 96 for s in log.records["/step"])
