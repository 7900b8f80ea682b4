# @package _global_
# AC-RRL (paper Sec. V-B): model-free recurrent actor-critic; a GRU over the received token sets
# and actions, A2C with GAE from real interactions; no world model, no counterfactuals.
defaults:
  - override /selector: policy
method:
  name: ac_rrl
  label: ac_rrl-${selector.name}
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
