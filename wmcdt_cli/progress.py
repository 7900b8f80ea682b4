"""Terminal output of the CLI: a progress bar that is a log sink, and the eval summary table."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from .analysis.stats import return_per_kbit


class ProgressSink:
    """Advances a rich progress bar on every ``/episode`` record (a sink of ``RunLog``)."""

    def __init__(self, total: int, description: str, console: Console):
        self._successes = 0
        self._progress = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("success {task.fields[success]}"),
            TimeRemainingColumn(),
            console=console,
            transient=False,
            disable=not console.is_terminal,
        )
        self._task = self._progress.add_task(description, total=total, success="–")
        self._progress.start()

    def write(self, topic: str, record: dict) -> None:
        if topic != "/episode":
            return
        self._successes += bool(record["success"])
        done = record["episode"] + 1
        self._progress.update(self._task, advance=1, success=f"{100 * self._successes / done:.0f}%")

    def close(self) -> None:
        self._progress.stop()


class TrainProgress:
    """The live line of ``wmcdt train``: a bar over env steps with the trainer's status text.

    Off a terminal (CI logs) it prints the status once every ``every`` env steps instead.
    """

    def __init__(self, total: int, description: str, console: Console, every: int = 5_000):
        self._console, self._every, self._printed = console, every, 0
        self._progress = Progress(TextColumn("{task.description}"), BarColumn(),
                                  MofNCompleteColumn(), TextColumn("{task.fields[status]}"),
                                  TimeRemainingColumn(), console=console,
                                  disable=not console.is_terminal)
        self._task = self._progress.add_task(description, total=total, status="")
        self._progress.start()

    def update(self, env_steps: int, status: str) -> None:
        self._progress.update(self._task, completed=env_steps, status=status)
        if not self._console.is_terminal and env_steps // self._every > self._printed:
            self._printed = env_steps // self._every
            self._console.print(status)

    def close(self) -> None:
        self._progress.stop()


def summary_rows(episodes: Sequence[dict]) -> list[tuple[str, str]]:
    """(label, value) pairs of the eval summary; return-per-kbit is "—" when no bit was sent."""
    n = len(episodes)
    slots = sum(e["length"] for e in episodes)
    rpk = return_per_kbit(
        np.array([e["discounted_return"] for e in episodes]),
        np.array([e["discounted_bits"] for e in episodes]),
    )
    return [
        ("episodes", str(n)),
        ("success rate", f"{100 * np.mean([e['success'] for e in episodes]):.1f} %"),
        ("collision rate", f"{100 * np.mean([e['collision'] for e in episodes]):.1f} %"),
        ("mean return", f"{np.mean([e['return'] for e in episodes]):.3f}"),
        ("mean length", f"{slots / n:.1f} slots"),
        ("mean bits per slot", f"{sum(e['bits'] for e in episodes) / max(slots, 1):.1f}"),
        ("return per kbit", "—" if not np.isfinite(rpk) else f"{rpk:.3f}"),
    ]


def print_summary(console: Console, title: str, episodes: Sequence[dict]) -> None:
    table = Table(title=title, show_header=False)
    table.add_column("metric")
    table.add_column("value", justify="right")
    for label, value in summary_rows(episodes):
        table.add_row(label, value)
    console.print(table)
