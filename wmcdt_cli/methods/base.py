"""The agent protocol shared by every method, and the uniform-random reference agent."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np


class Agent(Protocol):
    """What the episode loop needs from a method.

    ``reset(info, seed)`` starts an episode from the env's reset ``info`` and returns the agent's
    explicit state; ``act(state, obs, info)`` returns ``(state, action, metrics)`` with the action
    in the env's normalised [-1, 1]^3 space. ``info`` carries the true pose and, at reset, the
    obstacle layout: only privileged reference methods (``oracle``) may read it.
    ``transmits`` tells whether the method sends semantic tokens over the uplink.
    """

    name: str
    transmits: bool

    def reset(self, info: dict[str, Any], seed: int) -> Any:
        raise NotImplementedError("reset(info, seed) -> state")

    def act(self, state: Any, obs: dict, info: dict[str, Any]) -> tuple[Any, np.ndarray, dict]:
        raise NotImplementedError("act(state, obs, info) -> (state, action, metrics)")


class RandomAgent:
    """Uniform actions in [-1, 1]^3, seeded per episode: the floor row of every report."""

    name = "random"
    transmits = False

    def __init__(self, world=None, **params: Any):
        if params:
            raise ValueError(f"method 'random' takes no parameters, got {sorted(params)}")

    def reset(self, info: dict[str, Any], seed: int) -> np.random.Generator:
        return np.random.default_rng([seed, 0x5EED])

    def act(self, state: np.random.Generator, obs: dict, info: dict[str, Any]):
        return state, state.uniform(-1.0, 1.0, size=3).astype(np.float32), {}
