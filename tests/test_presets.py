"""The paper's experiment presets: their sweeps and scales compose with the paper's values, their
run directories keep every job apart, and a preset sweep runs for real, ends with each job's
final evaluation, is skipped when run again, and reduces with `wmcdt report`."""

from __future__ import annotations

import pytest
from hydra import compose

from wmcdt_cli.launch import config_context, group_options
from wmcdt_cli.runlog import read_topics

METHODS = "wmcdt,mbpo,ppo,ac_rrl,ac"
SWEEPS = {
    "paper_budgets": {"method": METHODS, "budget": "64,96,128,160,192"},
    "paper_convergence": {"method": METHODS},
    "paper_per": {"method": METHODS, "channel.per": "0.0,0.05,0.1,0.2,0.3"},
    "ablation_dynamics": {"twin.variant": "rssm,mbpo_latent,deterministic,no_stochastic,"
                                          "no_recurrent,one_step", "method.horizon": "1,5,10,15"},
    "ablation_encoder": {"encoder.variant": "td,reconstruction,no_td,no_action_cond,frozen",
                         "method.horizon": "1,5,10,15"},
    "ablation_selection": {"selector": "civ,no_civ,myopic_voi,no_per_bit,no_reverse_pruning",
                           "method.horizon": "1,5,10,15"},
}
SEEDS = {"default": None, "laptop": "0,1", "workstation": "range(0,5)", "paper": "range(0,10)"}


def _compose(*overrides: str):
    with config_context():
        return compose(config_name="eval", overrides=list(overrides), return_hydra_config=True)


@pytest.mark.parametrize("preset", list(SWEEPS))
@pytest.mark.parametrize("scale", list(SEEDS))
def test_every_preset_and_scale_compose_with_the_paper_values(preset, scale):
    cfg = _compose(f"experiment={preset}", f"scale={scale}")
    params = {k: str(v) for k, v in cfg.hydra.sweeper.params.items()}
    expected = {**SWEEPS[preset], **({"seed": SEEDS[scale]} if SEEDS[scale] else {})}
    assert params == expected
    assert cfg.experiment_name == preset and cfg.train.final_eval
    assert cfg.method.name == "wmcdt"  # `wmcdt train` needs a trainable default
    if scale == "paper":
        assert (cfg.train.env_steps, cfg.pretrain.transitions, cfg.eval.episodes) == (
            1_000_000, 50_000, 100)
    # the run directory of a job is Hydra's sweep directory for it
    assert cfg.run_dir.endswith(cfg.hydra.sweep.subdir)


def test_scales_are_the_documented_ones():
    assert set(group_options("scale")) == set(SEEDS)
    laptop = _compose("scale=laptop")
    assert (laptop.train.env_steps, laptop.eval.episodes) == (20_000, 50)


@pytest.mark.parametrize("preset, key, values", [
    ("paper_per", "channel.per", ("0.0", "0.2")),
    ("ablation_dynamics", "twin.variant", ("rssm", "deterministic")),
    ("ablation_encoder", "encoder.variant", ("td", "frozen")),
    ("ablation_selection", "selector", ("civ", "myopic_voi")),
    ("ablation_selection", "method.horizon", ("5", "10")),
])
def test_swept_settings_get_run_directories_of_their_own(preset, key, values):
    dirs = {_compose(f"experiment={preset}", f"{key}={v}", "runs_root=R").run_dir
            for v in values}
    assert len(dirs) == 2 and all(d.startswith(f"R/{preset}/") for d in dirs)


def test_every_job_of_a_preset_sweep_is_checked_before_any_starts(runner, runs_root):
    from test_train import invoke

    # WM-CDT, the preset's base method, has a horizon; PPO, a later job of its sweep, has not.
    result = invoke(runner, "train", "-m", "experiment=paper_convergence", "method.horizon=5")
    assert result.exit_code == 2 and "method.horizon" in result.output, result.output
    assert "Traceback" not in result.output and not runs_root.exists()
    # the command line's own sweep of a key replaces the preset's, as in Hydra
    result = invoke(runner, "train", "-m", "experiment=paper_convergence", "method=wmcdt",
                    "method.horizon=5", "train.env_steps=0")
    assert result.exit_code == 2 and "env_steps" in result.output, result.output


@pytest.mark.slow
def test_a_preset_sweep_runs_evaluates_is_skipped_when_rerun_and_reduces(runner, runs_root,
                                                                         tmp_path):
    from test_train import invoke

    args = ["train", "-m", "experiment=paper_convergence", "scale=laptop", "method=ac,ppo",
            "hydra/launcher=joblib_local", "world=easy", "pretrain.transitions=600",
            "pretrain.steps=10", "train.env_steps=64", "train.eval_every=64",
            "train.eval_episodes=1", "train.checkpoint_every=64", "eval.episodes=2"]
    first = invoke(runner, *args)
    assert first.exit_code == 0, first.output
    runs = [runs_root / f"paper_convergence/{m}-policy/budget=96/seed={s}"
            for m in ("ac", "ppo") for s in (0, 1)]
    for run in runs:
        final = read_topics(run / "eval-budget=96.mcap", ["/episode"])
        assert final.complete and len(final.records["/episode"]) == 2
        assert (run / "checkpoint.pt").is_file()
    stamps = {p: p.stat().st_mtime_ns for run in runs for p in run.iterdir()}
    again = invoke(runner, *args)
    assert again.exit_code == 0, again.output
    # (the jobs print in joblib's workers) nothing was trained or evaluated again
    assert {p: p.stat().st_mtime_ns for run in runs for p in run.iterdir()} == stamps
    report = invoke(runner, "report", str(runs_root / "paper_convergence"), "--out",
                    str(tmp_path / "rep"))
    assert report.exit_code == 0, report.output
    for name in ("conv.md", "conv.png", "complexity.tex", "report.csv"):
        assert (tmp_path / "rep" / name).stat().st_size > 0, name
