"""Run log: fan-out, MCAP round trip, determinism and recovery of damaged files."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import orjson
import pytest
from mcap.reader import make_reader

from wmcdt_cli.runlog import (
    SCHEMA_VERSION,
    SCHEMAS,
    McapSink,
    MemorySink,
    RunLog,
    read_topics,
    reader,
)
from wmcdt_cli.runlog.schemas import NUM_TOKENS

REPO = Path(__file__).resolve().parents[1]
METADATA = {"config": {"yaml": "seed: 3\nbudget: 96\n"}, "versions": {"mcap": "1.6.0"}}


def step(episode: int, t: int) -> dict:
    """A realistic /step record, with the numpy types a training loop produces."""
    mask = (np.arange(NUM_TOKENS) % (t + 2) == 0).astype(np.uint8)
    return {
        "episode": episode,
        "t": t,
        "x": np.float64(1.5 + t),
        "y": np.float32(-2.25),
        "z": 10.0,
        "yaw": np.float64(0.125),
        "action": np.array([1.0, 0.5, -0.25]),
        "reward": -0.01 * t,
        "distance": np.float64(40.0 - t),
        "bits": np.int64(8 * int(mask.sum())),
        "mask": mask,
        "received": mask,
        "lost": np.zeros(NUM_TOKENS, np.int8),
        "codes": np.zeros(NUM_TOKENS, np.int64),
        "snr_db": None if t == 0 else 12.5,
        "per": None if t == 0 else 0.01,
        "los": None if t == 0 else bool(t % 2),
        "budget": 96,
        "terminated": False,
        "truncated": np.bool_(t == 4),
    }


def as_json(record: dict) -> dict:
    """What a record reads back as: numpy values become plain JSON numbers and lists."""
    return orjson.loads(orjson.dumps(record, option=orjson.OPT_SERIALIZE_NUMPY))


def episode_summary(episode: int) -> dict:
    return {"episode": episode, "mode": "eval", "method": "wmcdt", "budget": 96, "seed": 3,
            "return": np.float64(1.25), "success": True}  # fmt: skip


def write_run(path: Path, episodes: int, steps: int = 5, **sink_args) -> list[tuple[str, dict]]:
    written = []
    with McapSink(path, METADATA, **sink_args) as sink:
        for e in range(episodes):
            for topic, record in [("/step", step(e, t)) for t in range(steps)] + [
                ("/episode", episode_summary(e))
            ]:
                sink.write(topic, record)
                written.append((topic, record))
    return written


# -- fan-out -------------------------------------------------------------------------------


def test_runlog_fans_out_to_every_sink_and_closes_them():
    first, second = MemorySink(), MemorySink()
    record = {"episode": 0}
    with RunLog([first, second]) as log:
        log.write("/episode", record)
        record["episode"] = 1  # a caller reusing its dict must not rewrite history
    assert first.records == second.records == [("/episode", {"episode": 0})]
    assert first.closed and second.closed
    with pytest.raises(ValueError, match="closed"):
        log.write("/episode", record)


def test_runlog_closes_all_sinks_even_if_one_fails():
    class Broken(MemorySink):
        def close(self) -> None:
            raise OSError("disk gone")

    last = MemorySink()
    with pytest.raises(OSError, match="disk gone"):
        RunLog([Broken(), last]).close()
    assert last.closed


# -- schemas -------------------------------------------------------------------------------


def test_schemas_declare_units_and_version():
    assert set(SCHEMAS) == {"/step", "/episode"}
    for schema in SCHEMAS.values():
        assert schema["$comment"] == f"wmcdt log schema v{SCHEMA_VERSION}"
        assert schema["$schema"].endswith("2020-12/schema") and schema["title"]
        assert set(schema["required"]) == set(schema["properties"])
        assert all(field.get("description") for field in schema["properties"].values())
    assert set(step(0, 0)) == set(SCHEMAS["/step"]["required"])
    assert SCHEMAS["/step"]["properties"]["mask"]["maxItems"] == 32
    assert "m/s" in SCHEMAS["/step"]["properties"]["action"]["description"]


# -- round trip ----------------------------------------------------------------------------


def test_round_trip_records_and_metadata(tmp_path):
    path = tmp_path / "run.mcap"
    written = write_run(path, episodes=2)
    log = read_topics(path, ["/step", "/episode"])
    assert log.complete and log.problem is None
    assert log.metadata == METADATA
    for topic in ("/step", "/episode"):
        assert log.records[topic] == [as_json(r) for t, r in written if t == topic]
    first = log.records["/step"][0]
    assert first["mask"][:3] == [1, 0, 1] and first["snr_db"] is None
    assert first["y"] == -2.25 and first["truncated"] is False


def test_finished_file_takes_the_indexed_path(tmp_path, monkeypatch):
    path = tmp_path / "run.mcap"
    write_run(path, episodes=2)

    def linear_read(*args):
        raise AssertionError("a finished file must not need the linear recovery read")

    monkeypatch.setattr(reader, "_recover", linear_read)
    assert len(read_topics(path, ["/episode"]).records["/episode"]) == 2


def test_channels_carry_json_schemas(tmp_path):
    path = tmp_path / "run.mcap"
    with McapSink(path) as sink:
        sink.write("/episode", episode_summary(0))
        sink.write("/train", {"loss": 0.5})
    with path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    schemas = {summary.channels[c].topic: summary.schemas[summary.channels[c].schema_id]
               for c in summary.channels}  # fmt: skip
    assert {c.message_encoding for c in summary.channels.values()} == {"json"}
    assert {s.encoding for s in schemas.values()} == {"jsonschema"}
    assert orjson.loads(schemas["/episode"].data) == SCHEMAS["/episode"]
    assert orjson.loads(schemas["/train"].data) == {"type": "object"}
    assert read_topics(path, ["/train"]).records == {"/train": [{"loss": 0.5}]}


def test_refuses_to_overwrite(tmp_path):
    path = tmp_path / "run.mcap"
    path.write_bytes(b"keep me")
    with pytest.raises(FileExistsError):
        McapSink(path)
    assert path.read_bytes() == b"keep me"


def test_metadata_must_be_strings(tmp_path):
    with pytest.raises(TypeError, match="config"):
        McapSink(tmp_path / "run.mcap", {"config": {"seed": 3}})  # type: ignore[dict-item]
    assert not (tmp_path / "run.mcap").exists()


def test_same_records_give_identical_bytes(tmp_path):
    write_run(tmp_path / "a.mcap", episodes=3)
    write_run(tmp_path / "b.mcap", episodes=3)
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()


def test_log_time_comes_from_clock_or_counter(tmp_path):
    ticks = iter(range(5_000, 10**9, 5_000))
    write_run(tmp_path / "clock.mcap", episodes=1, clock=lambda: next(ticks))
    write_run(tmp_path / "counter.mcap", episodes=1)

    def log_times(name: str) -> list[int]:
        with (tmp_path / name).open("rb") as stream:
            return [m.log_time for _, _, m in make_reader(stream).iter_messages()]

    assert log_times("clock.mcap") == [5_000 * k for k in range(1, 7)]
    assert log_times("counter.mcap") == [1_000 * k for k in range(6)]


# -- damaged files -------------------------------------------------------------------------

KILLED_WRITER = """
import os, signal, sys
import numpy as np
sys.path.insert(0, sys.argv[2])  # the repository, in case wmcdt is not installed
from wmcdt_cli.runlog import McapSink
sink = McapSink(sys.argv[1], {"config": {"yaml": "seed: 3"}})
for e in range(int(sys.argv[3])):
    for t in range(5):
        sink.write("/step", {"episode": e, "t": t, "mask": np.ones(32, np.uint8)})
    sink.write("/episode", {"episode": e, "return": np.float64(1.5)})
