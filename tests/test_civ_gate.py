"""The CIV gate of issue 17: its start scales with the run, the report flags a gate that never
trained, CIV̂ is an M-draw mean with a UCB pruning rule, and tokens outside TopM get explored."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from rich.console import Console

from wmcdt_cli.analysis import find_logs, load_logs, write_report
from wmcdt_cli.analysis.gates import UNTRAINED, flag_untrained, gate_steps, untrained_gates
from wmcdt_cli.methods.learned import gate_start
from wmcdt_cli.methods.mbpo import MbpoParams
from wmcdt_cli.methods.wmcdt import WmcdtParams
from wmcdt_cli.runlog import McapSink
from wmcdt_cli.selection import civ_draws, explore_outside, reverse_prune, twin_returns
from wmcdt_cli.twin import TwinState

N = 6


# ---- the gate's start ------------------------------------------------------------------------

def test_gate_start_is_a_fraction_of_the_run_unless_set():
    assert WmcdtParams().gate_start(100_000) == 20_000  # the old fixed 20k at the default run
    assert WmcdtParams().gate_start(20_000) == 4_000  # scale=laptop: it trains from 4k on
    assert WmcdtParams(gate_start_steps=6000).gate_start(10_000) == 6000  # an override wins
    assert WmcdtParams(gate_start_steps=0, gate_start_fraction=0.9).gate_start(10) == 0
    assert WmcdtParams(gate_start_fraction=0.5).gate_start(3) == 2
    assert gate_start(None, 0.1, 1_000_000) == 100_000  # MBPO's and experiment=paper's
    assert gate_start(None, MbpoParams().gate_start_fraction, 100_000) == 10_000
    for bad in ({"gate_start_fraction": 1.5}, {"gate_start_steps": -1}):
        with pytest.raises(ValueError, match="gate_start"):
            WmcdtParams(**bad)
    with pytest.raises(ValueError, match="gate_start"):
        MbpoParams(gate_start_fraction=-0.1)


def _compose(*overrides: str):
    from hydra import compose

    from wmcdt_cli.launch import config_context

    with config_context():
        return compose(config_name="eval", overrides=list(overrides))


PRESETS = [p.stem for p in sorted((Path(__file__).parents[1] / "conf/experiment").glob("*.yaml"))]
# every preset at scale=laptop (where the fixed 20k start never trained), every scale of the
# default and paper presets, and MBPO in the presets that train it
CASES = [*[("wmcdt", e, "laptop") for e in PRESETS],
         *[("wmcdt", e, s) for e in ("default", "paper") for s in ("default", "workstation",
                                                                   "paper")],
         *[("mbpo", e, s) for e in ("paper_budgets", "default") for s in ("laptop", "paper")]]


@pytest.mark.parametrize(("method", "experiment", "scale"), CASES)
def test_every_preset_starts_the_gate_within_the_run(method, experiment, scale):
    """Each preset composes, passes the range checks, and starts the gate before its last
    env step."""
    from wmcdt_cli.ranges import check_ranges

    cfg = _compose(f"experiment={experiment}", f"scale={scale}", f"method={method}")
    check_ranges(cfg)
    params = (WmcdtParams if method == "wmcdt" else MbpoParams)(**{
        k: v for k, v in cfg.method.items() if k not in ("name", "label")})
    steps = int(cfg.train.env_steps)
    start = gate_start(params.gate_start_steps, params.gate_start_fraction, steps)
    assert 0 <= start < steps, (experiment, scale, method, start, steps)
    if scale == "laptop" and method == "wmcdt":
        assert start <= steps // 2  # half the run or more for the gate


# ---- the report's flag -----------------------------------------------------------------------

def _episode(seed: int) -> dict:
    return {"episode": 0, "mode": "eval", "method": "wmcdt", "selector": "civ", "budget": 96,
            "seed": seed, "env_seed": 7, "env_steps": 200, "length": 200, "return": 1.0,
            "discounted_return": 0.5, "bits": 1000, "discounted_bits": 900.0, "gamma": 0.99,
            "success": True, "collision": False, "truncated": False}


def _run(root: Path, name: str, records: list[dict], selector: str = "civ") -> Path:
    """A run directory: a training part with ``records`` on /train, and a final evaluation."""
    run = root / name
    run.mkdir(parents=True)
    config = {"config": {"yaml": f"method:\n  name: wmcdt\nselector:\n  name: {selector}\n"}}
    with McapSink(run / "train-part=000.mcap", config) as sink:
        for r in records:
            sink.write("/train", r)
    with McapSink(run / "eval-budget=96.mcap", config) as sink:
        sink.write("/step", {"episode": 0, "t": 0})
        sink.write("/episode", {**_episode(int(name[-1])), "selector": selector})
    return run


def _records(gate_steps_logged: int | None, start: int = 20_000) -> list[dict]:
    out = []
    for step in (8000, 16000, 20000):
        r = {"env_steps": step, "updates": step // 8, "twin/kl": 1.0}
        if gate_steps_logged is not None:
            r.update({"selector/gate_steps": gate_steps_logged, "selector/gate_start": start})
        out.append(r)
    return out


def test_gate_steps_from_the_counter_or_from_older_logs():
    assert gate_steps(_records(0)) == 0 and gate_steps(_records(12)) == 12
    assert gate_steps(_records(None)) == 0  # an older log: no selector/* metric at all
    assert gate_steps([*_records(None), {"env_steps": 1, "selector/bce": 0.6}]) == 1


def test_report_flags_a_run_whose_gate_never_trained(tmp_path):
    untrained = _run(tmp_path / "runs", "seed=0", _records(0))
    _run(tmp_path / "runs", "seed=1", _records(40))
    _run(tmp_path / "runs", "seed=2", _records(0), selector="random")  # no gate to train
    logs = load_logs(find_logs([tmp_path / "runs"]))
    found = untrained_gates(logs.train, logs.configs)
    assert [u.run_dir for u in found] == [untrained]
    assert found[0].gate_start == 20_000 and found[0].env_steps == 20_000
    labels = dict(zip(*flag_untrained(logs.episodes, found).select("seed", "selector")
                      .to_dict(as_series=False).values(), strict=True))
    assert labels == {0: "civ" + UNTRAINED, 1: "civ", 2: "random"}

    console = Console(width=250, record=True)
    result = write_report([tmp_path / "runs"], tmp_path / "out", console)
    text = console.export_text()
    warnings = [p for p in result.problems if "never trained" in p]
    assert len(warnings) == 1 and str(untrained) in warnings[0]
    assert "civ (untrained gate)" in text and "never trained" in text
    assert "civ (untrained gate)" in (tmp_path / "out/report.md").read_text()
    assert sorted(result.summary["selector"].to_list()) == ["civ", "civ" + UNTRAINED, "random"]


# ---- CIV̂ over M draws and the UCB rule -------------------------------------------------------

def noisy(means: np.ndarray, spread: np.ndarray, draws: int, seed: int = 0):
    """Q(B) = Σ_{n∈B} (v_n + σ_n ε_{d,n}) for M draws: CIV̂_n has mean v_n and std σ_n per draw,
    the subsets of one draw sharing ε (common random numbers), as ``twin_returns`` gives."""
    rng = np.random.default_rng(seed)

    def q(rows: np.ndarray, masks: np.ndarray) -> np.ndarray:
        eps = rng.standard_normal((draws, len(rows), 1, masks.shape[-1]))
        value = means[rows, None, :] + spread[rows, None, :] * eps
        return (masks[None] * value).sum(-1)

    return q


def test_civ_draws_mean_and_standard_error():
    q = np.array([[[3.0, 1.0, 2.0]], [[5.0, 1.0, 5.0]]])  # (M=2, R=1, 1 + S)
    civ, se = civ_draws(q)
    np.testing.assert_allclose(civ, [[3.0, 0.5]])
    np.testing.assert_allclose(se, [[1.0, 0.5]])  # std (ddof 1) / √2
    one, zero = civ_draws(q[0])
    np.testing.assert_allclose(one, [[2.0, 1.0]])
    np.testing.assert_array_equal(zero, 0)


def test_ucb_drops_an_uncertain_positive_token_only_when_its_bound_is_below_zero():
    """Token 0: mean Γ̂ = 0.3 − 8α > 0 with σ large; token 1: mean Γ̂ < 0 with σ small."""
    means = np.array([[0.3, -0.2, 1.0, 1.0, 1.0, 1.0]])
    spread = np.array([[4.0, 0.01, 0.01, 0.01, 0.01, 0.01]])
    lengths, initial = np.full((1, N), 8), np.ones((1, N), np.int8)
    alpha = 0.01  # price 0.08 per token
    kept = []
    for z in (0.0, 1.0):
        out = reverse_prune(noisy(means, spread, 64), initial, lengths, alpha, 10_000, ucb_z=z)
        kept.append(out.masks[0])
        assert out.masks[0, 1] == 0  # sure to be worth less than its price: dropped either way
        assert out.civ_se[0, 0] == pytest.approx(4.0 / 8, rel=0.3)  # σ / √64
    # the 64-draw mean of token 0 is 0.3 ± 0.5: z = 0 keeps or drops it as that noise falls;
    # the upper bound 0.3 − 0.08 + 0.5 > 0 keeps it, a large negative mean would not
    assert kept[1][0] == 1
    sure_negative = means.copy()
    sure_negative[0, 0] = -3.0
    out = reverse_prune(noisy(sure_negative, spread, 64), initial, lengths, alpha, 10_000,
                        ucb_z=1.0)
    assert out.masks[0, 0] == 0 and out.ucb_pruned[0] == 2


def test_budget_forced_drops_stay_by_lowest_mean_whatever_the_uncertainty():
    """Over budget, the lowest mean Γ̂ goes first even where another token's UCB is lower."""
    means = np.array([[2.0, 1.5, 1.0, 0.9, 3.0, 2.5]])
    spread = np.zeros((1, N))  # exact, so the order is the means'
    lengths, initial = np.full((1, N), 8), np.ones((1, N), np.int8)
    for z in (0.0, 3.0):
        out = reverse_prune(noisy(means, spread, 4), initial, lengths, 0.0, 24, ucb_z=z)
        assert list(np.flatnonzero(out.masks[0])) == [0, 4, 5]
        assert out.ucb_pruned[0] == 0


