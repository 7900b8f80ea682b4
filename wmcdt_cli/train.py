"""`wmcdt train`: Algorithm 1's outer loop, the stateful shell around a method's learner.

Real episodes are played with the closed loop of ``loop.run_episode``; every slot goes to the
learner's replay, and every ``train_every`` env steps the learner makes an update stage, after
which the price α is re-estimated. Every ``train.eval_every`` env steps a fixed set of eval
episodes (env seeds ``eval.seed_base + i``) is played with the deterministic policy. Logs go to
``train-part=<k>.mcap`` in the run directory (a new part after each checkpoint), checkpoints to
``checkpoint.pt`` (everything, for resuming) and ``model.pt`` (weights, for ``wmcdt eval``).
"""

from __future__ import annotations

import io
import os
import signal
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from .allocator import ALLOCATORS, use_allocator
from .analysis.metrics import return_per_kbit
from .channel import make_channel
from .control.compute import Compute, resolve_compute
from .errors import UserError
from .evaluate import agent_seed, build_components, log_options, package_versions
from .loop import EpisodeSpec, run_episode
from .methods import TRAINABLE
from .methods.learned import CHECKPOINT, WEIGHTS, NonFiniteLoss
from .runlog import FoxgloveMcapSink, RunLog
from .runs import (
    check_run_dir,
    check_writable,
    claim_run_dir,
    close_quietly,
    disk_full_is_user_error,
    set_aside,
    set_aside_numbered,
)
from .threads import torch_threads
from .world import UAVWorldEnv


@dataclass
class TrainResult:
    run_dir: Path
    env_steps: int
    episodes: int
    resumed: bool
    finished_before: bool = False
    last_eval: list = field(default_factory=list)  # /episode records of the final evaluation


def train_env_seed(seed: int, episode: int) -> int:
    """Env seed of training episode ``episode``: never one of the eval seeds (< 2^31)."""
    return 2**31 + int(np.random.SeedSequence([seed, 0x7A, episode]).generate_state(1)[0] >> 2)


def train_preflight(cfg: DictConfig, run_dir: Path):
    """Every check that can fail before anything is written; returns (world, agent, channel)
    and the run's checkpoint state (None for a new run)."""
    if cfg.method.name not in TRAINABLE:
        raise UserError(f"method {cfg.method.name!r} is not trained by `wmcdt train`; "
                        f"trainable: {', '.join(TRAINABLE)}")
    t = cfg.train
    if min(int(t.env_steps), int(t.eval_every), int(t.checkpoint_every)) < 1:
        raise UserError("train.env_steps, train.eval_every and train.checkpoint_every must be "
                        ">= 1")
    if int(t.eval_episodes) < 0:
        raise UserError(f"train.eval_episodes={t.eval_episodes}; give 0 or more")
    log_options(cfg, "train")
    train_compute(cfg)
    if str(cfg.get("allocator", "retain")) not in ALLOCATORS:
        raise UserError(f"allocator={cfg.allocator}; choose one of {', '.join(ALLOCATORS)}")
    components = build_components(cfg, run_dir)
    check_writable(run_dir)
    if bool(cfg.force):  # the run starts over; train() moves the old one aside first
        return components, None
    check_run_dir(run_dir, cfg, force=False)
    path = run_dir / CHECKPOINT
    return components, _load_checkpoint(path) if path.exists() else None


def train_compute(cfg: DictConfig) -> Compute:
    """``train.device`` and ``train.precision``, resolved; a bad choice is a UserError."""
    t = cfg.train
    try:
        compute = resolve_compute(str(t.get("device", "cpu")), str(t.get("precision", "fp32")))
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    if (compute.mirrored or compute.precision != "fp32") and cfg.method.name != "wmcdt":
        raise UserError(f"train.device={compute.device.type} train.precision="
                        f"{compute.precision}: only method=wmcdt trains off the CPU or in bf16; "
                        f"give train.device=cpu train.precision=fp32 for {cfg.method.name}")
    return compute


def _load_checkpoint(path: Path) -> dict:
    try:
        return torch.load(path, weights_only=False)
    except Exception as exc:  # any unreadable file is the same mistake for the user
        raise UserError(f"checkpoint {path} is unreadable ({type(exc).__name__}); move it away "
                        "to train from scratch, or restore a good copy") from exc


