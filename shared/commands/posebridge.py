"""`nashteam posebridge WORLD --config FILE`: the team's worldsim role for real ROS 2 robots."""

from __future__ import annotations

import argparse

from shared.wire.transport import add_zenoh_args, zenoh_args

__all__ = ["configure", "run"]


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("world", metavar="WORLD", help="bundled world name or .json path")
    p.add_argument("--config", required=True, metavar="FILE",
                   help='JSON: robot id -> its ROS side (namespace, domain, connect, '
                        'pose_topic, pose_type, map_to_world, humble: '
                        'shared.wire.ros2.RosBodyConfig), e.g. {"1": {"namespace": "/robot1", '
                        '"connect": ["tcp/192.168.1.11:7447"]}}; see docs/ros2.md')
    p.add_argument("--robots", type=int, default=None, metavar="N",
                   help="serve the world's first N robots (default: all)")
    add_zenoh_args(p)


def run(args: argparse.Namespace) -> int:
    """Carry the robots' poses to the team until SIGINT or SIGTERM; exit status 0."""
    from shared.core.worldfile import load_world
    from shared.errors import UsageError
    from shared.wire.auth import keyring_for
    from shared.wire.runtime import stop_event
    from worldsim.posebridge import BridgeConfig, load_robots, run_bridge

    world = load_world(args.world)
    n = len(world.robots)
    if args.robots is not None and not 1 <= args.robots <= n:
        raise UsageError(f"--robots {args.robots}: world {world.name!r} has {n} robots (1..{n})")
    z = zenoh_args(args)  # raises UsageError
    try:
        robots = load_robots(args.config, world, args.robots)
    except ValueError as e:
        raise UsageError(f"--config {e}") from None
    cfg = BridgeConfig(robots=robots, zenoh=z, keys=keyring_for(z.key_file, z.team, "worldsim"))
    return run_bridge(world, cfg, stop_event())
