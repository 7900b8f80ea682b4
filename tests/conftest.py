"""Shared fixtures: a CliRunner with a wide terminal, an isolated runs root, and the stage-1
artifact key of an encoder config slice."""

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


@pytest.fixture
def encoder_key():
    """The stage-1 artifact key of an encoder config slice, every other input held fixed."""
    from wmcdt_cli.artifacts import artifact_key
    from wmcdt_cli.pretrain import encoder_identity

    return lambda encoder: artifact_key(encoder_identity({}, encoder, {}, 0, 0.99))


def pytest_configure(config):
    """One torch intra-op thread per test process. The suite runs two xdist workers on two
    cores; with torch's default of one thread per core each, the workers' threads spin while
    they wait for each other, and small operators slow down many times over (the code
    decoder's learning test: 37 s in the suite, 1.7 s alone). The CLI sets its own count
    (``train.threads``, one by default), so the commands under test run as a user runs them."""
    import torch

    torch.set_num_threads(1)


WORKERS = 2  # the README's `-n 2` (pyproject.toml addopts)


def pytest_collection_modifyitems(config, items):
    """Slow tests first, the longest first among them (``@pytest.mark.slow(minutes=M)``, a
    rough single-core figure; a stable sort keeps the order otherwise), then spread so that
    the two longest start on different workers.

    xdist's load scheduler with ``--maxschedchunk 1`` hands each of the two workers its first
    two tests at the start (items 0-1 and 2-3) and then keeps one test queued behind the
    running one, so the order [longest, 3rd, 2nd, 4th, 5th, ...] is the longest-first
    schedule: the WM-CDT learning run and the README's stage-1 lines run side by side, and the
    short tests fill in around the long ones. Sorted without the spread, both longest runs sat
    on one worker, one after the other. Either way the suite takes about its CPU time over the
    two cores (docs/performance.md, "The test suite"); the spread keeps the tail short when the
    rest does not fill the other worker. The WM-CDT run also builds the stage 1 that the other
    learning runs share before they ask for it.
    Every worker computes the same order (xdist requires it), so nothing here reads the worker
    count; ``WORKERS`` is the README's ``-n 2``."""
    def order(item):
        slow = item.get_closest_marker("slow")
        return (slow is None, -(slow.kwargs.get("minutes", 0) if slow else 0))

    items.sort(key=order)
    if len(items) >= 2 * WORKERS:
        longest, rest = items[:WORKERS], items[WORKERS:]
        spread = [test for k in range(WORKERS) for test in (longest[k], rest[k])]
        items[:] = spread + rest[WORKERS:]

