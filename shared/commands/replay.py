"""`nashteam replay FILE [--rate X]`: publish a recording again, with its timing, tokens
and state queryables (shared.tools.replay)."""

from __future__ import annotations

import argparse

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
    from shared.tools.replay import replay
    from shared.wire.recording import RecordingError, iter_records
    from shared.wire.runtime import announce_ready, stop_event

    if args.rate < 0:
        raise UsageError("--rate must be >= 0")
    try:
        _header, records = iter_records(args.file)
    except RecordingError as e:
        raise UsageError(str(e)) from None
    z = zenoh_args(args)  # raises UsageError
    stop = stop_event()
    with open_session(z) as session:
        announce_ready("replay", file=args.file, team=z.team)
        n = replay(session, records, rate=args.rate, wait=args.wait, hold=args.hold, stop=stop)
    if not args.quiet:
        print(f"replayed {n} records from {args.file}", flush=True)
    return 0
