"""`nashteam run WORLD`: the whole team as separate OS processes over Zenoh on loopback
(shared.tools.launch)."""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from datetime import datetime
from pathlib import Path

__all__ = ["configure", "run"]


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("world", help="bundled world name or world file path")
    p.add_argument("--robots", type=int, default=None, metavar="N", help="the world's first N robots")
    p.add_argument("--seed", type=int, default=0, help="worldsim seed (doors, furniture)")
    p.add_argument("--rtf", type=float, default=None,
                   help="pace worldsim at this real-time factor instead of lockstep")
    p.add_argument("--team", default="default", help="team name (key prefix nashteam/<team>)")
    p.add_argument("--planner", default="game", metavar="NAME",
                   help="the planner every replica runs: game (the paper, default), game-time, "
                        "uncoordinated, greedy, lookahead[-H], optimal, route")
    p.add_argument("--body", choices=("worldsim", "ros2"), default="worldsim",
                   help="ros2: worldsim --ros2 and every agent on a ROS 2 body over rmw_zenoh "
                        "(docs/ros2.md)")
    p.add_argument("--run-dir", default=None, help="run folder (default runs/<time>-<world>)")
    p.add_argument("--timeout", type=float, default=300.0, help="wall seconds before giving up")
    p.add_argument("--start-wait", type=float, default=None, metavar="S",
                   help="the coordinator's --start-wait: seconds the first stage waits for "
                        "every robot (default 60)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--no-record", action="store_true",
                   help="do not record the run's Zenoh traffic into run.mcap")
    p.add_argument("--no-report", action="store_true",
                   help="do not write the reports (operators.md/.csv, summary.md, trajectories.png)")


def run(args: argparse.Namespace) -> int:
    from shared.core.worldfile import load_world
    from shared.errors import UsageError
    from shared.tools.launch import TeamRun, run_team
    from shared.wire import keys

    world = load_world(args.world)
    n = args.robots if args.robots is not None else len(world.robots)
    if not 1 <= n <= len(world.robots):
        raise UsageError(f"--robots {n}: the world has {len(world.robots)} robots")
    try:
        keys.check_id(args.team, "team")
    except ValueError as e:
        raise UsageError(f"--team: {e}") from None
    if args.rtf is not None and not (math.isfinite(args.rtf) and args.rtf >= 0):
        raise UsageError(f"--rtf {args.rtf:g}: give a real-time factor >= 0 (0: unpaced)")
    if args.start_wait is not None and not (math.isfinite(args.start_wait) and args.start_wait >= 0):
        raise UsageError(f"--start-wait {args.start_wait:g}: give seconds >= 0")
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise UsageError(f"--timeout {args.timeout:g}: give a positive number of seconds")
    from shared.core.planners import canonical

    try:
        planner = canonical(args.planner)
    except ValueError as e:
        raise UsageError(f"--planner: {e}") from None
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    run_dir = _writable_dir(Path(args.run_dir or Path("runs") / f"{stamp}-{world.name}").resolve())
    return run_team(TeamRun(world_arg=args.world, world=world,
                            robots=tuple(r.id for r in world.robots[:n]), run_dir=run_dir,
                            team=args.team, seed=args.seed, rtf=args.rtf, timeout=args.timeout,
                            quiet=args.quiet, record=not args.no_record,
                            report=not args.no_report, planner=planner,
                            body=args.body, start_wait=args.start_wait))


def _writable_dir(d: Path) -> Path:
    """`d`, created if need be and known to take files; UsageError naming why not."""
    from shared.errors import UsageError

    if d.exists() and not d.is_dir():
        raise UsageError(f"--run-dir {d}: exists and is not a folder")
    try:
        d.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=d, prefix=".probe-"):
            pass
    except OSError as e:
        raise UsageError(f"--run-dir {d}: cannot write there ({e.strerror or e})") from None
    if not os.access(d, os.W_OK | os.X_OK):
        raise UsageError(f"--run-dir {d}: cannot write there")
    return d
