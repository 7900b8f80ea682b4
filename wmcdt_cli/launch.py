"""Hand a typer command's overrides to Hydra's real entry point, after validating them.

Hydra reports a bad override with a multi-line message and exit status 1, after it may already
have created output directories. So every command first composes its config (once per value of
each sweep) with the compose API, turns any failure into one line and exit status 2, and only
then calls the ``@hydra.main`` function with ``sys.argv`` set, so that ``-m``, ``--cfg job``,
``--info`` and launchers behave exactly as in any Hydra app.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import hydra
import yaml
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException, MissingConfigException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException, ValidationError

from .errors import UserError
from .ranges import check_ranges
from .runs import adopt_stored
from .schema import register as _register_schemas

_register_schemas()

CONFIG_MODULE = "wmcdt_cli.conf"
# Hydra's own flags and whether each takes a value (see `hydra --help`).
FLAGS_WITH_VALUE = {
    "--cfg",
    "-c",
    "--package",
    "-p",
    "--config-path",
    "-cp",
    "--config-name",
    "-cn",
    "--config-dir",
    "-cd",
    "--experimental-rerun",
}
FLAGS_OPTIONAL_VALUE = {"--info", "-i"}
FLAGS = {
    "--multirun",
    "-m",
    "--resolve",
    "--help",
    "-h",
    "--hydra-help",
    "--version",
    "--shell-completion",
    "-sc",
}


def split_args(args: list[str]) -> tuple[list[str], list[str]]:
    """Separate Hydra flags (``-m``, ``--cfg job``, ...) from ``key=value`` overrides."""
    flags, overrides, i = [], [], 0
    while i < len(args):
        arg = args[i]
        if arg in FLAGS_WITH_VALUE and i + 1 < len(args):
            flags += [arg, args[i + 1]]
            i += 2
        elif arg in FLAGS_OPTIONAL_VALUE:
            flags.append(arg)
            if i + 1 < len(args) and "=" not in args[i + 1] and not args[i + 1].startswith("-"):
                flags.append(args[i + 1])
                i += 1
            i += 1
        elif arg in FLAGS or arg.startswith("--"):
            if arg not in FLAGS:
                raise UserError(f"unknown option {arg!r}; see `--help` for this command's options")
            flags.append(arg)
            i += 1
        else:
            overrides.append(arg)
            i += 1
    return flags, overrides


def override_variants(overrides: list[str]) -> list[list[str]]:
    """One override list per sweep value, the others at their first value."""
    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except HydraException as exc:
        raise UserError(f"cannot parse overrides {overrides}: {_first_line(exc)}") from exc
    firsts, sweeps = [], []
    for i, ov in enumerate(parsed):
        if ov.is_sweep_override():
            values = list(ov.sweep_string_iterator())
            firsts.append(f"{ov.get_key_element()}={values[0]}")
            sweeps += [(i, f"{ov.get_key_element()}={v}") for v in values[1:]]
        else:
            firsts.append(overrides[i])
    variants = [firsts]
    for i, text in sweeps:
        variants.append([*firsts[:i], text, *firsts[i + 1 :]])
    return variants


@contextmanager
def config_context() -> Iterator[None]:
    GlobalHydra.instance().clear()
    with initialize_config_module(CONFIG_MODULE, version_base="1.3"):
        yield


def override_key(override: str) -> str:
    """The key an override sets: ``+a.b=1``, ``~a.b`` and ``a.b=1`` all set ``a.b``."""
    return override.split("=", 1)[0].lstrip("+~")


def adopt_run_config(cfg: DictConfig, run_dir: Path, overrides: list[str]) -> DictConfig:
    """``wmcdt eval --run DIR``: ``cfg`` with the run's own settings from DIR/config.yaml
    wherever the command line left them at their defaults (``runs.adopt_stored``), so that a
    run trained with overrides is evaluated as it was trained without repeating them."""
    path = run_dir / "config.yaml"
    if not path.is_file():
        return cfg
    try:
        stored = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise UserError(f"cannot read {path} ({_first_line(exc)}); restore it, or evaluate "
                        "without --run by passing the run's overrides") from exc
    if not isinstance(stored, dict):
        raise UserError(f"{path} holds no configuration; restore it, or evaluate without --run "
                        "by passing the run's overrides")
    defaults = compose_checked("eval", [])[0]
    chosen = [override_key(o).split("@", 1)[0] for o in overrides]
    adopted = adopt_stored(stored, OmegaConf.to_container(cfg, resolve=True),
                           OmegaConf.to_container(defaults, resolve=True), chosen)
    return OmegaConf.create(adopted)


def preset_sweeps(config_name: str, overrides: list[str]) -> list[str]:
    """The ``hydra.sweeper.params`` of the composed config (an experiment preset's sweep) as
    overrides, except for keys the command line sets itself, which win as in Hydra."""
    first = override_variants(overrides)[0]
    try:
        params = compose(config_name=config_name, overrides=first,
                         return_hydra_config=True).hydra.sweeper.params
    except (HydraException, OmegaConfBaseException, ValueError):
        return []  # the base config's own error is reported by the caller's compose
    given = {override_key(o) for o in overrides}
    return [f"{key}={value}" for key, value in (params or {}).items() if key not in given]


def compose_checked(config_name: str, overrides: list[str],
                    sweep: bool = False) -> list[DictConfig]:
    """Compose every sweep variant; a failure becomes a one-line UserError. ``sweep``
    (a ``-m`` run) adds the values of the config's own sweeper params, so that every job of
    a preset's sweep is checked before any starts."""
    out = []
    with config_context():
        if sweep:
            overrides = [*overrides, *preset_sweeps(config_name, overrides)]
        for variant in override_variants(overrides):
            try:
                cfg = compose(config_name=config_name, overrides=variant)
                OmegaConf.resolve(cfg)
            except MissingConfigException as exc:
                raise UserError(_missing_option(exc)) from exc
            except (HydraException, OmegaConfBaseException, ValueError) as exc:
                raise UserError(_explain(exc)) from exc
            check_ranges(cfg)
            out.append(cfg)
    return out


def group_options(group: str) -> list[str]:
    with config_context():
        return sorted(GlobalHydra.instance().config_loader().get_group_options(group))


def _missing_option(exc: MissingConfigException) -> str:
    missing = exc.missing_cfg_file or "?"
    group, _, option = missing.rpartition("/")
    if exc.options:
        return (f"unknown {group or 'config'} option {option!r}; available: "
                f"{', '.join(sorted(exc.options))}")
    return f"{_first_line(exc)}; check the config name"


def _explain(exc: Exception) -> str:
    cause = exc.__cause__ if isinstance(exc.__cause__, OmegaConfBaseException) else exc
    if isinstance(cause, ValidationError):
        key = getattr(cause, "full_key", "?")
        return f"{key}: {_first_line(cause)}; fix the value of {key}=..."
    text = " ".join(str(exc).split())
    if "Could not override" in text or "not in struct" in text or "Key '" in text:
        key = text.split("'")[1] if "'" in text else "?"
        return (
            f"unknown config key '{key}'; list the keys with `--cfg job`, "
            f"or add a new key with +{key}=VALUE"
        )
    return text[:300]


def _first_line(exc: Exception) -> str:
    return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__


def pin_environment(argv: list[str], environ) -> list[str]:
    """``argv`` with ``runs_root`` fixed to ``$WMCDT_RUNS_ROOT`` for a sweep that does not set it.

    The config reads the variable through ``${oc.env:...}``, which resolves where a job runs:
    in a launcher's worker process. joblib's workers outlive a sweep in the process that
    started them, with the environment they started with, so a second sweep from the same
    process (a notebook, a test session) after the variable changed wrote into the first
    sweep's root. Resolved here, every job gets the value of the command that launched it."""
    multirun = bool({"-m", "--multirun"} & set(argv))
    if not multirun or "WMCDT_RUNS_ROOT" not in environ or \
            any(override_key(a) == "runs_root" for a in argv):
        return list(argv)
    # quoted, so that a comma is not a sweep and a space or bracket not grammar
    path = environ["WMCDT_RUNS_ROOT"].replace("\\", "\\\\").replace("'", "\\'")
    return [*argv, f"runs_root='{path}'"]


def run_hydra(
    config_name: str, task: Callable[[DictConfig], object], argv: list[str], prog: str
) -> None:
    """Call ``task`` through ``@hydra.main`` with ``argv`` as the command line."""
    main = hydra.main(
        version_base="1.3", config_path=f"pkg://{CONFIG_MODULE}", config_name=config_name
    )(task)
    GlobalHydra.instance().clear()
    saved = sys.argv
    sys.argv = [prog, *pin_environment(argv, os.environ)]
    try:
        main()
    finally:
        sys.argv = saved
        GlobalHydra.instance().clear()
