"""How far a WM-CDT run is from this core's arithmetic limit: matrix-product FLOPs per update,
the core's measured fp32 (and bf16) matrix-product rate, and the wall time of a 100k-env-step
run if every update ran at that rate.

    taskset -c 1 python benchmarks/bench_flops.py [--updates 8] [--alpha 1e-3] [--env-steps 100000]
        [--train-every 4] [--set civ_draws=2 ...] [--twin code_rank=16 ...] [--precision bf16]

The learner is ``bench_update_sections.filled_learner``'s (the untrained default model on a
2,000-slot replay, the gate and the encoder on their schedules, α fixed so that ℓ of imagined
slots is priced). ``torch.utils.flop_counter.FlopCounterMode`` counts the FLOPs of the matrix
products (``mm``, ``addmm``, ``bmm``, convolutions), forward and backward, of ``--updates``
updates; the same number of updates is then timed without the counter. Element-wise work
(activations, norms, Adam) is not counted: the bound below is for the products alone, so the
real run is further from it than the ratio says.

The reference rate is the best of several fp32 products of the learner's own shapes, run
alone on this core; bf16 the same under ``torch.autocast``. A 100k-env-step run makes
``(env_steps − prefill) / train_every`` updates; at the reference rate they take at least
``updates × FLOPs / rate`` seconds.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import time
from pathlib import Path

import torch
import yaml
from torch.utils.flop_counter import FlopCounterMode

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_update_sections import SECTIONS, filled_learner, timed  # noqa: E402

from wmcdt_cli.allocator import use_allocator  # noqa: E402

# (M, K, N) of the learner's largest products: the code head on 1,280 imagined states, the
# gate's layers on the tokens of 512 slots, the GRU on 512 states (docs/performance.md)
SHAPES = ((1280, 128, 8256), (16384, 64, 64), (512, 128, 384), (40960, 64, 64))


def product_rate(dtype: torch.dtype, repeats: int = 5) -> dict[str, float]:
    """GFLOP/s of ``a @ b`` per shape, best of ``repeats`` (under autocast for bf16)."""
    rates = {}
    for m, k, n in SHAPES:
        a, b = torch.randn(m, k), torch.randn(k, n)
        best = float("inf")
        for _ in range(repeats + 1):  # the first allocates
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=dtype == torch.bfloat16):
                start = time.perf_counter()
                (a @ b).sum()
                best = min(best, time.perf_counter() - start)
        rates[f"{m}x{k}@{k}x{n}"] = 2 * m * k * n / best / 1e9
    return rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=8)
    parser.add_argument("--alpha", type=float, default=1e-3)
    parser.add_argument("--env-steps", type=int, default=100_000)
    parser.add_argument("--train-every", type=int, default=None,
                        help="default: the learner's own (method.train_every)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--twin", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--precision", choices=("fp32", "bf16"), default="fp32")
    args = parser.parse_args()
    use_allocator("retain")
    torch.set_num_threads(1)
    settings = {k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)}
    twin = {k: yaml.safe_load(v) for k, v in (s.split("=", 1) for s in args.twin)}
    learner = filled_learner(settings, args.alpha, twin, args.precision)
    learner.update()  # the first update allocates
    sections: dict[str, float] = collections.defaultdict(float)
    with FlopCounterMode(display=False) as counter:
        originals = {name: getattr(learner, name) for name in SECTIONS}
        timed(learner, sections, counter.get_total_flops)
        for _ in range(args.updates):
            learner.update()
        for name, method in originals.items():
            setattr(learner, name, method)
    gflop = counter.get_total_flops() / args.updates / 1e9
    start = time.perf_counter()
    for _ in range(args.updates):
        learner.update()
    seconds = (time.perf_counter() - start) / args.updates
    fp32, bf16 = product_rate(torch.float32), product_rate(torch.bfloat16)
    every = args.train_every or learner.p.train_every
    updates = max(args.env_steps - learner.p.prefill_steps, 0) / every
    peak = max(fp32.values())
    print(f"{gflop:.2f} GFLOP of matrix products per update, {1e3 * seconds:.0f} ms per "
          f"update: {gflop / seconds:.1f} GFLOP/s achieved")
    print("| section | GFLOP per update | share |\n|---|---:|---:|")
    for name, flops in sorted(sections.items(), key=lambda item: -item[1]):
        share = flops / args.updates / 1e9
        print(f"| `{name}` | {share:.2f} | {100 * share / gflop:.0f} % |")
    print("| product | fp32 GFLOP/s | bf16 GFLOP/s |\n|---|---:|---:|")
    for shape in fp32:
        print(f"| {shape} | {fp32[shape]:.1f} | {bf16[shape]:.1f} |")
    print(f"{args.env_steps} env steps at train_every={every}: {updates:.0f} updates, "
          f"{updates * gflop / 1e3:.0f} TFLOP; at {peak:.1f} GFLOP/s (the best fp32 product) "
          f"at least {updates * gflop / peak / 60:.0f} min of updates; at the measured "
          f"{1e3 * seconds:.0f} ms per update {updates * seconds / 60:.0f} min")


if __name__ == "__main__":
    main()
