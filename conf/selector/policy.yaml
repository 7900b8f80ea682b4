# Learned gate of the baselines (ac_rrl, mbpo, ac, ppo): Bernoulli choices truncated to the budget
# in a random order, trained by the method's own objective (docs/methods.md); TopM ∩ {p > ½} at eval
name: policy
