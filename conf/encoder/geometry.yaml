# Geometry-supervised tokens: stage 1 adds a term that makes every token predict, for its image
# columns, the range to the nearest obstacle blocking level flight and how far it rises above the
# UAV (privileged simulator geometry, centralised training only), and each token reads its whole
# column (context_rows=3), so that any token of a column can tell what lies at its bearing.
# Everything else is the default encoder (docs/tokens.md, "Geometry-supervised tokens").
defaults:
  - default
  - _self_
name: geometry
context_rows: 3
geometry_weight: 10.0
