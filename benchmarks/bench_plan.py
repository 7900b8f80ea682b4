"""Server-side control per slot: the actor's mean against MPPI over the twin (``eval.plan``).

    python benchmarks/bench_plan.py [--samples 64,256,512] [--repeats 20]

One belief (batch 1), one torch thread, the default twin and actor-critic architecture with
untrained weights (weights do not change the cost). Each planner setting is timed interleaved
with the actor in the same process and reported as a ratio to it, since this machine is
shared and noisy; the default planner is 256 samples, 16 of them the actor's, 4 rounds, H = 10.
"""

from __future__ import annotations

import argparse
import time

import torch

from wmcdt_cli.control import ControlParams, ImaginationAC, PlanParams, plan
from wmcdt_cli.twin import RSSM, twin_params_from_dict


def build() -> tuple[RSSM, ImaginationAC]:
    params = twin_params_from_dict({})
    twin = RSSM(params, 33, 16, 3, codebook_size=256, image_tokens=32)
    return twin.eval(), ImaginationAC(params.feature_dim, 3, ControlParams()).eval()


def seconds(fn, repeats: int) -> float:
    """The median wall time of ``fn()`` over ``repeats`` calls, after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return sorted(times)[len(times) // 2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", default="64,256,512")
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    twin, ac = build()
    start = twin.initial(1)
    with torch.inference_mode():
        actor = seconds(lambda: ac.actor.action(start.features(), deterministic=True),
                        args.repeats)
        print(f"actor's mean: {1e3 * actor:.3f} ms per slot")
        for n in (int(s) for s in args.samples.split(",")):
            q = PlanParams(samples=n, policy_samples=16, elites=min(32, n))
            noise = torch.randn(1, q.iterations, n, 10, 3)
            t = seconds(lambda q=q, noise=noise: plan(twin, ac.actor, ac.critic, start, 10,
                                                      0.99, q, noise), args.repeats)
            again = seconds(lambda: ac.actor.action(start.features(), deterministic=True),
                            args.repeats)
            print(f"MPPI, {n} samples x {q.iterations} rounds, H = 10: {1e3 * t:.1f} ms per "
                  f"slot, {t / ((actor + again) / 2):.0f}x the actor's mean")


if __name__ == "__main__":
    main()
