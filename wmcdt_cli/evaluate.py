"""`wmcdt eval`: play fixed evaluation episodes of one method and log them to MCAP."""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from omegaconf import DictConfig, OmegaConf

from .channel import make_channel
from .errors import UserError
from .loop import EpisodeSpec, run_episode
from .methods import METHODS, MethodContext, make_agent
from .runlog import FoxgloveMcapSink, RunLog, read_topics
from .runs import (
    check_run_dir,
    check_writable,
    claim_run_dir,
    close_quietly,
    disk_full_is_user_error,
    same_evaluation,
    set_aside_numbered,
)
from .world import UAVWorldEnv, world_params_from_dict

VERSIONED = (
    "wmcdt",
    "numpy",
    "pymunk",
    "gymnasium",
    "hydra-core",
    "omegaconf",
    "mcap",
    "orjson",
    "torch",
    "numba",
)

# How to mend a run directory trained under other settings: `--run DIR` reads them from it
# (launch.adopt_run_config), so only an override the user typed can still disagree.
EVAL_FIX = ("use another experiment_name=..., or --run DIR to evaluate the run with the "
            "settings in its config.yaml and leave that override out, or pass --force to play "
            "it under yours")


@dataclass(frozen=True)
class EvalResult:
    log_path: Path
    episodes: list[dict[str, Any]]
    reused: bool = False  # the same evaluation was already complete on disk


def eval_log_name(budget: int, selector: str | None = None, plan_samples: int = 0) -> str:
    selected = f"-selector={selector}" if selector else ""
    planned = f"-plan={plan_samples}" if plan_samples else ""
    return f"eval-budget={budget}{selected}{planned}.mcap"


def eval_log_of(cfg: DictConfig) -> str:
    """The eval log's file name for ``cfg``: its budget, ``eval.selector`` and planning."""
    plan = cfg.eval.get("plan") or {}
    return eval_log_name(int(cfg.budget), cfg.eval.selector, int(plan.get("samples", 0)))


def package_versions() -> dict[str, str]:
    out = {}
    for name in VERSIONED:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def agent_seed(seed: int, episode: int) -> int:
    """Per-episode agent seed: distinct per method seed and episode, stable across runs."""
    return int(np.random.SeedSequence([seed, episode]).generate_state(1)[0])


def build_components(cfg: DictConfig, run_dir: Path | None = None):
    """World params, agent and channel of ``cfg``; an invalid slice raises UserError.
    ``run_dir`` is where a learned method finds (or keeps) its checkpoints."""
    def plain(node):
        return OmegaConf.to_container(node, resolve=True)

    try:
        world = world_params_from_dict(plain(cfg.world))
        context = MethodContext(
            world=plain(cfg.world), encoder=plain(cfg.encoder), pretrain=plain(cfg.pretrain),
            selector=_eval_selector(cfg), budget=int(cfg.budget), seed=int(cfg.seed),
            gamma=float(cfg.gamma), runs_root=Path(cfg.runs_root), coding=str(cfg.tokens.coding),
            header=str(cfg.tokens.get("header", "none")), twin=plain(cfg.twin), run_dir=run_dir,
            plan=_eval_plan(cfg))
        agent = make_agent(plain(cfg.method), world, context)
        if context.plan and not getattr(agent, "plans", False):
            raise ValueError(f"eval.plan.samples={context.plan['samples']}: method "
                             f"{cfg.method.name} has no twin to plan over; only method=wmcdt "
                             "plans, so give eval.plan.samples=0")
        channel = make_channel(plain(cfg.channel), world)
    except (ValueError, TypeError) as exc:
        raise UserError(f"invalid configuration: {exc}") from exc
    return world, agent, channel


def _eval_plan(cfg: DictConfig) -> dict | None:
    """``eval.plan`` where it plans (samples > 0); ``build_components`` checks the agent can."""
    plan = OmegaConf.to_container(cfg.eval.plan, resolve=True) if "eval" in cfg and \
        cfg.eval.get("plan") else None
    return plan if plan and plan.get("samples") else None