sink.write("/step", {"episode": 99, "t": 0})  # the open episode: lost with the process
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_killed_writer_keeps_complete_episodes(tmp_path):
    path = tmp_path / "eval-budget=96.mcap"
    args = [sys.executable, "-c", KILLED_WRITER, str(path), str(REPO), "3"]
    assert subprocess.run(args, cwd=REPO).returncode == -signal.SIGKILL
    log = read_topics(path, ["/step", "/episode"])
    assert not log.complete
    assert [r["episode"] for r in log.records["/episode"]] == [0, 1, 2]
    assert len(log.records["/step"]) == 3 * 5
    assert log.metadata == {"config": {"yaml": "seed: 3"}}
    assert "eval-budget=96.mcap" in log.problem and "after 3 complete episodes" in log.problem


def test_open_file_is_readable_up_to_the_last_episode(tmp_path):
    path = tmp_path / "running.mcap"
    sink = McapSink(path, METADATA)
    sink.write("/episode", episode_summary(0))
    sink.write("/step", step(1, 0))
    log = read_topics(path, ["/episode"])
    sink.close()
    assert not log.complete and log.records["/episode"] == [as_json(episode_summary(0))]
    assert "still running" in log.problem


@pytest.mark.parametrize(
    ("content", "reason"),
    [(b"", "empty file"), (b"PK\x03\x04 not a log" * 50, "not an MCAP file")],
)
def test_foreign_files_are_reported_not_raised(tmp_path, content, reason):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    log = read_topics(path, ["/episode"])
    assert log == read_topics(path, ["/episode"])  # no state, no exception
    assert not log.complete and log.records == {"/episode": []}
    assert log.problem == f"{path}: {reason}; nothing read"


def test_damaged_chunk_keeps_what_precedes_it(tmp_path):
    path = tmp_path / "run.mcap"
    write_run(path, episodes=3)
    with path.open("rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    # Chunks alternate /step, /episode; flip the last bytes of episode 1's compressed data,
    # which either breaks zstd or the chunk CRC.
    end = chunks[3].chunk_start_offset + chunks[3].chunk_length
    data = bytearray(path.read_bytes())
    data[end - 4 : end] = bytes(b ^ 0xFF for b in data[end - 4 : end])
    path.write_bytes(bytes(data))
    log = read_topics(path, ["/episode"])
    assert not log.complete
    assert log.records["/episode"] == [as_json(episode_summary(0))]
    assert log.problem.startswith(f"{path}: damaged after 1 complete episode (")
