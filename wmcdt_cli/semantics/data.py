"""Stage-1 pretraining data (paper Algorithm 1): exploration transitions with Monte-Carlo returns.

Layout of a dataset (a dict of NumPy arrays, T rows, one row per *frame*):

| key | shape, dtype | meaning |
|---|---|---|
| ``image`` | (T, H, W, 3) uint8 | first-person camera o_t |
| ``proprio`` | (T, 7) float32 | GPS/IMU vector |
| ``action`` | (T, 3) float32 | a_t taken from this frame ([-1, 1]^3; zeros on final frames) |
| ``reward`` | (T,) float32 | r_t of that step (0 on final frames) |
| ``ret`` | (T,) float32 | G_t = Σ_k γ^k r_{t+k} within the episode (0 on final frames) |
| ``next_index`` | (T,) int64 | row of o_{t+1}, or -1 when the frame has no successor |
| ``episode`` | (T,) int64 | episode number |
| ``collision_slots`` | (T,) float32 | slots from this frame to its episode's collision (1: the
  next step crashes; 0 on the crash's own final frame), +inf when the episode does not end in
  a collision; the label of stage 1's event term |
| ``geometry`` | (T, W, 2) float32 | only with ``geometry=True``: per image column, the range (m)
  to the nearest obstacle blocking level flight and its top above the UAV (m)
  (``UAVWorldEnv.column_obstacles``); privileged targets of stage 1's geometry term |

Each frame is stored once: o_{t+1} of a transition is the next row, and the last observation of
an episode is a row of its own with ``next_index`` = -1 (never sampled as a transition start).
"""

from __future__ import annotations

import numpy as np

FRAME_KEYS = ("image", "proprio", "action", "reward", "ret", "next_index", "episode",
              "collision_slots")


def monte_carlo_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """G_t = r_t + γ G_{t+1}, G_T = 0, for one episode's rewards (T,) → (T,) float64.

    A truncated episode is not bootstrapped: its returns count only the rewards observed.
    """
    returns = np.zeros(len(rewards), dtype=np.float64)
    running = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        running = float(rewards[t]) + gamma * running
        returns[t] = running
    return returns


def _explore_action(rng: np.random.Generator, previous: np.ndarray, smoothing: float) -> np.ndarray:
    """AR(1) noise a ← clip(ρa + √(1−ρ²)ε, −1, 1): smooth flight, so frames vary slot to slot."""
    noise = rng.standard_normal(previous.shape)
    return np.clip(smoothing * previous + np.sqrt(1 - smoothing**2) * noise, -1, 1).astype(
        np.float32
    )


class SmoothRandomPolicy:
    """The default exploration: AR(1)-smoothed random actions (see ``_explore_action``)."""

    def __init__(self, smoothing: float = 0.8):
        self.smoothing = smoothing

    def reset(self, info: dict, rng: np.random.Generator) -> None:
        self.action = rng.uniform(-1, 1, 3).astype(np.float32)

    def __call__(self, obs: dict, info: dict, rng: np.random.Generator) -> np.ndarray:
        self.action = _explore_action(rng, self.action, self.smoothing)
        return self.action


def _run_episode(env, rng, budget: int, policy, reset_seed,
                 geometry: bool = False) -> tuple[list, list, list, bool]:
    """One episode of at most ``budget`` steps: (observations, actions, rewards, whether it
    ended in a collision); with ``geometry`` each observation also holds the env's
    ``column_obstacles()``."""
    def observed(obs):
        return {**obs, "geometry": env.column_obstacles()} if geometry else obs

    obs, info = env.reset(seed=reset_seed)
    policy.reset(info, rng)
    observations, actions, rewards = [observed(obs)], [], []
    while len(actions) < budget:
        action = policy(obs, info, rng)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(observed(obs))
        actions.append(action)
        rewards.append(reward)
        if terminated or truncated:
            break
    return observations, actions, rewards, bool(terminated and info["collision"])


def collect_exploration_data(
    env, n_transitions: int, seed: int, gamma: float = 0.99, smoothing: float = 0.8,
    policy=None, geometry: bool = False,
) -> dict[str, np.ndarray]:
    """Roll an exploration policy in ``env`` for ``n_transitions`` steps.

    ``env`` is a ``UAVWorldEnv`` (or any env with its dict observations); the first reset uses
    ``seed``, later ones continue the env's own RNG, and the policy draws from
    ``np.random.default_rng(seed)``, so the dataset is a function of ``seed``. ``policy`` has
    ``reset(info, rng)`` and ``__call__(obs, info, rng) -> action``; the default is
    ``SmoothRandomPolicy(smoothing)``. ``geometry``: also store each frame's ``geometry``
    (the env's ``column_obstacles()``; see the module table).
    """
    policy = policy or SmoothRandomPolicy(smoothing)
    rng = np.random.default_rng(seed)
    frames: dict[str, list] = {k: [] for k in (*FRAME_KEYS, *(("geometry",) if geometry else ()))}
    episode, remaining = 0, n_transitions
    while remaining > 0:
        observations, actions, rewards, collided = _run_episode(
            env, rng, remaining, policy, seed if episode == 0 else None, geometry
        )
        start, steps = len(frames["image"]), len(actions)
        returns = monte_carlo_returns(np.asarray(rewards), gamma)
        for i, obs in enumerate(observations):
            final = i == steps
            frames["image"].append(np.asarray(obs["image"], dtype=np.uint8))
            frames["proprio"].append(np.asarray(obs["proprio"], dtype=np.float32))
            frames["action"].append(np.zeros(3, np.float32) if final else actions[i])
            frames["reward"].append(0.0 if final else rewards[i])
            frames["ret"].append(0.0 if final else returns[i])
            frames["next_index"].append(-1 if final else start + i + 1)
            frames["episode"].append(episode)
            frames["collision_slots"].append(steps - i if collided else np.inf)
            if geometry:
                frames["geometry"].append(obs["geometry"])
        remaining -= steps
        episode += 1
    return _stack(frames)


def _stack(frames: dict[str, list]) -> dict[str, np.ndarray]:
    dtypes = {"reward": np.float32, "ret": np.float32, "next_index": np.int64, "episode": np.int64,
              "geometry": np.float32, "collision_slots": np.float32}
    return {k: np.asarray(v, dtype=dtypes.get(k)) for k, v in frames.items()}


def split_by_episode(data: dict[str, np.ndarray], held_out_fraction: float, seed: int):
    """(train, held_out) datasets with whole episodes on each side, ``next_index`` remapped."""
    episodes = np.unique(data["episode"])
    rng = np.random.default_rng(seed)
    n_held = max(1, round(held_out_fraction * len(episodes)))
    held = np.isin(data["episode"], rng.permutation(episodes)[:n_held])
    return _subset(data, ~held), _subset(data, held)


def _subset(data: dict[str, np.ndarray], keep: np.ndarray) -> dict[str, np.ndarray]:
    new_row = np.cumsum(keep) - 1  # old row → new row, valid where keep
    out = {k: v[keep] for k, v in data.items()}
    nxt = out["next_index"]
    out["next_index"] = np.where(nxt >= 0, new_row[np.maximum(nxt, 0)], -1)
    return out