def test_one_draw_and_z_zero_are_the_old_rule():
    rng = np.random.default_rng(3)
    values = rng.normal(0.1, 1.0, size=(5, N))

    def additive(rows, masks):
        return (masks * values[rows, None, :]).sum(-1)

    lengths, initial = np.full((5, N), 8), np.ones((5, N), np.int8)
    one = reverse_prune(additive, initial, lengths, 0.02, 32, ucb_z=2.0)  # SE = 0: z is moot
    np.testing.assert_array_equal(one.masks, reverse_prune(additive, initial, lengths, 0.02,
                                                           32).masks)
    np.testing.assert_array_equal(one.masks, ((values - 0.16 > 0) & (one.masks > 0)))
    assert np.all(one.civ_se[np.isfinite(one.civ_se)] == 0)


def test_averaging_m_draws_divides_the_variance_by_about_m():
    """The variance of CIV̂ over repeated estimates falls as 1/M on an additive noisy Q."""
    means, spread = np.zeros((1, N)), np.ones((1, N))
    masks = np.ones((1, 2, N))
    masks[0, 1, 0] = 0  # CIV̂ of token 0

    def spread_of(m: int) -> float:
        q = noisy(means, spread, m, seed=m)
        return float(np.var([civ_draws(q(np.array([0]), masks))[0][0, 0] for _ in range(400)]))

    ratio = spread_of(1) / spread_of(8)
    assert 6.0 < ratio < 10.5, ratio


