"""Token selection under the per-slot bit budget (paper Sec. IV-E; DESIGN 3.6)."""

from .budget import fit_budget, fit_budget_many, max_tokens, packet_bits
from .civ import (
    LEARNED,
    Gate,
    Pruned,
    balanced_bce,
    civ_draws,
    explore_outside,
    gate_priority,
    reverse_prune,
    twin_returns,
)
from .policy_gate import bernoulli_entropy, bernoulli_log_prob, sample_selection, sample_selections
from .selectors import Selector, selector_from_dict

__all__ = ["LEARNED", "Gate", "Pruned", "Selector", "bernoulli_entropy", "bernoulli_log_prob",
           "balanced_bce", "civ_draws", "explore_outside", "fit_budget",
           "fit_budget_many", "gate_priority", "max_tokens", "packet_bits", "reverse_prune",
           "sample_selection", "sample_selections", "selector_from_dict", "twin_returns"]
