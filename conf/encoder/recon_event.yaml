# Reconstruction codes with an event head: stage 1 trains each token to reconstruct its own
# 8 x 8 patch (encoder.variant=reconstruction, in place of the TD term) and, through a
# class-balanced head on the tokens, to tell whether the exploration flight crashes within
# 4 slots (event_weight). The codebook then describes what the patches show, whatever the
# network's initialisation, and selector=event_topk can send the patches that signal a crash.
# Everything else is the default encoder (docs/tokens.md, "Reconstruction codes").
defaults:
  - default
  - _self_
name: recon_event
variant: reconstruction
event_weight: 10.0
