"""`nashteam agent --id N --world W`: one robot's process (thin entry point)."""

from __future__ import annotations

import argparse

from shared.wire.transport import add_zenoh_args, zenoh_args

__all__ = ["configure", "run"]


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--id", type=int, required=True, dest="robot", help="robot id in the world file")
    p.add_argument("--world", default="paper-office", help="bundled world name or file path")
    p.add_argument("--max-speed", type=float, default=0.5, help="m/s (default 0.5)")
    p.add_argument("--progress-timeout", type=float, default=8.0,
                   help="simulated seconds without progress before an operator fails")
    p.add_argument("--quiet", action="store_true", help="no ACT/EVENT progress lines")
    ros = p.add_argument_group("ROS 2 body (docs/ros2.md)")
    ros.add_argument("--body", choices=("worldsim", "ros2"), default="worldsim",
                     help="drive worldsim's robot (default) or a ROS 2 robot over rmw_zenoh")
    ros.add_argument("--ros-namespace", default=None, help="the robot's namespace, e.g. /robot1")
    ros.add_argument("--ros-domain", type=int, default=None, help="ROS_DOMAIN_ID (default 0)")
    ros.add_argument("--ros-connect", action="append", default=[], metavar="ENDPOINT",
                     help="the robot's rmw_zenohd (default tcp/127.0.0.1:7447)")
    ros.add_argument("--ros-config", default=None, metavar="FILE",
                     help="JSON: topics, pose type, map_to_world, velocity limits "
                          "(shared.wire.ros2.RosBodyConfig)")
    ros.add_argument("--sim-clock", action="store_true",
                     help="paced by worldsim --ros2's clock (lockstep runs)")
    add_zenoh_args(p)


# Zenoh's runtimes in an agent (issue 18): its receive, accept and network work handed
# over to one application worker, so an agent runs 2-3 Zenoh threads instead of 8-11
# (RON syntax of zenoh-runtime's ZENOH_RUNTIME; read once, when the first session opens).
# An operator's own ZENOH_RUNTIME is kept.
AGENT_ZENOH_RUNTIME = "(rx: (handover: app), acc: (handover: app), net: (handover: app))"


def run(args: argparse.Namespace) -> int:
    import os

    os.environ.setdefault("ZENOH_RUNTIME", AGENT_ZENOH_RUNTIME)
    from agent.node import AgentConfig, run_agent
    from shared.errors import UsageError
    from shared.wire.runtime import stop_event
    from shared.core.worldfile import load_world

    world = load_world(args.world)
    if args.robot not in {r.id for r in world.robots}:
        raise UsageError(f"--id {args.robot}: world {world.name!r} has robots "
                         + ", ".join(str(r.id) for r in world.robots))
    if not args.max_speed > 0:
        raise UsageError("--max-speed must be positive")
    z = zenoh_args(args)  # raises UsageError
    stop = stop_event()
    from shared.wire.auth import agent_role, keyring_for

    cfg = AgentConfig(robot=args.robot, zenoh=z, max_speed=args.max_speed,
                      progress_timeout=args.progress_timeout, verbose=not args.quiet,
                      keys=keyring_for(z.key_file, z.team, agent_role(args.robot)),
                      body=args.body, ros=_ros_config(args) if args.body == "ros2" else None)
    return run_agent(cfg, world, stop)


def _ros_config(args: argparse.Namespace):
    """The ROS 2 body's config: --ros-config's file, the flags on top (UsageError)."""
    from shared.wire.ros2 import RosBodyConfig
    from shared.errors import UsageError

    try:
        return RosBodyConfig.load(args.ros_config, namespace=args.ros_namespace,
                                  domain=args.ros_domain,
                                  connect=tuple(args.ros_connect) or None,
                                  sim_clock=args.sim_clock or None)
    except (OSError, ValueError, TypeError) as e:
        raise UsageError(f"--ros-config: {e}") from None
