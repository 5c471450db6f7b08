"""Recordings of a team's Zenoh traffic as MCAP files (https://mcap.dev).

A recording holds two layers in one chunked, indexed, zstd-compressed MCAP file:

- **raw** (what nashteam reads back): every sample as received, lossless. One schemaless
  channel per (kind, key), topic `/zenoh/<kind>/<key>`, message encoding `msgpack`,
  channel metadata `{"kind": kind, "key": key}`; the message data is the sample's payload
  bytes exactly as they were on the wire (b"" for `delete`, `alive`, `gone`), its
  log_time the unix time in ns at which the recorder received it, its sequence the
  record's index in the file. `kind` is `put` | `delete` (publications), `reply` (a state
  queryable's answer, polled by the recorder), `alive` | `gone` (a liveliness token
  appeared / vanished).
- **derived** (what Foxglove, rerun or `mcap` tools show): channels a `derive` function
  computes from each raw record (shared.tools.scene: the office as a scene, poses, laser
  scans, logs, plots), written through `Writer.write_derived`.

A metadata record `nashteam` comes first: `format` ("nashteam-mcap"), `version` ("2"),
`team`, `keyexpr`, `started_ns`, `world` (a world name or path, "" when unknown), `meta`
(JSON). On close, a metadata record `nashteam.recorder` counts what was written and what
could not be kept (`dropped`, by reason, JSON; `dropped_total`), so a recording never loses
anything silently.

Chunks are closed at most every `flush_s` seconds, so a writer that is killed loses at
most that much: a torn file (no summary) is read up to its last complete chunk with a
warning, never an exception. Files of the old `nashteam-rec` format are not read.
"""

from __future__ import annotations

import json
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Callable, Iterable, Iterator

__all__ = ["FORMAT", "VERSION", "KINDS", "RAW_PREFIX", "RAW_ENCODING", "Record", "Header",
           "Schema", "Derived", "Message", "RecordingError", "Writer", "Recording", "read",
           "iter_records", "iter_messages", "counts", "Recorder"]

FORMAT = "nashteam-mcap"
VERSION = 2
KINDS = ("put", "delete", "reply", "alive", "gone")
RAW_PREFIX = "/zenoh/"
RAW_ENCODING = "msgpack"
_HEADER_NAME = "nashteam"
COUNTS_NAME = "nashteam.recorder"
_MAX_RECORD = 256 << 20


class RecordingError(Exception):
    """A file that is not a readable recording."""


@dataclass(frozen=True, slots=True)
class Record:
    """One recorded sample."""

    t_ns: int
    key: str
    kind: str
    payload: bytes


@dataclass(frozen=True, slots=True)
class Header:
    team: str
    keyexpr: str
    started_ns: int
    world: str = ""
    meta: dict = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Schema:
    """An MCAP schema: `name` (e.g. foxglove.SceneUpdate), `encoding` (protobuf,
    jsonschema), `data` (a FileDescriptorSet, a JSON schema)."""

    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True, slots=True)
class Derived:
    """One message of a derived channel: its topic, schema, message encoding, log time and
    encoded bytes."""

    topic: str
    schema: Schema
    encoding: str
    t_ns: int
    data: bytes


Derive = Callable[[Record], Iterable[Derived]]