def _twin_and_actor(k: int = 3):
    from wmcdt_cli.control import Actor, ControlParams
    from wmcdt_cli.twin import RSSM, TwinParams

    torch.manual_seed(0)
    twin = RSSM(TwinParams(deter_dim=16, stoch_dim=4, hidden_dim=16), num_tokens=N, token_dim=8,
                action_dim=3)
    actor = Actor(twin.params.feature_dim, 3, ControlParams(hidden_dim=16))
    g = torch.Generator().manual_seed(1)
    before = TwinState(torch.randn(k, 16, generator=g), torch.randn(k, 4, generator=g))
    return twin, actor, before, torch.rand(k, 3, generator=g) * 2 - 1, torch.randn(
        k, N, 8, generator=g)


def test_twin_returns_draws_are_distinct_batched_and_reproducible():
    twin, actor, before, prev, full = _twin_and_actor()
    masks = torch.ones(3, 2, N, dtype=torch.int8)
    masks[:, 1, 0] = 0

    def run(draws, seed=5):
        return twin_returns(twin, actor, before, prev, full, masks, 3, 0.9,
                            torch.Generator().manual_seed(seed), draws=draws)

    q = run(4)
    assert q.shape == (4, 3, 2) and torch.isfinite(q).all()
    assert not torch.allclose(q[0], q[1])  # distinct noise per draw
    torch.testing.assert_close(q, run(4))  # same seed, same draws
    torch.testing.assert_close(run(1)[0], run(None))  # draws=1 is the old single draw
    # each draw is the rollout its own noise gives: draw d of slot i equals one slot alone
    single = twin_returns(twin, actor, TwinState(before.h.repeat(4, 1), before.u.repeat(4, 1)),
                          prev.repeat(4, 1), full.repeat(4, 1, 1), masks.repeat(4, 1, 1), 3,
                          0.9, torch.Generator().manual_seed(5))
    torch.testing.assert_close(q.reshape(12, 2), single, rtol=1e-5, atol=1e-6)


