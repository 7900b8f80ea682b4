"""The run log: one write method, fanned out to any number of sinks."""

from __future__ import annotations

from collections.abc import Iterable
from types import TracebackType
from typing import Any, Protocol


class Sink(Protocol):
    """Anything that accepts records; the run log owns it and closes it."""

    def write(self, topic: str, record: dict[str, Any]) -> None: ...

    def close(self) -> None: ...


class RunLog:
    """Fan-out of records to sinks: ``write(topic, record)`` and ``close()``, nothing else.

    Training code holds one of these and never knows which sinks are behind it, so a test
    can swap the MCAP file for a :class:`MemorySink` without touching the loop.
    """

    def __init__(self, sinks: Iterable[Sink]) -> None:
        self._sinks = list(sinks)
        self._closed = False

    def write(self, topic: str, record: dict[str, Any]) -> None:
        """Send ``record`` on ``topic`` to every sink, in the order they were given."""
        if self._closed:
            raise ValueError("write to a closed RunLog")
        for sink in self._sinks:
            sink.write(topic, record)

    def close(self) -> None:
        """Close every sink, even if one fails; re-raise the first failure. Idempotent."""
        if self._closed:
            return
        self._closed = True
        first_error: BaseException | None = None
        for sink in self._sinks:
            try:
                sink.close()
            except BaseException as error:  # the remaining sinks must still close
                first_error = first_error or error
        if first_error is not None:
            raise first_error

    def __enter__(self) -> RunLog:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class MemorySink:
    """Keeps every record in ``records`` as ``(topic, record)``; for tests."""

    def __init__(self) -> None:
        self.records: list[tuple[str, dict[str, Any]]] = []
        self.closed = False

    def write(self, topic: str, record: dict[str, Any]) -> None:
        """Store a shallow copy, because callers may reuse the dict like the file sink allows."""
        self.records.append((topic, dict(record)))

    def close(self) -> None:
        """Mark the sink closed; the records stay readable."""
        self.closed = True
