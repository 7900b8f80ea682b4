# @package _global_
# MBPO (paper Sec. V-B; Janner et al. 2019): a probabilistic dynamics ensemble over a pooled
# token embedding (no RSSM belief), branched model rollouts, SAC on mixed real/model data and an
# explicit termination model; the gate is trained on SAC's soft value (docs/methods.md).
defaults:
  - override /selector: policy
method:
  name: mbpo
  label: mbpo-${selector.name}
  ensemble_size: 7           # MBPO: 7 networks
  elites: 5                  # MBPO: 5 elites
  model_hidden: 128          # MBPO: 200 units x 4 layers (CPU preset: 128)
  model_layers: 4
  model_lr: 0.001
  model_train_every: 250     # MBPO: model_train_freq 250
  model_updates: 50          # gradient steps per fit (MBPO trains until the hold-out loss stalls)
  model_batch: 128
  holdout_fraction: 0.1
  rollout_batch: 500         # start states per branch (MBPO: 1e5, on a GPU)
  rollout_schedule: [20000, 60000, 1, 5]   # [from_step, to_step, from_length, to_length]
  model_capacity: 20000
  real_ratio: 0.05           # MBPO: 0.05
  updates_per_step: 1        # SAC updates per env step (MBPO: 20-40; CPU preset: 1)
  batch_size: 128            # SAC batch (MBPO: 256)
  replay_capacity: 50000
  prefill_steps: 1000        # uniform random actions first
  hidden_dim: 128            # SAC's MLPs (MBPO: 256)
  actor_lr: 0.0003
  critic_lr: 0.0003
  tau: 0.005
  initial_temperature: 0.1
  gate_lr: 0.0003
  gate_start_steps: null     # env steps before the gate trains (its objective is SAC's critic);
  gate_start_fraction: 0.1   #   null: this fraction of train.env_steps (10k of 100k)
  gate_every: 8              # SAC updates between gate steps
  gate_batch: 64
  gate_samples: 4
  gate_hidden: 64
  counterfactual_batch: 64   # real rows per SAC update whose z is re-pooled from a re-drawn selection
  grad_clip: 100.0
  price_mode: adaptive
  price_value: 0.0
  price_window: 10