def test_the_closed_loop_variant_filters_its_predicted_packet_at_the_sent_positions(monkeypatch):
    """After slot t every arm receives the twin's own prediction at B_t's positions (the
    gate keeps sending); slot t itself is filtered with each arm's subset."""
    twin, actor, before, prev, full = _twin_and_actor()
    masks = torch.ones(3, 3, N, dtype=torch.int8)
    masks[:, :, 5:] = 0  # B_t = tokens 0..4
    masks[:, 1, 0] = masks[:, 2, 3] = 0
    seen, calls = [], []
    embed = twin.embed
    monkeypatch.setattr(twin, "embed", lambda t, r: seen.append(r.clone()) or embed(t, r))

    def feedback(features):
        calls.append(features.shape)
        return torch.ones(*features.shape[:-1], N, 8)

    q = twin_returns(twin, actor, before, prev, full, masks, 4, 0.9,
                     torch.Generator().manual_seed(5), feedback=feedback)
    assert q.shape == (3, 3) and torch.isfinite(q).all() and len(calls) == 4
    torch.testing.assert_close(seen[0], masks.reshape(9, N).float())  # slot t: each subset
    sent = masks[:, :1].expand(3, 3, N).reshape(9, N).float()
    for received in seen[1:]:
        torch.testing.assert_close(received, sent)  # after t: B_t in every arm
    plain = twin_returns(twin, actor, before, prev, full, masks, 4, 0.9,
                         torch.Generator().manual_seed(5))
    assert not torch.allclose(q, plain)  # the packets after t change the rollouts


def test_closed_loop_draws_are_batched_like_single_slots():
    twin, actor, before, prev, full = _twin_and_actor()
    masks = torch.ones(3, 2, N, dtype=torch.int8)
    masks[:, 1, 0] = 0

    def feedback(features):
        return twin.decode(features)

    q = twin_returns(twin, actor, before, prev, full, masks, 3, 0.9,
                     torch.Generator().manual_seed(5), draws=4, feedback=feedback)
    single = twin_returns(twin, actor, TwinState(before.h.repeat(4, 1), before.u.repeat(4, 1)),
                          prev.repeat(4, 1), full.repeat(4, 1, 1), masks.repeat(4, 1, 1), 3,
                          0.9, torch.Generator().manual_seed(5), feedback=feedback)
    torch.testing.assert_close(q.reshape(12, 2), single, rtol=1e-5, atol=1e-6)
    assert not torch.allclose(q[0], q[1])


# ---- exploring outside TopM --------------------------------------------------------------------

def test_explore_swaps_one_outsider_in_and_keeps_the_budget():
    rng = np.random.default_rng(0)
    k = 2000
    priority = rng.random((k, N))
    lengths = np.full((k, N), 8)
    initial = np.zeros((k, N), np.int8)
    initial[:, :3] = 1  # a full packet at 24 bits
    initial[:10] = 0  # and a few empty ones
    masks, explored = explore_outside(initial, priority, lengths, 24, 0.1,
                                      np.random.default_rng(1))
    assert 0.07 < explored.mean() < 0.13
    assert ((masks * lengths).sum(1) <= 24).all()
    changed = np.flatnonzero((masks != initial).any(1))
    np.testing.assert_array_equal(changed, np.flatnonzero(explored))
    for row in changed:
        new = np.flatnonzero(masks[row] & ~initial[row].astype(bool))
        assert len(new) == 1 and new[0] >= 3 or initial[row].sum() == 0
        if initial[row].sum():  # full: the member of lowest priority made room
            gone = np.flatnonzero(initial[row] & ~masks[row].astype(bool))
            assert list(gone) == [np.argmin(np.where(initial[row] > 0, priority[row], np.inf))]
    again, _ = explore_outside(initial, priority, lengths, 24, 0.1, np.random.default_rng(1))
    np.testing.assert_array_equal(masks, again)  # same seed, same swaps
    none, flags = explore_outside(initial, priority, lengths, 24, 0.0, np.random.default_rng(1))
    np.testing.assert_array_equal(none, initial)
    assert not flags.any()


