"""Encoder variants beside the paper's (wmcdt_cli.semantics): context windows, column strips,
the geometry and event terms. Each changes what a token reads or learns, and none may change
the stage-1 artifact key of a config that leaves it off."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from wmcdt_cli.semantics import (
    EncoderParams,
    SemanticEncoder,
    encoder_params_from_dict,
    make_batch,
    train_encoder,
)
from wmcdt_cli.world import UAVWorldEnv

# ---- context windows ---------------------------------------------------------------------------


@pytest.mark.parametrize("rows, cols", [(0, 0), (1, 0), (3, 1)])
def test_a_token_reads_exactly_its_context_window(rows, cols):
    """Token (r, c) changes with patch (r', c') iff |r − r'| ≤ context_rows and
    |c − c'| ≤ context_cols: the receptive field is the documented window, nothing more."""
    torch.manual_seed(0)
    encoder = SemanticEncoder(EncoderParams(proprio_film=False, context_rows=rows,
                                            context_cols=cols))
    image = torch.randint(0, 256, (1, 32, 64, 3), dtype=torch.uint8)
    proprio = torch.zeros(1, 7)
    base = encoder.encode(image, proprio)
    for r, c in [(0, 0), (2, 5), (3, 7)]:
        changed = image.clone()
        changed[0, 8 * r:8 * r + 8, 8 * c:8 * c + 8] = 255 - changed[0, 8 * r:8 * r + 8,
                                                                      8 * c:8 * c + 8]
        moved = (encoder.encode(changed, proprio) - base).abs().amax(-1)[0].reshape(4, 8) > 1e-6
        grid_r, grid_c = np.meshgrid(np.arange(4), np.arange(8), indexing="ij")
        window = (np.abs(grid_r - r) <= rows) & (np.abs(grid_c - c) <= cols)
        np.testing.assert_array_equal(moved.numpy(), window)


def test_context_must_fit_the_grid():
    with pytest.raises(ValueError, match="context_rows/context_cols"):
        EncoderParams(context_rows=4)


def test_a_context_free_encoder_keeps_the_artifact_key_of_older_configs(encoder_key):
    old = {"proprio_film": False, "grid_rows": 4}

    assert encoder_key({**old, "context_rows": 0, "context_cols": 0}) == encoder_key(old)
    assert encoder_key({**old, "context_rows": 3, "context_cols": 0}) != encoder_key(old)


# ---- column strips: non-square patches --------------------------------------------------------

STRIPS = dict(grid_rows=1, grid_cols=32, cnn_patch_sizes=((4, 2), (8, 1)))


