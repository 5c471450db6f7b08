"""`nashteam record FILE [KEYEXPR]`: record every sample under the team's key expression.

Writes an MCAP file (format in `shared.wire.recording`): publications, liveliness tokens
and the state queryables' replies (polled every `--poll` seconds), each with the time it
was received, and the Foxglove channels derived from them (`shared.tools.scene`; the
world is `--world`, else the one the team's state queryables name). Runs until Ctrl-C /
SIGTERM, `--duration` or, with `--until-end`, shortly after the coordinator's End. The
file's `nashteam.recorder` metadata counts what could not be kept; the last line says it.
"""

from __future__ import annotations

import argparse
import time

from shared.wire import keys
from shared.errors import UsageError
from shared.wire.transport import add_zenoh_args, check_keyexpr, open_session, zenoh_args

__all__ = ["configure", "run"]


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="the MCAP recording to write (e.g. run.mcap)")
    p.add_argument("keyexpr", nargs="?", default=None,
                   help="what to record (default nashteam/<team>/**)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S",
                   help="stop after S wall seconds (default: until interrupted)")
    p.add_argument("--until-end", action="store_true",
                   help="stop 0.5 s after the coordinator publishes the run's end")
    p.add_argument("--poll", type=float, default=1.0, metavar="S",
                   help="poll the state queryables every S seconds (0: once at start)")
    p.add_argument("--world", default="",
                   help="world name or path stored in the header and drawn in the scene "
                        "(default: the one the team's state queryables name)")
    add_zenoh_args(p)


def run(args: argparse.Namespace) -> int:
    from shared.tools.scene import Scene
    from shared.wire.recording import Header, Recorder, Writer
    from shared.wire.runtime import announce_ready, stop_event

    z = zenoh_args(args)  # raises UsageError
    ke = str(check_keyexpr(args.keyexpr or keys.team_all(z.team)))
    stop = stop_event()
    scene = Scene(z.team, world_name=args.world)
    try:
        writer = Writer(args.file, Header(team=z.team, keyexpr=ke, started_ns=time.time_ns(),
                                          world=args.world), derive=scene.take)
    except OSError as e:
        raise UsageError(f"cannot write {args.file}: {e.strerror or e}") from None
    with writer, open_session(z) as session:
        rec = Recorder(session, writer, ke, z.team, poll_s=args.poll)
        announce_ready("record", file=args.file, keyexpr=ke)
        t0 = time.monotonic()
        end_at = None
        try:
            while not stop.is_set():
                rec.step(0.1)
                now = time.monotonic()
                if args.duration and now - t0 >= args.duration:
                    break
                if args.until_end and rec.ends and end_at is None:
                    end_at = now + 0.5
                if end_at is not None and now >= end_at:
                    break
        finally:
            rec.close()
    lost = sum(writer.dropped.values())
    print(f"recorded {writer.count} samples and {writer.derived} derived messages to "
          f"{args.file}; not kept: {lost}" + (f" ({dict(writer.dropped)})" if lost else ""),
          flush=True)
    return 0
