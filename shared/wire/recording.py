"""Recordings of a team's Zenoh traffic: a streamable file of timestamped samples.

File format (`nashteam-rec`, version 1), a sequence of frames (shared.wire.framing):

    frame   := length:u32 big-endian | crc32(payload):u32 big-endian | payload
    payload := msgpack

The first frame is the header, a map: `format` ("nashteam-rec"), `version` (1), `team`,
`keyexpr` (what was recorded), `started_ns` (unix time, ns), `world` (a world name or
path when known, else ""), plus free-form `meta`. Every later frame is one record, an
array `[t_ns, key, kind, payload]`:

- `t_ns`: unix time in ns when the recorder received the sample;
- `key`: the sample's key expression;
- `kind`: `put` | `delete` (publications), `reply` (a state queryable's answer, polled
  by the recorder), `alive` | `gone` (a liveliness token appeared / vanished);
- `payload`: the sample's bytes (msgpack messages as on the wire), b"" when none.

Frames are appended and flushed regularly, so a recording can be read while it grows;
a truncated or corrupt tail (a crash mid-write) ends the read with a warning, never an
exception.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Iterator


from shared.wire.framing import Frames, pack

__all__ = ["FORMAT", "VERSION", "KINDS", "Record", "Header", "RecordingError", "Writer",
           "Recording", "read", "Recorder"]

FORMAT = "nashteam-rec"
VERSION = 1
KINDS = ("put", "delete", "reply", "alive", "gone")
_MAX_FRAME = 64 << 20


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


class Writer:
    """Appends frames to a recording file; thread-safe; flushes at most every `flush_s`."""

    def __init__(self, path: str | Path, header: Header, flush_s: float = 0.25):
        self.path = Path(path)
        self._f: BinaryIO = open(self.path, "wb")
        self._lock = threading.Lock()
        self._flush_s = flush_s
        self._flushed = time.monotonic()
        self.count = 0
        self._frame({"format": FORMAT, "version": VERSION, "team": header.team,
                     "keyexpr": header.keyexpr, "started_ns": header.started_ns,
                     "world": header.world, "meta": dict(header.meta)})
        self.flush()

    def _frame(self, obj) -> None:
        self._f.write(pack(obj))

    def write(self, rec: Record) -> None:
        with self._lock:
            if self._f.closed:
                return
            self._frame([rec.t_ns, rec.key, rec.kind, bytes(rec.payload)])
            self.count += 1
            if time.monotonic() - self._flushed >= self._flush_s:
                self._f.flush()
                self._flushed = time.monotonic()

    def flush(self) -> None:
        with self._lock:
            if not self._f.closed:
                self._f.flush()
                self._flushed = time.monotonic()

    def close(self) -> None:
        with self._lock:
            if not self._f.closed:
                self._f.flush()
                self._f.close()

    def __enter__(self) -> "Writer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class Recording:
    """A recording read whole: its header, records in file order, and read warnings."""

    header: Header
    records: list[Record]
    warnings: list[str]


def _frames(f: BinaryIO, name: str, warnings: list[str]) -> Iterator[object]:
    frames = Frames(f, _MAX_FRAME)
    yield from frames
    if frames.problem:
        warnings.append(f"{name}: {frames.problem}; tail ignored")


def iter_records(path: str | Path, warnings: list[str] | None = None
                 ) -> tuple[Header, Iterator[Record]]:
    """The header and a lazy iterator over the records (streaming: constant memory)."""
    p = Path(path)
    warns = warnings if warnings is not None else []
    try:
        f = open(p, "rb")
    except OSError as e:
        raise RecordingError(f"{p}: cannot be read ({e.strerror or e})") from None
    frames = _frames(f, str(p), warns)
    first = next(frames, None)
    if (not isinstance(first, dict) or first.get("format") != FORMAT):
        f.close()
        raise RecordingError(f"{p}: not a {FORMAT} recording")
    if first.get("version") != VERSION:
        f.close()
        raise RecordingError(f"{p}: recording version {first.get('version')!r}, "
                             f"this nashteam reads version {VERSION}")
    try:
        header = Header(team=str(first.get("team", "")), keyexpr=str(first.get("keyexpr", "")),
                        started_ns=int(first.get("started_ns", 0)),
                        world=str(first.get("world", "") or ""), meta=dict(first.get("meta") or {}))
    except (TypeError, ValueError):
        f.close()
        raise RecordingError(f"{p}: malformed recording header") from None

    def records() -> Iterator[Record]:
        try:
            for obj in frames:
                if (isinstance(obj, list) and len(obj) == 4 and isinstance(obj[0], int)
                        and isinstance(obj[1], str) and obj[2] in KINDS
                        and isinstance(obj[3], (bytes, type(None)))):
                    yield Record(obj[0], obj[1], obj[2], obj[3] or b"")
                else:
                    warns.append(f"{p}: malformed record skipped")
        finally:
            f.close()

    return header, records()


def read(path: str | Path) -> Recording:
    """Read a whole recording (a bad tail is skipped with a warning)."""
    warnings: list[str] = []
    header, recs = iter_records(path, warnings)
    return Recording(header, list(recs), warnings)


class Recorder:
    """Records every sample under `keyexpr` of an open session into a Writer.

    Subscribes to publications and liveliness tokens under the key expression and polls
    the state queryables it intersects every `poll_s` seconds (0: once at start). The
    Zenoh callbacks only append to a queue; `pump()` (called by the owner's loop, or by
    the background thread `start()` runs) writes it out.
    """

    def __init__(self, session, writer: Writer, keyexpr: str, team: str, poll_s: float = 1.0):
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
