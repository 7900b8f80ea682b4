# @package hydra.launcher
# A Ray cluster through hydra-ray-launcher, an optional extra (`pip install -e '.[ray]'`;
# docs/launchers.md). This preset composes without the plugin; launching needs it.
# `wmcdt train -m experiment=... hydra/launcher=ray_cluster hydra.launcher.ray.init.address=auto`
_target_: hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher
ray:
  init:
    address: null           # null starts a local Ray; "auto" or ray://HOST:10001 joins a cluster
  remote:
    num_cpus: 1             # one core and one torch/BLAS thread per job (hydra.job.env_set)
    num_gpus: 0
