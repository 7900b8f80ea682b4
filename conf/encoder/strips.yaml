# Column-strip tokens: token n is the full-height 32 x 2-pixel strip n of the view, one bearing
# (the renderer casts one ray per image column), so one token can say how near and how tall the
# obstacle at its bearing is. The default's 4 x 8 grid of 8 x 8 patches splits that over four
# rows. Everything else is the default encoder (docs/tokens.md, "Column strips").
defaults:
  - default
  - _self_
name: strips
grid_rows: 1
grid_cols: 32
cnn_patch_sizes: [[4, 2], [8, 1]]
