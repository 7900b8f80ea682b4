# @package _global_
# The easy world, a small stage 1 and a short training run: the toolchain end to end in
# minutes (`wmcdt train experiment=smoke`, `wmcdt eval experiment=smoke ...`).
defaults:
  - override /world: easy
experiment_name: smoke
eval:
  episodes: 3
pretrain:
  transitions: 5000
  steps: 300
train:
  env_steps: 3000
  eval_every: 1500
  eval_episodes: 3
  checkpoint_every: 1500
