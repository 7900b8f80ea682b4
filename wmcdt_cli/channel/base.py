"""The channel protocol, and the per-episode random streams every channel draws from."""

from __future__ import annotations

import copy
from typing import Any, Protocol

import numpy as np

from .tokens import Reception


class Channel(Protocol):
    """The uplink as the world sees it, one slot at a time.

    ``reset(layout, seed, x, y, z)`` starts an episode with the UAV at (x, y, z);
    ``advance(x, y, z, speed_mps, dt_s)`` moves the link state to the UAV's new pose after a
    slot of ``dt_s`` seconds; ``link()`` is the current (snr_db, los), None where undefined;
    ``transmit(mask, codes, bits)`` sends this slot's packet and returns its ``Reception``.
    ``snapshot()``/``restore()`` save and reload the complete state, random streams included;
    ``reseed(seed)`` replaces the random streams only (a fork's own channel future).
    """

    name: str

    def reset(self, layout: Any, seed: int, x: float, y: float, z: float) -> None: ...

    def advance(self, x: float, y: float, z: float, speed_mps: float, dt_s: float) -> None: ...

    def link(self) -> tuple[float | None, bool | None]: ...

    def transmit(self, mask: np.ndarray, codes: np.ndarray, bits: int) -> Reception: ...

    def snapshot(self) -> Any: ...

    def restore(self, snap: Any) -> None: ...

    def reseed(self, seed: int) -> None: ...


class Streams:
    """Two independent generators per episode: one evolves the link state every slot, one
    draws packet losses. Keeping them apart makes the fades of a flight the same whether or not
    (and however much) a method transmits, so methods are compared on the same channel."""

    def __init__(self, seed: int):
        state, loss = np.random.SeedSequence(seed).spawn(2)
        self.state = np.random.default_rng(state)
        self.loss = np.random.default_rng(loss)

    def snapshot(self) -> tuple[dict, dict]:
        return (copy.deepcopy(self.state.bit_generator.state),
                copy.deepcopy(self.loss.bit_generator.state))

    def restore(self, snap: tuple[dict, dict]) -> None:
        self.state.bit_generator.state = copy.deepcopy(snap[0])
        self.loss.bit_generator.state = copy.deepcopy(snap[1])


def check_keys(name: str, params: dict, allowed: set[str]) -> None:
    unknown = sorted(set(params) - allowed)
    if unknown:
        raise ValueError(f"channel '{name}' has no parameter(s) {unknown}; "
                         f"known: {sorted(allowed)}")
