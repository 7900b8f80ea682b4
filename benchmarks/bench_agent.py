"""Agent-side latency per slot: encoder + selector + packetisation, batch 1, one thread.

    python benchmarks/bench_agent.py

Target (issue: tokens) <= 0.3 ms per slot. Timed on real frames of the default world with an
untrained encoder of the default architecture (weights do not change the cost); each selector
is timed in the same process, interleaved, and reported as a ratio to ``random`` as well.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from wmcdt_cli.methods import BcAgent, MethodContext
from wmcdt_cli.semantics import EncoderParams, SemanticEncoder
from wmcdt_cli.world import UAVWorldEnv, WorldParams

SELECTORS = ("random", "fixed_topk", "confidence_topk", "saliency_topk")


def frames(n: int) -> list[dict]:
    env, out = UAVWorldEnv(), []
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    while len(out) < n:
        out.append(obs)
        obs, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 3))
        if terminated or truncated:
            obs, _ = env.reset()
    return out


def agent(selector: str, encoder: SemanticEncoder) -> BcAgent:
    context = MethodContext(world={}, encoder={}, pretrain={}, selector={"name": selector},
                            budget=96, seed=0, gamma=0.99, runs_root=Path("/nonexistent"))
    bc = BcAgent(WorldParams(), context)
    bc.encoder = encoder  # what prepare() would load; the cost does not depend on the weights
    return bc


def main() -> None:
    torch.set_num_threads(1)
    torch.manual_seed(0)
    encoder = SemanticEncoder(EncoderParams()).eval()
    agents = {name: agent(name, encoder) for name in SELECTORS}
    obs = frames(500)
    timings = {name: [] for name in SELECTORS}
    for repeat in range(3):
        for name, bc in agents.items():
            state = bc.reset({}, repeat)
            start = time.perf_counter()
            for o in obs:
                state, packet = bc.packet(state, o)
            timings[name].append((time.perf_counter() - start) / len(obs))
    print("| selector | ms per slot (best of 3) | ratio to random |")
    print("|---|---:|---:|")
    best = {name: min(t) for name, t in timings.items()}
    for name in SELECTORS:
        print(f"| {name} | {1e3 * best[name]:.3f} | {best[name] / best['random']:.2f} |")


if __name__ == "__main__":
    main()
