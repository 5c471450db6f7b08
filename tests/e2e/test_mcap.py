"""A run's run.mcap read back with the `mcap` reader: summary, indices, every channel
decoded against its schema, the derived channels against the stage log and statuses,
torn files."""

from __future__ import annotations

import json
import math
import signal
import time

import pytest

from shared.core.worldfile import load_world
from shared.tools.launch import sequences
from shared.wire.recording import RAW_PREFIX, counts, iter_messages, read
from shared.wire.stagelog import replay as read_stage_log
from shared.wire.supervise import Supervisor, free_ports, python_cmd
from tests.e2e.test_record_replay import TABLE1

pytest.importorskip("mcap")
pytest.importorskip("google.protobuf")

ROBOTS = (1, 2, 3)
PER_ROBOT = ("pose", "trail", "scan", "stats", "operators")
TOPICS = ({"/office", "/robots", "/tf", "/log", "/team"}
          | {f"/robot/{r}/{c}" for r in ROBOTS for c in PER_ROBOT})
_TYPES = {"integer": int, "number": (int, float), "string": str, "array": list}


def _derived(path):
    """{topic: [(log_time, decoded message)]} of the derived channels, and the schemas."""
    from shared.tools.sceneplot import decode

    out: dict[str, list] = {}
    schemas = {}
    _h, msgs = iter_messages(path)
    for m in msgs:
        if not m.topic.startswith(RAW_PREFIX):
            out.setdefault(m.topic, []).append((m.t_ns, decode(m)))
            schemas[m.topic] = m.schema
    return out, schemas


def _valid(obj: dict, schema) -> bool:
    """obj against a nashteam JSON schema (object of typed properties, all required)."""
    doc = json.loads(schema.data)
    props = doc["properties"]
    if set(obj) != set(doc["required"]) or set(obj) - set(props):
        return False
    for k, v in obj.items():
        t = props[k]
        if isinstance(v, bool) or not isinstance(v, _TYPES[t["type"]]):
            return False
        if t["type"] == "array" and not all(isinstance(x, _TYPES[t["items"]["type"]]) for x in v):
            return False
    return True


@pytest.mark.timeout(300)
def test_the_recording_has_its_summary_and_indices_and_kept_everything(paper_run):
    from mcap.reader import make_reader

    path = paper_run / "run.mcap"
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        scans = sum(1 for _ in reader.iter_messages(topics=["/robot/1/scan"]))
    stats = summary.statistics
    assert stats.message_count == sum(stats.channel_message_counts.values()) > 10_000
    assert set(stats.channel_message_counts) == set(summary.channels)  # no empty channel
    assert len(summary.chunk_indexes) >= 2
    assert all(ci.compression == "zstd" and ci.message_index_offsets
               for ci in summary.chunk_indexes)
    packed = sum(ci.compressed_size for ci in summary.chunk_indexes)
    assert sum(ci.uncompressed_size for ci in summary.chunk_indexes) > 2 * packed
    assert {m.name for m in summary.metadata_indexes} == {"nashteam", "nashteam.recorder"}
    by_topic = {c.topic: c for c in summary.channels.values()}
    assert scans == stats.channel_message_counts[by_topic["/robot/1/scan"].id] > 100
    assert TOPICS <= set(by_topic)
    for topic, ch in by_topic.items():
        schema = summary.schemas.get(ch.schema_id)
        if topic.startswith(RAW_PREFIX):
            assert ch.schema_id == 0 and ch.message_encoding == "msgpack"
            assert topic == f"{RAW_PREFIX}{ch.metadata['kind']}/{ch.metadata['key']}"
        elif ch.message_encoding == "protobuf":
            assert schema.encoding == "protobuf" and schema.name.startswith("foxglove.")
        else:
            assert ch.message_encoding == "json" and schema.encoding == "jsonschema"
    c = counts(path)
    raw = sum(n for i, n in stats.channel_message_counts.items()
              if summary.channels[i].topic.startswith(RAW_PREFIX))
    assert c["dropped_total"] == "0" and c["errors"] == "[]", c
    assert int(c["records"]) == raw and int(c["derived"]) == stats.message_count - raw


