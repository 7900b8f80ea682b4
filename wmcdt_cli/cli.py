"""The ``wmcdt`` command line: a thin composition root over Hydra configs.

Each command turns its options into Hydra overrides, validates the composed config, and hands
everything to Hydra's real entry point (``launch.run_hydra``), so ``-m`` sweeps, launchers and
``--cfg job`` work as in any Hydra application.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console

from .errors import UserError, fail
from .replay_cli import replay_command
from .report_cli import report_command, wide_console
from .threads import torch_threads

if TYPE_CHECKING:
    from omegaconf import DictConfig

# Hydra, torch, numba and polars are imported inside the commands that use them, never at
# module level: `wmcdt --help` and `--cfg job` must not pay seconds of imports
# (benchmarks/bench_cli.py, docs/performance.md).

HYDRA_ARGS = {"allow_extra_args": True, "ignore_unknown_options": True}
OVERRIDES_HELP = (
    "Hydra overrides and flags follow the options, e.g. [bold]method=oracle "
    "world.n_obstacles=60 seed=3[/], [bold]-m budget=64,96[/], [bold]hydra/launcher=joblib[/], "
    "[bold]--cfg job[/]."
)

app = typer.Typer(
    name="wmcdt",
    help="World-model causal digital twins for goal-oriented semantic communication: "
    "simulate, evaluate and report the closed UAV sensing-communication-control loop.",
    no_args_is_help=True,
    rich_markup_mode="rich",
    pretty_exceptions_enable=False,
    add_completion=False,
)


def _multirun(flags: list[str]) -> bool:
    return bool({"-m", "--multirun"} & set(flags))


def _runs_nothing(flags: list[str]) -> bool:
    """``--cfg``, ``--info`` and ``--help`` print and exit: no preflight (it loads torch)."""
    return bool({"--cfg", "-c", "--info", "-i", "--help", "-h", "--hydra-help"} & set(flags))


def _quote(path: Path) -> str:
    text = str(path)
    if "'" in text:
        raise UserError(f"path {text!r} contains a quote; rename it or pass run_dir=... yourself")
    return f"'{text}'"


def _run_option(run: Path, what: str) -> str:
    """The ``run_dir=`` override of ``--run``, which must name an existing directory."""
    if not run.is_dir():
        why = "is a file, not a directory" if run.exists() else "does not exist"
        raise UserError(f"--run {run} {why}; pass {what}")
    return f"run_dir={_quote(run.resolve())}"


def _eval_task(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    from .evaluate import evaluate
    from .progress import ProgressSink, bars_on, print_summary

    hydra_cfg = HydraConfig.get()
    run_dir = Path(hydra_cfg.runtime.output_dir)
    interactive = hydra_cfg.mode == RunMode.RUN and bool(cfg.progress)
    console = Console(stderr=True)
    title = f"{cfg.method.name} · budget {cfg.budget} bits/slot · seed {cfg.seed}"
    progress = ProgressSink(int(cfg.eval.episodes), title, console) if interactive else None
    try:
        with torch_threads(cfg.threads), bars_on(console):
            result = evaluate(cfg, run_dir, progress, log=console.print)
    except UserError as exc:
        fail(str(exc))
    finally:
        if progress is not None:
            progress.close()
    if result.reused:
        console.print(f"{result.log_path} already holds this evaluation; --force re-runs it")
    out = Console()
    print_summary(out, title, result.episodes)
    out.print(f"log: {result.log_path}", soft_wrap=True)


@app.command("eval", context_settings=HYDRA_ARGS, epilog=OVERRIDES_HELP)
def eval_command(
    ctx: typer.Context,
    budget: Annotated[int | None, typer.Option(help="Per-slot uplink budget U_t in bits.")] = None,
    episodes: Annotated[
        int | None, typer.Option(help="Evaluation episodes (fixed env seeds).")
    ] = None,
    run: Annotated[
        Path | None, typer.Option(help="Existing run directory to evaluate into, as it was "
                                  "trained: its config.yaml gives every setting not overridden.")
    ] = None,
    force: Annotated[bool, typer.Option(help="Replace an existing eval log.")] = False,
) -> None:
    """Play evaluation episodes and write [bold]eval-budget=<U>.mcap[/] in the run directory."""
    from .launch import run_hydra, split_args

    try:
        flags, overrides = split_args(list(ctx.args))
        if budget is not None:
            if budget < 0:
                raise UserError(f"--budget {budget} is negative; give bits per slot >= 0")
            overrides.append(f"budget={budget}")
        if episodes is not None:
            if episodes < 1:
                raise UserError(f"--episodes {episodes}; evaluate at least 1 episode")
            overrides.append(f"eval.episodes={episodes}")
        if run is not None:
            if _multirun(flags):
                raise UserError("--run names one run directory; it cannot be combined with -m")
            overrides.append(_run_option(run, "an existing run directory"))
        if force:
            overrides.append("force=true")
        cfgs, adopted = _composed(overrides, run, sweep=_multirun(flags))
        for cfg in cfgs:
            if not _runs_nothing(flags):
                from .evaluate import preflight

                preflight(cfg, Path(cfg.run_dir))
    except UserError as exc:
        fail(str(exc))
    run_hydra("eval", _with_config(_eval_task, adopted), [*flags, *overrides], prog="wmcdt eval")


def _composed(overrides: list[str], run: Path | None, sweep: bool = False):
    """Every configuration the command plays, and with ``--run DIR`` the one adopted from
    DIR's config.yaml (launch.adopt_run_config), else None."""
    from .launch import adopt_run_config, compose_checked

    cfgs = compose_checked("eval", overrides, sweep=sweep)
    if run is None:
        return cfgs, None
    adopted = adopt_run_config(cfgs[0], run.resolve(), overrides)
    return [adopted], adopted


