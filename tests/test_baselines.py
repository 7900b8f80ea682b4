"""The baselines (AC-RRL, MBPO, AC, PPO): their math against hand-computed values, and each
trained end to end by `wmcdt train` on a tiny preset (logs, checkpoints, resume, eval,
determinism, bad input)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from test_cli import assert_one_line_error

from wmcdt_cli.cli import app
from wmcdt_cli.control import gae
from wmcdt_cli.control.policy_gradient import (
    clipped_value_loss,
    explained_variance,
    gaussian_entropy_sum,
    gaussian_log_prob,
    ppo_clip_loss,
)
from wmcdt_cli.control.sac import SquashedGaussianActor, soft_q_target
from wmcdt_cli.methods.mbpo import MbpoParams, pooled_embedding
from wmcdt_cli.methods.onpolicy import TokenNormalizer
from wmcdt_cli.methods.onpolicy_learn import RewardScaler
from wmcdt_cli.runlog import read_topics
from wmcdt_cli.selection import bernoulli_entropy, bernoulli_log_prob, sample_selection

# ---------------------------------------------------------------------------------------- math


def test_gae_matches_a_hand_computed_rollout():
    # γ = 0.5, λ = 0.5; slot 1 ends its episode by termination, slot 3 by the rollout's end.
    r, v = [1.0, 2.0, 0.0, 1.0], [0.5, 1.0, 0.0, 2.0]
    next_v = [1.0, 9.0, 2.0, 4.0]  # slot 1's next value is ignored: it terminated
    adv = gae(r, v, np.array(next_v), [0, 1, 0, 0], [0, 1, 0, 0], 0.5, 0.5)
    d = [1 + 0.5 * 1.0 - 0.5, 2 - 1.0, 0 + 0.5 * 2.0 - 0.0, 1 + 0.5 * 4.0 - 2.0]
    a3 = d[3]
    a2 = d[2] + 0.25 * a3
    a1 = d[1]  # the recursion restarts after the episode's end
    a0 = d[0] + 0.25 * a1
    np.testing.assert_allclose(adv, [a0, a1, a2, a3])


def test_gae_bootstraps_a_truncated_slot_but_not_a_terminated_one():
    trunc = gae([0.0], [0.0], np.array([3.0]), [0], [1], 0.9, 0.95)
    term = gae([0.0], [0.0], np.array([3.0]), [1], [1], 0.9, 0.95)
    assert trunc[0] == pytest.approx(2.7) and term[0] == 0.0
    one_step = gae([1.0, 1.0], [0.0, 0.0], np.array([1.0, 1.0]), [0, 0], [0, 0], 0.9, 0.0)
    np.testing.assert_allclose(one_step, [1.9, 1.9])  # λ = 0: the TD errors


def test_ppo_clip_loss_and_diagnostics_by_hand():
    old = torch.zeros(3)
    new = torch.log(torch.tensor([1.5, 0.5, 1.1]))
    adv = torch.tensor([1.0, 1.0, -1.0])
    loss, m = ppo_clip_loss(new, old, adv, 0.2)
    # min(ρA, clip(ρ)A): 1.2 (clipped), 0.5 (unclipped is smaller), −1.1
    assert loss.item() == pytest.approx(-(1.2 + 0.5 - 1.1) / 3)
    assert m["train/clipfrac"] == pytest.approx(2 / 3)
    ratio = torch.tensor([1.5, 0.5, 1.1])
    assert m["train/approx_kl"] == pytest.approx(((ratio - 1) - ratio.log()).mean().item())


def test_clipped_value_loss_takes_the_larger_error():
    v, old, ret = torch.tensor([2.0]), torch.tensor([0.0]), torch.tensor([2.0])
    assert clipped_value_loss(v, old, ret, 0.5).item() == pytest.approx(0.5 * 1.5**2)
    assert clipped_value_loss(v, old, ret, None).item() == 0.0


def test_explained_variance_of_perfect_and_constant_critics():
    target = torch.tensor([1.0, 2.0, 3.0, 4.0])
    assert explained_variance(target, target) == pytest.approx(1.0)
    assert explained_variance(torch.full((4,), 2.5), target) == pytest.approx(0.0)
    assert math.isnan(explained_variance(target, torch.ones(4)))


def test_gaussian_log_prob_and_entropy_closed_forms():
    mean, log_std = torch.zeros(2), torch.log(torch.tensor([1.0, 2.0]))
    a = torch.tensor([1.0, -2.0])
    expected = sum(torch.distributions.Normal(0.0, s).log_prob(x).item()
                   for x, s in zip(a, (1.0, 2.0), strict=True))
    assert gaussian_log_prob(a, mean, log_std).item() == pytest.approx(expected, rel=1e-6)
    assert gaussian_entropy_sum(log_std).item() == pytest.approx(
        torch.distributions.Normal(mean, log_std.exp()).entropy().sum().item(), rel=1e-6)


def test_bernoulli_gate_log_prob_and_entropy():
    logits = torch.tensor([0.0, 2.0, -1.0])
    b = torch.tensor([1.0, 0.0, 1.0])
    p = torch.sigmoid(logits)
    expected = (b * p.log() + (1 - b) * (1 - p).log()).sum()
    assert bernoulli_log_prob(logits, b).item() == pytest.approx(expected.item(), rel=1e-6)
    entropy = -(p * p.log() + (1 - p) * (1 - p).log()).sum()
    assert bernoulli_entropy(logits).item() == pytest.approx(entropy.item(), rel=1e-6)


def test_sampled_selection_fits_the_budget_in_an_order_that_ignores_the_gate():
    rng = np.random.default_rng(0)
    lengths = np.full(6, 8)
    counts = np.zeros(6)
    for _ in range(4000):
        sampled, mask = sample_selection(np.full(6, 0.999), lengths, 24, rng)
        assert mask.sum() == 3 and np.all(mask <= sampled)
        counts += mask
    # every sampled token is equally likely to be sent: the order is uniform, not by p
    np.testing.assert_allclose(counts / 4000, 0.5, atol=0.03)
    sampled, mask = sample_selection(np.zeros(6), lengths, 24, rng)
    assert sampled.sum() == 0 and mask.sum() == 0


def test_token_normalizer_matches_the_statistics_of_all_data():
    norm = TokenNormalizer(3, clip=10.0, enabled=True)
    data = torch.randn(500, 3, dtype=torch.float64) * torch.tensor([1.0, 2.0, 3.0]) + 5.0
    for chunk in data.split(120):
        norm.update(chunk)
    np.testing.assert_allclose(norm.mean, data.mean(0), atol=1e-4)
    np.testing.assert_allclose(norm.var, data.var(0, unbiased=False), rtol=1e-3)


def test_reward_scaler_divides_by_the_std_of_the_discounted_return():
    scaler = RewardScaler(gamma=0.5, clip=10.0, enabled=True)
    returns, out = [], []
    g = 0.0
    for r in [1.0, 2.0, 3.0, 4.0]:
        g = 0.5 * g + r
        returns.append(g)
        out.append(scaler(r, end=False))
    assert out[-1] == pytest.approx(4.0 / math.sqrt(np.var(returns) + 1e-8),
                                    rel=1e-3)


def test_squashed_gaussian_log_prob_is_the_change_of_variables():
    torch.manual_seed(0)
    actor = SquashedGaussianActor(4, 2, 16)
    z, eps = torch.randn(5, 4), torch.randn(5, 2)
    action, log_prob = actor(z, eps)
    mean, log_std = actor.net(z).chunk(2, -1)
    u = mean + log_std.clamp(-5, 2).exp() * eps
    base = torch.distributions.Normal(mean, log_std.clamp(-5, 2).exp()).log_prob(u).sum(-1)
    expected = base - torch.log(1 - torch.tanh(u).pow(2)).sum(-1)
    torch.testing.assert_close(log_prob, expected, rtol=1e-4, atol=1e-4)
    assert torch.all(action.abs() < 1)


def test_soft_q_target_by_hand():
    y = soft_q_target(torch.tensor([1.0, 1.0]), torch.tensor([0.0, 1.0]),
                      torch.tensor([2.0, 2.0]), torch.tensor([3.0, 3.0]),
                      torch.tensor([-1.0, -1.0]), 0.9, 0.5)
    torch.testing.assert_close(y, torch.tensor([1 + 0.9 * (2.0 + 0.5), 1.0]))


def test_pooled_embedding_and_the_rollout_schedule():
    tokens = torch.tensor([[[1.0, 0.0], [3.0, 4.0], [9.0, 9.0]]])
    z = pooled_embedding(tokens, torch.tensor([[1, 1, 0]]))
    torch.testing.assert_close(z, torch.tensor([[2.0, 2.0, 3.0, 4.0, 2 / 3]]))
    assert torch.all(pooled_embedding(tokens, torch.zeros(1, 3)) == 0)
    p = MbpoParams(rollout_schedule=[100, 200, 1, 5])
    assert [p.rollout_length(s) for s in (0, 100, 150, 200, 900)] == [1, 1, 3, 5, 5]


# ------------------------------------------------------------------------------ end to end

BASE = ["world=easy", "pretrain.transitions=600", "pretrain.steps=10", "train.env_steps=240",
        "train.eval_every=120", "train.eval_episodes=1", "train.checkpoint_every=120",
        "progress=false"]
TINY = {
    "ac": ["method.rollout_steps=32"],
    "ac_rrl": ["method.rollout_steps=32"],
    "ppo": ["method.rollout_steps=64", "method.minibatches=4", "method.epochs=2"],
    "mbpo": ["method.prefill_steps=64", "method.model_train_every=50", "method.model_updates=5",
             "method.rollout_batch=16", "method.batch_size=32", "method.gate_batch=8",
             "method.gate_every=1", "method.gate_start_steps=0",
             "method.rollout_schedule=[0,200,1,3]"],
}
KEYS = {
    "ac": ["train/policy_loss", "train/value_loss", "train/explained_variance"],
    "ac_rrl": ["train/policy_loss", "train/value_loss", "train/explained_variance"],
    "ppo": ["train/approx_kl", "train/clipfrac", "train/explained_variance", "train/lr"],
    "mbpo": ["train/model_loss", "train/model_holdout_mse", "train/q_loss", "train/temperature",
             "train/rollout_length", "selector/pg_loss"],
}


def settings(method: str) -> list[str]:
    return [f"method={method}", *BASE, *TINY[method]]


def run_dir(root: Path, method: str) -> Path:
    return root / f"default/{method}-policy/budget=96/seed=0"


def records(run: Path) -> dict[str, list]:
    out = {"/episode": [], "/train": []}
    for part in sorted(run.glob("train-part=*.mcap")):
        log = read_topics(part, list(out))
        assert log.complete, log.problem
        for topic in out:
            out[topic] += log.records[topic]
    return out


@pytest.mark.parametrize("method", list(TINY))
def test_each_baseline_trains_checkpoints_resumes_and_evaluates(method, runner, runs_root):
    trained = runner.invoke(app, ["train", *settings(method)])
    assert trained.exit_code == 0, trained.output
    run = run_dir(runs_root, method)
    assert (run / "checkpoint.pt").is_file() and (run / "model.pt").is_file()
    logged = records(run)
    train = [e for e in logged["/episode"] if e["mode"] == "train"]
    assert train[-1]["env_steps"] >= 240 and all(e["method"] == method for e in train)
    assert {e["env_steps"] for e in logged["/episode"] if e["mode"] == "eval"} >= {0}
    for key in KEYS[method]:
        assert any(key in r for r in logged["/train"]), key
    updates = [r for r in logged["/train"] if "cost/parameters" not in r]
    assert updates and all(math.isfinite(r["train/alpha"]) for r in updates)
    more = runner.invoke(app, ["train", *settings(method), "--steps", "300"])
    assert more.exit_code == 0, more.output
    assert torch.load(run / "checkpoint.pt", weights_only=False)["env_steps"] >= 300
    evaluated = runner.invoke(app, ["eval", "--episodes", "2", *settings(method)])
    assert evaluated.exit_code == 0, evaluated.output
    log = read_topics(run / "eval-budget=96.mcap", ["/episode", "/step"])
    assert all(e["env_steps"] >= 300 for e in log.records["/episode"])
    assert all(s["bits"] <= 96 for s in log.records["/step"])


@pytest.mark.parametrize("method", list(TINY))
def test_each_baseline_trains_and_acts_on_the_header(method, runner, runs_root):
    """The honest interface (image-only codes + the 16-bit header) for every baseline: the
    packets carry the header's bits and the learner's update paths run on its state."""
    args = [*settings(method), "train.env_steps=200", "encoder.proprio_film=false",
            "tokens.header=gps", "experiment_name=header"]
    trained = runner.invoke(app, ["train", *args])
    assert trained.exit_code == 0, trained.output
    run = runs_root / f"header/{method}-policy/budget=96/seed=0"
    logged = records(run)
    assert [k for k in KEYS[method] if not any(k in r for r in logged["/train"])] == []
    evaluated = runner.invoke(app, ["eval", "--episodes", "2", *args])
    assert evaluated.exit_code == 0, evaluated.output
    steps = read_topics(run / "eval-budget=96.mcap", ["/step"]).records["/step"]
    assert steps and all(s["bits"] == 16 + 8 * sum(s["mask"][:32]) <= 96 for s in steps)


@pytest.mark.parametrize("method", list(TINY))
def test_each_baseline_trains_deterministically(method, runner, tmp_path, monkeypatch):
    # Run a builds its stage-1 encoder in the training process, run b loads the one that
    # `pretrain-encoder` built before: the same artifact, so the same logs (an in-process
    # encoder once carried its last stage-1 gradients into PPO's gradient clip).
    outputs = []
    for name in ("a", "b"):
        monkeypatch.setenv("WMCDT_RUNS_ROOT", str(tmp_path / name))
        if name == "b":
            built = runner.invoke(app, ["pretrain-encoder", *settings(method)])
            assert built.exit_code == 0, built.output
        result = runner.invoke(app, ["train", *settings(method), "train.env_steps=150",
                                     "train.checkpoint_every=1000"])
        assert result.exit_code == 0, result.output
        logged = records(run_dir(tmp_path / name, method))
        logged["/train"] = [{k: v for k, v in r.items() if not k.endswith("_ms")}
                            for r in logged["/train"]]
        outputs.append(logged)
    assert outputs[0] == outputs[1]


@pytest.mark.parametrize("args, needles", [
    (["method=ac", "selector=civ"], ["selector civ", "method ac", "selector=policy"]),
    (["method=wmcdt", "selector=policy"], ["selector policy", "method wmcdt"]),
    (["method=ppo", "method.clip=0"], ["clip"]),
    (["method=ac", "method.gate_start_steps=-1"], ["gate_start_steps"]),
    (["method=ppo", "method.gate_start_steps=null"], ["gate_start_steps=null", "count"]),
    (["method=mbpo", "method.elites=9"], ["elites"]),
    (["method=ac_rrl", "+method.horizon=3"], ["no parameter", "horizon"]),
])
def test_bad_baseline_settings_are_one_line(args, needles, runner, runs_root):
    assert_one_line_error(runner.invoke(app, ["train", *BASE, *args]), *needles)
    assert not runs_root.exists() or not any(runs_root.rglob("*.mcap"))


def test_a_random_selector_trains_the_controller_alone(runner, runs_root):
    result = runner.invoke(app, ["train", *settings("ac"), "selector=random",
                                 "train.env_steps=80"])
    assert result.exit_code == 0, result.output
    run = runs_root / "default/ac-random/budget=96/seed=0"
    episodes = records(run)["/episode"]
    assert episodes and all(e["selector"] == "random" for e in episodes)


def test_the_policy_gate_sends_its_expected_count_at_evaluation():
    from wmcdt_cli.selection import Selector

    lengths = np.full(8, 8)
    p = np.array([0.4, 0.3, 0.45, 0.1, 0.35, 0.2, 0.05, 0.15])  # all below ½, Σ p = 2.0
    mask = Selector("policy").select(lengths, 96, np.random.default_rng(0), p)
    np.testing.assert_array_equal(np.flatnonzero(mask), [0, 2])
    capped = Selector("policy").select(lengths, 8, np.random.default_rng(0), np.ones(8))
    assert capped.sum() == 1  # and never more than the budget


def test_on_policy_gate_trains_only_after_gate_start_steps(runner, runs_root):
    # rollouts of 32 slots: the updates at 32, 64 and 96 env steps hold only slots before the
    # gate starts (its log-probability and entropy are masked out); those from 160 on none
    trained = runner.invoke(app, ["train", *settings("ac"), "method.gate_start_steps=100"])
    assert trained.exit_code == 0, trained.output
    updates = [r for r in records(run_dir(runs_root, "ac"))["/train"] if "train/gate_entropy" in r]
    before = [r["train/gate_entropy"] for r in updates if r["env_steps"] <= 96]
    after = [r["train/gate_entropy"] for r in updates if r["env_steps"] >= 160]
    assert before and after and all(h == 0.0 for h in before) and all(h > 1.0 for h in after)
