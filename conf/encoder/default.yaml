# The semantic encoder f_ω with its 8-bit codebook (docs/tokens.md); variants for the ablation:
# encoder.variant=td (default) | reconstruction | no_td | no_action_cond | frozen.
name: default
image_height_px: 32
image_width_px: 64
proprio_dim: 7
action_dim: 3
proprio_scale: [100.0, 1.0, 1.0, 40.0, 10.0, 3.0, 1.0]
grid_rows: 4
grid_cols: 8
token_dim: 64
codebook_size: 256
cnn_channels: [32, 64]
cnn_patch_sizes: [4, 2]
hidden_dim: 128
variant: td
proprio_film: false      # image-only codes (the GPS/IMU goes in the packet header); true: the proprio FiLM inside every code (docs/tokens.md)
context_rows: 0          # token context in grid cells each side (0, 0: non-overlapping patches; docs/tokens.md)
context_cols: 0
geometry_weight: 0.0      # stage-1 geometry term: each token predicts its columns' nearest obstacle (0: the paper's L_enc; docs/tokens.md)
geometry_scale_m: [90.0, 40.0]   # its units: the view range and the world's ceiling
event_weight: 0.0         # stage-1 event term: the tokens predict a crash within event_horizon_slots (0: off; docs/tokens.md)
event_horizon_slots: 4
value_weight: 0.5
value_gamma: null         # discount of the stage-1 value target (null: the task's gamma; docs/tokens.md)
commitment_weight: 0.25
ema_decay: 0.99
ema_epsilon: 1.0e-05
dead_code_fraction: 0.05
