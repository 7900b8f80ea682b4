# @package _global_
# Paper Fig. per: the five trained methods at 96 bits/slot, each trained and evaluated over a
# fixed-PER uplink at PER 0 … 0.3 (the paper quotes its gains at 0.2). The run directory
# carries the PER.
defaults:
  - override /method: wmcdt
  - override /channel: fixed_per
experiment_name: paper_per
budget: 96
run_dir: ${runs_root}/${experiment_name}/${method.label}/per=${channel.per}/budget=${budget}/seed=${seed}
train:
  final_eval: true
hydra:
  sweep:
    subdir: ${method.label}/per=${channel.per}/budget=${budget}/seed=${seed}
  sweeper:
    params:
      method: wmcdt,mbpo,ppo,ac_rrl,ac   # longest jobs first: a short tail on N workers
      channel.per: 0.0,0.05,0.1,0.2,0.3
