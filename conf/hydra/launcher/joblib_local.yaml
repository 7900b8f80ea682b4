# @package hydra.launcher
# One machine, one process per job, one torch/BLAS thread each (set in hydra.job.env_set).
defaults:
  - joblib
n_jobs: 2
