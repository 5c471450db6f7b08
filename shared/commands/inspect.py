"""`nashteam inspect [KEYEXPR] [--watch] [--json]`: a running team's state by key expression
(shared.tools.inspect)."""

from __future__ import annotations

import argparse

from shared.wire import keys
from shared.wire.transport import add_zenoh_args, check_keyexpr, open_session, zenoh_args

__all__ = ["configure", "run"]


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("keyexpr", nargs="?", default=None,
                   help="what to inspect (default nashteam/<team>/**), e.g. "
                        "'nashteam/default/agent/*/status' or 'nashteam/default/agent/2/state'")
    p.add_argument("--watch", action="store_true", help="follow live changes, one line each")
    p.add_argument("--json", action="store_true", help="machine output (one object; with "
                   "--watch one object per line)")
    p.add_argument("--wait", type=float, default=0.5, metavar="S",
                   help="how long to listen to publish-only keys (default 0.5 s)")
    p.add_argument("--timeout", type=float, default=3.0, metavar="S",
                   help="how long to wait for queryables' replies (default 3 s)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S",
                   help="with --watch: stop after S seconds (default: until Ctrl-C)")
    add_zenoh_args(p)


def run(args: argparse.Namespace) -> int:
    from shared.tools.inspect import show
    from shared.wire.runtime import stop_event

    z = zenoh_args(args)  # raises UsageError
    ke = check_keyexpr(args.keyexpr or keys.team_all(z.team))
    stop = stop_event() if args.watch else None
    with open_session(z) as session:
        return show(session, z.team, ke, as_json=args.json, watching=args.watch,
                    wait=args.wait, timeout=args.timeout, duration=args.duration, stop=stop)
