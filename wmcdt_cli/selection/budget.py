"""The per-slot bit budget: the one place where a token subset is made to fit U_t.

Every selector ranks the N candidate tokens and hands the ranking to ``fit_budget``; nothing
else decides what is sent, so no selector can exceed the budget (property-tested).
"""

from __future__ import annotations

import numpy as np


def packet_bits(mask: np.ndarray, lengths: np.ndarray, header_bits: int = 0) -> int:
    """ℓ(c_t) = Σ_n b_{t,n} ℓ_{t,n} (+ header bits when anything is sent; paper eq. for ℓ)."""
    payload = int(np.dot(np.asarray(mask, np.int64), np.asarray(lengths, np.int64)))
    return payload + header_bits if payload > 0 else 0


def max_tokens(lengths: np.ndarray, budget_bits: int, header_bits: int = 0) -> int:
    """M_t: the most tokens whose lengths fit U_t (the shortest ones first)."""
    room = budget_bits - header_bits
    if room <= 0:
        return 0
    cumulative = np.cumsum(np.sort(np.asarray(lengths, np.int64)))
    return int(np.searchsorted(cumulative, room, side="right"))


def fit_budget(priority: np.ndarray, lengths: np.ndarray, budget_bits: int,
               header_bits: int = 0, limit: int | None = None) -> np.ndarray:
    """0/1 mask of the tokens sent: by decreasing ``priority`` (ties: lower position first),
    each token is taken if it still fits ``budget_bits`` (header included), at most ``limit``.

    With equal lengths this is TopM(priority; M_t) of the paper (Sec. IV-E); with variable
    lengths a token that does not fit is skipped and shorter ones may still follow. Tokens with
    priority −inf are never sent.
    """
    priority = np.asarray(priority, dtype=np.float64)
    lengths = np.asarray(lengths, dtype=np.int64)
    mask = np.zeros(priority.shape[0], np.int8)
    room = budget_bits - header_bits
    count, cap = 0, priority.shape[0] if limit is None else limit
    for n in np.lexsort((np.arange(priority.shape[0]), -priority)):
        if count >= cap or room <= 0:
            break
        if priority[n] == -np.inf or lengths[n] > room:
            continue
        mask[n] = 1
        room -= int(lengths[n])
        count += 1
    return mask


def fit_budget_many(priority: np.ndarray, lengths: np.ndarray, budget_bits,
                    header_bits: int = 0) -> np.ndarray:
    """``fit_budget`` for K rankings at once: (K, N) priorities, (N,) or (K, N) lengths, a
    budget per row or one for all → (K, N) int8 masks, each equal to its row's ``fit_budget``.

    The greedy pass walks the N ranks with all rows in step; a row that is full or out of
    room takes nothing more, which is what ``fit_budget``'s early exit does. (No ``limit``;
    the per-slot path keeps ``fit_budget``, whose early exit is faster for one row.)
    """
    priority = np.asarray(priority, dtype=np.float64)
    k, n = priority.shape
    lengths = np.broadcast_to(np.asarray(lengths, dtype=np.int64), (k, n))
    room = np.broadcast_to(np.asarray(budget_bits, np.int64) - header_bits, (k,)).copy()
    position = np.broadcast_to(np.arange(n), (k, n))
    order = np.lexsort((position, -priority), axis=-1)
    rows, mask = np.arange(k), np.zeros((k, n), np.int8)
    for rank in range(n):
        col = order[:, rank]
        length = lengths[rows, col]
        take = (room > 0) & (priority[rows, col] != -np.inf) & (length <= room)
        mask[rows, col] = take
        room -= np.where(take, length, 0)
    return mask
