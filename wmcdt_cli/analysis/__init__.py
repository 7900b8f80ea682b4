"""Offline reduction of run logs into the report tables.

Reads logs only through :mod:`wmcdt_cli.runlog`; nothing here imports world, method or
training code, so a report can be made from a directory of ``.mcap`` files alone.
Pipeline: :func:`find_logs` → :func:`load_episodes` → :func:`summarise` → tables.
"""

from wmcdt_cli.analysis.episodes import find_logs, load_episodes
from wmcdt_cli.analysis.stats import mean_ci, return_per_kbit, summarise
from wmcdt_cli.analysis.tables import (
    ReportResult,
    print_rich,
    to_csv,
    to_markdown,
    write_report,
)

__all__ = [
    "ReportResult",
    "find_logs",
    "load_episodes",
    "mean_ci",
    "print_rich",
    "return_per_kbit",
    "summarise",
    "to_csv",
    "to_markdown",
    "write_report",
]
