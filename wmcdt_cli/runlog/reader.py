"""Read run logs back: the indexed path for finished files, recovery for damaged ones."""

from __future__ import annotations

import io
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import orjson
from mcap.exceptions import EndOfFile
from mcap.reader import SeekingReader
from mcap.records import Channel, Footer, Message, Metadata
from mcap.stream_reader import StreamReader

from wmcdt_cli.runlog.schemas import EPISODE_TOPIC

_MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class LogRead:
    """What could be read from one log file.

    Attributes:
        records: topic -> decoded records in file order, one key per requested topic.
        metadata: MCAP metadata records, name -> {key: value}.
        complete: the file was finished (summary and footer present) and read without error.
        problem: one line for a human when ``complete`` is false, else None.
    """

    records: dict[str, list[dict[str, Any]]]
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = True
    problem: str | None = None


def read_topics(path: str | Path, topics: Iterable[str] | None = None) -> LogRead:
    """Read every record of ``topics`` (all topics if None) and the metadata of one file.

    Never raises for a damaged file: an empty, foreign or truncated file gives
    ``complete=False`` and a ``problem`` line, with whatever whole chunks could be recovered.
    """
    path = Path(path)
    wanted = None if topics is None else frozenset(topics)
    try:
        with path.open("rb") as stream:
            head = stream.read(len(_MAGIC))
            if head != _MAGIC:
                return _unreadable(path, wanted, "empty file" if not head else "not an MCAP file")
            # Only a finished file ends in the magic; anything else was cut off mid-write.
            stream.seek(-len(_MAGIC), io.SEEK_END)
            finished = stream.tell() > len(_MAGIC) and stream.read() == _MAGIC
            stream.seek(0)
            indexed = _read_indexed(stream, wanted) if finished else None
            if indexed is not None:
                return indexed
            stream.seek(0)
            return _recover(path, stream, wanted, finished)
    except OSError as error:
        return _unreadable(path, wanted, f"cannot open ({error.strerror or error})")


def _read_indexed(stream: Any, wanted: frozenset[str] | None) -> LogRead | None:
    """Fast path through the summary; None when the file has none or it does not hold up.

    Chunk CRCs are checked: a report must not reduce silently flipped bits.
    """
    try:
        reader = SeekingReader(stream, validate_crcs=True)
        if reader.get_summary() is None:
            return None
        records = _empty_records(wanted)
        for _, channel, message in reader.iter_messages(topics=wanted, log_time_order=False):
            records.setdefault(channel.topic, []).append(orjson.loads(message.data))
        metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
    # A killed writer leaves bytes where the footer should be, and damaged bytes surface as
    # mcap, struct, zstd or JSON errors alike; any of them means "read it linearly instead".
    except Exception:
        return None
    return LogRead(records=records, metadata=metadata)


def _recover(path: Path, stream: Any, wanted: frozenset[str] | None, finished: bool) -> LogRead:
    """Read records in file order until the data stops; keep every whole chunk."""
    records = _empty_records(wanted)
    metadata: dict[str, dict[str, str]] = {}
    channels: dict[int, Channel] = {}
    episodes = 0
    try:
        for record in StreamReader(
            stream, validate_crcs=True, record_size_limit=_size_limit(path)
        ).records:
            if isinstance(record, Message):
                topic = channels[record.channel_id].topic
                episodes += topic == EPISODE_TOPIC
                if wanted is None or topic in wanted:
                    records.setdefault(topic, []).append(orjson.loads(record.data))
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Metadata):
                metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Footer):
                return LogRead(records=records, metadata=metadata)
        error: Exception = EndOfFile()
    except Exception as caught:  # as in _read_indexed: report damage, never raise
        error = caught
    return LogRead(records, metadata, complete=False, problem=_why(path, episodes, error, finished))


def _why(path: Path, episodes: int, error: Exception, finished: bool) -> str:
    kept = f"after {episodes} complete episode{'s' if episodes != 1 else ''}"
    if not finished:
        cause = "writer was killed or is still running"
        return f"{path}: truncated {kept} ({cause}); the rest was recovered"
    detail = f"{type(error).__name__}: {error}".rstrip(": ")
    return f"{path}: damaged {kept} ({detail}); the records before the damage were kept"


def _unreadable(path: Path, wanted: frozenset[str] | None, reason: str) -> LogRead:
    problem = f"{path}: {reason}; nothing read"
    return LogRead(_empty_records(wanted), complete=False, problem=problem)


def _empty_records(wanted: frozenset[str] | None) -> dict[str, list[dict[str, Any]]]:
    return {} if wanted is None else {topic: [] for topic in sorted(wanted)}


def _size_limit(path: Path) -> int:
    # A garbage length field must not make the reader allocate more than the file holds.
    return max(path.stat().st_size, 1)
