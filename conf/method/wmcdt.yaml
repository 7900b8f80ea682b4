# @package _global_
# WM-CDT, paper Algorithm 1 (docs/wmcdt.md): the RSSM twin (twin group), actor-critic in
# imagination, Dinkelbach price, CIV-guided gate. Its default selector is the learned civ gate.
defaults:
  - override /selector: civ
method:
  name: wmcdt
  label: wmcdt-${selector.name}
  batch_size: 16             # sequences per twin update (paper Table II: 128, experiment=paper)
  sequence_length: 32        # L
  replay_capacity: 50000     # paper: 5e4
  prefill_steps: 1000        # env steps before the first update
  train_every: 8             # env steps per update stage
  updates_per_stage: 1
  twin_lr: 0.0003
  actor_lr: 0.0001
  critic_lr: 0.0003
  gate_lr: 0.0003
  encoder_lr: 0.00003        # stage-2 L_enc fine-tuning
  encoder_every: 4           # updates between L_enc steps (0: encoder frozen after stage 1)
  encoder_batch: 64
  gate_start_steps: 20000    # env steps before the gate trains (CIV needs a twin that reads tokens)
  gate_every: 4              # updates between gate steps
  gate_batch: 8              # slots reverse-pruned per gate step
  civ_bootstrap: true        # Q̂_t = H-step twin return + γ^H V(s_H) (the long-term return of eq. CIV)
  imagine_starts: 128        # posterior states (of B x L) that start imagined rollouts
  grad_clip: 100.0
  price_mode: adaptive       # adaptive: α ← max(0, R̂/(Ĉ+ε)) each stage | fixed: α = price_value
  price_value: 0.0
  price_window: 10           # latest real episodes behind R̂ and Ĉ
  gate_hidden: 64
  horizon: 10                # H (paper: 10)
  lam: 0.95
  hidden_dim: 128
  entropy: 0.001              # β of the squashed-entropy bonus
  explore_noise: true
