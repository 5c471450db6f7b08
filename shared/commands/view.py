"""`nashteam view [--save run.gif|run.mp4|DIR] [--duration S]`: draw the team live from
Zenoh (shared.tools.view)."""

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
    add_zenoh_args(p)


def run(args: argparse.Namespace) -> int:
    from shared.tools.view import backend, show
    from shared.wire.runtime import stop_event

    z = zenoh_args(args)  # raises UsageError
    display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    save = Path(args.save) if args.save else None
    backend(save, display)
    stop = stop_event()
    with open_session(z) as session:
        return show(session, z.team, args.world, save, duration=args.duration, fps=args.fps,
                    stop=stop)
