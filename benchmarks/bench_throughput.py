"""Training throughput: env steps per second of `wmcdt train`'s loop, per method, in the ways a
sweep can use the cores, and against another checkout of the code.

    python benchmarks/bench_throughput.py [--methods wmcdt,mbpo,ac_rrl,ppo,ac] [--steps 1500]
        [--baseline /path/to/older/checkout] [--repeats 2] [--layouts wmcdt]
        [--set wmcdt.train_every=2 ...]

Every figure comes from a fresh process that runs ``bench_methods.training`` (the real loop:
acting with exploration, recording, every update on its schedule, timed after the method's
first update is due) pinned to one core with one torch thread, unless a layout says otherwise.

``--baseline``: each method runs in this tree and in the baseline tree at the same time, one
per core, and the cores are swapped between repeats, so both see the same machine; the ratio
is the speed-up of this tree. ``--set method.key=value`` changes a method setting in both
trees (e.g. the update ratio, ``wmcdt.train_every=2``). A tree with the ``allocator`` setting
runs with the one ``wmcdt train`` would use (``WMCDT_ALLOCATOR``, default ``retain``).
``--layouts``: for the named methods,
the three ways of using two cores (one process with one thread, one process with two
threads, two processes with one thread each, counted together).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def worker(tree: str, method: str, steps: int, threads: int, core: int | None,
           settings: str = "{}") -> None:
    """Child process: import the package from ``tree`` and print ms per env step as JSON."""
    if core is not None:
        os.sched_setaffinity(0, {core})
    sys.path[:0] = [tree, str(Path(tree) / "benchmarks")]
    import torch

    torch.set_num_threads(threads)
    import bench_methods

    import wmcdt_cli

    try:  # the allocator `wmcdt train` sets in a tree that has the setting (WMCDT_ALLOCATOR)
        from wmcdt_cli.allocator import use_allocator
    except ImportError:
        pass
    else:
        use_allocator(os.environ.get("WMCDT_ALLOCATOR", "retain"))
    bench_methods.SETTINGS[method] = {**bench_methods.SETTINGS.get(method, {}),
                                      **json.loads(settings)}
    ms = bench_methods.training(bench_methods.make_agent(method), method, steps)
    print(json.dumps({"ms": ms, "package": wmcdt_cli.__file__}))


SETTINGS: dict[str, dict] = {}  # method → settings from --set, for every spawned process


def spawn(tree: Path, method: str, steps: int, threads: int = 1, core: int | None = None):
    args = [sys.executable, __file__, "--worker", str(tree), method, str(steps), str(threads),
            "-1" if core is None else str(core), json.dumps(SETTINGS.get(method, {}))]
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    return subprocess.Popen(args, stdout=subprocess.PIPE, text=True, env=env)


def result(process, tree: Path) -> float:
    out, _ = process.communicate()
    if process.returncode:
        raise SystemExit(f"a benchmark process failed (exit {process.returncode})")
    record = json.loads(out.strip().splitlines()[-1])
    if not record["package"].startswith(str(tree)):  # an editable install can shadow a tree
        raise SystemExit(f"{tree} imported wmcdt_cli from {record['package']}")
    return record["ms"]


def compare(methods: list[str], steps: int, baseline: Path, repeats: int) -> None:
    here = HERE.parent
    print("| method | this tree: env steps/s | baseline: env steps/s | speed-up |")
    print("|---|---:|---:|---:|")
    for method in methods:
        ours, theirs = [], []
        for r in range(repeats):
            a = spawn(here, method, steps, core=r % 2)
            b = spawn(baseline, method, steps, core=1 - r % 2)
            ours.append(result(a, here))
            theirs.append(result(b, baseline))
        mine, old = statistics.median(ours), statistics.median(theirs)
        print(f"| {method} | {1e3 / mine:.1f} | {1e3 / old:.1f} | {old / mine:.2f}× |",
              flush=True)


def layouts(methods: list[str], steps: int) -> None:
    here = HERE.parent
    print("| method | 1 process × 1 thread | 1 process × 2 threads | 2 processes × 1 thread |")
    print("|---|---:|---:|---:|")
    for method in methods:
        one = 1e3 / result(spawn(here, method, steps, 1, 0), here)
        two = 1e3 / result(spawn(here, method, steps, 2, None), here)
        pair = [spawn(here, method, steps, 1, core) for core in (0, 1)]
        both = sum(1e3 / result(p, here) for p in pair)
        print(f"| {method} | {one:.1f} env steps/s | {two:.1f} ({two / one:.2f}×) | "
              f"{both:.1f} ({both / one:.2f}×) |", flush=True)


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        tree, method, steps, threads, core, settings = [*sys.argv[2:8], "{}"][:6]
        worker(tree, method, int(steps), int(threads), None if core == "-1" else int(core),
               settings)
        return
    parser = argparse.ArgumentParser()
    parser.add_argument("--methods", default="wmcdt,mbpo,ac_rrl,ppo,ac")
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--baseline", type=Path)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--layouts", default="wmcdt", help="methods for the 2-core layouts")
    parser.add_argument("--set", nargs="*", default=[], metavar="METHOD.KEY=VALUE")
    args = parser.parse_args()
    for item in args.set:
        key, value = item.split("=", 1)
        method, name = key.split(".", 1)
        SETTINGS.setdefault(method, {})[name] = json.loads(value)
    methods = args.methods.split(",")
    if args.baseline is not None:
        compare(methods, args.steps, args.baseline.resolve(), args.repeats)
        print()
    if args.layouts:
        layouts(args.layouts.split(","), args.steps)


if __name__ == "__main__":
    main()
