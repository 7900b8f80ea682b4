"""`wmcdt replay`: rebuild one logged episode by re-simulating it, checked against its log.

The world is deterministic: ``reset(env_seed)`` and the logged actions give back the flight.
Every re-simulated pose is compared with the pose its ``/step`` record holds; a log written by
another code version (or edited) fails with one line instead of drawing a wrong flight.
The frames themselves are drawn and encoded by :mod:`wmcdt_cli.replay_render`.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .errors import UserError
from .runlog import read_topics
from .world import UAVWorldEnv, WorldParams, world_params_from_dict

POSE_TOLERANCE = 1e-6
"""Largest difference allowed between a re-simulated and a logged pose coordinate (m, rad):
far above the rounding of the logged physical action, far below any real divergence."""


@dataclass(frozen=True)
class LoggedEpisode:
    """One episode as its log holds it: the config's world, its summary and its slots, and
    the (rows, cols) token grid of its encoder (token n covers cell divmod(n, cols))."""

    path: Path
    world: WorldParams
    base_station: tuple[float, float, float] | None
    summary: dict[str, Any]
    steps: list[dict[str, Any]]
    token_grid: tuple[int, int] = (4, 8)


@dataclass(frozen=True)
class Frame:
    """What one video frame shows: the state before slot ``t`` (``t = T``: the final state).

    ``step`` is slot t's record (its packet and link), None for the final frame.
    """

    t: int
    top_down: np.ndarray
    first_person: np.ndarray
    step: dict[str, Any] | None


def resolve_log(run: Path | None, log: Path | None, compose) -> Path:
    """The log ``wmcdt replay`` reads: ``--log``, else ``--run``'s, else that of the config
    ``compose()`` returns (the command's overrides)."""
    from .evaluate import eval_log_of

    if log is not None:
        if not log.is_file():
            raise UserError(f"--log {log} does not exist; pass an eval-budget=<U>.mcap file")
        return log
    if run is not None:
        if not run.is_dir():
            raise UserError(f"--run {run} does not exist; pass an existing run directory")
        return find_eval_log(run)
    cfg = compose()
    path = Path(cfg.run_dir) / eval_log_of(cfg)
    if not path.is_file():
        raise UserError(f"{path} does not exist; run `wmcdt eval` with these overrides first, "
                        "or pass --run DIR")
    return path


def find_eval_log(run_dir: Path) -> Path:
    """The run directory's one evaluation log; several or none is a UserError."""
    logs = sorted(run_dir.glob("eval-budget=*.mcap"))
    if not logs:
        raise UserError(f"{run_dir} holds no eval-budget=*.mcap; run `wmcdt eval --run "
                        f"{run_dir}` first, or pass --log FILE")
    if len(logs) > 1:
        names = ", ".join(p.name for p in logs)
        raise UserError(f"{run_dir} holds several evaluation logs ({names}); pass --log FILE")
    return logs[0]


def load_episode(path: Path, episode: int | None = None) -> LoggedEpisode:
    """Read ``episode`` of the log at ``path`` (default: the first failed one, else the first)."""
    log = read_topics(path, ["/episode", "/step"])
    if not log.complete:
        raise UserError(f"{log.problem}; replay needs a complete log")
    summaries = log.records["/episode"]
    if not summaries:
        raise UserError(f"{path} holds no finished episode; nothing to replay")
    indices = [int(s["episode"]) for s in summaries]
    if len(set(indices)) != len(indices):
        raise UserError(f"{path} holds several episodes with one index (a training log); "
                        "replay an eval-budget=*.mcap log")
    if episode is None:
        failed = [s for s in summaries if not s["success"]]
        summary = (failed or summaries)[0]
    elif episode in indices:
        summary = summaries[indices.index(episode)]
    else:
        raise UserError(f"--episode {episode} is not in {path}; it holds episodes "
                        f"{min(indices)}..{max(indices)}")
    steps = sorted((s for s in log.records["/step"] if s["episode"] == summary["episode"]),
                   key=lambda s: s["t"])
    if [s["t"] for s in steps] != list(range(int(summary["length"]))):
        raise UserError(f"{path}: episode {summary['episode']} has {len(steps)} /step records "
                        f"for length {summary['length']}; the log is damaged")
    config = yaml.safe_load(log.metadata.get("config", {}).get("yaml", "")) or {}
    world, base_station = _logged_world(path, config)
    # As methods.base.token_grid reads it; not imported, because the methods pull in torch.
    encoder = config.get("encoder") or {}
    grid = int(encoder.get("grid_rows", 4)), int(encoder.get("grid_cols", 8))
    return LoggedEpisode(path, world, base_station, summary, steps, grid)


def _logged_world(path: Path, config: dict) -> tuple[WorldParams, Any]:
    if "world" not in config:
        raise UserError(f"{path} records no config (metadata 'config'); it was not written "
                        "by `wmcdt eval`")
    try:
        world = world_params_from_dict(config["world"])
    except (TypeError, ValueError) as exc:
        raise UserError(f"{path}: its world config does not load here ({exc}); it was "
                        "written by another wmcdt version") from exc
    channel = config.get("channel") or {}
    xy = channel.get("bs_xy_m")
    base = None if xy is None else (float(xy[0]), float(xy[1]),
                                    float(channel.get("bs_height_m", 10.0)))
    return world, base


def normalised_action(world: WorldParams, physical) -> np.ndarray:
    """Inverse of ``UAVWorldEnv.scale_action``: [v_f, v_z, ω] (m/s, m/s, rad/s) → [-1, 1]^3."""
    v_f, v_z, omega = (float(v) for v in physical)
    return np.array([2 * v_f / world.max_forward_mps - 1, v_z / world.max_vertical_mps,
                     omega / world.max_yaw_rate_radps])


def pose_error(pose: dict[str, float], step: dict[str, Any]) -> float:
    """Largest coordinate difference (m for x, y, z; rad, wrapped, for yaw)."""
    dyaw = abs(math.remainder(pose["yaw"] - step["yaw"], 2 * math.pi))
    return max(*(abs(pose[k] - step[k]) for k in "xyz"), dyaw)


def resimulate(flight: LoggedEpisode, map_size_px: int = 400) -> list[dict[str, Any]]:
    """Re-simulate the whole episode and check every pose; returns the re-simulated infos.

    Raises UserError naming the first slot whose pose differs from the log.
    """
    return [info for _, _, info in _replayed(flight, map_size_px, observe_image=False)]


def frames(flight: LoggedEpisode, map_size_px: int = 400) -> Iterator[Frame]:
    """The episode's frames, T + 1 of them (see :class:`Frame`), each pose checked."""
    steps = flight.steps
    for t, (env, obs, _) in enumerate(_replayed(flight, map_size_px, observe_image=True)):
        yield Frame(t, env.render(), obs["image"], steps[t] if t < len(steps) else None)


def _replayed(flight: LoggedEpisode, map_size_px: int, observe_image: bool):
    """Yield (env, obs, info) at the start and after every logged step, poses checked."""
    env = UAVWorldEnv(flight.world, render_mode="rgb_array", observe_image=observe_image,
                      map_size_px=map_size_px)
    obs, info = env.reset(seed=int(flight.summary["env_seed"]))
    yield env, obs, info
    for step in flight.steps:
        obs, _, terminated, truncated, info = env.step(normalised_action(flight.world,
                                                                       step["action"]))
        error = pose_error(info["pose"], step)
        if not error <= POSE_TOLERANCE:
            raise UserError(
                f"{flight.path}: episode {step['episode']} slot {step['t']}: the re-simulated "
                f"pose differs from the logged one by {error:.3g} (m or rad); the log was "
                "written by another wmcdt version or edited, so it cannot be replayed here")
        if (terminated or truncated) != (step["t"] == len(flight.steps) - 1):
            raise UserError(f"{flight.path}: episode {step['episode']} ends at slot "
                            f"{step['t']} when re-simulated, not where the log ends; the log "
                            "was written by another wmcdt version")
        yield env, obs, info


@dataclass(frozen=True)
class ReplayResult:
    path: Path
    frames: int
    episode: int
    wall_s: float


def default_out(log_path: Path, episode: int) -> Path:
    return log_path.parent / f"replay-{log_path.stem}-episode={episode}.mp4"


def replay(log_path: Path, out: Path | None = None, episode: int | None = None,
           fps: float = 10.0, console=None) -> ReplayResult:
    """Render one episode of ``log_path`` to ``out`` (.mp4 or .gif); see the module doc.

    Everything that can fail (the log, the output path, every pose) is checked before the
    video is written; an existing ``out`` is never overwritten.
    """
    import time

    from rich.progress import Progress

    from .replay_render import Strip, compose_frame, encode
    from .runs import check_writable

    if not fps > 0:
        raise UserError(f"--fps {fps}; give frames per second > 0")
    flight = load_episode(log_path, episode)
    number = int(flight.summary["episode"])
    out = out or default_out(log_path, number)
    if out.suffix not in (".mp4", ".gif"):
        raise UserError(f"--out {out}: write a .mp4 or a .gif file")
    if out.exists():
        raise UserError(f"{out} exists; choose another --out or remove it")
    check_writable(out.parent)
    start = time.perf_counter()
    resimulate(flight)
    strip = Strip(flight.steps, flight.world.slot_s)
    status = _status(flight.summary)
    area = flight.world.area_size_m
    with Progress(console=console, disable=console is None, transient=True) as bar:
        task = bar.add_task(f"replay episode {number}", total=len(flight.steps) + 1)
        images = (compose_frame(f, strip, area, flight.base_station, status, flight.token_grid)
                  for f in frames(flight))
        count = encode(out, images, fps, lambda: bar.advance(task))
    return ReplayResult(out, count, number, time.perf_counter() - start)


def _status(summary: dict[str, Any]) -> str:
    outcome = "success" if summary["success"] else \
        "collision" if summary["collision"] else "time limit"
    return (f"{summary['method']} · {summary['budget']} bit/slot · env seed "
            f"{summary['env_seed']}\nepisode {summary['episode']}: {outcome}")
