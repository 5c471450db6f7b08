"""The coordinator's append-only stage log: one fsynced record per stage, replayable.

File format (binary, little to parse, robust to a torn tail):

    frames of shared.wire.framing (length, crc32, msgpack), each payload a map

Every payload has `type` and `v` (= SCHEMA). Types:

- `stage`: epoch, stage, reason, tick, digest (sha256 hex of the stage input), input (the
  canonical `StageInput.encode()` bytes), visited (sector ids), beliefs ([door, ppm]
  pairs), members (robot ids), wall (unix time of writing);
- `end`: epoch, stage, status, visited, unreachable, wall: the run finished.

`StageLog.append` writes a record, flushes and fsyncs it before returning, so the
adapter broadcasts a stage only once it is durable. `replay(path)` reads records up to
the first one that is truncated or corrupt (bad length, CRC or msgpack): that tail is
skipped with a warning, never an exception. Opening a log for appending replays it and
cuts such a tail off first, so later records are never hidden behind garbage.
"""

from __future__ import annotations

import io
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from shared.core.stage import StageInput
from shared.wire.framing import Frames, pack

__all__ = ["SCHEMA", "Replay", "StageLog", "replay", "LogError"]

SCHEMA = 1
_MAX_RECORD = 16 << 20
_log = logging.getLogger(__name__)


class LogError(Exception):
    """A stage log that cannot be opened or written."""


@dataclass(slots=True)
class Replay:
    """What a stage log says: the last ids, the visited set and beliefs, and its health."""

    epoch: int = 0  # last epoch written (0: empty log)
    stage: int = 0  # last stage written (0: none)
    visited: tuple[str, ...] = ()
    beliefs: dict[str, int] = field(default_factory=dict)
    records: list[dict] = field(default_factory=list)
    ended: bool = False  # the last record is an `end`: that run is over
    good_bytes: int = 0  # length of the valid prefix
    warnings: list[str] = field(default_factory=list)

    @property
    def stages(self) -> int:
        return sum(1 for r in self.records if r.get("type") == "stage")


def replay(path: str | Path) -> Replay:
    """Read a stage log; a missing file is an empty log, a bad tail is skipped with a warning."""
    out = Replay()
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        return out
    except OSError as e:
        raise LogError(f"stage log {p}: cannot be read ({e})") from None
    frames = Frames(io.BytesIO(data), _MAX_RECORD)
    problem = ""
    for rec in frames:
        problem = _invalid(rec)
        if problem:
            break
        out.good_bytes = frames.good_bytes
        out.records.append(rec)
        kind = rec.get("type")
        if kind == "stage":
            out.epoch = max(out.epoch, rec["epoch"])
            out.stage = max(out.stage, rec["stage"])
            out.visited = tuple(rec.get("visited", ()))
            out.beliefs = {b[0]: b[1] for b in rec.get("beliefs", ())}
            out.ended = False
        elif kind == "end":
            out.epoch = max(out.epoch, rec.get("epoch", 0))
            out.stage = max(out.stage, rec.get("stage", 0))
            out.visited = tuple(rec.get("visited", out.visited))
            out.ended = True
    problem = problem and f"{problem} at byte {out.good_bytes}" or frames.problem
    if problem:
        msg = (f"stage log {p}: {problem}; skipping the last "
               f"{len(data) - out.good_bytes} bytes")
        out.warnings.append(msg)
        _log.warning(msg)
    return out


def _invalid(rec) -> str:
    """Why a decoded record is not one of this schema's ("" when it is)."""
    if not isinstance(rec, dict) or rec.get("v") != SCHEMA or rec.get("type") not in ("stage", "end"):
        return "record of unknown schema or type"
    if rec["type"] == "stage" and not all(
            isinstance(rec.get(k), int) and not isinstance(rec.get(k), bool) for k in ("epoch", "stage")):
        return "stage record without integer epoch/stage"
    return ""


class StageLog:
    """An open stage log: replayed on open (bad tail cut off), then appended to with fsync."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise LogError(f"stage log {self.path}: cannot create its directory ({e})") from None
        self.replayed = replay(self.path)
        existed = self.path.exists()
        try:
            self._f = open(self.path, "ab")
        except OSError as e:
            raise LogError(f"stage log {self.path}: cannot be opened for appending ({e})") from None
        if existed and self._f.tell() > self.replayed.good_bytes:
            self._f.truncate(self.replayed.good_bytes)
            self._f.seek(self.replayed.good_bytes)
            self._sync()
        if not existed:
            self._sync_dir()

    def append_stage(self, si: StageInput, reason: str, tick: int) -> None:
        """Append one stage record and fsync it."""
        self._write({"type": "stage", "epoch": si.epoch, "stage": si.stage, "reason": reason,
                     "tick": tick, "digest": si.digest(), "input": si.encode(),
                     "visited": list(si.visited), "beliefs": [list(b) for b in si.beliefs],
                     "members": [m.robot for m in si.members], "wall": time.time()})

    def append_end(self, epoch: int, stage: int, status: str, visited, unreachable) -> None:
        """Append the end-of-run record and fsync it."""
        self._write({"type": "end", "epoch": epoch, "stage": stage, "status": status,
                     "visited": list(visited), "unreachable": list(unreachable),
                     "wall": time.time()})

    def _write(self, rec: dict) -> None:
        self._f.write(pack({"v": SCHEMA, **rec}))
        self._sync()

    def _sync(self) -> None:
        self._f.flush()
        os.fsync(self._f.fileno())

    def _sync_dir(self) -> None:
        try:
            fd = os.open(self.path.parent, os.O_RDONLY)
        except OSError:
            return
        try:
            os.fsync(fd)
        except OSError:
            pass
        finally:
            os.close(fd)

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    def __enter__(self) -> "StageLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
