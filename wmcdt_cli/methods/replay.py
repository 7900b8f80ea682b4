"""A replay of whole episodes, sampled as fixed-length windows of slots (paper Table II:
sequences of L = 32, replay 5×10⁴).

Each slot t stores what centralised training may use: the agent's observation o_t (image and
proprio; tokens are re-encoded at sampling time, so they follow the current encoder, unless
the replay keeps ``codes``: the N codebook indices the agent sent, exact while the encoder is
frozen; −1 where unknown, e.g. rows of a replay saved before the field existed), the mask
that arrived at the server, the action a_t, r_{t−1} (``reward_in``), whether the slot is
non-terminal (``cont``) and first of its episode, and G_t once the episode has ended. An
episode of T actions has T + 1 entries: the last holds the final observation, no action.
"""

from __future__ import annotations

import numpy as np

from ..semantics import monte_carlo_returns

FIELDS = {  # name → (dtype, per-entry shape key)
    "image": (np.uint8, "image"), "proprio": (np.float32, "proprio"),
    "received": (np.int8, "tokens"), "lost": (np.bool_, ()), "action": (np.float32, "action"),
    "reward_in": (np.float32, ()), "cont": (np.float32, ()), "first": (np.bool_, ()),
    "ret": (np.float32, ()), "ret_known": (np.bool_, ()), "codes": (np.int16, "codes"),
}


class EpisodeReplay:
    """Ring buffer of slots in arrival order; windows never straddle the write position."""

    def __init__(self, capacity: int, image_shape: tuple[int, ...], proprio_dim: int,
                 n_tokens: int, action_dim: int, gamma: float, n_codes: int = 0):
        if capacity < 2:
            raise ValueError("replay capacity must be at least 2 slots")
        shapes = {"image": tuple(image_shape), "proprio": (proprio_dim,), "tokens": (n_tokens,),
                  "action": (action_dim,), "codes": (n_codes,), (): ()}
        fields = {k: v for k, v in FIELDS.items() if k != "codes" or n_codes}
        self.data = {k: np.zeros((capacity, *shapes[s]), d) for k, (d, s) in fields.items()}
        if n_codes:
            self.data["codes"].fill(-1)
        self.capacity, self.gamma = capacity, gamma
        self.size = self.head = 0  # head: next physical row to write
        self.open: list[int] = []  # physical rows of the episode being recorded

    def add(self, image, proprio, received, action, reward_in: float, cont: bool,
            first: bool, lost: bool = False, codes=None) -> None:
        row = self.head
        values = {"image": image, "proprio": proprio, "received": received, "lost": lost,
                  "action": action,
                  "reward_in": reward_in, "cont": float(cont), "first": first, "ret": 0.0,
                  "ret_known": False}
        if "codes" in self.data:
            values["codes"] = -1 if codes is None else codes
        for key, value in values.items():
            self.data[key][row] = value
        self.open.append(row)
        self.head = (self.head + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def end_episode(self) -> None:
        """G_t = Σ_k γ^k r_{t+k} for the closed episode's slots (its r_t is the next entry's
        ``reward_in``); rows already overwritten by a long episode are skipped."""
        rows = self.open
        rewards = self.data["reward_in"][rows[1:]]
        returns = np.append(monte_carlo_returns(rewards, self.gamma), 0.0)
        self.data["ret"][rows] = returns
        self.data["ret_known"][rows] = True
        self.open = []

    def sample(self, rng: np.random.Generator, batch: int, length: int) -> dict[str, np.ndarray]:
        """``batch`` windows of ``length`` consecutive slots: dict of (batch, length, ...)."""
        if self.size < length:
            raise ValueError(f"replay holds {self.size} slots, fewer than one window of {length}")
        start = rng.integers(0, self.size - length + 1, batch)
        oldest = self.head if self.size == self.capacity else 0
        rows = (oldest + start[:, None] + np.arange(length)[None]) % self.capacity
        out = {k: v[rows] for k, v in self.data.items()}
        out["first"][:, 0] = True  # a window opens with an empty belief
        return out

    def state_dict(self) -> dict:
        return {"data": {k: v[: self.size].copy() for k, v in self.data.items()},
                "size": self.size, "head": self.head, "open": list(self.open)}

    def load_state_dict(self, state: dict) -> None:
        if "codes" in self.data:  # a replay saved without codes: every row unknown
            self.data["codes"].fill(-1)
        for key, value in state["data"].items():
            if key in self.data:  # codes saved under a frozen encoder are of no use to a moving one
                self.data[key][: len(value)] = value
        self.size, self.head, self.open = state["size"], state["head"], list(state["open"])
