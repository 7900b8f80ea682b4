"""The agent protocol shared by every method, and the uniform-random reference agent."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class MethodContext:
    """What a method that sends tokens needs beyond its own config slice: the config slices of
    the world, encoder, stage-1 pretraining and selector, the run's budget, seed and γ, where
    artifacts are kept, how token lengths are coded (``fixed`` | ``entropy``), and for learned
    methods the twin's slice and the run directory that holds their checkpoints."""

    world: dict
    encoder: dict
    pretrain: dict
    selector: dict
    budget: int
    seed: int
    gamma: float
    runs_root: Path
    coding: str = "fixed"
    header: str = "none"  # ``tokens.header``: the packet header's fields (semantics.HEADERS)
    twin: dict | None = None  # the digital twin's slice, for methods that learn one
    run_dir: Path | None = None  # where a learned method keeps its checkpoints
    plan: dict | None = None  # ``eval.plan``: decision-time planning over a twin (control.plan)


def token_grid(encoder: dict) -> tuple[int, int]:
    """(rows, cols) of the token grid an ``encoder`` config slice describes (4 × 8 by default)."""
    return int(encoder.get("grid_rows", 4)), int(encoder.get("grid_cols", 8))


def context_selector(context: MethodContext):
    """The run's ``Selector`` on its encoder's token grid; refuses a selector that ranks by a
    head this encoder does not train (``event_topk`` without ``encoder.event_weight``)."""
    from ..selection import selector_from_dict

    selector = selector_from_dict(context.selector, token_grid(context.encoder))
    if selector.needs == "event" and not float(context.encoder.get("event_weight", 0.0)) > 0:
        raise ValueError(f"selector={selector.kind} ranks by the stage-1 event head; give "
                         "encoder.event_weight > 0 (e.g. 10) or another selector")
    return selector


@dataclass(frozen=True)
class Packet:
    """One slot's semantic packet: the 0/1 ``mask`` of token positions sent, the 8-bit
    ``codes`` of all N candidates (only the masked ones travel) and its length in ``bits``
    (the header's included). ``sampled`` is a stochastic gate's choice b_t before the budget
    truncated it (training). ``header``: the quantised GPS/IMU fields the packet carries in
    front of the tokens (``semantics.header_features``), None without a header."""

    mask: np.ndarray
    codes: np.ndarray
    bits: int
    sampled: np.ndarray | None = None
    header: np.ndarray | None = None


def fixed_token_lengths(context: MethodContext, selector) -> np.ndarray:
    """ℓ_{t,n} at fixed-length coding (N,) for a method that sends tokens, after checking that
    ``tokens.coding`` is known and the budget fits something: one token, or with a header the
    header (a header-only budget is the "0 image tokens" ablation); raises ValueError."""
    from ..semantics import encoder_params_from_dict, header_params

    enc = encoder_params_from_dict(context.encoder)
    header = header_params(context.header).bits
    if context.coding not in ("fixed", "entropy"):
        raise ValueError(f"tokens.coding must be fixed or entropy, got {context.coding!r}")
    need = header or enc.code_bits
    if context.budget < need and not selector.ignores_budget:
        what = f"does not fit the {header}-bit header" if header else \
            f"fits no token of {enc.code_bits} bits"
        raise ValueError(f"budget={context.budget} bits/slot {what}; give at least {need}")
    return np.full(enc.num_tokens, enc.code_bits, np.int64)


class Agent(Protocol):
    """What the episode loop needs from a method, split at the uplink.

    ``reset(info, seed)`` starts an episode from the env's reset ``info`` and returns the agent's
    explicit state. Agent side: ``packet(state, obs) -> (state, Packet | None)`` encodes and
    selects what to send (None: nothing). Server side: ``act(state, obs, info, reception) ->
    (state, action, metrics)`` with ``reception`` what the channel delivered (None when nothing
    was sent) and the action in the env's normalised [-1, 1]^3 space. A learned controller must
    read only ``reception``; ``obs`` and ``info`` (true pose and, at reset, the obstacle layout)
    are for privileged reference methods (``oracle``) and for training. ``transmits`` tells
    whether the method sends semantic tokens, ``selector_name`` which selector picks them.
    """

    name: str
    transmits: bool
    selector_name: str  # "none" for methods that send nothing

    def prepare(self, log) -> None:
        """Load or build what the method needs before its first episode (artifacts)."""

    def reset(self, info: dict[str, Any], seed: int) -> Any: ...

    def packet(self, state: Any, obs: dict) -> tuple[Any, Packet | None]: ...

    def act(self, state: Any, obs: dict, info: dict[str, Any],
            reception: Any = None) -> tuple[Any, np.ndarray, dict]: ...


def packet_many(agent, states: list, observations: list[dict]) -> tuple[list, list]:
    """``packet`` for several independent closed loops: the agent's batched ``packet_many``
    (one forward pass) where it has one, else one call per loop. Same results either way."""
    if hasattr(agent, "packet_many"):
        return agent.packet_many(states, observations)
    out = [agent.packet(state, obs) for state, obs in zip(states, observations, strict=True)]
    return [o[0] for o in out], [o[1] for o in out]


def act_many(agent, states: list, observations: list[dict], infos: list[dict],
             receptions: list) -> tuple[list, list[np.ndarray]]:
    """``act`` for several independent closed loops, batched where the agent can (as
    :func:`packet_many`); returns the new states and the actions."""
    if hasattr(agent, "act_many"):
        return agent.act_many(states, observations, infos, receptions)
    out = [agent.act(*args) for args in zip(states, observations, infos, receptions,
                                             strict=True)]
    return [o[0] for o in out], [o[1] for o in out]


class RandomAgent:
    """Uniform actions in [-1, 1]^3, seeded per episode: the floor row of every report."""

    name = "random"
    transmits = False
    selector_name = "none"

    def __init__(self, world=None, context=None, **params: Any):
        if params:
            raise ValueError(f"method 'random' takes no parameters, got {sorted(params)}")

    def prepare(self, log=None) -> None:
        """Nothing to load."""

    def reset(self, info: dict[str, Any], seed: int) -> np.random.Generator:
        return np.random.default_rng([seed, 0x5EED])

    def packet(self, state: np.random.Generator, obs: dict):
        return state, None

    def act(self, state: np.random.Generator, obs: dict, info: dict[str, Any], reception=None):
        return state, state.uniform(-1.0, 1.0, size=3).astype(np.float32), {}
