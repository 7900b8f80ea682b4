# @package _global_
# The default experiment: no deltas. Presets in this group hold only what they change.
experiment_name: default
