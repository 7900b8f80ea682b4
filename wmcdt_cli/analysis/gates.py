"""Runs whose learned gate never trained, found from their ``/train`` records alone.

A learned selector's rows mean "the gate this method trained" only if it trained: a run whose
gate start lay past its last env step sends TopM of the gate's initial scores, as many tokens
as fit the budget in a fixed order, and its "civ" row would then be a fixed-TopK row under
another name (issue 17: every WM-CDT job at ``scale=laptop`` once was). WM-CDT and MBPO log
``selector/gate_steps``, the gate steps taken so far, in every ``/train`` update record
(docs/logs.md); a log from before that counter counts as trained if any record holds a
``selector/*`` metric, which those learners logged only from their first gate step on. The
on-policy methods' gates learn with the policy from step ``gate_start_steps`` and keep no such
count, so they are not judged here.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import polars as pl

# The selectors that are a trained gate (selection.LEARNED and the baselines' ``policy``),
# spelled out: the report imports no training code.
LEARNED_GATES = frozenset({"civ", "no_civ", "myopic_voi", "no_per_bit", "no_reverse_pruning",
                           "policy"})
COUNTING_METHODS = frozenset({"wmcdt", "mbpo"})  # their /train records show gate steps
UNTRAINED = " (untrained gate)"


@dataclass(frozen=True)
class UntrainedGate:
    """A run directory whose gate took no step: what its records say about why."""

    run_dir: Path
    method: str
    selector: str
    env_steps: int  # the last env step of its /train records
    gate_start: int | None  # the env step its gate would have started at (None: not logged)

    def warning(self) -> str:
        start = ("" if self.gate_start is None
                 else f" (its gate starts at env step {self.gate_start})")
        return (f"{self.run_dir}: the {self.method} gate never trained in {self.env_steps} env "
                f"steps{start}, so its rows are labelled '{self.selector}{UNTRAINED}'; train "
                f"with method.gate_start_steps (or method.gate_start_fraction) below "
                f"train.env_steps")


def gate_steps(records: list[dict]) -> int:
    """The gate steps shown by a run's ``/train`` records (module docstring)."""
    counts = [r["selector/gate_steps"] for r in records
              if isinstance(r.get("selector/gate_steps"), int | float)]
    if counts:
        return int(max(counts))
    return int(any(key.startswith("selector/") for r in records for key in r))


def untrained_gates(train: dict[Path, list[dict]],
                    configs: dict[Path, dict]) -> list[UntrainedGate]:
    """Every run directory (the training logs' folder) of WM-CDT or MBPO with a learned
    selector whose ``/train`` records show no gate step."""
    runs: dict[Path, list[Path]] = defaultdict(list)
    for file in train:
        runs[Path(file).parent].append(Path(file))
    found = []
    for run_dir, files in sorted(runs.items()):
        config = next((configs.get(f) for f in files if configs.get(f)), {}) or {}
        method = str((config.get("method") or {}).get("name", ""))
        selector = str((config.get("selector") or {}).get("name", ""))
        if method not in COUNTING_METHODS or selector not in LEARNED_GATES:
            continue
        records = [r for f in sorted(files) for r in train[f]]
        if gate_steps(records) == 0:
            starts = [r["selector/gate_start"] for r in records if "selector/gate_start" in r]
            steps = max((int(r.get("env_steps") or 0) for r in records), default=0)
            found.append(UntrainedGate(run_dir, method, selector, steps,
                                       int(starts[-1]) if starts else None))
    return found


def flag_untrained(episodes: pl.DataFrame, untrained: list[UntrainedGate]) -> pl.DataFrame:
    """``episodes`` with the selector of every learned-gate row from an untrained run's
    directory renamed ``<selector> (untrained gate)`` (rows of other selectors, e.g. the
    same model evaluated with ``selector=random``, keep theirs)."""
    if not untrained or episodes.height == 0:
        return episodes
    dirs = [str(u.run_dir) for u in untrained]
    in_run = pl.col("file").map_elements(lambda f: str(Path(f).parent) in dirs,
                                         return_dtype=pl.Boolean)
    flagged = in_run & pl.col("selector").is_in(list(LEARNED_GATES))
    return episodes.with_columns(
        pl.when(flagged).then(pl.col("selector") + UNTRAINED).otherwise(pl.col("selector"))
        .alias("selector"))
