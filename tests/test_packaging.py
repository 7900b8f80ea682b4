"""The built wheel works non-editably, from outside the checkout (configs ship in the wheel)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_listed_for_the_wheel():
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "packages"])
    found = {"wmcdt_cli." + p.parent.name for p in (ROOT / "wmcdt_cli").glob("*/__init__.py")}
    assert found | {"wmcdt_cli", "wmcdt_cli.conf"} == listed


@pytest.mark.slow
def test_wheel_runs_eval_from_another_directory(tmp_path):
    wheels, target, runs = tmp_path / "wheels", tmp_path / "site", tmp_path / "runs"
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "-w", str(wheels), str(ROOT)], check=True,
                   timeout=600, capture_output=True)
    (wheel,) = wheels.glob("wmcdt-*.whl")
    subprocess.run([*pip, "install", "--no-deps", "--target", str(target), str(wheel)],
                   check=True, timeout=300, capture_output=True)
    # PYTHONPATH puts the installed wheel ahead of the editable checkout.
    env = {**os.environ, "PYTHONPATH": str(target), "WMCDT_RUNS_ROOT": str(runs)}
    where = subprocess.run([sys.executable, "-c", "import wmcdt_cli; print(wmcdt_cli.__file__)"],
                           cwd="/", env=env, capture_output=True, text=True, check=True)
    assert where.stdout.strip().startswith(str(target))
    result = subprocess.run(
        [sys.executable, "-m", "wmcdt_cli", "eval", "--budget", "96", "--episodes", "1",
         "method=oracle"], cwd="/", env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert (runs / "default/oracle/budget=96/seed=0/eval-budget=96.mcap").is_file()
