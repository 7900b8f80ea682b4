"""Token selection under the per-slot bit budget (paper Sec. IV-E; DESIGN 3.6)."""

from .budget import fit_budget, max_tokens, packet_bits
from .selectors import Selector, selector_from_dict

__all__ = ["Selector", "fit_budget", "max_tokens", "packet_bits", "selector_from_dict"]
