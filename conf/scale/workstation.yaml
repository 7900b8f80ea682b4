# @package _global_
# A day on a 16-core workstation (`hydra/launcher=joblib_local`: one job per core): 100k env
# steps, 5 seeds, 100 final evaluation episodes.
scale_name: workstation
train:
  env_steps: 100000
  eval_every: 10000
  eval_episodes: 10
  checkpoint_every: 25000
eval:
  episodes: 100
hydra:
  sweeper:
    params:
      seed: range(0,5)