def _with_config(task, adopted: DictConfig | None):
    """``task`` playing ``adopted`` (the configuration of ``--run DIR``, from its config.yaml:
    launch.adopt_run_config) in place of Hydra's composition of the command line."""
    def run(cfg: DictConfig) -> None:  # a plain function: Hydra inspects its module
        task(cfg if adopted is None else adopted)

    return run


def _train_task(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    from .analysis.convergence import run_curve
    from .progress import TrainProgress, print_curve, print_summary
    from .train import train

    hydra_cfg = HydraConfig.get()
    run_dir = Path(hydra_cfg.runtime.output_dir)
    console = Console(stderr=True)
    title = f"{cfg.method.label} · budget {cfg.budget} bits/slot · seed {cfg.seed}"
    interactive = hydra_cfg.mode == RunMode.RUN and bool(cfg.progress)
    progress = TrainProgress(int(cfg.train.env_steps), title, console) if interactive else None
    try:
        result = train(cfg, run_dir, progress, log=console.print)
    except UserError as exc:
        fail(str(exc))
    finally:
        if progress is not None:
            progress.close()
    out = Console()
    if result.finished_before:
        out.print(f"{run_dir} already holds this run, trained for {result.env_steps} env steps; "
                  "raise train.env_steps to continue it", soft_wrap=True)
        if bool(cfg.train.final_eval):  # e.g. a sweep re-run after a kill during the final eval
            _final_evaluation(cfg, run_dir, title, console, out)
        return
    curve = run_curve(run_dir)
    if curve.height > 1:
        print_curve(out, f"{title} · learning curve (periodic evaluations)", curve)
    if result.last_eval:
        print_summary(out, f"{title} · eval after {result.env_steps} env steps",
                      result.last_eval)
    out.print(f"checkpoint: {run_dir / 'checkpoint.pt'}", soft_wrap=True)
    if bool(cfg.train.final_eval) and result.env_steps >= int(cfg.train.env_steps):
        _final_evaluation(cfg, run_dir, title, console, out)


def _final_evaluation(cfg: DictConfig, run_dir: Path, title: str, console, out) -> None:
    """``train.final_eval``: the finished run's ``wmcdt eval`` (reused when already done)."""
    from .evaluate import evaluate, set_aside_killed, set_aside_superseded
    from .progress import print_summary

    try:
        set_aside_killed(cfg, run_dir, log=console.print)
        set_aside_superseded(cfg, run_dir, log=console.print)
        with torch_threads(cfg.threads):
            result = evaluate(cfg, run_dir, None, log=console.print)
    except UserError as exc:
        fail(str(exc))
    print_summary(out, f"{title} · final evaluation, {len(result.episodes)} episodes",
                  result.episodes)
    out.print(f"log: {result.log_path}", soft_wrap=True)


@app.command("train", context_settings=HYDRA_ARGS, epilog=OVERRIDES_HELP)
def train_command(
    ctx: typer.Context,
    budget: Annotated[int | None, typer.Option(help="Per-slot uplink budget U_t in bits.")] = None,
    steps: Annotated[int | None, typer.Option(help="Env steps to train for.")] = None,
    force: Annotated[bool, typer.Option(
        help="Start over: an existing run directory is moved aside to .<seed=…>.replaced-<k> "
             "next to it, never deleted.")] = False,
) -> None:
    """Train a learned method ([bold]method=wmcdt[/] by default), resuming its checkpoint."""
    from .launch import compose_checked, override_key, run_hydra, split_args
    from .methods import TRAINABLE
    from .train import train_preflight

    try:
        flags, overrides = split_args(list(ctx.args))
        if not any(override_key(o) == "method" for o in overrides):
            # WM-CDT unless the command or its experiment preset (its sweep) names a method;
            # only the preset can change the default, so compose it alone to find out
            presets = [o for o in overrides if override_key(o) == "experiment"]
            if compose_checked("eval", presets)[0].method.name not in TRAINABLE:
                overrides.insert(0, "method=wmcdt")
        if budget is not None:
            overrides.append(f"budget={budget}")
        if steps is not None:
            if steps < 1:
                raise UserError(f"--steps {steps}; train for at least 1 env step")
            overrides.append(f"train.env_steps={steps}")
        if force:
            overrides.append("force=true")
        for cfg in compose_checked("eval", overrides, sweep=_multirun(flags)):
            train_preflight(cfg, Path(cfg.run_dir))
    except UserError as exc:
        fail(str(exc))
    run_hydra("eval", _train_task, [*flags, *overrides], prog="wmcdt train")


def _civ_task(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig
    from rich.progress import Progress

    from .analysis.civ import civ_markdown, load_civ, reliability_table, write_civ_report
    from .civ_corr import civ_corr

    run_dir = Path(HydraConfig.get().runtime.output_dir)
    console = Console(stderr=True)
    with Progress(console=console, disable=not bool(cfg.progress), transient=True) as bar:
        task = bar.add_task("civ-corr: slots measured", total=int(cfg.civ.states))
        try:
            with torch_threads(cfg.threads):
                result = civ_corr(cfg, run_dir,
                                  lambda done, _: bar.update(task, completed=done),
                                  log=console.print)
        except UserError as exc:
            fail(str(exc))
    pairs, problems = load_civ([result.log_path])
    if problems or pairs.height == 0:
        fail(f"{result.log_path} holds no /civ record (no slot sent a token); raise "
             "civ.sample_prob or civ.max_episodes")
    table, _ = write_civ_report(pairs, run_dir / "civ-corr")
    out = Console()
    out.print(civ_markdown(table, reliability_table(pairs)), soft_wrap=True)
    out.print(f"{result.states} slots, {result.pairs} token pairs in {result.wall_s:.0f} s; "
              f"log: {result.log_path}; table and figure: {run_dir / 'civ-corr'}.{{md,csv,tex,"
              "png,pdf}", soft_wrap=True)


@app.command("civ-corr", context_settings=HYDRA_ARGS, epilog=OVERRIDES_HELP)
def civ_corr_command(
    ctx: typer.Context,
    run: Annotated[Path | None, typer.Option(help="Trained WM-CDT run directory.")] = None,
    states: Annotated[int | None, typer.Option(help="Decision slots to sample (N).")] = None,
    replicates: Annotated[
        int | None, typer.Option(help="Random futures per token (K): channel, wind, policy.")
    ] = None,
    draws: Annotated[
        int | None, typer.Option(help="Imagination draws averaged into CIV̂ (M).")
    ] = None,
    force: Annotated[bool, typer.Option(help="Replace an existing civ-corr.mcap.")] = False,
) -> None:
    """CIV̂, myopic VoI, saliency and confidence of sent tokens against their true
    counterfactual gain under both protocols, with reliabilities and a placebo:
    [bold]civ-corr.mcap[/], the correlation and reliability tables and a scatter."""
    from .launch import override_key, run_hydra, split_args

    try:
        flags, overrides = split_args(list(ctx.args))
        if run is None and not any(override_key(o) == "method" for o in overrides):
            overrides.insert(0, "method=wmcdt")  # with --run, the run's own method
        for name, value in (("states", states), ("replicates", replicates), ("draws", draws)):
            if value is not None:
                if value < 1:
                    raise UserError(f"--{name} {value}; give at least 1")
                overrides.append(f"civ.{name}={value}")
        if run is not None:
            overrides.append(_run_option(run, "a trained run directory"))
        if force:
            overrides.append("force=true")
        cfgs, adopted = _composed(overrides, run)
        for cfg in cfgs:
            if not _runs_nothing(flags):
                from .civ_corr import civ_preflight

                civ_preflight(cfg, Path(cfg.run_dir))
    except UserError as exc:
        fail(str(exc))
    run_hydra("eval", _with_config(_civ_task, adopted), [*flags, *overrides],
              prog="wmcdt civ-corr")


def _pretrain_task(cfg: DictConfig) -> None:
    from omegaconf import OmegaConf

    from .pretrain import pretrained_encoder
    from .progress import bars_on

    def plain(node):
        return OmegaConf.to_container(node, resolve=True)

    console = Console(stderr=True)
    try:
        with torch_threads(cfg.threads), bars_on(console):
            artifact = pretrained_encoder(plain(cfg.world), plain(cfg.encoder),
                                          plain(cfg.pretrain), int(cfg.seed), float(cfg.gamma),
                                          Path(cfg.runs_root), console.print)
    except ValueError as exc:
        fail(f"invalid configuration: {exc}")
    verb = "built" if artifact.built else "found (same config)"
    Console().print(f"encoder {verb}: {artifact.directory}", soft_wrap=True)


@app.command("pretrain-encoder", context_settings=HYDRA_ARGS, epilog=OVERRIDES_HELP)
def pretrain_command(ctx: typer.Context) -> None:
    """Stage 1: pretrain the semantic encoder, or find the artifact of the same config."""
    from .launch import compose_checked, run_hydra, split_args
    from .runs import check_writable

    try:
        flags, overrides = split_args(list(ctx.args))
        for cfg in compose_checked("pretrain", overrides):
            if _runs_nothing(flags):
                continue
            from .pretrain import PretrainParams
            from .semantics import encoder_params_from_dict

            try:
                encoder_params_from_dict(dict(cfg.encoder))
                PretrainParams(**cfg.pretrain)
            except ValueError as exc:
                raise UserError(f"invalid configuration: {exc}") from exc
            check_writable(Path(cfg.runs_root))
    except UserError as exc:
        fail(str(exc))
    run_hydra("pretrain", _pretrain_task, [*flags, *overrides], prog="wmcdt pretrain-encoder")


def _channel_map_task(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig
    from rich.table import Table

    from .channel_map import make_map, summary_rows

    try:
        result, written = make_map(cfg, Path(HydraConfig.get().runtime.output_dir))
    except UserError as exc:
        fail(str(exc))
    table = Table(title=f"uplink over world={cfg.world.name}, seed {cfg.seed}, "
                  f"{cfg.payload_bits}-bit packets")
    for header in ("altitude (m)", "LoS", "median SNR (dB)", "mean PER", "area at PER ≥ 20 %"):
        table.add_column(header, justify="right")
    for row in summary_rows(result):
        table.add_row(*row)
    out = wide_console()
    out.print(table)
    for path in written:
        out.print(f"wrote {path}", soft_wrap=True)


@app.command("channel-map", context_settings=HYDRA_ARGS, epilog=OVERRIDES_HELP)
def channel_map_command(ctx: typer.Context) -> None:
    """Heatmaps of the uplink's median SNR and mean PER over a layout ([bold]PNG + CSV[/])."""
    from .launch import compose_checked, run_hydra, split_args

    try:
        flags, overrides = split_args(list(ctx.args))
        for cfg in compose_checked("channel_map", overrides):
            if not _runs_nothing(flags):
                from .channel_map import build

                build(cfg)
    except UserError as exc:
        fail(str(exc))
    run_hydra("channel_map", _channel_map_task, [*flags, *overrides], prog="wmcdt channel-map")


# `wmcdt report` and `wmcdt replay` live in their own modules; registered here like the rest.
app.command("report", context_settings=HYDRA_ARGS, epilog=OVERRIDES_HELP)(report_command)
app.command("replay", context_settings=HYDRA_ARGS, epilog=OVERRIDES_HELP)(replay_command)


def main() -> None:
    """Console-script entry point."""
    app()
