"""Find run logs and read, in one pass per file, everything the report needs from them."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import polars as pl
import yaml

from wmcdt_cli.runlog import EPISODE_TOPIC, SCHEMAS, read_topics

REPORT_DIR = "report"

# Column types follow the /episode schema: JSON cannot tell 1.0 from 1, and a NaN return is
# logged as null, so inference alone could make a float column Int64 or Null.
_POLARS_TYPES = {
    "integer": pl.Int64(),
    "number": pl.Float64(),
    "string": pl.String(),
    "boolean": pl.Boolean(),
}
EPISODE_COLUMNS: dict[str, pl.DataType] = {
    name: _POLARS_TYPES[field["type"]]
    for name, field in SCHEMAS[EPISODE_TOPIC]["properties"].items()
}


def find_logs(paths: Iterable[Path]) -> list[Path]:
    """Return the ``.mcap`` files named by ``paths``, sorted and without duplicates.

    A file is taken as given; a directory is scanned recursively, skipping any ``report/``
    directory below it (reports are written there) and hidden directories (runs that
    ``wmcdt train --force`` moved aside).
    """
    found: set[Path] = set()
    for path in map(Path, paths):
        if path.is_dir():
            found.update(
                log
                for log in path.rglob("*.mcap")
                if log.is_file() and not any(
                    part == REPORT_DIR or part.startswith(".")
                    for part in log.relative_to(path).parts[:-1])
            )
        else:
            found.add(path)
    return sorted(found)


TRAIN_TOPIC, CIV_TOPIC = "/train", "/civ"
REPORT_TOPICS = (EPISODE_TOPIC, TRAIN_TOPIC, CIV_TOPIC)


@dataclass(frozen=True)
class Logs:
    """What the report reads, from the complete files only, each file read once.

    ``episodes`` and ``civ`` carry a ``file`` column; ``train`` and ``configs`` are keyed by
    file (``configs``: the resolved config stored in the file's metadata, ``{}`` if none).
    ``problems`` names every file that was left out and why.
    """

    files: list[Path]
    episodes: pl.DataFrame
    train: dict[Path, list[dict]]
    civ: pl.DataFrame
    configs: dict[Path, dict]
    problems: list[str]


def _config(metadata: dict) -> dict:
    text = metadata.get("config", {}).get("yaml")
    try:
        config = yaml.safe_load(text) if text else {}
    except yaml.YAMLError:
        return {}
    return config if isinstance(config, dict) else {}


def load_logs(files: Iterable[Path]) -> Logs:
    """Read ``/episode``, ``/train``, ``/civ`` and the stored config of every file.

    A truncated or damaged file is named in ``problems`` and skipped as a whole: a run still
    being written, or killed, must not mix part of itself into the tables.
    """
    files = list(files)
    episodes, civ, problems = [], [], []
    train: dict[Path, list[dict]] = {}
    configs: dict[Path, dict] = {}
    for file in files:
        log = read_topics(file, REPORT_TOPICS)
        if not log.complete:
            problems.append(f"{log.problem}; skipped, none of its records are used")
            continue
        episodes.extend({**r, "file": str(file)} for r in log.records[EPISODE_TOPIC])
        civ.extend({**r, "file": str(file)} for r in log.records[CIV_TOPIC])
        if log.records[TRAIN_TOPIC]:
            train[file] = log.records[TRAIN_TOPIC]
        configs[file] = _config(log.metadata)
    return Logs(files, _frame(episodes), train, pl.DataFrame(civ) if civ else pl.DataFrame(),
                configs, problems)


def load_episodes(files: Iterable[Path]) -> tuple[pl.DataFrame, list[str]]:
    """Every ``/episode`` record of the complete ``files`` (with a ``file`` column), and one
    line per file skipped as truncated or damaged (:func:`load_logs`)."""
    logs = load_logs(files)
    return logs.episodes, logs.problems


def _frame(rows: list[dict]) -> pl.DataFrame:
    schema = {**EPISODE_COLUMNS, "file": pl.String()}
    if not rows:
        return pl.DataFrame(schema=schema)
    try:
        frame = pl.from_dicts(rows, schema_overrides=schema, infer_schema_length=None)
    except (pl.exceptions.PolarsError, TypeError, ValueError):
        # Extra fields are free-form (additionalProperties); if two files disagree on one's
        # type, drop the extras rather than the report.
        rows = [{name: row.get(name) for name in schema} for row in rows]
        frame = pl.from_dicts(rows, schema=schema)
    missing = [
        pl.lit(None, dtype).alias(name) for name, dtype in schema.items() if name not in frame
    ]
    return frame.with_columns(missing) if missing else frame
