# The RSSM digital twin (docs/wmcdt.md); every field of wmcdt_cli.twin.TwinParams.
# Variants for the paper's dynamics ablation: twin.variant=rssm (default) | mbpo_latent |
# deterministic | no_stochastic | no_recurrent | one_step.
variant: rssm
deter_dim: 128
stoch_dim: 32
hidden_dim: 128
min_std: 0.1
free_nats: 1.0             # DreamerV3 free bits, summed over the latent
kl_dynamics: 0.5           # KL(sg(q) || p)
kl_representation: 0.1     # KL(q || sg(p))
decoder_weight: 1.0
reward_weight: 1.0
continue_weight: 1.0
submask_fraction: 0.5      # training slots whose received mask is a random subset of all N
reward_head: mse          # mse | twohot: a softmax over symlog-spaced bins, cross-entropy (twin.twohot)
reward_bins: 41
reward_symlog_limit: 3.0  # bins over ±symexp(3) ≈ ±19 reward units
event_head: false         # a none / collision / success head with a balanced loss; r̂ its calibrated mixture (twin.events)
event_weight: 1.0
decoder: code             # code: a categorical over the codebook per image position | vector: regress each token vector (twin.rssm)
code_rank: 0              # decoder=code: 0 a full hidden → N·K head | r: N r-vectors, one shared r → K matrix (TwinParams)
overshoot: 0              # K: also fit the reward/event heads on states imagined 1..K steps ahead (latent overshooting); 0 off
overshoot_weight: 1.0
