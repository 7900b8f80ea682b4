"""The ideal uplink: every packet arrives intact."""

from __future__ import annotations

import numpy as np

from .base import check_keys
from .tokens import Reception


class IdealChannel:
    """No loss, no noise: ``received`` equals the transmitted mask and the PER is 0."""

    name = "ideal"

    def __init__(self, **params):
        check_keys(self.name, params, set())

    def reset(self, layout, seed: int, x: float, y: float, z: float) -> None:
        """The ideal channel has no state."""

    def advance(self, x: float, y: float, z: float, speed_mps: float, dt_s: float) -> None:
        """Nothing evolves."""

    def link(self) -> tuple[None, None]:
        return None, None

    def transmit(self, mask: np.ndarray, codes: np.ndarray, bits: int) -> Reception:
        mask = np.asarray(mask, dtype=np.int8)
        zeros = np.zeros_like(mask)
        return Reception(mask.copy(), np.asarray(codes, np.int64).copy(), zeros, zeros, None,
                         0.0 if bits > 0 else None, None)

    def reseed(self, seed: int) -> None:
        """Nothing is random."""

    def snapshot(self) -> None:
        return None

    def restore(self, snap: None) -> None:
        """Nothing to restore."""
