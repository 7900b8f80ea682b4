# @package _global_
# Paper Fig. selection: WM-CDT with each learned selector variant (docs/wmcdt.md) against the
# imagination horizon H, at 96 bits/slot. The selector is part of the method label, so the run
# directory carries it and H.
defaults:
  - override /method: wmcdt
experiment_name: ablation_selection
budget: 96
run_dir: ${runs_root}/${experiment_name}/${method.label}/H=${method.horizon}/budget=${budget}/seed=${seed}
train:
  final_eval: true
hydra:
  sweep:
    subdir: ${method.label}/H=${method.horizon}/budget=${budget}/seed=${seed}
  sweeper:
    params:
      selector: civ,no_civ,myopic_voi,no_per_bit,no_reverse_pruning
      method.horizon: 1,5,10,15