def _check_scene(obj, topic: str, w) -> None:
    inside = lambda p: -1e-6 <= p.x <= w.width + 1e-6 and -1e-6 <= p.y <= w.height + 1e-6  # noqa: E731
    ids = {e.id for e in obj.entities}
    if topic == "/office":
        assert ids == ({f"sector/{s.id}" for s in w.sectors} | {f"door/{d.id}" for d in w.doors}
                       | {"walls", "furniture"})
        for e in obj.entities:
            assert all(inside(c.pose.position) for c in [*e.cubes, *e.cylinders])
            assert all(0 <= c.color.a <= 1 for c in [*e.cubes, *e.cylinders])
    else:
        assert len(ids) == 1 and next(iter(ids)).split("/")[1] in {str(r) for r in ROBOTS}
        assert all(inside(c.pose.position) for e in obj.entities for c in e.cylinders)


@pytest.mark.timeout(300)
def test_every_message_of_every_channel_decodes_with_plausible_values(paper_run):
    import msgpack

    w = load_world("paper-office")
    rad = w.params.robot_diameter / 2
    inside = lambda p: 0 <= p.x <= w.width and 0 <= p.y <= w.height  # noqa: E731
    warnings: list[str] = []
    _h, msgs = iter_messages(paper_run / "run.mcap", warnings)
    for m in msgs:
        if m.topic.startswith(RAW_PREFIX):
            if m.metadata["kind"] in ("put", "reply"):
                assert isinstance(msgpack.unpackb(m.data, raw=False, strict_map_key=False), dict)
            else:
                assert m.data == b""
    assert warnings == []
    derived, schemas = _derived(paper_run / "run.mcap")
    assert set(derived) == TOPICS
    last_odo: dict[int, tuple[float, float]] = {}
    for topic, items in derived.items():
        for _t, obj in items:
            if topic in ("/office", "/robots"):
                _check_scene(obj, topic, w)
            elif topic.endswith("/pose"):
                assert obj.frame_id == "office" and inside(obj.pose.position)
                q = obj.pose.orientation
                assert math.isclose(q.z ** 2 + q.w ** 2, 1.0, abs_tol=1e-9)
            elif topic.endswith("/trail"):
                assert obj.poses and all(inside(p.position) for p in obj.poses)
            elif topic.endswith("/scan"):
                assert len(obj.ranges) == 8 and inside(obj.pose.position)
                assert all(rad - 1e-9 <= r <= 4.0 + rad + 1e-9 for r in obj.ranges)
                assert (obj.start_angle, obj.end_angle) == (0.0, pytest.approx(7 * math.pi / 4))
            elif topic == "/tf":
                assert obj.parent_frame_id == "office" and inside(obj.translation)
            elif topic == "/log":
                assert obj.message and obj.level in (2, 3)  # info, warning
            else:
                assert _valid(obj, schemas[topic]), (topic, obj)
                if topic.endswith("/stats"):
                    prev = last_odo.get(obj["robot"], (0.0, 0.0))
                    assert obj["distance"] >= prev[0] - 1e-9 and obj["energy"] >= prev[1] - 1e-9
                    last_odo[obj["robot"]] = (obj["distance"], obj["energy"])
                elif topic == "/team":
                    assert set(obj["visited"]) <= {s.id for s in w.sectors}
                    assert obj["visited_count"] <= obj["goal_count"] == len(w.goal)
    assert sorted(last_odo) == list(ROBOTS) and all(d > 1.0 for d, _ in last_odo.values())


