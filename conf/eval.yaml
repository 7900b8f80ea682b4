# `wmcdt eval`: N evaluation episodes of one method at one per-slot bit budget.
# Every key can be overridden after the command's options: `wmcdt eval --budget 96 seed=3`.
defaults:
  - eval_schema       # types of the top-level keys (wmcdt_cli/schema.py)
  - _self_
  - world: default
  - channel: uav_fading
  - encoder: default
  - selector: random
  - twin: default
  - method: oracle        # after selector: a method may choose its own default selector
  - experiment: default
  - scale: default         # after the experiment: sizes its sweep (laptop, workstation, paper)
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none

experiment_name: default   # first level of the run directory; experiment presets set it
budget: 96                 # U_t, bits per slot (paper: {64, 96, 128, 160, 192})
seed: 0                    # method seed (training seed for learned methods)
gamma: 0.99                # discount of the logged discounted return and discounted bits
tokens:
  n: 32                    # N candidate semantic tokens per slot (paper Sec. V-A)
  coding: fixed            # fixed: 8 bits per token (paper) | entropy: Huffman lengths from code use
  header: gps              # gps: the quantised goal bearing/distance and altitude in every packet (16 bits) | none (docs/tokens.md)
pretrain:                  # stage 1 of Algorithm 1, shared by every method that sends tokens
  transitions: 50000       # paper Table II: 5e4 encoder pretraining samples
  steps: 2000              # updates at batch 128
  batch_size: 128
  lr: 0.0003
  held_out_fraction: 0.1
runs_root: ${oc.env:WMCDT_RUNS_ROOT,runs}
run_dir: ${runs_root}/${experiment_name}/${method.label}/budget=${budget}/seed=${seed}
force: false               # eval: replace an existing eval log; train: start over (the old run moved aside)
eval:
  episodes: 20
  # Episode i is played on env seed seed_base + i for every method, budget and seed, so that
  # rows of a report compare the same worlds.
  seed_base: 1000000
  # Evaluate the trained controller with another selector than the one it was trained with
  # (e.g. eval.selector=random); the log is then eval-budget=<U>-selector=<name>.mcap.
  selector: null
  # Decision-time planning (WM-CDT only; control/planning.py, docs/wmcdt.md): each evaluation
  # slot's action is MPPI over the twin's imagined task returns instead of the actor's mean.
  # samples=0 is off; with samples=N the log is eval-budget=<U>[-selector=<name>]-plan=<N>.mcap.
  plan:
    samples: 0             # action sequences per round (TD-MPC2: 512)
    policy_samples: 16     # of them, sampled rollouts of the actor
    elites: 32             # the best, refitted to (weights exp(temperature * (G - max G)))
    iterations: 4          # rounds of refitting
    temperature: 0.5       # per unit of imagined return
    init_std: 0.5          # the first round's spread around the actor's own rollout, in action units
    min_std: 0.05
civ:                       # `wmcdt civ-corr` (docs/civ.md): CIV̂ vs the true counterfactual gain
  states: 30               # N decision slots, sampled from eval episodes (env seeds eval.seed_base + i)
  replicates: 128          # K random futures per (slot, token), shared by the arms; 128: what the closed-loop gain's reliability asks (docs/civ.md, "Choosing K and M")
  horizon_slots: 40        # slots of the true closed-loop rollouts (20 s; default-world episodes last ~20-120)
  sample_prob: 0.1         # chance that a slot with a non-empty packet is sampled
  max_episodes: 200
  batch: 64                # rollouts played in lockstep, the agent batched across them (one env each)
  protocols: [closed_loop, withhold_h]  # closed_loop: tokens keep flowing after t | withhold_h: none for method.horizon slots
  policy: stochastic       # stochastic: the actor's sampling of training | deterministic: its mean (eval)
  draws: 16                # M imagination draws averaged into CIV̂ and myopic VoI
  placebo: true            # a placebo arm per token: slot t's action nudged as far as removing the token moves it
train:                     # `wmcdt train` (learned methods); WM-CDT at these defaults: ~2–3 h of one core (docs/performance.md)
  env_steps: 100000
  eval_every: 10000        # env steps between periodic evaluations (logged as mode=eval)
  eval_episodes: 10        # on env seeds eval.seed_base + i, at the run's budget
  checkpoint_every: 25000
  threads: ${threads}      # torch threads of one training process: the top-level setting
  device: cpu              # learner's device: auto | cpu | cuda (the world, channel and acting stay on the CPU)
  precision: fp32          # fp32 | bf16 (torch.autocast of the learner's update; docs/performance.md)
  final_eval: false        # then `wmcdt eval` it: eval.episodes into eval-budget=<U>.mcap (presets turn it on)
log:                       # what the MCAP logs hold beside the JSON topics (docs/logs.md)
  foxglove: eval           # /scene + /tf for Foxglove's 3D panel in: eval (eval logs) | all (train logs too) | none
  images: false            # the first-person frame on /camera (foxglove.RawImage), in logs with foxglove topics
  image_stride: 10         # with images: one frame every this many slots
progress: true
# torch threads of every command (eval, train, pretrain-encoder, civ-corr); WMCDT_THREADS sets
# it for a shell. One: a second thread on a loaded 2-core machine made acting 100x and
# training 5x slower (docs/performance.md, "Torch threads").
threads: ${oc.env:WMCDT_THREADS,1}
# glibc malloc of a training process: retain keeps freed blocks in the heap (an update 1.3-1.4x
# faster on one core) | system leaves malloc as it is (docs/performance.md, "The allocator").
allocator: ${oc.env:WMCDT_ALLOCATOR,retain}

hydra:
  run:
    dir: ${run_dir}
  sweep:
    dir: ${runs_root}/${experiment_name}
    subdir: ${method.label}/budget=${budget}/seed=${seed}
  output_subdir: null      # the run directory holds our own config.yaml, not .hydra/
  job:
    chdir: false
    env_set:
      OMP_NUM_THREADS: "1"
      MKL_NUM_THREADS: "1"
