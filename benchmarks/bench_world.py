"""World step throughput on one core, with and without the first-person render.

    python benchmarks/bench_world.py              # 20 episodes per variant, default world
    python benchmarks/bench_world.py --episodes 5

Target (DESIGN 7): >= 5,000 slots/s including the render. Episodes are flown by a fixed
"circling" policy (slow forward speed, steady turn, mild climb) so that most last the full
200 slots and reset cost does not dominate; resets are timed separately. Both variants run in
the same process, interleaved, and the ratio is reported because this machine is shared.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from wmcdt_cli.world import UAVWorldEnv  # noqa: E402

ACTION = np.array([-0.8, 0.1, 0.35], np.float32)


def time_episodes(env: UAVWorldEnv, seeds) -> tuple[int, float, float]:
    slots, step_s, reset_s = 0, 0.0, 0.0
    for seed in seeds:
        t0 = time.perf_counter()
        env.reset(seed=seed)
        t1 = time.perf_counter()
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(ACTION)
            slots += 1
            done = terminated or truncated
        step_s += time.perf_counter() - t1
        reset_s += t1 - t0
    return slots, step_s, reset_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args()
    with_image, without = UAVWorldEnv(), UAVWorldEnv(observe_image=False)
    time_episodes(with_image, [0])  # compile the render kernel (numba, cached) before timing
    totals = {"render": [0, 0.0, 0.0], "no render": [0, 0.0, 0.0]}
    for seed in range(args.episodes):  # interleaved, so both see the same machine load
        for name, env in (("render", with_image), ("no render", without)):
            slots, step_s, reset_s = time_episodes(env, [seed])
            totals[name][0] += slots
            totals[name][1] += step_s
            totals[name][2] += reset_s
    print("| variant | slots | slots/s | µs/slot | reset ms |")
    print("|---|---|---|---|---|")
    for name, (slots, step_s, reset_s) in totals.items():
        print(f"| {name} | {slots} | {slots / step_s:,.0f} | {1e6 * step_s / slots:.1f} | "
              f"{1e3 * reset_s / args.episodes:.2f} |")
    ratio = (totals["render"][1] / totals["render"][0]) / (totals["no render"][1]
                                                           / totals["no render"][0])
    print(f"\nrender / no-render time per slot: {ratio:.2f}x")


if __name__ == "__main__":
    main()
