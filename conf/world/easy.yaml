# A sparse, short-range world (few obstacles, near goal) for smoke tests and small learning runs.
defaults:
  - default
name: easy
goal_distance_m: 40.0
max_slots: 100
n_obstacles: 6