def test_a_strip_token_reads_exactly_its_two_image_columns():
    """With ``cnn_patch_sizes=[[4,2],[8,1]]`` on a 1 × 32 grid, token n is a function of image
    columns 2n and 2n + 1 over the full height, and of nothing else."""
    torch.manual_seed(0)
    encoder = SemanticEncoder(EncoderParams(**STRIPS))
    assert encoder.params.token_patch_px == (32, 2)
    image = torch.randint(0, 256, (1, 32, 64, 3), dtype=torch.uint8)
    proprio = torch.zeros(1, 7)
    base = encoder.encode(image, proprio)
    for column, row in [(0, 31), (13, 0), (63, 17)]:
        changed = image.clone()
        changed[0, row, column] = 255 - changed[0, row, column]
        moved = (encoder.encode(changed, proprio) - base).abs().amax(-1)[0] > 1e-6
        np.testing.assert_array_equal(moved.numpy(), np.arange(32) == column // 2)


def test_space_to_depth_with_rectangular_cells_round_trips():
    from wmcdt_cli.semantics.encoder import depth_to_space, space_to_depth

    x = torch.arange(2 * 8 * 6 * 3, dtype=torch.float32).reshape(2, 8, 6, 3)
    cells = space_to_depth(x, (4, 2))
    assert cells.shape == (2, 2, 3, 24)
    # Cell (1, 2) holds rows 4..7 and columns 4..5, flattened as (row, col, channel).
    np.testing.assert_array_equal(cells[0, 1, 2].numpy(), x[0, 4:8, 4:6].reshape(-1).numpy())
    np.testing.assert_array_equal(depth_to_space(cells, (4, 2), 3).numpy(), x.numpy())


def test_patch_shapes_must_tile_the_image_and_be_pairs():
    for bad in [((4, 2), (4, 1)), ((4, 2, 1), (8, 1)), ((4, 0), (8, 1))]:
        with pytest.raises(ValueError, match="cnn_patch_sizes"):
            EncoderParams(**{**STRIPS, "cnn_patch_sizes": bad})
    assert EncoderParams(**{**STRIPS, "variant": "reconstruction"}).token_patch_px == (32, 2)


def test_the_strips_preset_composes_to_a_valid_encoder_with_its_own_artifact_key(encoder_key):
    from hydra import compose
    from omegaconf import OmegaConf

    from wmcdt_cli.launch import config_context

    with config_context():
        strips = compose("eval", overrides=["encoder=strips"])
        default = compose("eval")
    params = encoder_params_from_dict(strips.encoder)
    assert (params.grid_rows, params.grid_cols, params.token_patch_px) == (1, 32, (32, 2))
    assert encoder_key(OmegaConf.to_container(strips.encoder)) != \
        encoder_key(OmegaConf.to_container(default.encoder))


# ---- geometry-supervised tokens ---------------------------------------------------------------


def test_geometry_targets_take_each_grid_columns_nearest_block():
    from wmcdt_cli.semantics.losses import geometry_targets

    geometry = torch.tensor([[[90.0, 0.0], [45.0, 20.0], [9.0, np.inf], [18.0, 4.0]]])
    target = geometry_targets(geometry, grid_rows=2, grid_cols=2, scale_m=(90.0, 40.0))
    # grid column 0 = image columns 0-1: the 45 m block rising 20 m; column 1: the fence at 9 m
    expected = torch.tensor([[0.5, 0.5], [0.1, 1.0]]).repeat(2, 1)  # tokens 0..3 = r · 2 + c
    torch.testing.assert_close(target[0], expected)


def test_the_geometry_term_trains_the_tokens_and_leaves_the_default_key_alone(encoder_key):
    from wmcdt_cli.semantics.data import collect_exploration_data
    from wmcdt_cli.semantics.losses import encoder_loss, geometry_targets

    data = collect_exploration_data(UAVWorldEnv(), 600, seed=1, geometry=True)
    assert data["geometry"].shape == (len(data["image"]), 64, 2)
    assert "geometry" not in collect_exploration_data(UAVWorldEnv(), 20, seed=1)
    torch.manual_seed(0)
    params = EncoderParams(geometry_weight=10.0)
    model = SemanticEncoder(params)
    rows = np.flatnonzero(data["next_index"] >= 0)
    batch = make_batch(data, rows[:256])
    target = geometry_targets(batch["geometry"], 4, 8, params.geometry_scale_m)
    baseline = float((target - target.mean((0, 1))).pow(2).sum((1, 2)).mean())
    history = train_encoder(model, data, 150, 64, seed=0)
    assert history[-1]["encoder/geometry"] < history[0]["encoder/geometry"]
    model.eval()
    with torch.no_grad():
        _, metrics = encoder_loss(model, batch)
    assert metrics["encoder/geometry"] < 0.8 * baseline  # beats predicting the mean
    # stage 2's replayed batches hold no simulator geometry: the term is left out, not an error
    with torch.no_grad():
        _, replayed = encoder_loss(model, {k: v for k, v in batch.items() if k != "geometry"})
    assert "encoder/geometry" not in replayed and np.isfinite(replayed["encoder/loss"])
    with pytest.raises(ValueError, match="geometry_weight"):
        SemanticEncoder(EncoderParams()).geometry(torch.zeros(1, 32, 64))

    old = {"proprio_film": False, "grid_rows": 4}
    neutral = {**old, "geometry_weight": 0.0, "geometry_scale_m": (90.0, 40.0)}
    assert encoder_key(neutral) == encoder_key(old)
    assert encoder_key({**old, "geometry_weight": 10.0}) != encoder_key(old)


@pytest.fixture(scope="module")
def crash_data():
    """1,500 exploration transitions with both crashed and safe episodes (seed 2)."""
    from wmcdt_cli.semantics.data import collect_exploration_data

    return collect_exploration_data(UAVWorldEnv(), 1500, seed=2)


def test_event_labels_count_down_to_the_crash_and_the_loss_is_balanced(crash_data):
    from wmcdt_cli.semantics.losses import event_term

    data = crash_data
    slots, final = data["collision_slots"], data["next_index"] < 0
    crashed = np.isfinite(slots)
    assert crashed.any() and (~crashed).any()
    # within a crashed episode the count runs down to 0 on the crash's final frame
    assert np.all(slots[final & crashed] == 0)
    rows = np.flatnonzero(~final & crashed)
    nxt = data["next_index"][rows]
    np.testing.assert_array_equal(slots[rows] - 1, slots[nxt])
    # balanced: a constant logit costs ln 2 whatever the class shares
    crash = torch.tensor([True, False, False, False])
    assert float(event_term(torch.zeros(4), crash)) == pytest.approx(np.log(2))
    assert float(event_term(torch.tensor([5.0, -5, -5, -5]), crash)) < 0.01


def test_the_event_head_learns_and_scores_tokens_by_its_soft_maximum(crash_data, encoder_key):
    from wmcdt_cli.methods.bc import token_scores
    from wmcdt_cli.semantics.losses import encoder_loss

    data = crash_data
    final = data["next_index"] < 0
    torch.manual_seed(0)
    model = SemanticEncoder(EncoderParams(event_weight=1.0))
    history = train_encoder(model, data, 120, 64, seed=0)
    first, last = history[0]["encoder/event"], np.mean([h["encoder/event"] for h in history[-3:]])
    assert last < first
    with torch.no_grad():
        batch = make_batch(data, np.flatnonzero(~final)[:64])
        _, replayed = encoder_loss(model, {k: v for k, v in batch.items()
                                           if k != "collision_slots"})
    assert "encoder/event" not in replayed  # stage 2's replay holds no labels
    with torch.no_grad():  # the frame's logit is the soft maximum of the tokens' own scores
        z_q = model(batch["image"], batch["proprio"]).z_q
        per_token = model.event_scores(z_q)
        torch.testing.assert_close(model.event_logit(z_q),
                                   torch.logsumexp(per_token, -1) - np.log(32))
    codes, scores = token_scores(model, batch["image"], batch["proprio"], "event", 1.0)
    torch.testing.assert_close(torch.from_numpy(scores), model.event_scores(
        model.codebook[torch.from_numpy(codes)]).detach())
    with pytest.raises(ValueError, match="event_weight"):
        SemanticEncoder(EncoderParams()).event_logit(torch.zeros(1, 32, 64))

    neutral = {"grid_rows": 4, "event_weight": 0.0, "event_horizon_slots": 4}
    assert encoder_key(neutral) == encoder_key({"grid_rows": 4})
    assert encoder_key({"grid_rows": 4, "event_weight": 1.0}) != encoder_key({"grid_rows": 4})

