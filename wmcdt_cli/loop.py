"""The closed loop of one episode: agent → (uplink) → world, every slot logged.

The loop owns no files: it hands each record to ``log.write(topic, record)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .channel import Reception


@dataclass(frozen=True)
class EpisodeSpec:
    """Identity of one episode in the logs."""

    episode: int
    env_seed: int
    agent_seed: int
    mode: str
    method: str
    budget: int
    seed: int
    gamma: float
    n_tokens: int


def run_episode(env, agent, channel, log, spec: EpisodeSpec, env_steps: int) -> dict[str, Any]:
    """Play one episode to its end; returns the ``/episode`` record (also written to ``log``).

    ``env_steps`` is the run's step counter before this episode.
    """
    obs, info = env.reset(seed=spec.env_seed)
    channel.reset(spec.env_seed)
    state = agent.reset(info, spec.agent_seed)
    silent = Reception(np.zeros(spec.n_tokens, np.int8), None, None)
    ret = disc_ret = disc_bits = 0.0
    bits_total, discount, t, done = 0, 1.0, 0, False
    while not done:
        state, action, metrics = agent.act(state, obs, info)
        mask = metrics.get("mask", silent.received)
        bits = int(metrics.get("bits", 0))
        reception = channel.transmit(mask, bits) if agent.transmits else silent
        obs, reward, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        pose = info["pose"]
        log.write(
            "/step",
            {
                "episode": spec.episode,
                "t": t,
                "x": pose["x"],
                "y": pose["y"],
                "z": pose["z"],
                "yaw": pose["yaw"],
                "action": env.scale_action(action),
                "reward": reward,
                "distance": info["distance"],
                "bits": bits,
                "mask": mask,
                "received": reception.received,
                "snr_db": reception.snr_db,
                "per": reception.per,
                "budget": spec.budget,
                "terminated": terminated,
                "truncated": truncated,
            },
        )
        ret += reward
        disc_ret += discount * reward
        bits_total += bits
        disc_bits += discount * bits
        discount *= spec.gamma
        t += 1
    record = {
        "episode": spec.episode,
        "mode": spec.mode,
        "method": spec.method,
        "budget": spec.budget,
        "seed": spec.seed,
        "env_seed": spec.env_seed,
        "env_steps": env_steps + t,
        "length": t,
        "return": ret,
        "discounted_return": disc_ret,
        "bits": bits_total,
        "discounted_bits": disc_bits,
        "gamma": spec.gamma,
        "success": bool(info["success"]),
        "collision": bool(info["collision"]),
        "truncated": bool(truncated),
    }
    log.write("/episode", record)
    return record