def _eval_selector(cfg: DictConfig) -> dict:
    """The selector slice, or ``eval.selector``'s default config when one is given."""
    name = cfg.eval.get("selector") if "eval" in cfg else None
    if not name:
        return OmegaConf.to_container(cfg.selector, resolve=True)
    from importlib.resources import files

    folder = files("wmcdt_cli.conf") / "selector"
    options = sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))
    if name not in options:
        raise ValueError(f"eval.selector={name!r} is not a selector; available: "
                         f"{', '.join(options)}")
    return yaml.safe_load((folder / f"{name}.yaml").read_text())


def preflight(cfg: DictConfig, run_dir: Path):
    """Every check that can fail before anything is written; raises UserError.

    Returns the built ``(world, agent, channel)``.
    """
    if cfg.method.name not in METHODS:
        raise UserError(f"unknown method {cfg.method.name!r}; available: {', '.join(METHODS)}")
    if int(cfg.budget) < 0:
        raise UserError(f"budget={cfg.budget} is negative; give the per-slot budget in bits >= 0")
    if int(cfg.eval.episodes) < 1:
        raise UserError(f"eval.episodes={cfg.eval.episodes}; evaluate at least 1 episode")
    log_options(cfg, "eval")
    components = build_components(cfg, run_dir)
    if hasattr(components[1], "check_trained"):  # a learned method evaluates its checkpoint
        try:
            components[1].check_trained()
        except ValueError as exc:
            raise UserError(str(exc)) from exc
    check_writable(run_dir)
    check_run_dir(run_dir, cfg, force=bool(cfg.force), fix=EVAL_FIX)
    finished_result(cfg, run_dir)
    return components


def finished_result(cfg: DictConfig, run_dir: Path) -> EvalResult | None:
    """The existing log of exactly this evaluation, if complete; a different one is refused.

    Re-running a finished evaluation is a no-op, so a sweep or the quickstart can be repeated;
    ``--force`` replaces the log instead.
    """
    final = run_dir / eval_log_of(cfg)
    if cfg.force or not final.exists():
        return None
    log = read_topics(final, ["/episode"])
    stored = _logged_config(log)
    if log.complete and same_evaluation(stored, OmegaConf.to_container(cfg, resolve=True)):
        return EvalResult(final, log.records["/episode"], reused=True)
    why = "is incomplete" if not log.complete else "holds a different evaluation"
    raise UserError(f"{final} {why}; pass --force to replace it, or choose another --run")


def _logged_config(log) -> dict:
    """The resolved configuration an eval log's metadata records ({} for none)."""
    return yaml.safe_load(log.metadata.get("config", {}).get("yaml", "")) or {}


def set_aside_killed(cfg: DictConfig, run_dir: Path, log=print) -> Path | None:
    """Rename an incomplete eval log of ``cfg`` (a killed or failed evaluation) to a numbered
    ``.stale-<k>`` beside it and return the new path. For ``train.final_eval``: the command that
    was killed, run again, evaluates again instead of refusing the log it left."""
    final = run_dir / eval_log_of(cfg)
    if cfg.force or not final.exists() or read_topics(final, ["/episode"]).complete:
        return None
    moved = set_aside_numbered(final, "stale")
    log(f"an unfinished evaluation was moved to {moved}; playing it again")
    return moved


def set_aside_superseded(cfg: DictConfig, run_dir: Path, log=print) -> Path | None:
    """Rename the final evaluation of fewer env steps' weights (the run has been continued
    since: ``--steps N``) to a numbered ``.superseded-<k>`` beside it and return the new path,
    so that ``train.final_eval`` evaluates the new weights instead of refusing the old log."""
    final = run_dir / eval_log_of(cfg)
    if cfg.force or not final.exists():
        return None
    read = read_topics(final, ["/episode"])
    stored = _logged_config(read)
    new = OmegaConf.to_container(cfg, resolve=True)
    before = (stored.get("train") or {}).get("env_steps")
    if not (read.complete and isinstance(before, int) and before < int(cfg.train.env_steps)
            and same_evaluation({**stored, "train": None}, {**new, "train": None})):
        return None
    moved = set_aside_numbered(final, "superseded")
    log(f"the evaluation of the weights of {before} env steps was moved to {moved}; "
        f"evaluating those of {cfg.train.env_steps}")
    return moved