class Writer:
    """Writes a recording: raw records and derived messages; thread-safe; closes a chunk at
    most every `flush_s` seconds. `derive(record)`, if given, is called for each raw record
    and what it returns is written too; its failures are counted, never raised."""

    def __init__(self, path: str | Path, header: Header, flush_s: float = 1.0,
                 derive: Derive | None = None, chunk_size: int = 1 << 20):
        from mcap.writer import CompressionType, IndexType
        from mcap.writer import Writer as McapWriter

        self.path = Path(path)
        self._f: BinaryIO = open(self.path, "wb")
        self._w = McapWriter(self._f, chunk_size=chunk_size, compression=CompressionType.ZSTD,
                             index_types=IndexType.ALL)
        self._lock = threading.Lock()
        self._flush_s = flush_s
        self._flushed = time.monotonic()
        self._derive = derive
        self._channels: dict[tuple[str, str], int] = {}
        self._schemas: dict[Schema, int] = {}
        self.count = 0  # raw records written
        self.derived = 0  # derived messages written
        self.dropped: Counter[str] = Counter()  # what could not be kept, by reason
        self.errors: list[str] = []  # the first few reasons, for the file's metadata
        self._w.start(profile="", library="nashteam")
        self._w.add_metadata(_HEADER_NAME, {
            "format": FORMAT, "version": str(VERSION), "team": header.team,
            "keyexpr": header.keyexpr, "started_ns": str(header.started_ns),
            "world": header.world, "meta": json.dumps(dict(header.meta), sort_keys=True)})
        self.flush()

    def write(self, rec: Record) -> None:
        """Write one raw record, then what `derive` makes of it."""
        with self._lock:
            if self._f.closed:
                self._drop("written after close", rec.key)
                return
            try:
                ch = self._raw_channel(rec.kind, rec.key)
                self._w.add_message(ch, rec.t_ns, bytes(rec.payload), rec.t_ns,
                                    self.count & 0xFFFFFFFF)
                self.count += 1
            except Exception as e:  # an I/O error: counted in the file, not raised
                self._drop(f"raw write failed ({type(e).__name__})", f"{rec.key}: {e}")
            self._derived_of(rec)
            self._maybe_flush()

    def write_derived(self, msg: Derived) -> None:
        """Write one derived message (its channel and schema are registered on first use)."""
        with self._lock:
            if self._f.closed:
                self._drop("written after close", msg.topic)
                return
            self._put_derived(msg)
            self._maybe_flush()

    def _derived_of(self, rec: Record) -> None:
        if self._derive is None:
            return
        try:
            out = list(self._derive(rec))
        except Exception as e:  # a bug or an odd sample: the raw record is kept anyway
            self._drop(f"derive failed ({type(e).__name__})", f"{rec.key}: {e}")
            return
        for msg in out:
            self._put_derived(msg)

    def _put_derived(self, msg: Derived) -> None:
        try:
            sid = self._schemas.get(msg.schema)
            if sid is None:
                sid = self._schemas[msg.schema] = self._w.register_schema(
                    msg.schema.name, msg.schema.encoding, msg.schema.data)
            ch = self._channels.get(("", msg.topic))
            if ch is None:
                ch = self._channels[("", msg.topic)] = self._w.register_channel(
                    msg.topic, msg.encoding, sid)
            self._w.add_message(ch, msg.t_ns, msg.data, msg.t_ns, self.derived & 0xFFFFFFFF)
            self.derived += 1
        except Exception as e:  # an I/O error: counted, not raised
            self._drop(f"derived write failed ({type(e).__name__})", f"{msg.topic}: {e}")

    def _raw_channel(self, kind: str, key: str) -> int:
        ch = self._channels.get((kind, key))
        if ch is None:
            ch = self._channels[(kind, key)] = self._w.register_channel(
                f"{RAW_PREFIX}{kind}/{key}", RAW_ENCODING, 0, {"kind": kind, "key": key})
        return ch

    def _drop(self, reason: str, detail: str) -> None:
        self.dropped[reason] += 1
        if len(self.errors) < 5:
            self.errors.append(f"{reason}: {detail}"[:300])

    def _maybe_flush(self) -> None:
        if time.monotonic() - self._flushed >= self._flush_s:
            self._flush_locked()

    def _flush_locked(self) -> None:
        try:
            self._w.flush()
        except Exception as e:  # an I/O error: counted, not raised
            self._drop(f"flush failed ({type(e).__name__})", str(e))
        self._flushed = time.monotonic()

    def flush(self) -> None:
        """Close the chunk in progress and flush the file."""
        with self._lock:
            if not self._f.closed:
                self._flush_locked()

    def tally(self) -> dict[str, str]:
        """What the `nashteam.recorder` metadata record says (strings, as MCAP wants)."""
        return {"records": str(self.count), "derived": str(self.derived),
                "dropped": json.dumps(dict(self.dropped), sort_keys=True),
                "dropped_total": str(sum(self.dropped.values())),
                "errors": json.dumps(self.errors)}

    def close(self) -> None:
        """Write the counts, the summary and the indices, and close the file."""
        with self._lock:
            if self._f.closed:
                return
            try:
                self._w.add_metadata(COUNTS_NAME, self.tally())
                self._w.finish()
            finally:
                self._f.close()

    def __enter__(self) -> "Writer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---- reading ------------------------------------------------------------------------------

@dataclass
class Recording:
    """A recording read whole: its header, raw records in file order, read warnings, and the
    recorder's counts (empty when the file is torn)."""

    header: Header
    records: list[Record]
    warnings: list[str]
    counts: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Message:
    """One message of any channel, in file order."""

    topic: str
    schema: Schema | None
    encoding: str
    metadata: dict
    t_ns: int
    data: bytes


