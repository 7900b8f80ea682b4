# The paper's setting (Sec. V-A): 200 m x 200 m, start at the centre, goal on the 70 m circle,
# success within 5 m, T = 200 slots. Field meanings and units: docs/world.md.
name: default
area_size_m: 200.0
goal_distance_m: 70.0
success_radius_m: 5.0
max_slots: 200
slot_s: 0.5                # one closed-loop decision slot
substeps: 5                # <= 1 m per physics substep at full speed
uav_radius_m: 0.5
max_forward_mps: 10.0      # v_f in [0, 10] m/s
max_vertical_mps: 3.0      # v_z in [-3, 3] m/s
max_yaw_rate_radps: 1.0    # omega in [-1, 1] rad/s
response_time_s: 0.25      # first-order autopilot lag
z_min_m: 2.0
z_max_m: 40.0              # taller obstacles can only be flown around
z_start_m: 10.0
random_start_yaw: true
# obstacle field
n_obstacles: 60
shapes: [circle, box]
circle_radius_range_m: [2.0, 7.0]
box_side_range_m: [3.0, 14.0]
height_range_m: [4.0, 60.0]
clear_radius_m: 10.0       # around start and goal
border_margin_m: 2.0
reward:
  success_reward: 10.0     # R_succ
  collision_penalty: 10.0  # R_col
  step_penalty: 0.01       # beta_r
camera:
  height_px: 32
  width_px: 64
  fov_deg: 90.0
  view_range_m: 90.0
  fog_m: 100.0
  beacon_radius_m: 1.5
  beacon_height_m: 80.0
# Wind (off here): horizontal gusts, a per-slot Ornstein-Uhlenbeck velocity (docs/world.md,
# "Wind"). Added on the command line, not listed here, so that the config of every existing
# run and stage-1 encoder stays what it was: +world.wind.gust_mps=2.0 (stationary std per
# axis, m/s; 0 = off) and +world.wind.correlation_s=2.0 (default 2 s).