@pytest.mark.timeout(300)
def test_operators_and_visited_from_the_recording_alone_equal_stage_log_and_statuses(paper_run):
    derived, _ = _derived(paper_run / "run.mcap")
    from_statuses = sequences(paper_run / "statuses.jsonl", list(ROBOTS))
    for r in ROBOTS:
        ops = derived[f"/robot/{r}/operators"][-1][1]["operators"]
        assert ops == from_statuses[r] == TABLE1[str(r)]
        logged = [m.message.split(": ", 1)[1].rsplit(" (stage", 1)[0]
                  for _t, m in derived["/log"] if m.message.startswith(f"robot {r}: ")]
        assert logged == ops
    log = read_stage_log(paper_run / "stages.log")
    stages = [x for x in log.records if x["type"] == "stage"]
    end = next(x for x in log.records if x["type"] == "end")
    team = [obj for _t, obj in derived["/team"]]
    seen = []
    for obj in team:
        if (obj["epoch"], obj["stage"], obj["reason"]) not in seen:
            seen.append((obj["epoch"], obj["stage"], obj["reason"]))
    assert seen == [(s["epoch"], s["stage"], s["reason"]) for s in stages]
    for s in stages:
        at = next(o for o in team if (o["epoch"], o["stage"]) == (s["epoch"], s["stage"]))
        assert set(at["visited"]) >= set(s["visited"])
    assert set(team[-1]["visited"]) == set(end["visited"]) == set(load_world("paper-office").goal)
    assert team[-1]["status"] == end["status"] == "complete"
    stage_lines = [m.message for _t, m in derived["/log"] if m.message.startswith("stage ")]
    assert [x.split()[1] for x in stage_lines] == [f"{s['epoch']}:{s['stage']}" for s in stages]


@pytest.mark.timeout(300)
def test_a_recording_cut_anywhere_opens_up_to_its_last_chunk_with_a_warning(paper_run, tmp_path):
    data = (paper_run / "run.mcap").read_bytes()
    whole = read(paper_run / "run.mcap").records
    lengths = []
    for frac in (0.3, 0.6, 0.9, 0.999):
        cut = tmp_path / f"cut{frac}.mcap"
        cut.write_bytes(data[: int(len(data) * frac)])
        rec = read(cut)
        assert any("truncated" in w for w in rec.warnings), rec.warnings
        assert rec.records == whole[:len(rec.records)] and rec.counts == {}
        derived, _ = _derived(cut)  # every derived message up to the cut decodes
        assert "/office" in derived
        lengths.append(len(rec.records))
    assert 0 < lengths[0] < lengths[1] < lengths[2] <= lengths[3] <= len(whole)


@pytest.mark.timeout(300)
def test_a_killed_recorder_leaves_a_file_that_opens_to_its_last_chunk(paper_run, tmp_path):
    (port,) = free_ports(1)
    ep = f"tcp/127.0.0.1:{port}"
    torn = tmp_path / "killed.mcap"
    with Supervisor(log_dir=tmp_path / "logs", cwd=tmp_path) as sup:
        rp = sup.start("replay", python_cmd("replay", str(paper_run / "run.mcap"), "--listen", ep,
                                            "--wait", "2", "--rate", "1"))
        rp.wait_ready(60)
        rec = sup.start("record", python_cmd("record", str(torn), "--connect", ep))
        rec.wait_ready(60)
        deadline = time.monotonic() + 60
        while torn.stat().st_size < 100_000 and time.monotonic() < deadline and rp.alive():
            time.sleep(0.2)
        rec.signal(signal.SIGKILL)
        assert rec.proc.wait(timeout=10) == -signal.SIGKILL
        sup.stop_all()
    got = read(torn)
    assert any("truncated" in w for w in got.warnings) and got.counts == {}
    assert len(got.records) > 200
    original = {(r.key, r.payload) for r in read(paper_run / "run.mcap").records if r.kind == "put"}
    assert {(r.key, r.payload) for r in got.records if r.kind == "put"} <= original
    derived, _ = _derived(torn)
    assert {"/office", "/robot/1/scan", "/robot/2/pose"} <= set(derived)
