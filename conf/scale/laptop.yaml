# @package _global_
# Overnight on 2 cores (`hydra/launcher=joblib_local`): 20k env steps, 2 seeds, 50 final
# evaluation episodes. docs/reproduce.md has the expected wall time of each preset.
scale_name: laptop
pretrain:
  transitions: 10000
train:
  env_steps: 20000
  eval_every: 5000
  eval_episodes: 5
  checkpoint_every: 5000
eval:
  episodes: 50
hydra:
  sweeper:
    params:
      seed: 0,1
