"""Shared fixtures: a CliRunner with a wide terminal, and an isolated runs root."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner


@pytest.fixture
def runner() -> CliRunner:
    return CliRunner(env={"COLUMNS": "200", "NO_COLOR": "1"})


@pytest.fixture
def runs_root(tmp_path, monkeypatch):
    root = tmp_path / "runs"
    monkeypatch.setenv("WMCDT_RUNS_ROOT", str(root))
    return root


def pytest_configure(config):
    """One torch intra-op thread per test process. The suite runs two xdist workers on two
    cores; with torch's default of one thread per core each, the workers' threads spin while
    they wait for each other, and small operators slow down many times over (the code
    decoder's learning test: 37 s in the suite, 1.7 s alone). The CLI sets its own count
    (``train.threads``, one by default), so the commands under test run as a user runs them."""
    import torch

    torch.set_num_threads(1)


def pytest_collection_modifyitems(config, items):
    """Slow tests first, the longest first among them (``@pytest.mark.slow(minutes=M)``, a
    rough single-core figure; a stable sort keeps the order otherwise). With two xdist workers
    fed one test at a time (``--maxschedchunk 1``) that is the longest-first schedule: the two
    longest runs start at once, the short tests fill in around the long ones instead of
    queueing behind them, and the WM-CDT learning run builds the stage 1 that the other
    learning runs share before any of them asks for it (they would wait at its lock)."""
    def order(item):
        slow = item.get_closest_marker("slow")
        return (slow is None, -(slow.kwargs.get("minutes", 0) if slow else 0))

    items.sort(key=order)
