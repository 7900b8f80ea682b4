"""`wmcdt report`: every log under the given paths → the paper's tables and figures.

Each file is read once (:func:`load_logs`); truncated or damaged files are named and left
out. Then each part of the report (:data:`PARTS`, in order) writes its tables in the chosen
formats and its figures as PNG and PDF, or prints one line saying which runs would make it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import polars as pl
from rich.console import Console
from rich.text import Text

from wmcdt_cli.analysis.episodes import Logs, find_logs, load_logs
from wmcdt_cli.analysis.gates import flag_untrained, untrained_gates
from wmcdt_cli.analysis.render import FORMATS, latex, write_csv
from wmcdt_cli.analysis.settings import settings_frame, settings_line
from wmcdt_cli.analysis.stats import summarise
from wmcdt_cli.analysis.tables import CI_NOTE, print_rich, summary_table, to_markdown

TRAINING_LOG = "train-part="


@dataclass(frozen=True)
class ReportResult:
    """What :func:`write_report` read and wrote."""

    summary: pl.DataFrame
    problems: list[str]
    written: list[Path]
    files: list[Path]


@dataclass(frozen=True)
class Inputs:
    """What every part sees: the logs, the final evaluations, and where and how to write."""

    logs: Logs
    final: pl.DataFrame
    out_dir: Path
    formats: tuple[str, ...]
    level: float
    settings: tuple[str, ...] = ()  # the differing settings, columns of ``final``


def final_evaluations(episodes: pl.DataFrame) -> pl.DataFrame:
    """Drop the periodic evaluations logged during training (``train-part=*.mcap``): they are
    learning-curve points of many policies, not the final evaluation that ``wmcdt eval`` logs."""
    during_training = pl.col("file").str.contains(TRAINING_LOG, literal=True) & (
        pl.col("mode") == "eval")
    return episodes.filter(~during_training)


def write_report(paths: Iterable[Path], out_dir: Path, console: Console,
                 convergence_level: float = 1.0,
                 formats: Iterable[str] = FORMATS) -> ReportResult:
    """Reduce every log under ``paths`` into ``out_dir``: report.* (the summary of the final
    evaluations), then every part of :data:`PARTS` that its logs allow."""
    paths = [Path(path) for path in paths]
    files = find_logs(paths)
    logs = load_logs(files)
    untrained = untrained_gates(logs.train, logs.configs)
    problems = [*logs.problems, *(u.warning() for u in untrained)]
    logs = dataclasses.replace(logs, episodes=flag_untrained(logs.episodes, untrained))
    if not files:
        problems.append(f"no .mcap files found in {', '.join(map(str, paths)) or 'no paths'}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    formats = tuple(formats)
    settings, names = settings_frame(logs.configs)
    episodes = logs.episodes.join(settings, on="file", how="left")
    summary = summarise(final_evaluations(episodes), settings=names)
    final = final_evaluations(episodes).filter(pl.col("mode") == "eval")
    inputs = Inputs(logs, final, out_dir, formats, convergence_level, tuple(names))
    skipped: dict[str, str] = {}
    made = []
    for name, part in PARTS:
        result = part(inputs)
        if isinstance(result, str):
            skipped[name] = result
        else:
            made += result
    written = _write_summary(summary, logs, problems, out_dir, formats, names, skipped)
    tables = ", ".join(path.name for path in written)
    written += made
    print_rich(summary, console)
    console.print(settings_line(names), soft_wrap=True)
    if skipped:
        console.print(f"not made yet, for want of the runs that make them (report.md says "
                      f"which): {', '.join(skipped)}", soft_wrap=True)
    for problem in problems:
        # Text, not markup: a path such as runs/[a]/x.mcap must print as it is.
        console.print(Text(f"problem: {problem}", style="yellow"))
    console.print(Text(f"full tables in {out_dir}/: {tables}"
                       + (f", and {len(made)} files of the other parts" if made else "")),
                  soft_wrap=True)
    return ReportResult(summary=summary, problems=problems, written=written, files=files)


def _write_summary(summary: pl.DataFrame, logs: Logs, problems: list[str], out_dir: Path,
                   formats: tuple[str, ...], names: list[str],
                   skipped: dict[str, str]) -> list[Path]:
    written = []
    if "md" in formats:
        lines = ["# wmcdt report", "", f"- Files read: {len(logs.files)}",
                 f"- Episodes: {logs.episodes.height}",
                 f"- Problems: {len(problems) or 'none'}",
                 *[f"  - {problem}" for problem in problems],
                 f"- {settings_line(names)}",
                 f"- Not made: {'none' if not skipped else ''}",
                 *[f"  - {name}: {why}" for name, why in skipped.items()], ""]
        body = (to_markdown(summary) + "\n" + CI_NOTE if summary.height
                else "No episodes found.")
        (out_dir / "report.md").write_text("\n".join(lines) + "\n" + body + "\n")
        written.append(out_dir / "report.md")
    if "csv" in formats:
        write_csv(summary, out_dir / "report.csv")
        written.append(out_dir / "report.csv")
    if "tex" in formats:
        (out_dir / "report.tex").write_text(latex(summary_table(summary)))
        written.append(out_dir / "report.tex")
    return written


# ---- the parts: each returns what it wrote, or why it was skipped ------------------------------
def _convergence(inputs: Inputs) -> list[Path] | str:
    from wmcdt_cli.analysis.convergence import write_convergence

    written = write_convergence(inputs.logs.episodes, inputs.out_dir, inputs.level,
                                inputs.formats)
    return written or "no periodic evaluations; `wmcdt train` runs make them"


def _losses(inputs: Inputs) -> list[Path] | str:
    from wmcdt_cli.analysis.losses import loss_figure, wmcdt_training

    runs = wmcdt_training(inputs.logs.train, inputs.logs.configs)
    return (loss_figure(runs, inputs.out_dir / "conv2")
            or "no /train records of a WM-CDT run; `wmcdt train` makes them")


def _budgets(inputs: Inputs) -> list[Path] | str:
    from wmcdt_cli.analysis.comparisons import budget_figures

    return (budget_figures(inputs.final, inputs.out_dir, inputs.formats)
            or "needs final evaluations at two or more budgets, e.g. "
               "`wmcdt eval -m budget=64,96,128,160,192 ...`")


def _per(inputs: Inputs) -> list[Path] | str:
    from wmcdt_cli.analysis.sweeps import per_figure, run_settings

    written = per_figure(inputs.final, run_settings(inputs.logs.configs), inputs.out_dir,
                         inputs.formats)
    return written or "needs evaluations with channel=fixed_per at two or more channel.per values"


def _complexity(inputs: Inputs) -> list[Path] | str:
    from wmcdt_cli.analysis.complexity import complexity_frame, complexity_table, run_costs
    from wmcdt_cli.analysis.render import write_table

    runs = run_costs(inputs.logs.train, inputs.logs.configs)
    if runs.height == 0:
        return "no cost records; `wmcdt train` logs them with every periodic evaluation"
    frame = complexity_frame(runs)
    return write_table(complexity_table(frame), frame, inputs.out_dir / "complexity",
                       inputs.formats)


def _civ(inputs: Inputs) -> list[Path] | str:
    from wmcdt_cli.analysis.civ import write_civ_report

    if inputs.logs.civ.height == 0:
        return "no /civ records; `wmcdt civ-corr` on a trained WM-CDT run makes them"
    return write_civ_report(inputs.logs.civ, inputs.out_dir / "civ",
                            formats=inputs.formats)[1]


def _ablation(name: str) -> Callable[[Inputs], list[Path] | str]:
    def part(inputs: Inputs) -> list[Path] | str:
        from wmcdt_cli.analysis.sweeps import ABLATIONS, ablation_figures, run_settings

        made = ablation_figures(inputs.final, run_settings(inputs.logs.configs),
                                inputs.out_dir, inputs.formats, only=name)
        return made.get(name) or f"needs WM-CDT runs of two or more {ABLATIONS[name]} values"

    return part


def _claims(inputs: Inputs) -> list[Path] | str:
    from wmcdt_cli.analysis.comparisons import claims_table, claims_text
    from wmcdt_cli.analysis.render import write_table

    claims = claims_table(inputs.final, settings=inputs.settings)
    if claims.height == 0:
        return ("needs final evaluations of wmcdt and of a baseline at one budget: "
                "`wmcdt eval method=ppo ...`")
    return write_table(claims_text(claims), claims, inputs.out_dir / "claims", inputs.formats)


# report item → part, in the order of the list (paper Sec. V)
def _floor(inputs: Inputs) -> list[Path] | str:
    from wmcdt_cli.analysis.floor import floor_frame, floor_table
    from wmcdt_cli.analysis.render import write_table

    frame = floor_frame(inputs.final, inputs.settings)
    if frame.height == 0:
        return ("needs a final evaluation of the floor, `wmcdt eval method=goal_seeker`, and "
                "of a method to place above it")
    return write_table(floor_table(frame, inputs.settings), frame, inputs.out_dir / "floor",
                       inputs.formats)


def _selectors(inputs: Inputs) -> list[Path] | str:
    from wmcdt_cli.analysis.render import write_table
    from wmcdt_cli.analysis.selectors import selector_frame, selector_table

    frame = selector_frame(inputs.final, inputs.settings)
    if frame.height == 0:
        return ("needs final evaluations of one method trained with its own selector and with "
                "another at one budget: `wmcdt train selector=random ...`, then `wmcdt eval`")
    return write_table(selector_table(frame, inputs.settings), frame,
                       inputs.out_dir / "selectors", inputs.formats)


PARTS: list[tuple[str, Callable[[Inputs], list[Path] | str]]] = [
    ("floor", _floor), ("selectors", _selectors), ("conv", _convergence), ("conv2", _losses),
    ("return/success vs budget", _budgets),
    ("per", _per), ("complexity", _complexity), ("civ", _civ),
    ("ablation_dynamics", _ablation("dynamics")), ("ablation_encoder", _ablation("encoder")),
    ("ablation_selection", _ablation("selection")), ("claims", _claims),
]
