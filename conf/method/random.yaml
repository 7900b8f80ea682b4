# Uniform random actions in [-1, 1]^3; transmits nothing.
name: random
label: random
