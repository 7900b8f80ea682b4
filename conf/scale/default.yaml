# @package _global_
# No deltas: the step counts of conf/eval.yaml and of the experiment preset. The other scales
# size a preset's sweep (docs/reproduce.md): env steps, seeds and evaluation episodes.
scale_name: default
