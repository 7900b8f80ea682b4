# The tokens with the largest value-head gradient magnitude (saliency), as many as fit.
name: saliency_topk
