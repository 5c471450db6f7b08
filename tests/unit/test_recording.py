"""The MCAP recording format (shared.wire.recording), without processes."""

from __future__ import annotations

import json

import pytest

from shared.wire.recording import (COUNTS_NAME, Derived, Header, Record, RecordingError, Schema,
                                   Writer, counts, iter_messages, read)
from tests.imports import modules_after

pytest.importorskip("mcap")

HEADER = Header(team="t1", keyexpr="nashteam/t1/**", started_ns=7, world="paper-office",
                meta={"robots": [1]})


def _write(path, n=5, flush_s=1.0, derive=None):
    with Writer(path, HEADER, flush_s=flush_s, derive=derive) as w:
        for i in range(n):
            w.write(Record(1000 + i, f"nashteam/t1/agent/1/k{i}", "put", bytes([i]) * i))
        w.write(Record(2000, "nashteam/t1/alive/agent/1", "alive", b""))
        w.write(Record(2001, "nashteam/t1/state", "reply", b"\x80"))
        w.write(Record(2002, "nashteam/t1/agent/1/k0", "delete", b""))
    return w


def test_recording_round_trips_header_and_records(tmp_path):
    p = tmp_path / "a.mcap"
    _write(p)
    rec = read(p)
    assert rec.warnings == []
    assert rec.header == HEADER
    assert [r.t_ns for r in rec.records] == [1000, 1001, 1002, 1003, 1004, 2000, 2001, 2002]
    assert rec.records[3] == Record(1003, "nashteam/t1/agent/1/k3", "put", b"\x03\x03\x03")
    assert [r.kind for r in rec.records[-3:]] == ["alive", "reply", "delete"]
    assert rec.counts["records"] == "8" and rec.counts["dropped_total"] == "0"


def test_the_file_is_chunked_indexed_and_compressed_with_raw_channels_per_kind_and_key(tmp_path):
    from mcap.reader import make_reader

    p = tmp_path / "a.mcap"
    _write(p, flush_s=0.0)
    with open(p, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count == 8
    assert len(summary.chunk_indexes) >= 8
    assert all(ci.compression == "zstd" and ci.message_index_offsets
               for ci in summary.chunk_indexes)
    topics = {c.topic: c for c in summary.channels.values()}
    put = topics["/zenoh/put/nashteam/t1/agent/1/k3"]
    assert put.metadata == {"kind": "put", "key": "nashteam/t1/agent/1/k3"}
    assert put.message_encoding == "msgpack" and put.schema_id == 0
    assert "/zenoh/delete/nashteam/t1/agent/1/k0" in topics
    assert {m.name for m in summary.metadata_indexes} == {"nashteam", COUNTS_NAME}


def test_a_torn_file_opens_up_to_its_last_complete_chunk_with_a_warning(tmp_path):
    p = tmp_path / "a.mcap"
    _write(p, flush_s=0.0)  # one chunk per record
    data = p.read_bytes()
    whole = read(p).records
    seen = set()
    for cut in range(len(data) - 1, 300, -7):
        p.write_bytes(data[:cut])
        try:
            rec = read(p)
        except RecordingError:
            continue  # cut inside the header
        assert rec.records == whole[:len(rec.records)]
        assert any("truncated" in w for w in rec.warnings)
        assert rec.counts == {}  # a torn file has no summary
        seen.add(len(rec.records))
    assert len(seen) > 4  # prefixes of several lengths were recovered
    assert max(seen) == len(whole)  # a file torn in its summary keeps every record


def test_a_corrupt_chunk_ends_the_read(tmp_path):
    from mcap.reader import make_reader

    p = tmp_path / "a.mcap"
    _write(p, flush_s=0.0)
    with open(p, "rb") as f:
        last = make_reader(f).get_summary().chunk_indexes[-1]
    data = bytearray(p.read_bytes())
    data[last.chunk_start_offset + last.chunk_length - 3] ^= 0xFF
    p.write_bytes(bytes(data))
    rec = read(p)
    assert len(rec.records) == 7 and "damaged" in rec.warnings[0]


def test_not_a_recording_is_refused(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"hello world, not a recording")
    with pytest.raises(RecordingError, match="not an MCAP"):
        read(p)
    with pytest.raises(RecordingError, match="cannot be read"):
        read(tmp_path / "missing.mcap")
    old = tmp_path / "old.rec"  # the nashteam-rec format of before: not read any more
    old.write_bytes(b"\x00\x00\x00\x10\x12\x34\x56\x78" + b"\x81\xa6format\xacnashteam-rec")
    with pytest.raises(RecordingError, match="not an MCAP.*old nashteam-rec format"):
        read(old)


def test_derived_messages_are_written_and_a_failing_derive_is_counted_not_raised(tmp_path):
    schema = Schema("nashteam.Test", "jsonschema", b'{"type": "object"}')

    def derive(rec):
        if rec.kind == "alive":
            raise ValueError("boom")
        return [Derived("/test", schema, "json", rec.t_ns, json.dumps({"t": rec.t_ns}).encode())]

    p = tmp_path / "a.mcap"
    w = _write(p, derive=derive)
    assert w.derived == 7 and dict(w.dropped) == {"derive failed (ValueError)": 1}
    w.write(Record(3000, "nashteam/t1/late", "put", b""))  # after close
    c = counts(p)
    assert c["dropped_total"] == "1" and "boom" in c["errors"]
    _, msgs = iter_messages(p)
    test = [m for m in msgs if m.topic == "/test"]
    assert len(test) == 7 and test[0].schema == schema and test[0].encoding == "json"
    assert json.loads(test[0].data) == {"t": 1000}
    assert w.dropped["written after close"] == 1
    assert len(read(p).records) == 8  # the raw records are all there


def test_a_process_that_does_not_record_imports_neither_mcap_nor_foxglove():
    mods = modules_after(
        "import agent.node, coordinator.node, worldsim.engine, shared.cli\n"
        "import shared.commands.agent, shared.commands.coordinator, shared.commands.worldsim\n"
        "import shared.commands.inspect, shared.commands.plan, shared.commands.run\n"
        "import shared.tools.launch, shared.wire.recording, shared.tools.scene\n")
    bad = sorted(m for m in mods if m.split(".")[0] in
                 ("mcap", "foxglove", "google", "zstandard", "lz4"))
    assert bad == []


def test_a_status_before_the_first_stage_makes_no_team_message_of_stage_zero():
    """The recorder can get an agent's status of stage 1 before stage 1 itself (different
    links): /team follows the stages, so that status adds its visited set silently."""
    from shared.core.worldfile import load_world
    from shared.tools.scene import Scene
    from shared.wire.messages import Status, encode

    w = load_world("paper-office")
    scene = Scene("t1", w, "paper-office")
    st = Status("1", 1, 1, 1, "s1", "W()", "d", "s", (w.goal[0],), "run", 0.0, 0.0, 0.1)
    out = scene.take(Record(1000, "nashteam/t1/agent/1/status", "put", encode(st)))
    assert not [d for d in out if d.topic == "/team"]
    assert w.goal[0] in scene.visited
