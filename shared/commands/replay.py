"""`nashteam replay FILE [--rate X]`: publish a recording again.

Publications are put (or deleted) on their recorded keys with the recorded spacing
divided by `--rate` (0: as fast as possible); liveliness tokens are declared and
undeclared as recorded; the recorded state-queryable replies are served by queryables
on their keys (the latest one recorded up to the replay's current time), so
`nashteam inspect` and `nashteam view` work on a replay as on a live team.
"""

from __future__ import annotations

import argparse
import threading
import time

from shared.errors import UsageError
from shared.wire.transport import add_zenoh_args, open_session, zenoh_args

__all__ = ["configure", "run"]


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="a recording made by `nashteam record` or `nashteam run`")
    p.add_argument("--rate", type=float, default=1.0, metavar="X",
                   help="replay speed: 1 = original timing, 2 = twice as fast, 0 = no waits")
    p.add_argument("--wait", type=float, default=0.5, metavar="S",
                   help="wait S seconds after joining before publishing (discovery)")
    p.add_argument("--hold", type=float, default=0.0, metavar="S",
                   help="keep the tokens and queryables up S seconds after the last record")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    add_zenoh_args(p)


def run(args: argparse.Namespace) -> int:
    import zenoh

    from shared.wire.recording import RecordingError, iter_records
    from shared.wire.runtime import announce_ready, stop_event

    if args.rate < 0:
        raise UsageError("--rate must be >= 0")
    try:
        header, records = iter_records(args.file)
    except RecordingError as e:
        raise UsageError(str(e)) from None
    z = zenoh_args(args)  # raises UsageError
    stop = stop_event()
    n = 0
    with open_session(z) as s:
        pubs: dict[str, object] = {}
        tokens: dict[str, object] = {}
        replies: dict[str, bytes] = {}
        lock = threading.Lock()
        queryables = []

        def answer(key: str):
            def on_query(q) -> None:
                with lock:
                    data = replies.get(key)
                if data is not None:
                    q.reply(key, data, encoding="application/msgpack")
            return on_query

        announce_ready("replay", file=args.file, team=z.team)
        stop.wait(args.wait)
        t_first = None
        w0 = time.monotonic()
        try:
            for rec in records:
                if stop.is_set():
                    break
                if t_first is None:
                    t_first = rec.t_ns
                if args.rate > 0:
                    due = w0 + (rec.t_ns - t_first) / 1e9 / args.rate
                    delay = due - time.monotonic()
                    if delay > 0 and stop.wait(delay):
                        break
                if rec.kind == "put":
                    pub = pubs.get(rec.key)
                    if pub is None:
                        pub = pubs[rec.key] = s.declare_publisher(
                            rec.key, reliability=zenoh.Reliability.RELIABLE,
                            congestion_control=zenoh.CongestionControl.BLOCK)
                    pub.put(rec.payload)
                elif rec.kind == "delete":
                    s.delete(rec.key)
                elif rec.kind == "alive":
                    if rec.key not in tokens:
                        tokens[rec.key] = s.liveliness().declare_token(rec.key)
                elif rec.kind == "gone":
                    tok = tokens.pop(rec.key, None)
                    if tok is not None:
                        tok.undeclare()
                elif rec.kind == "reply":
                    with lock:
                        first = rec.key not in replies
                        replies[rec.key] = rec.payload
                    if first:
                        queryables.append(s.declare_queryable(rec.key, answer(rec.key)))
                n += 1
            if args.hold > 0:
                stop.wait(args.hold)
        finally:
            for q in queryables:
                q.undeclare()
            for tok in tokens.values():
                tok.undeclare()
    if not args.quiet:
        print(f"replayed {n} records from {args.file}", flush=True)
    return 0
