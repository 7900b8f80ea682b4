# Learned gate (method=wmcdt); its targets: one pass: drop every token of B⁽⁰⁾ with Γ̂ ≤ 0 at once
name: no_reverse_pruning
