"""How many imagination draws M CIV̂ needs: its reliability and the gate step's cost against M.

    WMCDT_RUNS_ROOT=... python benchmarks/civ_draws.py --draws 32 --batches 4 -- <train overrides>

Loads a finished `wmcdt train` run (its checkpoint.pt: weights and replay) and, on slots drawn
as the gate step draws them (on-policy history, B⁽⁰⁾ = TopM ∩ {p > ½}), computes the
leave-one-out CIV̂ of every token of B⁽⁰⁾ with ``--draws`` independent draws. Per (slot, token)
the draws give the noise variance σ²_e (within) and the signal variance σ²_s (between, less
σ²_e / D), so the reliability of an M-draw mean is ρ(M) = σ²_s / (σ²_s + σ²_e / M); the
split-half correlation of two disjoint M-draw means checks it. Then the CPU time of one
pruning pass's rollouts (``gate_batch`` slots) at M = 1, 2, 4, 8 with one thread.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from wmcdt_cli.control.compute import as_numpy
from wmcdt_cli.launch import compose_checked
from wmcdt_cli.selection import fit_budget_many, twin_returns
from wmcdt_cli.selection.civ import _leave_one_out
from wmcdt_cli.train import Trainer
from wmcdt_cli.twin import TwinState


def load(overrides: list[str]):
    cfg = compose_checked("eval", overrides)[0]
    trainer = Trainer(cfg, Path(cfg.run_dir), log=lambda _: None)
    trainer.agent.build_model(lambda _: None)
    trainer.learner = trainer.agent.make_learner(float(cfg.gamma), int(cfg.seed),
                                                 trainer.target)
    if not trainer._resume():
        raise SystemExit(f"no checkpoint in {cfg.run_dir}")
    return trainer.learner


def slots(learner, batches: int):
    """(state, prev action, full tokens, B⁽⁰⁾) of ``batches`` × gate_batch slots."""
    out = []
    for _ in range(batches):
        batch = learner.batch()
        b, length = batch["first"].shape
        before = learner._on_policy_history(batch)
        late = np.arange(length // 2, length)
        pick = learner.rng.choice(b * len(late), size=learner.p.gate_batch, replace=False)
        rows, cols = pick // len(late), late[pick % len(late)]
        full = batch["full"][rows, cols]
        h = torch.stack([s.h for s, _ in before])[cols, rows]
        u = torch.stack([s.u for s, _ in before])[cols, rows]
        prev = torch.stack([a for _, a in before])[cols, rows]
        probs = as_numpy(torch.sigmoid(learner.model.gate(full[:, :learner.n_image])))
        initial = fit_budget_many(probs, learner.agent.fixed, learner.agent.token_budget)
        out.append((TwinState(h, u), prev, full, initial))
    return out


def civ_per_draw(learner, state, prev, full, initial, draws: int) -> np.ndarray:
    """(D, pairs) CIV̂ of every (slot, member of B⁽⁰⁾), one row per draw."""
    masks, index = _leave_one_out(initial)
    q = twin_returns(learner.model.twin, learner.model.ac.actor, state, prev, full,
                     torch.from_numpy(learner._with_header(masks)), learner.p.horizon,
                     learner.gamma, learner.generator, learner.model.civ_critic(learner.p),
                     draws=draws).numpy()
    civ = q[..., :1] - q[..., 1:]
    return civ[:, index >= 0]


def reliability(learner, data, draws: int) -> None:
    per = np.concatenate([civ_per_draw(learner, *d, draws) for d in data], axis=1)
    noise = per.var(0, ddof=1).mean()
    signal = max(per.mean(0).var(ddof=1) - noise / draws, 0.0)
    print(f"pairs {per.shape[1]}, draws {draws}: mean CIV̂ {per.mean():+.4f}, per-draw std "
          f"{np.sqrt(noise):.4f}, signal std {np.sqrt(signal):.4f}, α·8 = "
          f"{8 * float(learner.model.alpha):.4f}")
    for m in (1, 2, 4, 8, 16):
        rho = signal / (signal + noise / m) if signal + noise else float("nan")
        half = ""
        if 2 * m <= draws:
            a, b = per[:m].mean(0), per[m:2 * m].mean(0)
            half = f", split-half r of two {m}-draw means {np.corrcoef(a, b)[0, 1]:.3f}"
        print(f"  M = {m:2d}: ρ(M) = {rho:.3f}{half}")


def cost(learner, data) -> None:
    """CPU time (one thread: the wall time of an idle core) of one pruning pass's rollouts
    over the gate batch, the leave-one-out subsets of B⁽⁰⁾, against M."""
    for m in (1, 2, 4, 8):
        times = []
        for _ in range(3):
            start = time.process_time()
            civ_per_draw(learner, *data[0], m)
            times.append(time.process_time() - start)
        print(f"  one pass over {len(data[0][3])} slots, M = {m}: "
              f"{1e3 * np.median(times):.0f} ms CPU (median of 3)")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--draws", type=int, default=32)
    parser.add_argument("--batches", type=int, default=4)
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    torch.set_num_threads(1)
    learner = load(args.overrides)
    with torch.no_grad():
        data = slots(learner, args.batches)
        reliability(learner, data, args.draws)
        cost(learner, data)


if __name__ == "__main__":
    main()
