"""Offline reduction of run logs into the report's tables and figures.

Reads logs only through :mod:`wmcdt_cli.runlog`; nothing here imports world, method or
training code, so a report can be made from a directory of ``.mcap`` files alone.
Pipeline: :func:`find_logs` → :func:`load_logs` → :func:`summarise` and the parts of
:func:`write_report` → tables (:mod:`~wmcdt_cli.analysis.render`) and figures.
"""

from wmcdt_cli.analysis.episodes import Logs, find_logs, load_episodes, load_logs
from wmcdt_cli.analysis.render import FORMATS, TextTable, parse_formats, write_table
from wmcdt_cli.analysis.report import ReportResult, write_report
from wmcdt_cli.analysis.stats import return_per_kbit, seed_interval, summarise
from wmcdt_cli.analysis.tables import print_rich, to_csv, to_markdown

__all__ = [
    "FORMATS",
    "Logs",
    "ReportResult",
    "TextTable",
    "find_logs",
    "load_episodes",
    "load_logs",
    "parse_formats",
    "print_rich",
    "return_per_kbit",
    "seed_interval",
    "summarise",
    "to_csv",
    "to_markdown",
    "write_report",
    "write_table",
]
