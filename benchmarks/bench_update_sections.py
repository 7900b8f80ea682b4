"""Where one WM-CDT update's time goes: wall ms per update of each section of the learner.

    python benchmarks/bench_update_sections.py [--updates 16] [--alpha 1e-3]
        [--set encoder_every=0 --set civ_draws=2 ...] [--twin code_rank=16 ...]
        [--allocator retain|system] [--precision fp32|bf16]

The untrained model of ``bench_wmcdt.make_agent`` (default world, civ gate) fills a replay with
2,000 exploring slots, then runs ``--updates`` updates with the gate and the encoder on their
schedules (env steps past the gate's start) and α fixed (ℓ of imagined slots is computed only
while α ≠ 0). Sections are nested: ``bits_of`` is inside ``_control``, ``_targets`` (reverse
pruning) inside ``_gate``, every optimiser step inside ``_step``. One torch thread; pin the
process to a core (``taskset -c 0``) for a steadier figure.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_wmcdt  # noqa: E402

from wmcdt_cli.allocator import ALLOCATORS, use_allocator  # noqa: E402
from wmcdt_cli.channel import make_channel  # noqa: E402
from wmcdt_cli.control.compute import PRECISIONS, resolve_compute  # noqa: E402
from wmcdt_cli.loop import EpisodeSpec, run_episode  # noqa: E402
from wmcdt_cli.methods.wmcdt_learn import WmcdtLearner  # noqa: E402
from wmcdt_cli.runlog import MemorySink, RunLog  # noqa: E402
from wmcdt_cli.world import UAVWorldEnv, WorldParams  # noqa: E402

SECTIONS = ("batch", "_control", "bits_of", "_task_critic", "_gate", "_on_policy_history",
            "_targets", "_encoder", "_step")


def timed(learner: WmcdtLearner, totals: dict[str, float],
          reading: Callable[[], float] = time.perf_counter) -> None:
    """Wrap each section of ``learner`` so that the change of ``reading()`` across it (wall
    seconds by default; e.g. a FLOP counter's total) adds to ``totals`` (inclusive: nested
    sections count inside their parent too)."""
    for name in SECTIONS:
        inner = getattr(learner, name)

        def wrapper(*args, _inner=inner, _name=name, **kwargs):
            start = reading()
            try:
                return _inner(*args, **kwargs)
            finally:
                totals[_name] += reading() - start

        setattr(learner, name, wrapper)


def filled_learner(settings: dict, alpha: float, twin: dict | None = None,
                   precision: str = "fp32") -> WmcdtLearner:
    agent = bench_wmcdt.make_agent(twin=twin)
    agent.params = dataclasses.replace(agent.params, **settings)
    learner = WmcdtLearner(agent, 0.99, 0, resolve_compute("cpu", precision))
    world = WorldParams()
    env = UAVWorldEnv(world, channel=make_channel({"name": "uav_fading"}, world))
    agent.explore, episode = True, 0
    agent.model.env_steps.fill_(10**6)  # past the gate's start
    while learner.replay.size < 2000:
        spec = EpisodeSpec(episode, episode, episode, "train", "wmcdt", "civ", 96, 0, 0.99, 32)
        run_episode(env, agent, RunLog([MemorySink()]), spec, 0, learner.record)
        episode += 1
    learner.model.alpha.fill_(alpha)
    return learner


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=16)
    parser.add_argument("--alpha", type=float, default=1e-3)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a WmcdtParams field (value parsed as JSON)")
    parser.add_argument("--twin", action="append", default=[], metavar="KEY=VALUE",
                        help="a TwinParams field (e.g. decoder=vector; default the run config's)")
    parser.add_argument("--allocator", choices=ALLOCATORS, default="retain",
                        help="the process's malloc setting (wmcdt_cli/allocator.py)")
    parser.add_argument("--precision", choices=PRECISIONS, default="fp32",
                        help="train.precision: bf16 autocasts the update")
    args = parser.parse_args()
    use_allocator(args.allocator)
    torch.set_num_threads(1)
    settings = {k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)}
    # values typed as Hydra types an override (decoder=code → str, code_rank=16 → int)
    twin = {k: yaml.safe_load(v) for k, v in (s.split("=", 1) for s in args.twin)}
    learner = filled_learner(settings, args.alpha, twin, args.precision)
    learner.update()  # the first update allocates; not timed
    totals: dict[str, float] = collections.defaultdict(float)
    timed(learner, totals)
    start = time.perf_counter()
    for _ in range(args.updates):
        learner.update()
    total = time.perf_counter() - start
    print(f"settings {settings or 'default'}, twin {twin or 'default'}, {args.precision}: "
          f"{1e3 * total / args.updates:.1f} ms per update")
    print("| section | ms per update | share |\n|---|---:|---:|")
    for name, seconds in sorted(totals.items(), key=lambda item: -item[1]):
        print(f"| `{name}` | {1e3 * seconds / args.updates:.1f} | {100 * seconds / total:.0f} % |")


if __name__ == "__main__":
    main()
