# `wmcdt channel-map`: median SNR and mean PER of the uplink over one world layout.
defaults:
  - channel_map_schema
  - _self_
  - world: default
  - channel: uav_fading
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none

seed: 1000000              # env seed of the layout (the first `wmcdt eval` episode by default)
altitudes_m: [10.0, 25.0, 40.0]
grid_m: 2.0                # map resolution
payload_bits: 96           # packet payload (the budget of a full packet), CRC added by the channel
samples: 200               # shadowing and fading draws per point (the same at every point)
runs_root: ${oc.env:WMCDT_RUNS_ROOT,runs}
out_dir: ${runs_root}/channel-map/${world.name}/seed=${seed}

hydra:
  run:
    dir: ${out_dir}
  sweep:
    dir: ${runs_root}/channel-map
    subdir: ${world.name}/seed=${seed}
  output_subdir: null
  job:
    chdir: false