class _Stream:
    """The records of an MCAP file in file order, up to its end or its first damage."""

    def __init__(self, path: Path, warnings: list[str]):
        from mcap.exceptions import InvalidMagic
        from mcap.stream_reader import StreamReader

        self.path, self.warnings = path, warnings
        try:
            self._f = open(path, "rb")
        except OSError as e:
            raise RecordingError(f"{path}: cannot be read ({e.strerror or e})") from None
        self._reader = StreamReader(self._f, validate_crcs=True, record_size_limit=_MAX_RECORD)
        self._it = self._reader.records
        try:
            next(self._it)  # the MCAP header record
        except (InvalidMagic, Exception):  # noqa: B014 - anything: not an MCAP file
            self._f.seek(0)
            old = b"nashteam-rec" in self._f.read(256)
            self._f.close()
            raise RecordingError(
                f"{path}: not an MCAP recording ({FORMAT})" + (
                    "; it is in the old nashteam-rec format, which this nashteam does not read "
                    "(record the run again)" if old else "")) from None
    def records(self) -> Iterator[object]:
        try:
            while True:
                try:
                    r = next(self._it)
                except StopIteration:
                    break
                except Exception as e:  # a torn or damaged tail ends the read here
                    self.warnings.append(
                        f"{self.path}: truncated or damaged after the last complete chunk "
                        f"({type(e).__name__}); the rest is ignored")
                    break
                yield r
        finally:
            self._f.close()


def _header_of(meta, path: Path) -> Header:
    m = meta.metadata
    if m.get("format") != FORMAT:
        raise RecordingError(f"{path}: not a {FORMAT} recording")
    if m.get("version") != str(VERSION):
        raise RecordingError(f"{path}: recording version {m.get('version')!r}, "
                             f"this nashteam reads version {VERSION}")
    try:
        return Header(team=m.get("team", ""), keyexpr=m.get("keyexpr", ""),
                      started_ns=int(m.get("started_ns", "0")), world=m.get("world", ""),
                      meta=dict(json.loads(m.get("meta") or "{}")))
    except (TypeError, ValueError):
        raise RecordingError(f"{path}: malformed recording header") from None


def _open(path: str | Path, warnings: list[str]) -> tuple[Header, _Stream, Iterator[object]]:
    """The header and the records after it (the header must come before any message)."""
    from mcap.records import Message as McapMessage
    from mcap.records import Metadata

    p = Path(path)
    stream = _Stream(p, warnings)
    it = stream.records()
    for r in it:
        if isinstance(r, Metadata) and r.name == _HEADER_NAME:
            return _header_of(r, p), stream, it
        if isinstance(r, McapMessage):
            break
    it.close()
    raise RecordingError(f"{p}: not a {FORMAT} recording (no `{_HEADER_NAME}` metadata)")


def iter_messages(path: str | Path, warnings: list[str] | None = None
                  ) -> tuple[Header, Iterator[Message]]:
    """The header and a lazy iterator over every message of every channel, in file order."""
    from mcap.records import Channel
    from mcap.records import Message as McapMessage
    from mcap.records import Schema as McapSchema

    warns = warnings if warnings is not None else []
    header, _stream, it = _open(path, warns)

    def messages() -> Iterator[Message]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, tuple] = {}
        for r in it:
            if isinstance(r, McapSchema):
                schemas[r.id] = Schema(r.name, r.encoding, bytes(r.data))
            elif isinstance(r, Channel):
                channels[r.id] = (r.topic, schemas.get(r.schema_id), r.message_encoding,
                                  dict(r.metadata))
            elif isinstance(r, McapMessage):
                ch = channels.get(r.channel_id)
                if ch is None:
                    warns.append(f"{path}: a message of an unknown channel skipped")
                    continue
                yield Message(ch[0], ch[1], ch[2], ch[3], r.log_time, bytes(r.data))

    return header, messages()


def iter_records(path: str | Path, warnings: list[str] | None = None
                 ) -> tuple[Header, Iterator[Record]]:
    """The header and a lazy iterator over the raw records (streaming: constant memory)."""
    header, msgs = iter_messages(path, warnings)

    def records() -> Iterator[Record]:
        for m in msgs:
            kind = m.metadata.get("kind")
            if m.topic.startswith(RAW_PREFIX) and kind in KINDS and "key" in m.metadata:
                yield Record(m.t_ns, m.metadata["key"], kind, m.data)

    return header, records()


