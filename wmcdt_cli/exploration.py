"""Stage-1 data (paper Algorithm 1): transitions collected by an exploration policy.

The policy perturbs the privileged oracle planner — centralised training may use it — so that
the data covers purposeful flights toward the goal as well as near-misses, collisions and
hovering: per episode a noise scale is drawn from ``noise_levels`` (1.0 means uniform random
actions); the action is the oracle's plus Gaussian noise of that scale, clipped to [-1, 1].
"""

from __future__ import annotations

import numpy as np

from .methods.oracle import OracleAgent
from .world import UAVWorldEnv, WorldParams


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """Monte-Carlo returns G_t = Σ_{k≥t} γ^{k−t} r_k of one episode (no bootstrap)."""
    out = np.empty(len(rewards))
    running = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        running = rewards[t] + gamma * running
        out[t] = running
    return out


def collect_transitions(world: WorldParams, n: int, seed: int, gamma: float,
                        noise_levels=(0.0, 0.3, 0.6, 1.0)) -> dict[str, np.ndarray]:
    """At least ``n`` transitions from whole episodes (env seeds drawn from ``seed``).

    Returns frame arrays ``image`` (F, H, W, 3) uint8 and ``proprio`` (F, 7), and per
    transition ``frame`` and ``next_index`` into them, ``action`` (T, 3), ``reward`` and ``ret``
    (G_t). A terminal observation is stored as a frame but starts no transition.
    """
    env, oracle = UAVWorldEnv(world), OracleAgent(world)
    rng = np.random.default_rng([seed, 0xE4])
    images, proprios, frames, nexts, actions, rewards, returns = [], [], [], [], [], [], []
    while len(actions) < n:
        obs, info = env.reset(seed=int(rng.integers(2**31)))
        state, noise = oracle.reset(info, 0), float(rng.choice(noise_levels))
        images.append(obs["image"])
        proprios.append(obs["proprio"])
        episode_rewards, done = [], False
        while not done:
            state, action, _ = oracle.act(state, obs, info)
            if noise >= 1.0:
                action = rng.uniform(-1, 1, 3)
            elif noise > 0:
                action = np.clip(action + noise * rng.standard_normal(3), -1, 1)
            obs, reward, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            frames.append(len(images) - 1)
            images.append(obs["image"])
            proprios.append(obs["proprio"])
            nexts.append(len(images) - 1)
            actions.append(np.asarray(action, np.float32))
            episode_rewards.append(reward)
        rewards += episode_rewards
        returns += list(discounted_returns(np.array(episode_rewards), gamma))
    return {"image": np.stack(images), "proprio": np.stack(proprios).astype(np.float32),
            "frame": np.array(frames), "next_index": np.array(nexts),
            "action": np.stack(actions), "reward": np.array(rewards, np.float32),
            "ret": np.array(returns, np.float32)}
