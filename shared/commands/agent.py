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
                      keys=keyring_for(z.key_file, z.team, agent_role(args.robot)))
    return run_agent(cfg, world, stop)
