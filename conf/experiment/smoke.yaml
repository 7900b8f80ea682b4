# @package _global_
# A first training run that shows learning: the easy world, a small stage 1 and 10,000 env
# steps (`wmcdt train experiment=smoke`, then `wmcdt eval experiment=smoke method=wmcdt`).
# The settings of WM-CDT's easy-world learning test (tests/test_learning.py, docs/results.md),
# except that the gate starts at its default fraction of the run (2k env steps): 13.8 CPU-minutes,
# stage 1 included (docs/performance.md, "A first run that learns"). `experiment=plumbing` is the
# 1-minute version for tests of the toolchain.
defaults:
  - override /world: easy
experiment_name: smoke
eval:
  episodes: 20
pretrain:
  transitions: 10000
  steps: 600
train:
  env_steps: 10000
  eval_every: 2500
  eval_episodes: 5
  checkpoint_every: 5000
