# Learned gate (method=wmcdt); its targets: reverse pruning on CIV̂ alone (no price, no per-bit cost)
name: no_per_bit
