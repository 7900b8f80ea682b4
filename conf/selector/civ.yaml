# Learned gate (method=wmcdt); its targets: reverse pruning on Γ̂ = CIV̂ − αℓ with the twin's H-step rollouts
name: civ