def read(path: str | Path) -> Recording:
    """Read a whole recording (a torn or damaged tail is skipped with a warning)."""
    warnings: list[str] = []
    header, recs = iter_records(path, warnings)
    records = list(recs)
    return Recording(header, records, warnings, counts(path))


def counts(path: str | Path) -> dict[str, str]:
    """The recorder's counts from the file's summary (empty when the file is torn)."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            for m in make_reader(f).iter_metadata():
                if m.name == COUNTS_NAME:
                    return dict(m.metadata)
    except Exception:  # a torn file has no summary to seek to
        return {}
    return {}


# ---- recording a session ------------------------------------------------------------------

class Recorder:
    """Records every sample under `keyexpr` of an open session into a sink (a Writer, or
    anything with `write(Record)` and `flush()`).

    Subscribes to publications and liveliness tokens under the key expression and polls
    the state queryables it intersects every `poll_s` seconds (0: once at start). The
    Zenoh callbacks only append to a queue; `pump()` (called by the owner's loop, or by
    the background thread `start()` runs) writes it out.
    """

    def __init__(self, session, writer, keyexpr: str, team: str, poll_s: float = 1.0):
        import zenoh

        from shared.wire import keys

        self.writer = writer
        self.session = session
        self.keyexpr = keyexpr
        self._q: deque = deque()
        self._bell = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.poll_s = poll_s
        self._next_poll = 0.0
        self.flush_s = 1.0  # the sink is flushed at least this often
        self._flushed = time.monotonic()
        ke = zenoh.KeyExpr(keyexpr)
        self._polled = [k for k in (keys.state(team), keys.world_state(team),
                                    keys.all_agent_states(team))
                        if ke.intersects(zenoh.KeyExpr(k))]
        self._subs = [session.declare_subscriber(keyexpr, self._on_sample),
                      session.liveliness().declare_subscriber(keyexpr, self._on_token,
                                                              history=True)]
        self.ends = 0  # End messages seen (the caller may stop after one)
        self._end_key = zenoh.KeyExpr(keys.end(team))

    # callbacks: append only
    def _on_sample(self, s) -> None:
        self._q.append((time.time_ns(), s, False))
        self._bell.set()

    def _on_token(self, s) -> None:
        self._q.append((time.time_ns(), s, True))
        self._bell.set()

    def poll(self) -> None:
        """Ask each intersecting state queryable once; replies are recorded."""
        from zenoh.handlers import FifoChannel

        for k in self._polled:
            try:
                h = self.session.get(k, FifoChannel(64), timeout=1.0)
            except Exception:  # a session closing under us
                return
            for reply in h:
                ok = getattr(reply, "ok", None)
                if ok is not None:
                    self._q.append((time.time_ns(), ok, None))
        self._bell.set()

    def pump(self) -> int:
        """Write everything queued; return how many records were written."""
        import zenoh

        n = 0
        while self._q:
            t, s, token = self._q.popleft()
            key = str(s.key_expr)
            put = s.kind == zenoh.SampleKind.PUT
            if token is None:
                kind = "reply"
            elif token:
                kind = "alive" if put else "gone"
            else:
                kind = "put" if put else "delete"
            payload = s.payload.to_bytes() if kind in ("put", "reply") else b""
            self.writer.write(Record(t, key, kind, payload))
            if kind == "put" and self._end_key.intersects(zenoh.KeyExpr(key)):
                self.ends += 1
            n += 1
        return n

    def step(self, timeout: float = 0.1) -> None:
        """Wait for samples (or the next poll) and write them."""
        now = time.monotonic()
        if self._polled and now >= self._next_poll and (self.poll_s > 0 or self._next_poll == 0):
            self._next_poll = now + (self.poll_s if self.poll_s > 0 else float("inf"))
            self.poll()
        self._bell.wait(timeout)
        self._bell.clear()
        self.pump()
        if now - self._flushed >= self.flush_s:  # a quiet team's last samples reach the file
            self._flushed = now
            self.writer.flush()

    def start(self) -> "Recorder":
        """Record on a background thread until `close()`."""
        def loop() -> None:
            while not self._stop.is_set():
                self.step(0.1)
        self._thread = threading.Thread(target=loop, name="recorder", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop the thread, undeclare, write what is queued and flush (the writer stays open)."""
        self._stop.set()
        self._bell.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # already closed with the session
                pass
        self.pump()
        self.writer.flush()
