# `wmcdt pretrain-encoder`: stage 1 of Algorithm 1, the shared TD-pretrained encoder artifact.
defaults:
  - eval                   # the same world, encoder, pretrain, seed and γ keys as `wmcdt eval`
  - _self_
hydra:
  run:
    dir: ${runs_root}/artifacts
  sweep:
    dir: ${runs_root}/artifacts
    subdir: sweep-${hydra:job.num}