class TimedAgent:
    """An agent whose per-slot calls (``packet``: encode, score, select; ``act``: the server's
    control) are timed: their summed wall time over ``slots`` is the online latency."""

    def __init__(self, agent):
        self.agent, self.seconds, self.slots = agent, 0.0, 0

    def __getattr__(self, name):
        return getattr(self.agent, name)

    def packet(self, state, obs):
        start = time.perf_counter()
        out = self.agent.packet(state, obs)
        self.seconds += time.perf_counter() - start
        return out

    def act(self, state, obs, info, reception=None):
        start = time.perf_counter()
        out = self.agent.act(state, obs, info, reception)
        self.seconds += time.perf_counter() - start
        self.slots += 1
        return out


class Trainer:
    """The loop state of one training run; ``run()`` trains to ``train.env_steps``."""

    def __init__(self, cfg: DictConfig, run_dir: Path, progress=None, log=print):
        self.cfg, self.run_dir, self.progress, self.say = cfg, run_dir, progress, log
        (self.world, self.agent, channel), self.saved = train_preflight(cfg, run_dir)
        self.log_options = log_options(cfg, "train")
        self.env = UAVWorldEnv(self.world, channel=channel)
        self.eval_env = UAVWorldEnv(self.world,
                                    channel=make_channel(_plain(cfg.channel), self.world))
        self.target = int(cfg.train.env_steps)
        self.env_steps = self.episodes = self.segment = 0
        self.recent = deque(maxlen=20)
        self.last_metrics: dict = {}
        self.last_eval: list[dict] = []
        self.train_clock = [0.0, 0]  # wall seconds and env steps of training since the last cost
        self.checkpoint_bytes = 0  # of checkpoint.pt and model.pt together, once serialised

    def run(self) -> TrainResult:
        self.agent.build_model(self.say)
        self.learner = self.agent.make_learner(float(self.cfg.gamma), int(self.cfg.seed),
                                               self.target)
        if hasattr(self.learner, "use"):  # the learners that can change device or precision
            self.learner.use(train_compute(self.cfg))
        resumed = self._resume()
        if self.env_steps >= self.target:
            return TrainResult(self.run_dir, self.env_steps, self.episodes, resumed, True)
        if resumed:  # not said for a finished run, which the caller reports as such
            self.say(f"resuming from {self.run_dir / CHECKPOINT} at env step {self.env_steps}")
        with disk_full_is_user_error(self._space_needed, "run the same command again: it "
                                     "resumes from the last checkpoint, keeping every log"):
            claim_run_dir(self.run_dir, self.cfg, force=False)
            self._set_aside_stale_parts()
            self._train(resumed)
        return TrainResult(self.run_dir, self.env_steps, self.episodes, resumed,
                           last_eval=self.last_eval)

    def _train(self, resumed: bool) -> None:
        next_eval = self._next(int(self.cfg.train.eval_every))
        next_checkpoint = self._next(int(self.cfg.train.checkpoint_every))
        log = self._open_part()
        try:
            with _StopRequest(self.say) as stop:
                if not resumed:
                    self._evaluate(log)
                while self.env_steps < self.target and not stop.requested:
                    self._train_episode(log)
                    if self.env_steps >= next_eval or self.env_steps >= self.target:
                        self._evaluate(log)
                        next_eval = self._next(int(self.cfg.train.eval_every))
                    if self.target > self.env_steps >= next_checkpoint and not stop.requested:
                        log.close()
                        self._checkpoint()
                        next_checkpoint = self._next(int(self.cfg.train.checkpoint_every))
                        log = self._open_part()
        except NonFiniteLoss as exc:
            log.close()
            raise UserError(f"training stopped at env step {self.env_steps}: {exc}; the last "
                            f"good checkpoint is kept in {self.run_dir}; lower the learning "
                            "rates or change the seed") from exc
        except OSError:
            close_quietly(log)  # the part stays as written; the next run sets it aside
            raise
        log.close()
        self._checkpoint()

    def _space_needed(self) -> int:
        """Bytes the rest of the run writes, about: its logs so far per env step times the steps
        left, and both checkpoint files twice (each is written beside the one it replaces)."""
        logged = sum(p.stat().st_size for p in self.run_dir.glob("train-part=*.mcap"))
        per_step = logged / max(self.env_steps, 1)
        return int(per_step * (self.target - self.env_steps) + 2 * self.checkpoint_bytes)

    def _next(self, every: int) -> int:
        return (self.env_steps // every + 1) * every

    # ---- episodes -----------------------------------------------------------------------------
    def _spec(self, episode: int, env_seed: int, mode: str) -> EpisodeSpec:
        cfg = self.cfg
        return EpisodeSpec(episode=episode, env_seed=env_seed,
                           agent_seed=agent_seed(int(cfg.seed), episode), mode=mode,
                           method=self.agent.name, selector=self.agent.selector_name,
                           budget=int(cfg.budget), seed=int(cfg.seed), gamma=float(cfg.gamma),
                           n_tokens=int(cfg.tokens.n), scene=self.log_options.foxglove,
                           image_stride=self.log_options.image_stride)

    def _train_episode(self, log: RunLog) -> None:
        self.agent.explore = getattr(self.agent.params, "explore_noise", True)
        spec = self._spec(self.episodes, train_env_seed(int(self.cfg.seed), self.episodes),
                          "train")
        start, steps = time.perf_counter(), self.env_steps
        record = run_episode(self.env, self.agent, log, spec, self.env_steps, self._on_slot(log))
        self.train_clock[0] += time.perf_counter() - start
        self.train_clock[1] += self.env_steps - steps
        self.episodes += 1
        self.learner.end_episode(record)
        self.recent.append(record)
        if self.progress is not None:
            self.progress.update(self.env_steps, self.status())

    def _on_slot(self, log: RunLog):
        learner = self.learner

        def on_slot(slot) -> None:
            learner.record(slot)
            self.env_steps += 1
            self.agent.model.env_steps.fill_(self.env_steps)
            metrics = learner.after_step(self.env_steps)
            if metrics:
                log.write("/train", {"env_steps": self.env_steps, "updates": learner.updates,
                                     **metrics})
                self.last_metrics = metrics

        return on_slot

    def _evaluate(self, log: RunLog) -> None:
        self.agent.explore = False
        self.last_eval = []
        timed = TimedAgent(self.agent)
        for i in range(int(self.cfg.train.eval_episodes)):
            spec = self._spec(i, int(self.cfg.eval.seed_base) + i, "eval")
            self.last_eval.append(run_episode(self.eval_env, timed, log, spec, self.env_steps))
        self._log_cost(log, timed)

    def _log_cost(self, log: RunLog, timed: TimedAgent) -> None:
        """The method's cost (paper Table III) as a /train record; ``*_ms`` is wall time."""
        seconds, steps = self.train_clock
        log.write("/train", {
            "env_steps": self.env_steps, "updates": getattr(self.learner, "updates", 0),
            "cost/parameters": sum(p.numel() for p in self.agent.model.parameters()),
            "cost/train_step_ms": 1e3 * seconds / steps if steps else None,
            "cost/latency_slot_ms": 1e3 * timed.seconds / timed.slots if timed.slots else None})
        self.train_clock = [0.0, 0]

    def status(self) -> str:
        """The live line: env steps, episodes, recent success and return-per-kbit, α, update."""
        recent = list(self.recent)
        success = 100 * np.mean([e["success"] for e in recent]) if recent else float("nan")
        rpk = return_per_kbit(np.array([e["discounted_return"] for e in recent]),
                              np.array([e["discounted_bits"] for e in recent])) if recent \
            else float("nan")
        update_ms = self.last_metrics.get("train/update_ms", 0.0)
        return (f"steps {self.env_steps}/{self.target} · episodes {self.episodes} · "
                f"success {success:.0f}% · return/kbit {rpk:.2f} · "
                f"α {float(self.agent.model.alpha):.2e} · update {update_ms:.0f} ms")

    # ---- files --------------------------------------------------------------------------------
    def _open_part(self) -> RunLog:
        path = self.run_dir / f"train-part={self.segment:03d}.mcap"
        metadata = {"config": {"yaml": OmegaConf.to_yaml(self.cfg, resolve=True)},
                    "versions": package_versions()}
        self.segment += 1
        return RunLog([FoxgloveMcapSink(path, metadata, self.world.slot_s,
                                        foxglove=self.log_options.foxglove)])

    def _checkpoint(self) -> None:
        model = self.agent.model
        state = _serialised({"model": model.state_dict(), "learner": self.learner.state_dict(),
                             "env_steps": self.env_steps, "episodes": self.episodes,
                             "segment": self.segment, "code_lengths": self.agent.code_lengths,
                             "torch_rng": torch.get_rng_state()})
        weights = _serialised({"model": model.state_dict(),
                               "code_lengths": self.agent.code_lengths,
                               "env_steps": self.env_steps})
        self.checkpoint_bytes = len(state) + len(weights)
        # model.pt first: checkpoint.pt is what a re-run resumes from, so a kill between the two
        # must leave it the older one (the re-run then writes model.pt again), never the newer
        _atomic_write(weights, self.run_dir / WEIGHTS)
        _atomic_write(state, self.run_dir / CHECKPOINT)

    def _resume(self) -> bool:
        state, self.saved = self.saved, None  # read once, by the preflight; released here
        if state is None:
            return False
        self.agent.model.load_state_dict(state["model"])
        self.learner.load_state_dict(state["learner"])
        torch.set_rng_state(state["torch_rng"])
        self.env_steps, self.episodes = state["env_steps"], state["episodes"]
        self.segment = state["segment"]
        self.checkpoint_bytes = sum(
            (self.run_dir / name).stat().st_size for name in (CHECKPOINT, WEIGHTS)
            if (self.run_dir / name).exists())
        return True

    def _set_aside_stale_parts(self) -> None:
        """Parts from ``self.segment`` on were written after the checkpoint we start from (or,
        with none, by a run killed before its first one): keep them, renamed, for nobody to read."""
        for part in sorted(self.run_dir.glob("train-part=*.mcap")):
            if int(part.stem.split("=")[1]) >= self.segment:
                set_aside_numbered(part, "stale")


class _StopRequest:
    """SIGINT/SIGTERM while training: finish the episode, checkpoint, stop (run again to resume).
    A second signal interrupts at once, as usual."""

    def __init__(self, say):
        self.say, self.requested, self.saved = say, False, {}

    def _handle(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        self.say("stopping after this episode to write a checkpoint (signal again to abort)")

    def __enter__(self) -> _StopRequest:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.saved[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self.saved.items():
            signal.signal(sig, handler)


def _serialised(obj) -> memoryview:
    # in memory first: torch.save to a file turns a full disk into a RuntimeError without errno
    # (a view, not getvalue(): a replay buffer's checkpoint is not held twice)
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getbuffer()


def _atomic_write(data: bytes | memoryview, path: Path) -> None:
    """Write ``path`` through ``<path>.tmp`` and a rename: a kill leaves the old file whole."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
    except OSError as exc:
        tmp.unlink(missing_ok=True)  # a partial copy of nothing worth keeping
        exc.filename = exc.filename or str(path)
        raise
    os.replace(tmp, path)


def _plain(node):
    return OmegaConf.to_container(node, resolve=True)


def train(cfg: DictConfig, run_dir: Path, progress=None, log=print) -> TrainResult:
    """Train with ``train.threads`` torch threads (restored afterwards: results depend on the
    thread count, and the caller's process may go on to other work) and the ``allocator``
    (a process setting that changes no result: wmcdt_cli/allocator.py)."""
    if bool(cfg.force) and run_dir.is_dir() and any(run_dir.iterdir()):
        log(f"--force: the previous run moved to {set_aside(run_dir)}")
    with torch_threads(cfg.train.threads):
        trainer = Trainer(cfg, run_dir, progress, log)  # its preflight checks the allocator name
        use_allocator(str(cfg.get("allocator", "retain")))
        return trainer.run()


__all__ = ["TrainResult", "Trainer", "train", "train_env_seed", "train_preflight"]
