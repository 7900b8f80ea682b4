# Twice the paper's default obstacle density.
defaults:
  - default
name: dense
n_obstacles: 120
