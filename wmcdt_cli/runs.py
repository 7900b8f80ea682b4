"""Run directories: ``<runs_root>/<experiment>/<method>/budget=<U>/seed=<s>/`` and config.yaml."""

from __future__ import annotations

import errno
import os
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

import yaml
from omegaconf import DictConfig, OmegaConf

from .errors import UserError

# Keys that may differ between two commands sharing a run directory (``train`` holds loop
# settings only, so a finished run can be continued with more env steps; ``log`` says what the
# log files hold beside the results, not what the run is; ``eval`` and ``civ`` are how a trained
# run is measured, so a changed civ-corr default must not orphan the runs trained before it).
# Of those, the keys that say how one command runs, not what it runs: `wmcdt eval --run DIR`
# takes every other key from DIR's config.yaml (adopt_stored).
COMMAND_KEYS = ("allocator", "civ", "eval", "force", "log", "progress", "run_dir", "runs_root")
VOLATILE_KEYS = (*COMMAND_KEYS, "scale_name", "train")
# Keys added to the configuration since runs were stored without them, each with the value that
# reproduces the code from before it: an older config.yaml that lacks one matches a new config
# holding that value, and no other. A key whose default changes what a run does is never listed
# here: the runs stored before it are a different configuration.
ADDED_KEYS = {"method.replay_value_weight": 0.0, "encoder.value_gamma": None,
              "encoder.event_weight": 0.0, "encoder.event_horizon_slots": 4}


def stored_identity(cfg: dict) -> dict:
    return {k: v for k, v in cfg.items() if k not in VOLATILE_KEYS}


def adopt_stored(stored: dict, composed: dict, defaults: dict, chosen: list[str]) -> dict:
    """The configuration that ``wmcdt eval --run DIR`` plays: the run as it was trained.

    Every key but ``COMMAND_KEYS`` (the run's identity, and its ``train`` loop, so that a
    finished run's final evaluation is recognised) takes its value from DIR's config.yaml
    ``stored``, except where the command line chose it: a key an override names (``chosen``:
    ``channel``, ``world.n_obstacles``, ``budget``) or a value the command line's choices changed
    from ``defaults`` (the selector a ``method=`` preset sets). ``COMMAND_KEYS`` (``eval``,
    ``civ``, paths and flags) come from ``composed``, the command line's configuration. A chosen
    value that is not the stored one is then refused by ``check_run_dir``, as before.
    """
    out = dict(composed)
    for key, value in stored.items():
        if key in COMMAND_KEYS:
            continue
        merged = _overlay(value, composed.get(key, _ABSENT), defaults.get(key, _ABSENT), key,
                          tuple(chosen))
        if merged is not _ABSENT:
            out[key] = merged
    return out


_ABSENT = object()


def _overlay(old, new, default, path: str, chosen: tuple[str, ...]):
    if any(path == c or path.startswith(f"{c}.") for c in chosen):
        return old if new is _ABSENT else new
    if isinstance(old, dict) and isinstance(new, dict):
        default = default if isinstance(default, dict) else {}
        if "name" in old and old["name"] != new.get("name") == default.get("name"):
            return old  # another component than the default's: none of its keys carry over
        out = {}
        for key in [*old, *(k for k in new if k not in old)]:
            # a key the stored run lacks holds, if listed, the value that reproduces it
            before = old.get(key, ADDED_KEYS.get(f"{path}.{key}", _ABSENT))
            merged = _overlay(before, new.get(key, _ABSENT), default.get(key, _ABSENT),
                              f"{path}.{key}", chosen)
            if merged is not _ABSENT:
                out[key] = merged
        return out
    if new is not _ABSENT and (old is _ABSENT or new != default):
        return new
    return old


def same_evaluation(old: dict, new: dict) -> bool:
    """Whether two resolved configs describe the same evaluation (paths, flags and the
    civ-corr settings aside: ``wmcdt eval`` does not read them)."""
    ignore = set(COMMAND_KEYS) - {"eval"}
    return {k: v for k, v in old.items() if k not in ignore} == {
        k: v for k, v in new.items() if k not in ignore}


def check_writable(path: Path, option: str = "runs_root=DIR") -> None:
    """The nearest existing ancestor of ``path`` must be a writable directory; ``option`` is
    how the user chose ``path``, named in the fix."""
    probe = _existing_ancestor(path)
    if not probe.is_dir() or not os.access(probe, os.W_OK):
        why = "is a file, not a directory" if not probe.is_dir() else "is not writable"
        raise UserError(f"cannot write {path}: {probe} {why}; choose another {option}")


