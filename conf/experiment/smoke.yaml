# @package _global_
# A first training run that shows learning: the easy world, a small stage 1 and 6,000 env
# steps (`wmcdt train experiment=smoke`, then `wmcdt eval experiment=smoke method=wmcdt`).
# The settings of WM-CDT's easy-world learning test (tests/test_learning.py, docs/results.md),
# except that the gate starts at its default fraction of the run (1.2k env steps), on two torch
# threads: 5.7 minutes on an idle 2-core machine, stage 1 included, 100 % success from 3k env
# steps on (docs/performance.md, "A first run that learns"). On a machine that is busy with other
# work, add train.threads=1: there a second thread makes every operator wait (docs/performance.md,
# "Torch threads"). `experiment=plumbing` is the 1-minute version for tests of the toolchain.
defaults:
  - override /world: easy
experiment_name: smoke
eval:
  episodes: 20
pretrain:
  transitions: 10000
  steps: 600
train:
  threads: 2                 # the run has the machine to itself: use both cores
  env_steps: 6000            # at one update per 4 env steps (the default) the easy world is learned by 3k
  eval_every: 1500
  eval_episodes: 5
  checkpoint_every: 3000
