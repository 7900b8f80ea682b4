"""benchmarks/belief_dagger.py: the run's agent filters its belief; only the actor is replaced."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch
from test_civ_corr import _env, _wmcdt_agent

from wmcdt_cli.loop import EpisodeSpec, run_episode
from wmcdt_cli.runlog import MemorySink, RunLog

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from belief_dagger import BeliefDaggerAgent, BeliefPolicy  # noqa: E402

LABEL = np.array([0.5, 0.1, -0.2], np.float32)


class FixedLabeller:
    def __init__(self):
        self.resets = 0

    def reset(self, info):
        self.resets += 1

    def label(self, info):
        return LABEL.copy()


class Recorder(BeliefDaggerAgent):
    """Keeps what each slot flew and what the state carries on to the next filter step."""

    def act(self, state, obs, info, reception=None):
        state, action, extra = super().act(state, obs, info, reception)
        self.flown.append((action.copy(), state["action"][0].numpy().copy(),
                           state["twin"].features()[0].numpy().copy()))
        return state, action, extra


def _fly(agent) -> dict:
    spec = EpisodeSpec(episode=0, env_seed=3, agent_seed=3, mode="eval", method="wmcdt",
                       selector="civ", budget=96, seed=0, gamma=0.99, n_tokens=32)
    with RunLog([MemorySink()]) as log:
        return run_episode(_env("ideal"), agent, log, spec, 0)


def test_the_labels_fly_and_the_next_belief_step_reads_the_action_flown():
    labeller = FixedLabeller()
    agent = Recorder(_wmcdt_agent(), None, labeller, 1.0, 0.0, np.random.default_rng(0))
    agent.flown = []
    episode = _fly(agent)
    assert labeller.resets == 1 and len(agent.rows) == episode["length"] == len(agent.flown)
    for (action, carried, feat), (kept, label) in zip(agent.flown, agent.rows, strict=True):
        np.testing.assert_array_equal(action, LABEL)
        np.testing.assert_array_equal(carried, action)  # not the replaced actor's action
        np.testing.assert_array_equal(kept, feat)  # the features the slot was labelled at
        np.testing.assert_array_equal(label, LABEL)


def test_without_a_labeller_the_fitted_policy_flies_from_the_belief_features():
    base = _wmcdt_agent()
    torch.manual_seed(1)
    policy = BeliefPolicy(base.model.twin.initial(1).features().shape[-1]).eval()
    agent = Recorder(base, policy, None, 1.0, 0.0, np.random.default_rng(0))
    agent.flown = []
    _fly(agent)
    assert agent.rows == [] and len(agent.flown) > 1
    for action, carried, feat in agent.flown:
        with torch.no_grad():
            expected = policy(None, torch.from_numpy(feat)[None])[0].numpy()
        np.testing.assert_allclose(action, expected, rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(carried, action)