def _existing_ancestor(path: Path) -> Path:
    probe = path.absolute()
    while not probe.exists():
        probe = probe.parent
    return probe


# errno of a full disk, and of a full quota (cluster home directories)
NO_SPACE = frozenset({errno.ENOSPC, errno.EDQUOT})


@contextmanager
def disk_full_is_user_error(needed_bytes: Callable[[], int], then: str) -> Iterator[None]:
    """A full disk inside becomes one UserError naming the file, the free space,
    ``needed_bytes()`` (an estimate of what the command still writes) and ``then``."""
    try:
        yield
    except OSError as exc:
        if exc.errno not in NO_SPACE:
            raise
        raise UserError(disk_full_message(exc, needed_bytes(), then)) from exc


def disk_full_message(exc: OSError, needed: int,
                      then: str = "run the same command again") -> str:
    path = Path(exc.filename) if exc.filename else None
    where = f"writing {path}" if path else "writing"
    free = shutil.disk_usage(_existing_ancestor(path)).free if path else None
    have = f" ({_mib(free)} free there)" if free is not None else ""
    return (f"no space left on the device {where}{have}; free at least "
            f"{_mib(max(needed, 1 << 20))}, then {then}")


def _mib(size: int) -> str:
    return f"{size / 2**20:,.0f} MiB" if size >= 2**20 else f"{size / 2**10:,.0f} KiB"


def close_quietly(log) -> None:
    """Close ``log`` after a failed write, whose error is the one worth reporting."""
    with suppress(OSError):
        log.close()


def set_aside_numbered(path: Path, tag: str) -> Path:
    """Rename ``path`` to the first free ``<name>.<tag>-<k>`` beside it (k = 1, 2, ...): every
    set-aside copy is kept, none replaces another."""
    k = 1
    while (target := path.with_name(f"{path.name}.{tag}-{k}")).exists():
        k += 1
    path.rename(target)
    return target


TRAIN_FIX = "use another experiment_name=... or --run DIR, or pass --force"


def check_run_dir(run_dir: Path, cfg: DictConfig, force: bool, fix: str = TRAIN_FIX) -> None:
    """Refuse a run directory whose config.yaml records a different configuration; ``fix``
    ends the message."""
    path = run_dir / "config.yaml"
    if force or not path.exists():
        return
    old = yaml.safe_load(path.read_text()) or {}
    new = OmegaConf.to_container(cfg, resolve=True)
    diff = _first_difference(stored_identity(old), stored_identity(new))
    if diff:
        raise UserError(f"{path} belongs to a different configuration ({diff}); {fix}")


def claim_run_dir(run_dir: Path, cfg: DictConfig, force: bool, keep_config: bool = False,
                  fix: str = TRAIN_FIX) -> Path:
    """Create ``run_dir`` and write its ``config.yaml`` (after ``check_run_dir``).

    ``keep_config`` (``wmcdt eval``) leaves an existing config.yaml as it is: it records how
    the run was trained, and an evaluation's own settings live in its log's metadata, so a
    later tool that rebuilds the run from config.yaml gets the trained run, not the settings of
    whichever evaluation came last (a planned one, say)."""
    check_run_dir(run_dir, cfg, force, fix)
    path = run_dir / "config.yaml"
    if keep_config and path.is_file():
        return path
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create run directory {run_dir}: {exc.strerror}; "
                        "choose a writable runs_root=DIR") from exc
    tmp = path.with_name("config.yaml.tmp")
    tmp.write_text(OmegaConf.to_yaml(OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))))
    tmp.replace(path)
    return path


def set_aside(run_dir: Path) -> Path:
    """Move ``run_dir`` to the first free ``.<name>.replaced-<k>`` beside it and return that
    path: hidden, so that ``wmcdt report`` does not read it, and never deleted."""
    k = 1
    while (target := run_dir.with_name(f".{run_dir.name}.replaced-{k}")).exists():
        k += 1
    run_dir.rename(target)
    return target


def _first_difference(old, new, prefix: str = "") -> str | None:
    if isinstance(old, dict) and isinstance(new, dict):
        # A component's ``name`` first: "channel.name: 'uav_fading' -> 'fixed_per'" says more
        # than the first parameter the two components do not share.
        for key in sorted(set(old) | set(new), key=lambda k: (k != "name", k)):
            before = old.get(key, ADDED_KEYS.get(f"{prefix}{key}"))
            found = _first_difference(before, new.get(key), f"{prefix}{key}.")
            if found:
                return found
        return None
    return None if old == new else f"{prefix.rstrip('.')}: {old!r} -> {new!r}"
