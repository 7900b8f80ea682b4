"""The README's Quickstart runs as written (issue 21): its lines are parsed from README.md and
run in order, as shell commands, in an empty directory, each of which must exit 0.

Lines left out by design: the `train` lines (the CPU preset is ~1 h, the smoke run minutes)
and the lines that evaluate what they train (`method=wmcdt|ppo|…` evaluations, `civ-corr`).
The lines that need stage 1 (`pretrain-encoder` and the `bc` evaluations: the default stage 1
collects 5·10⁴ transitions and makes 2,000 updates) run in the slow test, with the one fast
line its report check reads; the fast test runs every other line. Each ends with
`wmcdt report`.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
TRAINED = ("wmcdt", "ac_rrl", "mbpo", "ac", "ppo")


def quickstart() -> list[str]:
    """The `wmcdt ...` lines of the README's Quickstart block, in order."""
    text = README.read_text()
    block = re.search(r"## Quickstart\n\n```bash\n(.*?)```", text, re.S)
    assert block, "README.md has no ```bash block under ## Quickstart"
    return [line for line in block.group(1).splitlines() if line.startswith("wmcdt ")]


def kind(line: str) -> str:
    """'training' (left out by design), 'stage1' (slow) or 'fast'."""
    words = shlex.split(line, comments=True)
    command = words[1]
    methods = [w.split("=", 1)[1] for w in words if w.startswith("method=")]
    if command in ("train", "civ-corr") or any(m in TRAINED for m in methods):
        return "training"
    if command == "pretrain-encoder" or "bc" in methods:
        return "stage1"
    return "fast"


def run_lines(lines: list[str], cwd: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "WMCDT_RUNS_ROOT"}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    for line in lines:
        done = subprocess.run(line, shell=True, cwd=cwd, env=env, capture_output=True,
                              text=True, timeout=1800)
        assert done.returncode == 0, f"{line}\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
        assert "Traceback" not in done.stderr, f"{line}\n{done.stderr[-2000:]}"
    assert (cwd / "runs/report/report.md").is_file()


def test_the_quickstart_is_parsed_and_every_line_is_classified():
    lines = quickstart()
    kinds = [kind(line) for line in lines]
    assert len(lines) >= 15 and lines[-1].startswith("wmcdt report")
    assert kinds.count("fast") >= 4 and kinds.count("stage1") >= 3
    # what the issue asked of the PER and budget-sweep lines: a method that sends tokens
    for line in lines:
        if "channel.per" in line or " -m " in line and "budget=" in line:
            assert kind(line) == "stage1", line


def test_the_fast_quickstart_lines_run_as_written(tmp_path):
    run_lines([line for line in quickstart() if kind(line) == "fast"], tmp_path)


@pytest.mark.slow(minutes=5.5)
def test_the_stage1_quickstart_lines_run_as_written_and_reported(tmp_path):
    """The stage-1 lines, in order, then the report. Of the fast lines (the test above runs
    each) only the 30-obstacle one runs here again: the report's grouping line is about it."""
    lines = [line for line in quickstart() if kind(line) == "stage1" or
             kind(line) == "fast" and ("n_obstacles" in line or line.startswith("wmcdt report"))]
    run_lines(lines, tmp_path)
    report = (tmp_path / "runs/report/report.md").read_text()
    # the PER line is its own row: the report splits it off by experiment and channel (the
    # world.n_obstacles column is there because the random line flies a 30-obstacle world)
    assert "| bc | saliency_topk | 96 | eval | per10 | 60 | fixed_per |" in report
    assert "show them as columns: experiment_name, world.n_obstacles, channel.name." in report
