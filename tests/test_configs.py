"""Every config group option composes, and its slice builds the component it names."""

from __future__ import annotations

import pytest
from hydra import compose
from omegaconf import OmegaConf

from wmcdt_cli.channel import CHANNELS
from wmcdt_cli.evaluate import build_components
from wmcdt_cli.launch import config_context, group_options
from wmcdt_cli.methods import METHODS
from wmcdt_cli.world import UAVWorldEnv, world_params_from_dict

GROUPS = ("world", "channel", "method", "encoder", "selector", "twin", "experiment")


@pytest.mark.parametrize("group", GROUPS)
def test_every_option_of_every_group_composes_and_builds(group):
    options = group_options(group)
    assert options, f"conf/{group}/ is empty"
    with config_context():
        for option in options:
            cfg = compose(config_name="eval", overrides=[f"{group}={option}"])
            world, agent, channel = build_components(cfg)  # the composition root's builder
            UAVWorldEnv(world, channel=channel).reset(seed=0)
            assert agent.name == cfg.method.name


def test_registries_match_config_groups():
    assert set(group_options("method")) == set(METHODS)
    assert set(group_options("channel")) == set(CHANNELS)


def test_launcher_presets_compose():
    with config_context():
        for launcher in ("basic", "joblib", "joblib_local", "submitit_local", "submitit_slurm",
                         "slurm"):
            cfg = compose(config_name="eval", overrides=[f"hydra/launcher={launcher}"],
                          return_hydra_config=True)
            assert cfg.hydra.launcher._target_
        slurm = compose(config_name="eval", overrides=["hydra/launcher=slurm",
                                                       "hydra.launcher.partition=cpu"],
                        return_hydra_config=True).hydra.launcher
        assert (slurm.partition, slurm.cpus_per_task, slurm.gpus_per_node) == ("cpu", 1, 0)
        assert slurm.array_parallelism == 64 and slurm.timeout_min == 1440
        ray = compose(config_name="eval", overrides=["hydra/launcher=ray_cluster"],
                      return_hydra_config=True).hydra.launcher
        assert ray._target_ == "hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher"
        assert (ray.ray.remote.num_cpus, ray.ray.remote.num_gpus, ray.ray.init.address) == \
            (1, 0, None)
        local = compose(config_name="eval", overrides=["hydra/launcher=joblib_local"],
                        return_hydra_config=True).hydra
        assert local.launcher.n_jobs == -1 and local.job.env_set.OMP_NUM_THREADS == "1"


def test_run_dir_layout_and_report_config():
    with config_context():
        cfg = compose(config_name="eval", overrides=["runs_root=R", "method=random", "budget=64",
                                                     "seed=3", "experiment=plumbing"])
        assert cfg.run_dir == "R/plumbing/random/budget=64/seed=3"
        bc = compose(config_name="eval", overrides=["runs_root=R", "method=bc",
                                                   "selector=saliency_topk"])
        assert bc.run_dir == "R/default/bc-saliency_topk/budget=96/seed=0"
        assert cfg.world.name == "easy" and cfg.eval.episodes == 3
        report = compose(config_name="report", overrides=["runs_root=R"])
        assert report.out_dir == "R/report"


def test_group_defaults_equal_the_parameter_dataclasses():
    """The YAML files are the documented defaults; the dataclasses must not drift from them."""
    import dataclasses

    from wmcdt_cli.channel.fixed_per import FixedPerParams
    from wmcdt_cli.channel.uav_fading import UavFadingParams
    from wmcdt_cli.methods.wmcdt import WmcdtParams
    from wmcdt_cli.twin import TwinParams
    from wmcdt_cli.world import WorldParams

    def plain(value):
        return [plain(v) for v in value] if isinstance(value, tuple | list) else value

    with config_context():
        for group, option, params in [("channel", "uav_fading", UavFadingParams()),
                                      ("channel", "fixed_per", FixedPerParams())]:
            cfg = OmegaConf.to_container(compose(config_name="eval",
                                                 overrides=[f"{group}={option}"])[group])
            cfg.pop("name")
            assert cfg == {k: plain(v) for k, v in dataclasses.asdict(params).items()}
        world = OmegaConf.to_container(compose(config_name="eval")["world"])
        assert world_params_from_dict(world) == WorldParams()
        twin = OmegaConf.to_container(compose(config_name="eval")["twin"])
        # the one documented difference (TwinParams' docstring): a run's twin decodes codes
        # over the encoder's codebook, an RSSM built on its own has none and regresses vectors
        assert twin.pop("decoder") == "code"
        assert twin == {k: v for k, v in dataclasses.asdict(TwinParams()).items()
                        if k != "decoder"}
        wmcdt = OmegaConf.to_container(compose(config_name="eval", overrides=["method=wmcdt"])[
            "method"], resolve=True)
        assert wmcdt.pop("name") == "wmcdt" and wmcdt.pop("label") == "wmcdt-civ"
        assert wmcdt == dataclasses.asdict(WmcdtParams())
