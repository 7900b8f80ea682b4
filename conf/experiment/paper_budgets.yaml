# @package _global_
# Paper Figs. return and success and the gains of Sec. V-C: the five trained methods at the five
# bit budgets. `wmcdt train -m experiment=paper_budgets scale=laptop hydra/launcher=joblib_local`
# then `wmcdt report runs/paper_budgets` (docs/reproduce.md).
defaults:
  - override /method: wmcdt
experiment_name: paper_budgets
train:
  final_eval: true           # each job ends with its `wmcdt eval` (eval-budget=<U>.mcap)
hydra:
  sweeper:
    params:
      method: wmcdt,mbpo,ppo,ac_rrl,ac   # longest jobs first: a short tail on N workers
      budget: 64,96,128,160,192
