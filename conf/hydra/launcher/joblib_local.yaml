# @package hydra.launcher
# This machine, one process per job and as many at once as it has cores for this process
# (joblib counts CPU affinity and cgroup quotas), one torch/BLAS thread each (set in
# hydra.job.env_set). Two processes of one thread train 2.05x as many env steps per second as
# one, and one process of two threads 1.29x (docs/performance.md). Each WM-CDT job holds
# about 0.8-1 GB; cap the workers with hydra.launcher.n_jobs=K where memory is short.
defaults:
  - joblib
n_jobs: -1
