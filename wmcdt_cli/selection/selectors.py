"""Token selectors: each ranks the candidate tokens; ``fit_budget`` decides.

The learned kinds (``civ`` and its ablations, ``selection.civ.LEARNED``, and the baselines'
``policy``) rank by the gate's probabilities p_{t,n}, which the method that trains the gate
supplies as ``scores``.

``all`` is the exception: it sends every token whatever the budget, for diagnostics only, and
says so (``ignores_budget``) so that reports can label its rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import policy_gate
from .budget import fit_budget
from .civ import LEARNED, gate_priority


def _centre_out(rows: int, cols: int) -> tuple[int, ...]:
    """Positions of a rows × cols grid ordered by distance from the image centre."""
    r, c = np.divmod(np.arange(rows * cols), cols)
    dist = np.hypot(r + 0.5 - rows / 2, c + 0.5 - cols / 2)
    return tuple(int(n) for n in np.lexsort((np.arange(rows * cols), dist)))


@dataclass(frozen=True)
class Selector:
    """``kind``: random | fixed_topk | saliency_topk | confidence_topk | event_topk | all, or a
    learned kind: civ | no_civ | myopic_voi | no_per_bit | no_reverse_pruning (WM-CDT) or
    policy (the baselines' policy-gradient gate). ``event_topk`` ranks by the stage-1 event head's
    per-token crash evidence (an encoder with ``encoder.event_weight`` > 0).

    ``positions`` (fixed_topk): token positions in priority order; empty = centre-out order of
    the encoder's token grid (4 × 8 by default). ``needs``: the score this selector ranks by,
    if any.
    """

    kind: str = "random"
    positions: tuple[int, ...] = ()
    grid_rows: int = 4
    grid_cols: int = 8

    KINDS = ("random", "fixed_topk", "saliency_topk", "confidence_topk", "event_topk", "all",
             *LEARNED, policy_gate.KIND)

    def __post_init__(self):
        if self.kind not in self.KINDS:
            raise ValueError(f"selector.kind must be one of {list(self.KINDS)}, got {self.kind!r}")
        n = self.grid_rows * self.grid_cols
        if any(not 0 <= p < n for p in self.positions) or len(set(self.positions)) != len(
                self.positions):
            raise ValueError(f"selector.positions must be distinct positions in [0, {n})")

    @property
    def needs(self) -> str | None:
        if self.learned:
            return "gate"
        return {"saliency_topk": "saliency", "confidence_topk": "confidence",
                "event_topk": "event"}.get(self.kind)

    @property
    def learned(self) -> bool:
        return self.kind in LEARNED or self.kind == policy_gate.KIND

    @property
    def counterfactual(self) -> bool:
        """A gate whose targets come from the twin (WM-CDT's kinds)."""
        return self.kind in LEARNED

    @property
    def ignores_budget(self) -> bool:
        return self.kind == "all"

    def select(self, lengths: np.ndarray, budget_bits: int, rng: np.random.Generator,
               scores: np.ndarray | None = None, header_bits: int = 0) -> np.ndarray:
        """0/1 mask of the tokens to send this slot."""
        n = len(lengths)
        if self.kind == "all":
            return np.ones(n, np.int8)
        if self.kind == "random":
            priority = rng.random(n)
        elif self.learned:
            if scores is None:
                raise ValueError(f"selector {self.kind} needs the gate's probabilities")
            if self.kind == policy_gate.KIND:
                return policy_gate.expected_count_topk(scores, lengths, budget_bits, header_bits)
            priority = gate_priority(scores)
        elif self.kind == "fixed_topk":
            order = self.positions or _centre_out(self.grid_rows, self.grid_cols)
            priority = np.full(n, -np.inf)
            priority[list(order)] = -np.arange(len(order), dtype=float)
        else:
            if scores is None:
                raise ValueError(f"selector {self.kind} needs {self.needs} scores")
            priority = np.asarray(scores, dtype=np.float64)
        return fit_budget(priority, lengths, budget_bits, header_bits)


def selector_from_dict(config: dict, grid: tuple[int, int] | None = None) -> Selector:
    """The selector of a ``selector`` config slice; ``grid``: the encoder's (rows, cols) token
    grid, which ``fixed_topk``'s centre-out order follows unless the slice sets its own."""
    params = {k: v for k, v in config.items() if k != "name"}
    unknown = sorted(set(params) - {"positions", "grid_rows", "grid_cols"})
    if unknown:
        raise ValueError(f"selector '{config.get('name')}' has no parameter(s) {unknown}")
    if grid is not None:
        params.setdefault("grid_rows", int(grid[0]))
        params.setdefault("grid_cols", int(grid[1]))
    if "positions" in params:
        params["positions"] = tuple(int(p) for p in params["positions"])
    return Selector(kind=config["name"], **params)
