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
    """Slow tests first (a stable sort keeps the order otherwise). With two xdist workers fed
    one test at a time (``--maxschedchunk 1``), the long learning runs then start at once and
    overlap, and the short tests fill in around them instead of queueing behind them."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
