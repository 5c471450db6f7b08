"""`nashteam coordinator`: parse flags into a `CoordinatorConfig` and run the node."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from shared.core.model import ENERGY_MODES
from shared.wire.transport import add_zenoh_args, zenoh_args

__all__ = ["configure", "run", "default_log", "default_summary"]


def default_log(team: str) -> Path:
    """The stage log used when --log is not given: ./nashteam-<team>.stagelog."""
    return Path(f"nashteam-{team}.stagelog")


def default_summary(log: Path) -> Path:
    """The summary next to the log: <log stem>.summary.json."""
    return log.with_name(log.stem + ".summary.json")


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--world", default="paper-office",
                   help="bundled world name or path to a world file (default paper-office)")
    p.add_argument("--robots", type=int, default=None, metavar="N",
                   help="expected robots: the world's first N robot ids (default: all)")
    p.add_argument("--log", type=Path, default=None, metavar="FILE",
                   help="append-only stage log, replayed on start (default ./nashteam-<team>.stagelog)")
    p.add_argument("--summary", type=Path, default=None, metavar="FILE",
                   help="summary JSON written at the end (default: <log stem>.summary.json)")
    p.add_argument("--game", choices=("team", "selfish"), default="team",
                   help="the stage game the replicas solve (default team)")
    p.add_argument("--energy", choices=ENERGY_MODES, default="physical",
                   help="I_E semantics put in every stage input (default physical)")
    p.add_argument("--planner", default="game", metavar="NAME",
                   help="planner field of the stage input: game (default), game-time, "
                        "uncoordinated, greedy, lookahead[-H], optimal, route")
    p.add_argument("--settle", type=float, default=0.5, metavar="S",
                   help="after a restart, seconds before the first stage may form (default 0.5)")
    p.add_argument("--start-wait", type=float, default=None, metavar="S",
                   help="seconds the first stage waits for every expected robot; then the "
                        "team starts with the robots that are here, the others join when "
                        "they come (default 60)")
    p.add_argument("--query-timeout", type=float, default=1.0, metavar="S",
                   help="before the first stage, seconds to wait for the agents' and "
                        "worldsim's state replies (default 1)")
    add_zenoh_args(p)


def run(args: argparse.Namespace) -> int:
    from coordinator.node import CoordinatorConfig
    from coordinator.state import START_WAIT
    from coordinator.node import run as run_node
    from shared.errors import UsageError
    from shared.wire.runtime import stop_event
    from shared.core.worldfile import load_world

    world = load_world(args.world)
    z = zenoh_args(args)  # raises UsageError
    n = len(world.robots)
    if args.robots is not None and not 1 <= args.robots <= n:
        raise UsageError(f"--robots {args.robots}: world {world.name!r} has {n} robots (1..{n})")
    from shared.core.planners import canonical

    try:
        planner = canonical(args.planner)
    except ValueError as e:
        raise UsageError(f"--planner: {e}") from None
    for flag, v in (("--settle", args.settle), ("--query-timeout", args.query_timeout),
                    ("--start-wait", args.start_wait)):
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise UsageError(f"{flag} must be a finite number >= 0, not {v:g}")
    log = args.log if args.log is not None else default_log(z.team)
    summary = args.summary if args.summary is not None else default_summary(log)
    from shared.wire.auth import keyring_for

    cfg = CoordinatorConfig(world=world, zenoh=z, log=log, summary=summary, robots=args.robots,
                            settle=args.settle, query_timeout=args.query_timeout,
                            game=args.game, energy=args.energy, planner=planner,
                            keys=keyring_for(z.key_file, z.team, "coordinator"),
                            start_wait=START_WAIT if args.start_wait is None else args.start_wait)
    stop = stop_event()
    from shared.wire.stagelog import LogError

    import zenoh

    try:
        return run_node(cfg, stop)
    except LogError as e:
        raise UsageError(str(e)) from None
    except UsageError:
        raise
    except zenoh.ZError as e:  # e.g. the listen port is taken, nothing to connect to
        raise UsageError(f"cannot open the Zenoh session: {e}") from None
