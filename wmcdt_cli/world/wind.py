"""Horizontal wind gusts: a per-slot Ornstein-Uhlenbeck velocity added to the UAV's motion.

The gust state and its RNG are part of the world's snapshot, and ``reseed`` gives a fork a
fresh gust future (as ``reseed_channel`` does for the uplink), so forks of one state can share
or differ in their disturbance on purpose (``wmcdt civ-corr``'s common random numbers).
"""

from __future__ import annotations

import copy
import math

import numpy as np

from .params import WindParams


def ou_step(gust_mps: np.ndarray, phi: float, sigma_mps: float, noise: np.ndarray) -> np.ndarray:
    """One exact Ornstein-Uhlenbeck step, g' = φ g + σ √(1 − φ²) ε, with φ = e^{−Δt/τ}.

    σ is the stationary standard deviation per axis: g ~ N(0, σ²) stays N(0, σ²)."""
    return phi * gust_mps + sigma_mps * math.sqrt(1.0 - phi * phi) * noise


class Gusts:
    """The wind of one world: ``gust`` (m/s, world x and y) held over a slot, then advanced."""

    def __init__(self, params: WindParams, slot_s: float):
        self.params = params
        self.phi = math.exp(-slot_s / params.correlation_s)
        self.rng: np.random.Generator | None = None
        self.gust = np.zeros(2)

    @property
    def enabled(self) -> bool:
        return self.params.gust_mps > 0

    def reset(self, seed: int) -> None:
        """Start an episode: the first gust from the stationary distribution N(0, σ²)."""
        self.rng = np.random.default_rng(seed)
        self.gust = self.rng.normal(0.0, self.params.gust_mps, 2)

    def advance(self) -> None:
        self.gust = ou_step(self.gust, self.phi, self.params.gust_mps, self.rng.normal(size=2))

    def reseed(self, seed: int) -> None:
        """A fresh random future from ``seed``; the current gust is kept."""
        self.rng = np.random.default_rng(seed)

    def snapshot(self) -> tuple[np.ndarray, dict] | None:
        if self.rng is None:
            return None
        return self.gust.copy(), copy.deepcopy(self.rng.bit_generator.state)

    def restore(self, snap: tuple[np.ndarray, dict] | None) -> None:
        if snap is None:
            return
        self.gust = snap[0].copy()
        if self.rng is None:
            self.rng = np.random.default_rng()
        self.rng.bit_generator.state = copy.deepcopy(snap[1])