def test_explore_adds_without_a_swap_where_the_budget_has_room():
    initial = np.array([[1, 0, 0, 0, 0, 0]], np.int8)
    masks, explored = explore_outside(initial, np.ones((1, N)), np.full((1, N), 8), 96, 1.0,
                                      np.random.default_rng(0))
    assert explored[0] and masks[0, 0] == 1 and masks.sum() == 2


# ---- determinism of the gate's targets --------------------------------------------------------

def _learner(**settings):
    from wmcdt_cli.methods import METHODS, MethodContext
    from wmcdt_cli.semantics import EncoderParams, SemanticEncoder
    from wmcdt_cli.world import WorldParams

    context = MethodContext(world={}, encoder={}, pretrain={}, selector={"name": "civ"},
                            budget=96, seed=0, gamma=0.99, runs_root=Path("/nonexistent"))
    small = {"gate_batch": 2, "batch_size": 2, "sequence_length": 8, "prefill_steps": 8,
             "imagine_starts": 16, "horizon": 3, "hidden_dim": 32}  # a fast update
    agent = METHODS["wmcdt"](WorldParams(), context, **{**small, **settings})
    torch.manual_seed(0)
    agent.model = agent.new_model(SemanticEncoder(EncoderParams()))
    learner = agent.make_learner(0.99, 0, 1000)
    rng, enc = np.random.default_rng(0), agent.model.encoder.params
    for _ in range(2):
        learner.replay.add(np.zeros((enc.image_height_px, enc.image_width_px, 3), np.uint8),
                           np.zeros(enc.proprio_dim, np.float32), np.ones(enc.num_tokens),
                           np.zeros(enc.action_dim, np.float32), 0.0, True, True)
        for t in range(12):
            learner.replay.add(rng.integers(0, 255, (enc.image_height_px, enc.image_width_px, 3),
                                            dtype=np.uint8),
                               rng.normal(size=enc.proprio_dim).astype(np.float32),
                               rng.integers(0, 2, enc.num_tokens),
                               rng.uniform(-1, 1, enc.action_dim).astype(np.float32),
                               float(rng.normal()), t < 11, False)
        learner.replay.end_episode()
    learner.model.alpha.fill_(1e-3)
    return learner


@pytest.mark.slow  # about 40 s on a loaded 2-core machine, 10 s idle
def test_gate_targets_are_the_same_for_the_same_seed():
    """Two learners of one seed give the same B*_t, CIV̂ and SE: every draw of the targets
    (slots, exploration, imagination noise) comes from the learner's seeded generators."""
    outs = []
    for _ in range(2):
        learner = _learner(civ_draws=3, civ_explore=0.5)
        assert learner.gate_start == 200  # 0.2 of the 1,000 steps it was made for
        batch = learner.batch()
        outs.append(learner._gate(batch))
    assert outs[0] == outs[1]
    assert outs[0]["selector/civ_se_mean"] > 0 and 0 <= outs[0]["selector/explored"] <= 1


@pytest.mark.slow
def test_the_gate_step_counter_is_logged_and_checkpointed():
    learner = _learner(gate_every=1, gate_start_steps=0)
    metrics = learner.update()
    assert metrics["selector/gate_steps"] == 1 and metrics["selector/gate_start"] == 0
    assert "control/task_critic" in metrics  # the task-return critic of CIV̂'s bootstrap
    state = learner.state_dict()
    again = _learner(gate_every=1, gate_start_steps=0)
    again.load_state_dict(state)
    assert again.gate_steps == 1
    del state["gate_steps"], state["optimizers"]["task_critic"]  # a checkpoint from before
    again.load_state_dict(state)
    assert again.gate_steps == 0
