"""Every trained method's cost (paper Table III): parameters, training ms per env step and online
decision latency ms per slot, measured in one process so that the figures compare as ratios.

    taskset -c 0 python benchmarks/bench_methods.py [--steps 3000] [--methods wmcdt,ppo,...]

Online latency: the agent side (encoder, scores, selection; ``packet``) plus the server side
(``act``), batch 1, one thread, deterministic policy, over real frames of the default world;
the uplink itself is not timed. Training: the real loop of `wmcdt train` (acting with
exploration, recording, every update on its schedule) for ``--steps`` env steps after the
method's first update is due, divided by the steps: the cost of one env step of training.
Gates train from the start here (``gate_start_steps=0``), so the figure is the steady state.
Weights start untrained, which does not change the cost.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import bench_wmcdt
import numpy as np
import torch

from wmcdt_cli.channel import make_channel
from wmcdt_cli.loop import EpisodeSpec, run_episode
from wmcdt_cli.methods import METHODS, TRAINABLE, MethodContext
from wmcdt_cli.runlog import MemorySink, RunLog
from wmcdt_cli.semantics import EncoderParams, SemanticEncoder
from wmcdt_cli.world import UAVWorldEnv, WorldParams

SELECTOR = {"wmcdt": "civ"}
SETTINGS = {"wmcdt": {"gate_start_steps": 0}, "mbpo": {"gate_start_steps": 0}}
WARMUP = {"wmcdt": 1000, "mbpo": 1000, "ppo": 1024, "ac": 64, "ac_rrl": 64}


def make_agent(method: str):
    context = MethodContext(world={}, encoder={}, pretrain={},
                            selector={"name": SELECTOR.get(method, "policy")}, budget=96, seed=0,
                            gamma=0.99, runs_root=Path("/nonexistent"),
                            header=bench_wmcdt.RUN_HEADER, twin=bench_wmcdt.RUN_TWIN)
    agent = METHODS[method](WorldParams(), context, **SETTINGS.get(method, {}))
    torch.manual_seed(0)
    agent.model = agent.new_model(SemanticEncoder(EncoderParams()))
    return agent


def environment() -> UAVWorldEnv:
    world = WorldParams()
    return UAVWorldEnv(world, channel=make_channel({"name": "uav_fading"}, world))


def latency(agent, slots: int = 2000) -> float:
    env, times = environment(), []
    agent.model.eval()
    agent.explore = False
    obs, info = env.reset(seed=0)
    state = agent.reset(info, 0)
    for _ in range(slots):
        t0 = time.perf_counter()
        state, packet = agent.packet(state, obs)
        t1 = time.perf_counter()
        reception = env.transmit(packet.mask, packet.codes, packet.bits)
        t2 = time.perf_counter()
        state, action, _ = agent.act(state, obs, info, reception)
        times.append(t1 - t0 + time.perf_counter() - t2)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            obs, info = env.reset()
            state = agent.reset(info, 0)
    return 1e3 * float(np.median(times[200:]))


def training(agent, method: str, steps: int) -> float:
    """Wall ms per env step of the training loop, after ``WARMUP`` steps."""
    learner = agent.make_learner(0.99, 0, 10**6)
    env = environment()
    agent.model.train()
    agent.explore = True
    counter = {"steps": 0, "start": None}
    target = WARMUP[method] + steps

    def on_slot(slot) -> None:
        learner.record(slot)
        counter["steps"] += 1
        agent.model.env_steps.fill_(counter["steps"])
        learner.after_step(counter["steps"])
        if counter["steps"] == WARMUP[method]:
            counter["start"] = time.perf_counter()

    episode = 0
    while counter["steps"] < target:
        spec = EpisodeSpec(episode, episode, episode, "train", method, agent.selector_name, 96,
                           0, 0.99, 32)
        record = run_episode(env, agent, RunLog([MemorySink()]), spec, counter["steps"],
                             on_slot)
        learner.end_episode(record)
        episode += 1
    return 1e3 * (time.perf_counter() - counter["start"]) / (counter["steps"] - WARMUP[method])


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--methods", default=",".join(TRAINABLE))
    args = parser.parse_args()
    torch.set_num_threads(1)
    print("| method | parameters | training ms / env step | online latency ms / slot |")
    print("|---|---:|---:|---:|")
    for method in args.methods.split(","):
        agent = make_agent(method)
        params = sum(p.numel() for p in agent.model.parameters())
        encoder = sum(p.numel() for p in agent.model.encoder.parameters())
        ms_slot = latency(agent)
        ms_step = training(make_agent(method), method, args.steps)
        print(f"| {method} | {params / 1e6:.2f} M ({(params - encoder) / 1e6:.2f} M besides the "
              f"encoder) | {ms_step:.1f} | {ms_slot:.2f} |", flush=True)


if __name__ == "__main__":
    main()
