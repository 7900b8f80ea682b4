# @package _global_
# A few short episodes on the easy world: for trying the toolchain end to end in seconds.
defaults:
  - override /world: easy
experiment_name: smoke
eval:
  episodes: 3
