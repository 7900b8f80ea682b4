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
  train_every: 4             # env steps per update stage (against 8: +9.7 ± 5.2 points at 24k on 3 seeds for 2x the
                             #   updates per env step; docs/results.md, "The update ratio")
  updates_per_stage: 1
  twin_lr: 0.0003
  actor_lr: 0.0001
  critic_lr: 0.0003
  gate_lr: 0.0003
  encoder_lr: 0.00003        # stage-2 L_enc fine-tuning
  encoder_every: 0           # updates between L_enc steps; 0: the stage-1 encoder stays frozen, its sent codes
                             #   are replayed (docs/results.md §0: the codes drift 69 % in 50 steps;
                             #   experiment=paper and the encoder ablation fine-tune with 4, as the paper does)
  encoder_batch: 64
  gate_start_steps: null     # env steps before the gate trains (CIV needs a twin that reads tokens);
  gate_start_fraction: 0.2   #   null: this fraction of train.env_steps (20k of 100k, 4k of laptop's 20k)
  gate_every: 4              # updates between gate steps
  gate_batch: 8              # slots reverse-pruned per gate step
  civ_bootstrap: true        # Q̂_t = H-step twin return + γ^H V(s_H) (the long-term return of eq. CIV)
  civ_value: task            # that V: task (critic of the task reward r̂) | shaped (critic of r̂ − αℓ)
  civ_draws: 4               # M imagination draws CIV̂ averages (docs/wmcdt.md: reliability vs cost)
  civ_ucb_z: 1.0             # prune a token only when Γ̂ + z·SE ≤ 0 (over-budget drops: lowest Γ̂)
  civ_explore: 0.1           # per gate-batch slot: one token from outside TopM swapped into B⁽⁰⁾
  imagine_starts: 128        # posterior states (of B x L) that start imagined rollouts
  replay_value_weight: 0.0   # w: the critic also regresses λ-returns of the real replayed slots (DreamerV3's
                             #   replay value loss, 0.3 there); 0 off, the default until measured here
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
