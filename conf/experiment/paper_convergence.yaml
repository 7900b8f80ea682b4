# @package _global_
# Paper Fig. conv (and conv2, Table III): the five trained methods at 96 bits/slot, with dense
# periodic evaluations for the return-per-kbit curves.
defaults:
  - override /method: wmcdt
experiment_name: paper_convergence
budget: 96
train:
  final_eval: true
hydra:
  sweeper:
    params:
      method: wmcdt,mbpo,ppo,ac_rrl,ac   # longest jobs first: a short tail on N workers
