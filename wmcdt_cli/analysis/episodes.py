"""Find run logs and load their ``/episode`` records into one DataFrame."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import polars as pl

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
    directory below it, since that is where reports are written.
    """
    found: set[Path] = set()
    for path in map(Path, paths):
        if path.is_dir():
            found.update(
                log
                for log in path.rglob("*.mcap")
                if log.is_file() and REPORT_DIR not in log.relative_to(path).parts[:-1]
            )
        else:
            found.add(path)
    return sorted(found)


def load_episodes(files: Iterable[Path]) -> tuple[pl.DataFrame, list[str]]:
    """Read every ``/episode`` record of ``files`` into one DataFrame with a ``file`` column.

    Damaged or truncated files still contribute what could be recovered; each one adds a
    line to the returned problems instead of stopping the reduction.
    """
    rows: list[dict] = []
    problems: list[str] = []
    for file in files:
        log = read_topics(file, [EPISODE_TOPIC])
        if log.problem is not None:
            problems.append(log.problem)
        rows.extend({**record, "file": str(file)} for record in log.records[EPISODE_TOPIC])
    return _frame(rows), problems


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
