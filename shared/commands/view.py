"""`nashteam view [--save run.gif|run.mp4|DIR] [--duration S]`: draw the team live from
Zenoh (shared.tools.view); `nashteam view --foxglove [--port 8765]`: serve it to Foxglove
over its WebSocket protocol instead (shared.tools.foxlive)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from shared.wire.transport import add_zenoh_args, open_session, zenoh_args

__all__ = ["configure", "run"]


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--world", default=None,
                   help="world name or file (default: the one the coordinator or worldsim names)")
    p.add_argument("--save", default=None, metavar="OUT",
                   help="write frames: OUT.gif, OUT.mp4 or a folder for PNGs (needed without a display)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S",
                   help="stop after S seconds (default: until Ctrl-C or the run's end + 1 s)")
    p.add_argument("--fps", type=float, default=4.0, help="frames per second (default 4)")
    p.add_argument("--foxglove", action="store_true",
                   help="serve the team to Foxglove (WebSocket) instead of drawing it")
    p.add_argument("--port", type=int, default=8765,
                   help="the Foxglove WebSocket port (default 8765; 0: any free port)")
    p.add_argument("--host", default="127.0.0.1",
                   help="the address the Foxglove server binds (default 127.0.0.1)")
    add_zenoh_args(p)


def run(args: argparse.Namespace) -> int:
    from shared.tools.view import backend, show
    from shared.wire.runtime import stop_event

    z = zenoh_args(args)  # raises UsageError
    if args.foxglove:
        return _foxglove(args, z)
    display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    save = Path(args.save) if args.save else None
    backend(save, display)
    stop = stop_event()
    with open_session(z) as session:
        return show(session, z.team, args.world, save, duration=args.duration, fps=args.fps,
                    stop=stop)


def _foxglove(args: argparse.Namespace, z) -> int:
    from shared.errors import UsageError
    from shared.wire.runtime import stop_event

    if args.save:
        raise UsageError("--foxglove serves the team; --save draws it: choose one")
    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port {args.port}: not a TCP port")
    try:
        import foxglove  # noqa: F401
    except ImportError:
        raise UsageError("nashteam view --foxglove needs foxglove-sdk: "
                         "pip install 'nashteam[mcap]'") from None
    from shared.tools.foxlive import serve

    stop = stop_event()
    with open_session(z) as session:
        try:
            return serve(session, z.team, args.world, host=args.host, port=args.port,
                         duration=args.duration, stop=stop)
        except RuntimeError as e:  # the port is taken, say
            raise UsageError(f"cannot serve Foxglove on {args.host}:{args.port}: {e}") from None
