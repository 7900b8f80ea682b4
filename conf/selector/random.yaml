# Uniformly random tokens, as many as fit the budget.
name: random
