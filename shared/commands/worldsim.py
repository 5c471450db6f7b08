"""`nashteam worldsim`: parse flags into a `SimConfig` and run the worldsim process."""

from __future__ import annotations

import argparse
import math

from shared.wire.runtime import stop_event
from shared.wire.transport import add_zenoh_args, zenoh_args

__all__ = ["configure", "run", "parse_door"]

_MAX_ROBOTS = 1000  # more bodies than any office holds; ids stay short key chunks
_OPEN = {"open": True, "opened": True, "true": True, "1": True,
         "closed": False, "close": False, "false": False, "0": False}


def parse_door(text: str) -> tuple[str, bool]:
    """'d3-6=open' -> ('d3-6', True); argparse.ArgumentTypeError otherwise."""
    door, sep, state = text.partition("=")
    if not sep or not door or state.lower() not in _OPEN:
        raise argparse.ArgumentTypeError(f"{text!r}: give DOOR=open or DOOR=closed, e.g. d3-6=open")
    return door, _OPEN[state.lower()]


def configure(p: argparse.ArgumentParser) -> None:
    """Add worldsim's flags."""
    p.add_argument("--world", default="paper-office", help="bundled world name or .json path")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of door states, furniture and sensor noise (default 0)")
    p.add_argument("--robots", type=int, default=None, metavar="N",
                   help="simulate the world's first N robots (beyond its count: extra robots "
                        "near the sector centres, for benchmarks)")
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", action="store_true", default=True,
                       help="advance a tick when every live agent answered (default)")
    clock.add_argument("--rtf", type=float, default=None, metavar="X",
                       help="paced: X times real time, no waiting for commands; 0 = unpaced")
    p.add_argument("--grace-ms", type=float, default=10000.0,
                   help="lockstep: wall-clock wait for a live agent that has not answered "
                        "before a tick advances without it (default 10000: only a hung agent, "
                        "which its lease drops sooner, ever hits it; load never does)")
    p.add_argument("--idle-rtf", type=float, default=1.0, metavar="X",
                   help="lockstep with no live agent: run at X times real time (0: unpaced)")
    p.add_argument("--cmd-timeout", type=float, default=0.5, metavar="S",
                   help="simulated seconds without commands after which a robot brakes")
    p.add_argument("--door", action="append", type=parse_door, default=[], metavar="DOOR=STATE",
                   help="override a door's drawn state, e.g. --door d3-6=open (repeatable)")
    p.add_argument("--physics-hz", type=int, default=100, help="physics steps per simulated second")
    p.add_argument("--tick-hz", type=int, default=20, help="sensing/control ticks per second")
    p.add_argument("--sensor-range", type=float, default=4.0, help="range sensors' reach, m")
    p.add_argument("--noise", type=float, default=0.0, help="range noise sigma, m (seeded)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S",
                   help="exit after S simulated seconds (0: run until SIGINT/SIGTERM)")
    ros = p.add_argument_group("ROS 2 (docs/ros2.md)")
    ros.add_argument("--ros2", action="store_true",
                     help="every robot a ROS 2 robot over rmw_zenoh (/robot<id>/scan, odom, "
                          "cmd_vel; /clock), on a router session ROS tools join as clients")
    ros.add_argument("--ros-listen", action="append", default=[], metavar="ENDPOINT",
                     help="where the ROS router listens (default tcp/127.0.0.1:7447)")
    ros.add_argument("--ros-domain", type=int, default=0, help="ROS_DOMAIN_ID (default 0)")
    add_zenoh_args(p)


def run(args: argparse.Namespace) -> int:
    """Run worldsim until SIGINT or SIGTERM; exit status 0."""
    from shared.errors import UsageError
    from shared.core.worldfile import load_world
    from worldsim.engine import EngineConfig
    from worldsim.sim import SimConfig, run_sim

    stop = stop_event()
    world = load_world(args.world)
    known = {d.id for d in world.doors}
    for door, _ in args.door:
        if door not in known:
            raise UsageError(f"--door {door}: no such door in {world.name}; doors: "
                             + ", ".join(sorted(known)))
    if args.robots is not None and not 1 <= args.robots <= _MAX_ROBOTS:
        raise UsageError(f"--robots {args.robots}: simulate 1..{_MAX_ROBOTS} robots")
    for flag, x in (("--rtf", args.rtf), ("--idle-rtf", args.idle_rtf)):
        if x is not None and not (math.isfinite(x) and x >= 0):
            raise UsageError(f"{flag} {x:g}: give a real-time factor >= 0 (0: unpaced)")
    for flag, x in (("--grace-ms", args.grace_ms), ("--cmd-timeout", args.cmd_timeout),
                    ("--duration", args.duration), ("--sensor-range", args.sensor_range),
                    ("--noise", args.noise)):
        if not (math.isfinite(x) and x >= 0):
            raise UsageError(f"{flag} {x:g}: give a finite number >= 0")
    if args.tick_hz <= 0 or args.physics_hz <= 0 or args.physics_hz % args.tick_hz:
        raise UsageError("--physics-hz must be a positive multiple of --tick-hz")
    lockstep = args.rtf is None
    eng = EngineConfig(seed=args.seed, robots=args.robots, doors=tuple(args.door),
                       physics_hz=args.physics_hz, tick_hz=args.tick_hz,
                       cmd_timeout=args.cmd_timeout, sensor_range=args.sensor_range,
                       noise=args.noise, lockstep=lockstep)
    from shared.wire.auth import keyring_for

    z = zenoh_args(args)
    cfg = SimConfig(engine=eng, zenoh=z, rtf=args.rtf or 0.0,
                    grace_ms=args.grace_ms, idle_rtf=args.idle_rtf, duration=args.duration,
                    keys=keyring_for(z.key_file, z.team, "worldsim"), ros2=args.ros2,
                    ros_listen=tuple(args.ros_listen), ros_domain=args.ros_domain)
    return run_sim(world, cfg, stop)
