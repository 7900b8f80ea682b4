"""WM-CDT cost: online decision latency per slot, training time per update, parameter count.

    python benchmarks/bench_wmcdt.py

Online latency (target <= 1 ms per slot, paper 6.4 ms): agent encoder + gate + packetisation
(``packet``) and the server's twin update + actor (``act``), batch 1, one thread, over real
frames of the default world; the uplink itself is not timed. Weights are untrained (they do
not change the cost). Training: one learner update (twin ELBO, actor-critic in imagination,
and on their schedules the gate's reverse pruning and an L_enc step) on a replay filled with
random-policy episodes, with the per-part split measured in the same process.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from wmcdt_cli.channel import make_channel
from wmcdt_cli.loop import EpisodeSpec, run_episode
from wmcdt_cli.methods import MethodContext, WmcdtAgent
from wmcdt_cli.methods.wmcdt_learn import WmcdtLearner
from wmcdt_cli.runlog import MemorySink, RunLog
from wmcdt_cli.semantics import EncoderParams, SemanticEncoder
from wmcdt_cli.world import UAVWorldEnv, WorldParams

# The run config's defaults that differ from the dataclasses' (conf/eval.yaml's tokens.header,
# conf/twin/default.yaml's decoder), so that the benchmarks time what `wmcdt train` runs.
RUN_HEADER = "gps"
RUN_TWIN = {"decoder": "code"}


def make_agent(selector: str = "civ", twin: dict | None = None,
               header: str = RUN_HEADER) -> WmcdtAgent:
    context = MethodContext(world={}, encoder={}, pretrain={}, selector={"name": selector},
                            budget=96, seed=0, gamma=0.99, runs_root=Path("/nonexistent"),
                            header=header, twin={**RUN_TWIN, **(twin or {})})
    agent = WmcdtAgent(WorldParams(), context)
    torch.manual_seed(0)
    agent.model = agent.new_model(SemanticEncoder(EncoderParams())).eval()
    return agent


def latency(agent: WmcdtAgent, slots: int = 3000) -> dict[str, float]:
    world = WorldParams()
    env = UAVWorldEnv(world, channel=make_channel({"name": "uav_fading"}, world))
    obs, info = env.reset(seed=0)
    state = agent.reset(info, 0)
    times = {"packet": [], "act": []}
    for _ in range(slots):
        t0 = time.perf_counter()
        state, packet = agent.packet(state, obs)
        t1 = time.perf_counter()
        reception = env.transmit(packet.mask, packet.codes, packet.bits)
        t2 = time.perf_counter()
        state, action, _ = agent.act(state, obs, info, reception)
        t3 = time.perf_counter()
        times["packet"].append(t1 - t0)
        times["act"].append(t3 - t2)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            obs, info = env.reset()
            state = agent.reset(info, 0)
    out = {k: 1e3 * float(np.median(v[200:])) for k, v in times.items()}
    out["total"] = out["packet"] + out["act"]
    return out


def update_cost(agent: WmcdtAgent, updates: int = 40) -> dict[str, float]:
    learner = WmcdtLearner(agent, 0.99, 0)
    world = WorldParams()
    env = UAVWorldEnv(world, channel=make_channel({"name": "uav_fading"}, world))
    log = RunLog([MemorySink()])
    agent.explore = True
    episode = 0
    while learner.replay.size < 2000:
        spec = EpisodeSpec(episode, episode, episode, "train", "wmcdt", "civ", 96, 0, 0.99, 32)
        run_episode(env, agent, log, spec, 0, learner.record)
        episode += 1
    learner.update()
    times = []
    for _ in range(updates):
        t0 = time.perf_counter()
        learner.update()
        times.append(time.perf_counter() - t0)
    return {"update_ms_mean": 1e3 * float(np.mean(times)),
            "update_ms_median": 1e3 * float(np.median(times))}


def main() -> None:
    torch.set_num_threads(1)
    agent = make_agent()
    parts = {name: sum(p.numel() for p in getattr(agent.model, name).parameters())
             for name in ("encoder", "twin", "ac", "gate")}
    print("parameters:", parts, "total", sum(parts.values()))
    for selector in ("civ", "random"):
        result = latency(make_agent(selector))
        print(f"online latency, selector={selector}: " +
              ", ".join(f"{k} {v:.3f} ms" for k, v in result.items()))
    print("training:", {k: round(v, 1) for k, v in update_cost(make_agent()).items()},
          "(batch 16 x 32, imagination 128 x H=10; gate every 4, L_enc every 4 updates)")


if __name__ == "__main__":
    main()
