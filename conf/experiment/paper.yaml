# @package _global_
# Paper Table II for learned methods (GPUs and clusters; days on a CPU): batch 128 sequences
# of L = 32, replay 5e4, 1e6 env steps, 5e4 pretraining samples, hidden 128, lr 3e-4,
# H = 10, gamma 0.99, lambda 0.95. Use with method=wmcdt (or a learned baseline).
defaults:
  - override /method: wmcdt
experiment_name: paper
pretrain:
  transitions: 50000
train:
  env_steps: 1000000
  eval_every: 20000
  eval_episodes: 20
  checkpoint_every: 50000
method:
  batch_size: 128
  sequence_length: 32
  replay_capacity: 50000
  imagine_starts: 1024
  gate_batch: 32
  train_every: 4
  twin_lr: 0.0003
  critic_lr: 0.0003
  horizon: 10
  gate_start_fraction: 0.1   # 100k of 1e6; scales with the run (scale=...)
  encoder_every: 4           # the paper fine-tunes the encoder in stage 2 (the project default freezes it)
