# A fixed set of token positions in priority order (empty: the 4 x 8 grid from the centre out).
name: fixed_topk
positions: []
