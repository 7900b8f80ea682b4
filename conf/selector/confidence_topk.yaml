# The tokens with the most confident codebook assignment, as many as fit.
name: confidence_topk