def evaluate(cfg: DictConfig, run_dir: Path, progress=None, log=print) -> EvalResult:
    """Run ``cfg.eval.episodes`` episodes into ``run_dir/eval-budget=<U>.mcap``.

    ``progress`` is an optional extra log sink (the CLI's progress bar). A new log is written
    in place, so a killed evaluation leaves a truncated file that ``report`` names and
    skips; with ``force`` the new log goes to a temporary file that replaces the old one only
    once it is complete.
    """
    world, agent, channel = preflight(cfg, run_dir)
    done = finished_result(cfg, run_dir)
    if done is not None:
        return done
    agent.prepare(log=log)
    final = run_dir / eval_log_of(cfg)
    path = final.with_name(final.name + ".partial") if final.exists() else final
    episodes: list[dict[str, Any]] = []

    def needed() -> int:  # the log so far per episode, times the episodes left
        written = path.stat().st_size if path.exists() else 0
        return written * (int(cfg.eval.episodes) - len(episodes)) // max(len(episodes), 1)

    with disk_full_is_user_error(needed, "run the same command again with --force (it "
                                 "replaces the partial log)"):
        claim_run_dir(run_dir, cfg, force=bool(cfg.force), keep_config=True, fix=EVAL_FIX)
        path.unlink(missing_ok=True)
        _play(cfg, world, agent, channel, path, progress, episodes)
    if path != final:
        os.replace(path, final)
    return EvalResult(final, episodes)


def _play(cfg: DictConfig, world, agent, channel, path: Path, progress,
          episodes: list[dict[str, Any]]) -> None:
    """Play the evaluation episodes into a new log at ``path``, appending to ``episodes``."""
    metadata = {"config": {"yaml": OmegaConf.to_yaml(cfg, resolve=True)},
                "versions": package_versions()}
    options = log_options(cfg, "eval")
    sinks = [FoxgloveMcapSink(path, metadata, world.slot_s, foxglove=options.foxglove),
             *([progress] if progress else [])]
    env = UAVWorldEnv(world, channel=channel)
    policy_steps = int(getattr(agent, "trained_steps", 0))  # what a learned method was trained for
    log = RunLog(sinks)
    try:
        for i in range(int(cfg.eval.episodes)):
            spec = EpisodeSpec(
                episode=i, env_seed=int(cfg.eval.seed_base) + i, agent_seed=agent_seed(cfg.seed, i),
                mode="eval", method=agent.name, selector=agent.selector_name,
                budget=int(cfg.budget), seed=int(cfg.seed),
                gamma=float(cfg.gamma), n_tokens=int(cfg.tokens.n),
                scene=options.foxglove, image_stride=options.image_stride)
            episodes.append(run_episode(env, agent, log, spec, policy_steps))
    except OSError:
        close_quietly(log)  # a partial log stays, named and skipped by `wmcdt report`
        raise
    log.close()


@dataclass(frozen=True)
class LogOptions:
    """What a command's logs hold beside the JSON topics (the ``log`` config)."""

    foxglove: bool  # /scene per episode and /tf per slot
    image_stride: int  # /camera every this many slots; 0: never


FOXGLOVE_CHOICES = {"eval": ("eval",), "all": ("eval", "train"), "none": ()}


def log_options(cfg: DictConfig, command: str) -> LogOptions:
    """``cfg.log`` for ``command`` ("eval" or "train"); a bad value raises UserError."""
    log = cfg.get("log")
    if log is None:
        return LogOptions(False, 0)
    choice = str(log.foxglove)
    if choice not in FOXGLOVE_CHOICES:
        raise UserError(f"log.foxglove={choice}; choose one of {', '.join(FOXGLOVE_CHOICES)}")
    if bool(log.images) and int(log.image_stride) < 1:
        raise UserError(f"log.image_stride={log.image_stride}; log a frame every >= 1 slots")
    foxglove = command in FOXGLOVE_CHOICES[choice]
    return LogOptions(foxglove, int(log.image_stride) if foxglove and bool(log.images) else 0)
