# @package _global_
# PPO (paper Sec. V-B): clipped PPO for selection and control with CleanRL's continuous-action
# details (docs/methods.md); the gate is part of the policy (selector policy).
defaults:
  - override /selector: policy
method:
  name: ppo
  label: ppo-${selector.name}
  rollout_steps: 1024        # CleanRL: 2048 (for 1M steps); 1024 gives ~100 updates in 100k
  epochs: 10
  minibatches: 16            # of 64 slots
  clip: 0.2                  # paper Table II
  value_clip: 0.2            # CleanRL clip_vloss (null: unclipped)
  target_kl: null
  lr: 0.0003
  anneal_lr: true
  gae_lambda: 0.95
  value_coef: 0.5
  entropy_coef: 0.0
  gate_entropy_coef: 0.0
  max_grad_norm: 0.5
  hidden_dim: 128
  token_hidden: 64
  init_log_std: 0.0
  normalize_observations: true
  normalize_rewards: true
  clip_observations: 10.0
  clip_rewards: 10.0
  price_mode: adaptive
  price_value: 0.0
  price_window: 10
  gate_hidden: 64
  gate_start_steps: 0        # env steps before the gate trains (its log-probability enters the update)
