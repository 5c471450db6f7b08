"""Publish a recording again (`nashteam replay`).

Publications are put (or deleted) on their recorded keys with the recorded spacing
divided by the rate (0: as fast as possible); liveliness tokens are declared and
undeclared as recorded; the recorded state-queryable replies are served by queryables
on their keys (the latest one recorded up to the replay's current time), so
`nashteam inspect` and `nashteam view` work on a replay as on a live team.
"""

from __future__ import annotations

import threading
import time
from typing import Iterable

from shared.wire.recording import Record

__all__ = ["replay"]


def replay(session, records: Iterable[Record], *, rate: float, wait: float, hold: float,
           stop: threading.Event) -> int:
    """Replay `records` on `session` after `wait` seconds, keep its tokens and queryables up
    `hold` seconds after the last, and return how many records were replayed."""
    player = _Player(session)
    stop.wait(wait)
    try:
        n = _play(player, records, rate, stop)
        if hold > 0:
            stop.wait(hold)
    finally:
        player.close()
    return n


def _play(player: "_Player", records: Iterable[Record], rate: float, stop: threading.Event) -> int:
    """Take each record at its recorded offset divided by `rate` (0: at once) until stopped."""
    n = 0
    t_first = None
    w0 = time.monotonic()
    for rec in records:
        if stop.is_set():
            break
        if t_first is None:
            t_first = rec.t_ns
        if rate > 0:
            due = w0 + (rec.t_ns - t_first) / 1e9 / rate
            delay = due - time.monotonic()
            if delay > 0 and stop.wait(delay):
                break
        player.take(rec)
        n += 1
    return n


class _Player:
    """What a replay has declared on its session: a publisher per put key, the recorded
    liveliness tokens, and a queryable per reply key serving its latest reply."""

    def __init__(self, session):
        self._s = session
        self._pubs: dict[str, object] = {}
        self._tokens: dict[str, object] = {}
        self._replies: dict[str, bytes] = {}
        self._lock = threading.Lock()  # _replies is read by the queryables' callbacks
        self._queryables: list = []

    def take(self, rec: Record) -> None:
        """Do on the session what the record says happened."""
        if rec.kind == "put":
            self._publisher(rec.key).put(rec.payload)
        elif rec.kind == "delete":
            self._s.delete(rec.key)
        elif rec.kind == "alive":
            if rec.key not in self._tokens:
                self._tokens[rec.key] = self._s.liveliness().declare_token(rec.key)
        elif rec.kind == "gone":
            tok = self._tokens.pop(rec.key, None)
            if tok is not None:
                tok.undeclare()
        elif rec.kind == "reply":
            with self._lock:
                first = rec.key not in self._replies
                self._replies[rec.key] = rec.payload
            if first:
                self._queryables.append(self._s.declare_queryable(rec.key, self._answer(rec.key)))

    def close(self) -> None:
        """Undeclare the queryables and the tokens still held."""
        for q in self._queryables:
            q.undeclare()
        for tok in self._tokens.values():
            tok.undeclare()

    def _publisher(self, key: str):
        import zenoh

        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self._s.declare_publisher(
                key, reliability=zenoh.Reliability.RELIABLE,
                congestion_control=zenoh.CongestionControl.BLOCK)
        return pub

    def _answer(self, key: str):
        def on_query(q) -> None:
            with self._lock:
                data = self._replies.get(key)
            if data is not None:
                q.reply(key, data, encoding="application/msgpack")
        return on_query
