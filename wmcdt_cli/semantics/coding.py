"""Variable-length (entropy-coded) tokens: per-code bit lengths ℓ_k from code statistics.

With fixed-length codes every token costs ceil(log2 K) = 8 bits (paper Sec. V-A). The
variable-length option gives each code k a prefix-code length ℓ_k, so that ℓ_{t,n} = ℓ_{k_{t,n}}
differs per token and frequent codes are cheaper. Lengths come from a length-limited Huffman code
(package-merge, Larmore & Hirschberg 1990), which is optimal among prefix codes whose longest
word has at most ``max_bits`` bits, and equals plain Huffman when the limit does not bind.
"""

from __future__ import annotations

import numpy as np


def entropy_bits(probabilities: np.ndarray) -> float:
    """H(p) = −Σ p_k log2 p_k in bits (zero-probability codes contribute 0)."""
    p = np.asarray(probabilities, dtype=np.float64)
    p = p[p > 0]
    return float(-(p * np.log2(p)).sum())


def smoothed_probabilities(code_counts: np.ndarray) -> np.ndarray:
    """(c_k + 1) / Σ (c_j + 1): add-one smoothing, so an unseen code still has a codeword."""
    w = np.asarray(code_counts, dtype=np.float64) + 1.0
    return w / w.sum()


def entropy_code_lengths(code_counts: np.ndarray, max_bits: int = 16) -> np.ndarray:
    """Codeword lengths ℓ_k (K,) int64 of the optimal prefix code with ℓ_k <= ``max_bits``.

    Weights are the add-one-smoothed counts. Package-merge: start from the K leaves sorted by
    weight; L − 1 times, pair adjacent items of the current list into packages and merge them
    with the leaves; ℓ_k is the number of the first 2K − 2 items of the final list that contain
    leaf k. The result satisfies Kraft Σ 2^{−ℓ_k} = 1 and, when the limit does not bind,
    H(p) <= Σ p_k ℓ_k < H(p) + 1 (Huffman's bound).
    """
    counts = np.asarray(code_counts)
    if counts.ndim != 1 or len(counts) < 2:
        raise ValueError("code_counts must be a 1-D array of at least 2 codes")
    if np.any(counts < 0) or not np.all(np.isfinite(counts)):
        raise ValueError("code_counts must be finite and >= 0")
    k = len(counts)
    if max_bits < 1 or 2**max_bits < k:
        raise ValueError(f"max_bits={max_bits} cannot give {k} distinct codewords (need 2^L >= K)")
    levels = min(max_bits, k - 1)  # an optimal code never needs words longer than K − 1
    weights = np.asarray(counts, dtype=np.float64) + 1.0
    order = np.argsort(weights, kind="stable")
    leaf_w, leaf_c = weights[order], np.eye(k, dtype=np.int64)[order]
    item_w, item_c = leaf_w, leaf_c
    for _ in range(levels - 1):
        pairs = len(item_w) // 2
        pack_w = item_w[0 : 2 * pairs : 2] + item_w[1 : 2 * pairs : 2]
        pack_c = item_c[0 : 2 * pairs : 2] + item_c[1 : 2 * pairs : 2]
        # Leaves first, then a stable sort: on a weight tie the leaf wins (shorter max length).
        merged_w = np.concatenate([leaf_w, pack_w])
        merged_c = np.concatenate([leaf_c, pack_c])
        keep = np.argsort(merged_w, kind="stable")
        item_w, item_c = merged_w[keep], merged_c[keep]
    return item_c[: 2 * k - 2].sum(axis=0)


def token_bits(codes: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """ℓ_{t,n} = ℓ_{k_{t,n}}: bits of each token under the per-code lengths; same shape as codes."""
    return np.asarray(lengths)[np.asarray(codes)]


def expected_length(code_counts: np.ndarray, lengths: np.ndarray) -> float:
    """Σ_k p_k ℓ_k in bits per token under the add-one-smoothed distribution."""
    return float((smoothed_probabilities(code_counts) * np.asarray(lengths)).sum())
