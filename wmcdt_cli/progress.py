"""Terminal output of the CLI: a progress bar that is a log sink, and the eval summary table."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from contextvars import ContextVar

import numpy as np
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from .analysis.metrics import return_per_kbit


class ProgressSink:
    """Advances a rich progress bar on every ``/episode`` record (a sink of ``RunLog``).

    The bar appears with the first record, not before: a reused evaluation writes none and
    leaves no stale "0/20" behind, and a method that first trains (bc) shows its own bars.
    """

    def __init__(self, total: int, description: str, console: Console):
        self._successes, self._started = 0, False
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

    def write(self, topic: str, record: dict) -> None:
        if not self._started:
            self._progress.start()
            self._started = True
        if topic != "/episode":
            return
        self._successes += bool(record["success"])
        done = record["episode"] + 1
        self._progress.update(self._task, advance=1, success=f"{100 * self._successes / done:.0f}%")

    def close(self) -> None:
        if self._started:
            self._progress.stop()
            self._started = False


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


# The console of the running command, for long steps deep in library code (stage 1, bc's
# controller) to show a bar on; None outside the CLI (tests, notebooks): no bars.
_CONSOLE: ContextVar[Console | None] = ContextVar("wmcdt_progress_console", default=None)


@contextmanager
def bars_on(console: Console) -> Iterator[None]:
    """Let :func:`work_bar` draw on ``console`` (a terminal) within the body."""
    token = _CONSOLE.set(console)
    try:
        yield
    finally:
        _CONSOLE.reset(token)


@contextmanager
def work_bar(description: str, total: int) -> Iterator[Callable[[int], None]]:
    """A transient bar of ``total`` units for one long step; yields ``advance(n)``. Nothing
    is drawn outside :func:`bars_on` or off a terminal (the step's log line says enough)."""
    console = _CONSOLE.get()
    if console is None or not console.is_terminal or total <= 0:
        yield lambda n=1: None
        return
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), TimeRemainingColumn(), console=console,
                  transient=True) as bar:
        task = bar.add_task(description, total=total)
        yield lambda n=1: bar.update(task, advance=n)


@contextmanager
def counting_updates(advance: Callable[[int], None]) -> Iterator[None]:
    """Call ``advance(1)`` after every optimizer step in the body: torch's global step hook,
    so a training loop shows progress without taking a callback."""
    from torch.optim.optimizer import register_optimizer_step_post_hook

    handle = register_optimizer_step_post_hook(lambda *_: advance(1))
    try:
        yield
    finally:
        handle.remove()


class CountingEnv:
    """``env`` with every ``step`` also calling ``advance(1)``: progress of a data collection
    loop that takes an env and no callback. Everything else is the env's own."""

    def __init__(self, env, advance: Callable[[int], None]):
        self._env, self._advance = env, advance

    def step(self, action):
        out = self._env.step(action)
        self._advance(1)
        return out

    def __getattr__(self, name: str):
        return getattr(self._env, name)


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
        ("mean return (undiscounted, sum of rewards)",
         f"{np.mean([e['return'] for e in episodes]):.3f}"),
        (f"mean discounted return (γ = {episodes[0]['gamma']:g}; the report's)",
         f"{np.mean([e['discounted_return'] for e in episodes]):.3f}"),
        ("mean length", f"{slots / n:.1f} slots"),
        ("mean bits per slot", f"{sum(e['bits'] for e in episodes) / max(slots, 1):.1f}"),
        ("return per kbit (discounted return / discounted kbit)",
         "—" if not np.isfinite(rpk) else f"{rpk:.3f}"),
    ]


def print_summary(console: Console, title: str, episodes: Sequence[dict]) -> None:
    table = Table(title=title, show_header=False)
    table.add_column("metric")
    table.add_column("value", justify="right")
    for label, value in summary_rows(episodes):
        table.add_row(label, value)
    console.print(table)


def print_curve(console: Console, title: str, curve) -> None:
    """The learning curve (``analysis.convergence.run_curve``) as one row per evaluation."""
    table = Table(title=title)
    for name in ("env steps", "episodes", "success", "collision", "discounted return"):
        table.add_column(name, justify="right")
    for row in curve.iter_rows(named=True):
        table.add_row(f"{row['env_steps']:,}", str(row["episodes"]),
                      f"{100 * row['success']:.0f} %", f"{100 * row['collision']:.0f} %",
                      f"{row['discounted_return']:.1f}")
    console.print(table)
