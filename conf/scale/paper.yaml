# @package _global_
# Paper Table II's run sizes (a cluster: `hydra/launcher=slurm`): 10^6 env steps, 10 random
# seeds, 5e4 pretraining samples, 100 final evaluation episodes. WM-CDT's Table II
# hyperparameters (batch 128 x L = 32, replay 5e4, ...) are `experiment=paper`'s; they are not
# set here because the baselines do not share them.
scale_name: paper
pretrain:
  transitions: 50000
train:
  env_steps: 1000000
  eval_every: 20000
  eval_episodes: 20
  checkpoint_every: 50000
eval:
  episodes: 100
hydra:
  sweeper:
    params:
      seed: range(0,10)
