"""Logging and report benchmark: µs per logged /step slot, and report time over many slots.

    python benchmarks/bench_logging.py              # 10^6 slots, 200-slot episodes, 4 files
    python benchmarks/bench_logging.py --slots 100000

The files are training logs as `wmcdt train` writes them (``train-part=000.mcap``: training
episodes, a ``/train`` record every 8 slots as WM-CDT logs them, a cost record and 5
evaluation episodes every 5,000 slots), one per (method, seed), with 2 methods. Targets: at
most 15 µs per /step slot written (serialisation, chunking, the per-episode flush and the
summary records included), and at most 20 s for the whole ``wmcdt report`` over 10^6 slots
(``write_report``: every table in md, csv and tex, every figure in png and pdf). Writing is
timed as the first figure; the reduction alone (``load_episodes`` + ``summarise``) and the
whole report as the others.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

try:
    import wmcdt_cli  # noqa: F401
except ModuleNotFoundError:  # a checkout without `pip install -e .`
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rich.console import Console

from wmcdt_cli.analysis import find_logs, load_episodes, summarise, write_report
from wmcdt_cli.runlog import McapSink
from wmcdt_cli.runlog.schemas import NUM_TOKENS

GAMMA = 0.99


def step_records(length: int, rng: np.random.Generator) -> list[dict]:
    """One episode of realistic /step records, with the numpy types a training loop makes."""
    records = []
    for t in range(length):
        mask = (rng.random(NUM_TOKENS) < 0.4).astype(np.uint8)
        received = mask & (rng.random(NUM_TOKENS) < 0.95).astype(np.uint8)
        records.append(
            {
                "episode": 0,
                "t": t,
                "x": np.float64(rng.uniform(0, 100)),
                "y": np.float64(rng.uniform(0, 100)),
                "z": np.float64(rng.uniform(5, 20)),
                "yaw": np.float64(rng.uniform(-np.pi, np.pi)),
                "action": rng.uniform(-1, 1, size=3),
                "reward": np.float64(rng.normal(-0.01, 0.1)),
                "distance": np.float64(rng.uniform(0, 140)),
                "bits": np.int64(8 * mask.sum()),
                "mask": mask,
                "received": received,
                "lost": mask - received,
                "codes": rng.integers(0, 256, NUM_TOKENS) * mask,
                "snr_db": np.float64(rng.normal(12, 4)),
                "per": np.float64(rng.uniform(0, 0.1)),
                "los": bool(rng.random() < 0.5),
                "budget": 96,
                "terminated": False,
                "truncated": t == length - 1,
            }
        )
    return records


def episode_record(file: int, episode: int, length: int, steps: list[dict]) -> dict:
    discount = GAMMA ** np.arange(length)
    rewards = np.array([s["reward"] for s in steps])
    bits = np.array([s["bits"] for s in steps])
    return {
        "episode": episode, "mode": "eval", "method": f"method-{file % 2}",
        "budget": 96, "seed": file // 2, "env_seed": episode, "env_steps": (episode + 1) * length,
        "length": length, "return": rewards.sum(), "discounted_return": discount @ rewards,
        "bits": bits.sum(), "discounted_bits": discount @ bits, "gamma": GAMMA,
        "success": episode % 3 == 0, "collision": episode % 7 == 0, "truncated": False,
        "selector": "civ" if file % 2 == 0 else "policy",
    }  # fmt: skip


TRAIN_EVERY, EVAL_EVERY, EVAL_EPISODES = 8, 5000, 5


def train_record(step: int) -> dict:
    """A /train update record with WM-CDT's keys."""
    keys = ("twin/loss", "twin/decoder", "twin/reward", "twin/continue", "twin/kl",
            "control/actor", "control/critic", "control/entropy", "train/alpha", "train/ratio")
    return {"env_steps": step, "updates": step // TRAIN_EVERY, "train/update_ms": 12.5,
            **{k: 1.0 / (1 + step) for k in keys}}


def write_run(sink, file: int, episodes: int, length: int, steps: list[dict]) -> None:
    """Training episodes with their /train records, periodic evaluations and cost records."""
    done = 0
    for episode in range(episodes):
        for record in steps:
            record["episode"] = episode  # the sink serialises at once; reuse is safe
            sink.write("/step", record)
            done += 1
            if done % TRAIN_EVERY == 0:
                sink.write("/train", train_record(done))
        summary = episode_record(file, episode, length, steps)
        sink.write("/episode", {**summary, "mode": "train", "env_steps": done})
        if done % EVAL_EVERY < length:
            for e in range(EVAL_EPISODES):
                sink.write("/episode", {**summary, "episode": e, "env_steps": done})
            sink.write("/train", {"env_steps": done, "updates": done // TRAIN_EVERY,
                                  "cost/parameters": 1_240_000, "cost/train_step_ms": 40.0,
                                  "cost/latency_slot_ms": 1.0})


def write_logs(root: Path, slots: int, length: int, files: int) -> tuple[float, int]:
    """Write ``slots`` /step slots over ``files`` files; return (seconds writing, slots)."""
    rng = np.random.default_rng(0)
    steps = step_records(length, rng)
    episodes_per_file = max(1, slots // (length * files))
    written, seconds = 0, 0.0
    for file in range(files):
        summaries = [episode_record(file, e, length, steps) for e in range(episodes_per_file)]
        method = summaries[0]["method"]
        run = root / method / f"seed={file // 2}"
        run.mkdir(parents=True)
        config = f"method:\n  name: {method}\nseed: {file // 2}\n"
        start = time.perf_counter()
        with McapSink(run / "train-part=000.mcap", {"config": {"yaml": config}}) as sink:
            write_run(sink, file, episodes_per_file, length, steps)
        seconds += time.perf_counter() - start
        written += episodes_per_file * length
    return seconds, written


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--slots", type=int, default=1_000_000, help="total /step slots")
    parser.add_argument("--episode-length", type=int, default=200, help="slots per episode")
    parser.add_argument("--files", type=int, default=4, help="log files to spread them over")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        write_seconds, slots = write_logs(root, args.slots, args.episode_length, args.files)
        size_mb = sum(p.stat().st_size for p in root.rglob("*.mcap")) / 1e6
        start = time.perf_counter()
        episodes, problems = load_episodes(find_logs([root]))
        summary = summarise(episodes)
        reduce_seconds = time.perf_counter() - start
        start = time.perf_counter()
        result = write_report([root], root / "report", Console(quiet=True))
        report_seconds = time.perf_counter() - start
    assert not problems and summary.height == 4, (problems, summary)
    assert not result.problems and len(result.written) > 10, result
    print("| measure | value |")
    print("|---|---:|")
    print(f"| /step slots, episodes, files | {slots}, {episodes.height}, {args.files} |")
    print(f"| log size | {size_mb:.1f} MB ({1e6 * size_mb / slots:.0f} B/slot) |")
    print(f"| write, µs per /step slot (target ≤ 15) | {1e6 * write_seconds / slots:.2f} |")
    print(f"| load_episodes + summarise, s | {reduce_seconds:.3f} |")
    print(f"| wmcdt report (write_report, all parts), s (target ≤ 20 at 10^6) | "
          f"{report_seconds:.2f} |")


if __name__ == "__main__":
    main()
