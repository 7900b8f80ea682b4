"""Offline reduction of run logs into the report's tables and figures.

Reads logs only through :mod:`wmcdt_cli.runlog`; nothing here imports world, method or
training code, so a report can be made from a directory of ``.mcap`` files alone.
Pipeline: :func:`find_logs` → :func:`load_logs` → :func:`summarise` and the parts of
:func:`write_report` → tables (:mod:`~wmcdt_cli.analysis.render`) and figures.
"""

from importlib import import_module

# name → submodule. The names load on first use (PEP 562), so that a training process that
# reads one metric (``analysis.metrics``) does not import polars, scipy and matplotlib.
_EXPORTS = {
    "Logs": "episodes", "find_logs": "episodes", "load_episodes": "episodes",
    "load_logs": "episodes", "FORMATS": "render", "TextTable": "render",
    "parse_formats": "render", "write_table": "render", "ReportResult": "report",
    "write_report": "report", "return_per_kbit": "metrics", "seed_interval": "stats",
    "summarise": "stats", "t_interval": "stats",
    "print_rich": "tables", "to_csv": "tables", "to_markdown": "tables",
}


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    globals()[name] = value
    return value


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
    "t_interval",
    "to_csv",
    "to_markdown",
    "write_report",
    "write_table",
]
