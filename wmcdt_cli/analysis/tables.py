"""Render the summary table as Markdown, CSV and a rich terminal table; write the report."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import polars as pl
from rich import box
from rich.console import Console
from rich.table import Table
from rich.text import Text

from wmcdt_cli.analysis.episodes import find_logs, load_episodes
from wmcdt_cli.analysis.stats import summarise

MISSING = "—"
CI_NOTE = (
    "Values are mean ± 95 % CI (Student t) over seeds, each seed's metric taken over its own "
    f"episodes; no ± means a single seed. {MISSING} = undefined (return per kbit, no bits sent)."
)


def _fixed(value: float, ci: float, decimals: int) -> str:
    if not math.isfinite(value):
        return MISSING
    if not math.isfinite(ci):
        return f"{value:.{decimals}f}"
    return f"{value:.{decimals}f} ± {ci:.{decimals}f}"


def _percent(value: float, ci: float = math.nan) -> str:
    return _fixed(100.0 * value, 100.0 * ci, 1)


def _significant(value: float, ci: float = math.nan, digits: int = 3) -> str:
    # Return per kbit spans decades across budgets; three significant digits of the mean fix
    # the decimals, and the CI uses the same ones so the columns line up.
    if not math.isfinite(value) or value == 0.0:
        return _fixed(value, ci, digits - 1)
    decimals = max(0, digits - 1 - math.floor(math.log10(abs(value))))
    return _fixed(value, ci, decimals)


# (header, right-aligned, row -> cell text), in display order.
_COLUMNS: list[tuple[str, bool, Callable[[dict], str]]] = [
    ("method", False, lambda row: str(row["method"])),
    ("selector", False, lambda row: _selector_label(row["selector"])),
    ("budget (bit/slot)", True, lambda row: str(row["budget"])),
    ("mode", False, lambda row: str(row["mode"])),
    ("episodes", True, lambda row: str(row["episodes"])),
    ("seeds", True, lambda row: str(row["seeds"])),
    ("success (%)", True, lambda row: _percent(row["success_rate"], row["success_ci"])),
    ("collision (%)", True, lambda row: _percent(row["collision_rate"])),
    (
        "discounted return",
        True,
        lambda row: _fixed(row["discounted_return"], row["discounted_return_ci"], 2),
    ),
    ("kbit / episode", True, lambda row: _fixed(row["kbit_per_episode"], math.nan, 2)),
    (
        "return / kbit",
        True,
        lambda row: _significant(row["return_per_kbit"], row["return_per_kbit_ci"]),
    ),
]


def _selector_label(selector) -> str:
    # `all` sends every token whatever the budget: its rows are diagnostics, not comparisons.
    return "all (ignores budget)" if selector == "all" else str(selector)


def _cells(summary: pl.DataFrame) -> list[list[str]]:
    # None (a null from an empty group) reads as NaN so that it renders as MISSING too.
    rows = [{k: math.nan if v is None else v for k, v in r.items()} for r in summary.to_dicts()]
    return [[render(row) for _, _, render in _COLUMNS] for row in rows]


def to_markdown(summary: pl.DataFrame) -> str:
    """Return the summary as a GitHub Markdown table; NaN renders as an em dash."""
    headers = [header for header, _, _ in _COLUMNS]
    rule = ["---:" if right else "---" for _, right, _ in _COLUMNS]
    lines = [headers, rule] + [
        [cell.replace("|", r"\|") for cell in row] for row in _cells(summary)
    ]
    return "\n".join("| " + " | ".join(line) + " |" for line in lines) + "\n"


def to_csv(summary: pl.DataFrame, path: Path) -> None:
    """Write the raw summary numbers to ``path``; NaN is written as an empty field."""
    floats = [name for name, dtype in summary.schema.items() if dtype.is_float()]
    summary.with_columns(pl.col(floats).fill_nan(None)).write_csv(path)


def print_rich(summary: pl.DataFrame, console: Console) -> None:
    """Print the summary as a rich table, formatted as in :func:`to_markdown`."""
    # Two-line headers and a light box keep the table inside an 80-column terminal (CI logs).
    table = Table(title="wmcdt report", caption=CI_NOTE, caption_justify="left",
                  box=box.SIMPLE_HEAD, padding=(0, 1))
    cells = _cells(summary)
    for i, (header, right, _) in enumerate(_COLUMNS):
        widest = max([len(row[i]) for row in cells] + [max(map(len, header.split()))])
        table.add_column(header, justify="right" if right else "left", min_width=widest)
    for row in cells:
        table.add_row(*row)
    console.print(table)


@dataclass(frozen=True)
class ReportResult:
    """What :func:`write_report` read and wrote."""

    summary: pl.DataFrame
    problems: list[str]
    written: list[Path]
    files: list[Path]


TRAINING_LOG = "train-part="


def final_evaluations(episodes: pl.DataFrame) -> pl.DataFrame:
    """Drop the periodic evaluations logged during training (``train-part=*.mcap``): they are
    learning-curve points of many policies, not the final evaluation that ``wmcdt eval`` logs."""
    during_training = pl.col("file").str.contains(TRAINING_LOG, literal=True) & (
        pl.col("mode") == "eval")
    return episodes.filter(~during_training)


def write_report(paths: Iterable[Path], out_dir: Path, console: Console,
                 convergence_level: float = 1.0) -> ReportResult:
    """Reduce every log under ``paths`` into ``out_dir``: report.md and report.csv (final
    evaluations), conv.* (periodic evaluations of training runs) and civ.* (``/civ`` logs).

    Damaged files do not stop the report: their problems are listed in report.md and
    printed after the table, and whatever could be recovered from them is counted. A part
    whose logs are missing is skipped with one line saying which runs would make it.
    """
    paths = [Path(path) for path in paths]
    files = find_logs(paths)
    episodes, problems = load_episodes(files)
    if not files:
        problems.append(f"no .mcap files found in {', '.join(map(str, paths)) or 'no paths'}")
    summary = summarise(final_evaluations(episodes))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    markdown, csv = out_dir / "report.md", out_dir / "report.csv"
    markdown.write_text(_report_markdown(len(files), episodes.height, problems, summary))
    to_csv(summary, csv)
    print_rich(summary, console)
    written = [markdown, csv, *_extra_parts(episodes, files, out_dir, convergence_level,
                                            console)]
    for problem in problems:
        # Text, not markup: a path such as runs/[a]/x.mcap must print as it is.
        console.print(Text(f"problem: {problem}", style="yellow"))
    return ReportResult(summary=summary, problems=problems, written=written, files=files)


def _sweep_parts(final: pl.DataFrame, files: list[Path], out_dir: Path,
                 console: Console) -> list[Path]:
    from wmcdt_cli.analysis.sweeps import ABLATIONS, ablation_figures, per_figure, run_settings

    settings = run_settings(sorted({Path(f) for f in final["file"].to_list()}))
    written = per_figure(final, settings, out_dir)
    if not written:
        console.print("per: skipped (needs evaluations with channel=fixed_per at two or more "
                      "channel.per values)")
    ablations = ablation_figures(final, settings, out_dir)
    for name in ABLATIONS:
        if name not in ablations:
            console.print(f"ablation_{name}: skipped (needs WM-CDT runs of two or more "
                          f"{ABLATIONS[name]} values)")
    return written + [p for paths in ablations.values() for p in paths]


def _extra_parts(episodes: pl.DataFrame, files: list[Path], out_dir: Path, level: float,
                 console: Console) -> list[Path]:
    from wmcdt_cli.analysis.civ import load_civ, write_civ_report
    from wmcdt_cli.analysis.comparisons import budget_figures, claims_markdown, claims_table
    from wmcdt_cli.analysis.convergence import write_convergence
    from wmcdt_cli.analysis.losses import loss_figure, wmcdt_training

    written = write_convergence(episodes, out_dir, level)
    if not written:
        console.print("conv: skipped (no periodic evaluations; `wmcdt train` runs make it)")
    losses = loss_figure(wmcdt_training(files), out_dir / "conv2")
    if not losses:
        console.print("conv2: skipped (no /train records of a WM-CDT run; `wmcdt train` makes "
                      "them)")
    written += losses
    final = final_evaluations(episodes).filter(pl.col("mode") == "eval")
    claims = claims_table(final)
    if claims.height:
        (out_dir / "claims.md").write_text(claims_markdown(claims))
        claims.write_csv(out_dir / "claims.csv")
        written += [out_dir / "claims.md", out_dir / "claims.csv"]
    else:
        console.print("claims: skipped (needs final evaluations of wmcdt and of a baseline at "
                      "one budget: `wmcdt eval method=ppo ...`)")
    written += _sweep_parts(final, files, out_dir, console)
    figures = budget_figures(final, out_dir)
    if not figures:
        console.print("return/success vs budget: skipped (needs final evaluations at two or "
                      "more budgets, e.g. `wmcdt eval -m budget=64,96,128,160,192 ...`)")
    written += figures
    civ_files = [f for f in files if f.name.startswith("civ-corr")]
    pairs, civ_problems = load_civ(civ_files)
    for problem in civ_problems:
        console.print(Text(f"problem: {problem}", style="yellow"))
    if pairs.height:
        write_civ_report(pairs, out_dir / "civ")
        written += [out_dir / f"civ{s}" for s in (".md", ".csv", ".tex", ".png", ".pdf")]
    else:
        console.print("civ: skipped (no /civ records; `wmcdt civ-corr` on a trained WM-CDT run "
                      "makes them)")
    return written


def _report_markdown(files: int, episodes: int, problems: list[str], summary: pl.DataFrame) -> str:
    lines = [
        "# wmcdt report",
        "",
        f"- Files read: {files}",
        f"- Episodes: {episodes}",
        f"- Problems: {len(problems) or 'none'}",
        *[f"  - {problem}" for problem in problems],
        "",
    ]
    body = to_markdown(summary) + "\n" + CI_NOTE if summary.height else "No episodes found."
    return "\n".join(lines) + "\n" + body + "\n"
