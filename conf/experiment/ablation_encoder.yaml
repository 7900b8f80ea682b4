# @package _global_
# Paper Fig. encoder: WM-CDT with each encoder variant (docs/tokens.md) against the imagination
# horizon H, at 96 bits/slot. The run directory carries the variant and H.
defaults:
  - override /method: wmcdt
experiment_name: ablation_encoder
budget: 96
run_dir: ${runs_root}/${experiment_name}/${method.label}/encoder=${encoder.variant}/H=${method.horizon}/budget=${budget}/seed=${seed}
method:
  encoder_every: 4           # stage-2 fine-tuning, as the paper: the variants differ in what L_enc trains
train:
  final_eval: true
hydra:
  sweep:
    subdir: ${method.label}/encoder=${encoder.variant}/H=${method.horizon}/budget=${budget}/seed=${seed}
  sweeper:
    params:
      encoder.variant: td,reconstruction,no_td,no_action_cond,frozen
      method.horizon: 1,5,10,15
