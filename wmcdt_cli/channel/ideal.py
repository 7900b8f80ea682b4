"""The ideal uplink: every packet arrives intact."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Reception:
    """What the server got from one slot's packet.

    ``received`` is the 0/1 mask of tokens that arrived; ``snr_db`` and ``per`` are None where the
    channel has no such notion (nothing sent, or the ideal channel's infinite SNR).
    """

    received: np.ndarray
    snr_db: float | None
    per: float | None


class IdealChannel:
    """No loss, no noise: ``received`` equals the transmitted mask and the PER is 0."""

    name = "ideal"

    def __init__(self, **params):
        if params:
            raise ValueError(f"channel 'ideal' takes no parameters, got {sorted(params)}")

    def reset(self, seed: int) -> None:
        """Start an episode; the ideal channel has no state."""

    def transmit(self, mask: np.ndarray, bits: int) -> Reception:
        """Send the tokens selected by ``mask`` in one packet of ``bits`` bits."""
        mask = np.asarray(mask, dtype=np.int8)
        return Reception(received=mask.copy(), snr_db=None, per=0.0 if bits > 0 else None)
