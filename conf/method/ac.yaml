# @package _global_
# AC (paper Sec. V-B): feedforward advantage actor-critic acting on the currently received tokens
# only; the gate is part of the policy (selector policy). docs/methods.md has every setting's source.
defaults:
  - override /selector: policy
method:
  name: ac
  label: ac-${selector.name}
  rollout_steps: 64          # env steps per update (one env; A2C's n-step rollout)
  lr: 0.0003
  gae_lambda: 0.95
  value_coef: 0.5
  entropy_coef: 0.0
  gate_entropy_coef: 0.0
  max_grad_norm: 0.5
  hidden_dim: 128
  token_hidden: 64
  init_log_std: -0.5
  normalize_observations: true
  normalize_rewards: true
  clip_observations: 10.0
  clip_rewards: 10.0
  anneal_lr: false
  price_mode: adaptive       # the Dinkelbach price of WM-CDT (docs/wmcdt.md)
  price_value: 0.0
  price_window: 10
  gate_hidden: 64
  gate_start_steps: 0        # env steps before the gate trains (its log-probability enters the update)
