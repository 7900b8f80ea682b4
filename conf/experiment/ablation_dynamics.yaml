# @package _global_
# Paper Fig. dynamics: WM-CDT with each twin variant (docs/wmcdt.md) against the imagination
# horizon H, at 96 bits/slot. The run directory carries the variant and H.
defaults:
  - override /method: wmcdt
experiment_name: ablation_dynamics
budget: 96
run_dir: ${runs_root}/${experiment_name}/${method.label}/twin=${twin.variant}/H=${method.horizon}/budget=${budget}/seed=${seed}
train:
  final_eval: true
hydra:
  sweep:
    subdir: ${method.label}/twin=${twin.variant}/H=${method.horizon}/budget=${budget}/seed=${seed}
  sweeper:
    params:
      twin.variant: rssm,mbpo_latent,deterministic,no_stochastic,no_recurrent,one_step
      method.horizon: 1,5,10,15
