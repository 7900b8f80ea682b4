"""The token pipeline end to end: encoder artifact, selectors under the budget, method=bc."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from wmcdt_cli.cli import app
from wmcdt_cli.pretrain import pretrained_encoder, train_stage1
from wmcdt_cli.runlog import read_topics

# Small enough for the test suite; the defaults (5e4 transitions, 2000 updates) are benchmarked.
TINY = ["world=easy", "pretrain.transitions=3000", "pretrain.steps=150",
        "method.demo_transitions=3000", "method.train_steps=400"]
# The selector and report tests check the packets, not the flight: a clone of a few
# demonstrations and updates (the learning tests fly the TINY clone)
PLUMBING = [*TINY[:3], "method.demo_transitions=400", "method.train_steps=20"]
WORLD = {"name": "easy", "goal_distance_m": 40.0, "max_slots": 100, "n_obstacles": 6}


@pytest.fixture(scope="module")
def shared_root(tmp_path_factory):
    """One runs root for the module, so the encoder and controllers are built once."""
    return tmp_path_factory.mktemp("runs")


def run(shared_root, *args):
    runner = CliRunner(env={"COLUMNS": "200", "WMCDT_RUNS_ROOT": str(shared_root)})
    return runner.invoke(app, list(args))


def episodes(shared_root, selector, budget):
    path = shared_root / f"default/bc-{selector}/budget={budget}/seed=0/eval-budget={budget}.mcap"
    return read_topics(path, ["/step", "/episode"]).records


def test_encoder_artifact_is_found_again_and_rebuilt_for_another_config(tmp_path):
    encoder = {"name": "default", "variant": "td"}
    pretrain = {"transitions": 400, "steps": 3}
    first = pretrained_encoder(WORLD, encoder, pretrain, 0, 0.99, tmp_path)
    again = pretrained_encoder(WORLD, encoder, pretrain, 0, 0.99, tmp_path)
    other = pretrained_encoder(WORLD, encoder, pretrain, 1, 0.99, tmp_path)
    assert first.built and not again.built and other.built
    assert again.directory == first.directory != other.directory
    # built or loaded, stage 2 gets the same encoder state: no gradients left from stage 1
    assert all(q.grad is None for q in first.model.parameters())
    for name, tensor in first.model.state_dict().items():
        assert torch.equal(tensor, again.model.state_dict()[name])
    lengths = first.code_lengths
    assert lengths.shape == (256,) and np.sum(2.0 ** -lengths.astype(float)) <= 1 + 1e-12


def _build_in_another_process(root, queue):
    artifact = pretrained_encoder(WORLD, {"name": "default", "variant": "td"},
                                  {"transitions": 400, "steps": 3}, 0, 0.99, root)
    queue.put(artifact.built)


def test_parallel_jobs_needing_one_encoder_build_it_once(tmp_path):
    import multiprocessing

    context = multiprocessing.get_context("spawn")  # as joblib's and submitit's workers start
    queue = context.Queue()
    jobs = [context.Process(target=_build_in_another_process, args=(tmp_path, queue))
            for _ in range(2)]
    for job in jobs:
        job.start()
    for job in jobs:
        job.join(timeout=300)
    assert [job.exitcode for job in jobs] == [0, 0]
    assert sorted([queue.get(timeout=5), queue.get(timeout=5)]) == [False, True]


def test_encoder_pretraining_is_deterministic(tmp_path):
    encoder, pretrain = {"name": "default"}, {"transitions": 400, "steps": 3}
    a = pretrained_encoder(WORLD, encoder, pretrain, 0, 0.99, tmp_path / "a").model
    b = pretrained_encoder(WORLD, encoder, pretrain, 0, 0.99, tmp_path / "b").model
    assert all(torch.equal(t, b.state_dict()[k]) for k, t in a.state_dict().items())


def test_stage1_data_seed_separates_the_data_from_the_initialisation(tmp_path):
    """``train_stage1`` with no data seed is the artifact's encoder; a data seed changes the
    exploration data only: the held-out data (and so its figures) follow it, not the init."""
    encoder, pretrain = {"name": "default"}, {"transitions": 400, "steps": 3}
    artifact = pretrained_encoder(WORLD, encoder, pretrain, 0, 0.99, tmp_path).model

    def build(seed, data_seed):
        return train_stage1(WORLD, encoder, pretrain, seed, 0.99, data_seed=data_seed)

    same, _, _ = build(0, None)
    assert all(torch.equal(t, same.state_dict()[k]) for k, t in artifact.state_dict().items())
    explicit, _, report = build(0, 0)
    assert all(torch.equal(t, explicit.state_dict()[k]) for k, t in same.state_dict().items())
    moved, _, other = build(0, 1)
    assert any(not torch.equal(t, moved.state_dict()[k]) for k, t in same.state_dict().items())
    assert other["held_out"]["encoder/loss"] != report["held_out"]["encoder/loss"]


@pytest.mark.slow
def test_bc_on_received_tokens_learns_the_easy_world(shared_root):
    result = run(shared_root, "eval", "--budget", "96", "--episodes", "20", "method=bc", *TINY)
    assert result.exit_code == 0, result.output
    records = episodes(shared_root, "random", 96)
    success = np.mean([e["success"] for e in records["/episode"]])
    assert success >= 0.8, f"success {success:.2f}"
    steps = records["/step"]
    # the default packet: the 16-bit GPS header and 10 image tokens of 8 bits
    assert all(s["bits"] == 96 and sum(s["mask"][:32]) == 10 for s in steps)
    assert all(0 <= c < 256 for s in steps for c in s["codes"])
    assert all(c == 0 for s in steps for c, m in zip(s["codes"], s["mask"][:32], strict=True)
               if not m)
    assert records["/episode"][0]["selector"] == "random"


@pytest.mark.slow
@pytest.mark.parametrize("selector", ["fixed_topk", "saliency_topk", "confidence_topk", "all"])
def test_every_selector_runs_within_the_budget(shared_root, selector):
    budget = 64
    result = run(shared_root, "eval", "--budget", str(budget), "--episodes", "2", "method=bc",
                 f"selector={selector}", *PLUMBING)
    assert result.exit_code == 0, result.output
    path = shared_root / f"default/bc-{selector}/budget={budget}/seed=0/eval-budget={budget}.mcap"
    steps = read_topics(path, ["/step"]).records["/step"]
    bits = {s["bits"] for s in steps}
    assert bits == {16 + 256} if selector == "all" else max(bits) <= budget


@pytest.mark.slow
def test_report_labels_selectors_and_the_budget_ignoring_one(shared_root, tmp_path):
    run(shared_root, "eval", "--budget", "64", "--episodes", "2", "method=bc", "selector=all",
        *PLUMBING)
    result = run(shared_root, "report", str(shared_root), "--out", str(tmp_path))
    assert result.exit_code == 0, result.output
    assert "all (ignores budget)" in (tmp_path / "report.md").read_text()


@pytest.mark.slow
def test_bc_on_the_film_encoder_without_a_header_sends_12_tokens_and_flies(shared_root):
    """The interface before issue "Vision that matters", kept for comparison: no header, so 96
    bits are 12 tokens; the bearing reaches the server only through the FiLM inside the codes
    (the easy world's goal needs it)."""
    result = run(shared_root, "eval", "--budget", "96", "--episodes", "10", "method=bc",
                 "encoder.proprio_film=true", "tokens.header=none", "experiment_name=film",
                 *TINY)
    assert result.exit_code == 0, result.output
    path = shared_root / "film/bc-random/budget=96/seed=0/eval-budget=96.mcap"
    records = read_topics(path, ["/step", "/episode"]).records
    assert all(s["bits"] == 96 and sum(s["mask"][:32]) == 12 for s in records["/step"])
    success = np.mean([e["success"] for e in records["/episode"]])
    assert success >= 0.7, f"success {success:.2f}"


def test_budget_below_the_header_or_one_token_is_refused(shared_root):
    result = run(shared_root, "eval", "--budget", "4", "method=bc", *TINY)
    assert result.exit_code == 2 and "does not fit the 16-bit header" in result.stderr
    result = run(shared_root, "eval", "--budget", "4", "method=bc", "tokens.header=none", *TINY)
    assert result.exit_code == 2 and "fits no token of 8 bits" in result.stderr


@pytest.mark.slow
def test_a_dagger_round_flies_the_clone_and_labels_every_slot_it_visits(shared_root, monkeypatch):
    """``method.dagger_rounds``: the clone's own flights, each slot with the command sent the
    slot before (0 at a start) and a label from the replanning oracle."""
    from wmcdt_cli.evaluate import build_components
    from wmcdt_cli.launch import compose_checked
    from wmcdt_cli.methods.bc import dagger_round

    monkeypatch.setenv("WMCDT_RUNS_ROOT", str(shared_root))
    (cfg,) = compose_checked("eval", ["method=bc", "budget=96", *TINY, "method.dagger_episodes=3"])
    _, agent, _ = build_components(cfg)
    agent.prepare()
    rows = dagger_round(agent, 1, 0)
    n = len(rows["label"])
    assert n > 3 and all(len(v) == n for v in rows.values())
    assert np.all(np.abs(rows["label"]) <= 1) and np.all(rows["received"].sum(1) <= 12)
    starts = np.flatnonzero(np.all(rows["previous"] == 0, axis=1))
    assert len(starts) >= 3 and starts[0] == 0  # one zero command per flight start at least
    dropped = rows["received"].sum(1) == 0
    assert 0 < dropped.mean() < 0.5  # the uplink drops ~packet_loss = 10 % of the packets
    trained = run(shared_root, "eval", "--budget", "96", "--episodes", "2", "method=bc", *TINY,
                  "method.dagger_rounds=1", "method.dagger_episodes=3",
                  "method.dagger_steps=50", "experiment_name=dagger")
    assert trained.exit_code == 0, trained.output
    rounds = {json.loads(p.read_text())["bc"]["dagger_rounds"]
              for p in (shared_root / "artifacts/bc").glob("*/identity.json")}
    assert rounds == {0, 1}  # its own artifact beside the plain clone's


def test_the_server_view_has_a_header_position_only_when_packets_carry_one():
    """Training and acting share ``server_view``: without a header no N+1-th position appears,
    whatever the simulated arrivals say."""
    from wmcdt_cli.methods.bc import server_view
    from wmcdt_cli.semantics import SemanticEncoder

    encoder = SemanticEncoder()
    codes, received = np.zeros((2, 32), np.int64), np.ones((2, 32), np.int8)
    header, arrived = np.zeros((2, 4), np.float32), np.array([True, False])
    tokens, mask = server_view(encoder, codes, received, header, arrived, with_header=False)
    assert tokens.shape[:2] == (2, 32) and mask.shape == (2, 32)
    tokens, mask = server_view(encoder, codes, received, header, arrived, with_header=True)
    assert tokens.shape[:2] == (2, 33) and mask[:, 32].tolist() == [1.0, 0.0]


def test_stage1_value_gamma_sets_the_value_target_discount_and_keeps_the_default_key(
        tmp_path, encoder_key):
    """``encoder.value_gamma`` discounts stage 1's value target G_t (the value head's output
    affine is fitted to those returns); null is the task's γ and the artifact key of before."""
    from wmcdt_cli.semantics import EncoderParams
    from wmcdt_cli.semantics.data import collect_exploration_data, split_by_episode
    from wmcdt_cli.world import UAVWorldEnv, world_params_from_dict

    pretrain = {"transitions": 400, "steps": 0, "held_out_fraction": 0.25}
    model, _, _ = train_stage1(WORLD, {"value_gamma": 0.5}, pretrain, 0, 0.99)
    data = collect_exploration_data(UAVWorldEnv(world_params_from_dict(WORLD)), 400, 0, 0.5)
    train, _ = split_by_episode(data, 0.25, 0)
    rows = train["next_index"] >= 0
    assert float(model.return_offset) == pytest.approx(float(train["ret"][rows].mean()), rel=1e-5)
    default, _, _ = train_stage1(WORLD, {}, pretrain, 0, 0.99)
    assert float(default.return_scale) > float(model.return_scale)  # the longer horizon
    with pytest.raises(ValueError, match="value_gamma"):
        EncoderParams(value_gamma=0.0)
    runner = CliRunner(env={"WMCDT_RUNS_ROOT": str(tmp_path)})
    result = runner.invoke(app, ["eval", "encoder.value_gamma=1.5", "method=goal_seeker"])
    assert result.exit_code == 2 and "encoder.value_gamma=1.5 is out of range" in result.stderr

    assert encoder_key({"grid_rows": 4, "value_gamma": None}) == encoder_key({"grid_rows": 4})
    assert encoder_key({"grid_rows": 4, "value_gamma": 0.9}) != encoder_key({"grid_rows": 4})


def test_event_topk_without_an_event_head_is_refused_before_anything_is_built(tmp_path):
    runner = CliRunner(env={"WMCDT_RUNS_ROOT": str(tmp_path)})
    result = runner.invoke(app, ["eval", "method=bc", "selector=event_topk", *TINY])
    assert result.exit_code == 2
    assert "give encoder.event_weight > 0" in result.stderr and "Traceback" not in result.output
    assert not any(tmp_path.iterdir())  # no encoder artifact, no run directory
