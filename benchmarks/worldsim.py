"""Real-time factor of worldsim: physics + sensing alone, and the real process over Zenoh.

    .venv/bin/python benchmarks/worldsim.py [--world paper-office] [--seconds 20] [--reps 5]
    (or: .venv/bin/python -m benchmarks.worldsim)

Physics + sensing: an `Engine` (100 Hz physics, 20 Hz ticks, all 8 sensors of every
robot read every tick, localisation), robots wandering with a deterministic command
script, no Zenoh; median over repetitions. Zenoh: the real `nashteam worldsim --rtf 0`
process with no agents (it publishes every robot's Pose and Scan every tick),
measured by the simulated clock of two world-state queries.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

# this file is named like the package it measures: keep its own folder off the path
sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import msgpack  # noqa: E402

from shared import keys  # noqa: E402
from shared.wire.supervise import Supervisor, free_ports, python_cmd  # noqa: E402
from shared.wire.transport import ZenohArgs, open_session  # noqa: E402
from shared.core.worldfile import load_world  # noqa: E402
from worldsim.engine import Engine, EngineConfig  # noqa: E402

ROBOTS = (1, 3, 10, 20)


def physics_rtf(world, n: int, seconds: float) -> float:
    """Simulated seconds per wall second for n wandering robots, sensing every tick."""
    eng = Engine(world, EngineConfig(robots=n))
    pw = eng.physics
    ids = eng.robot_ids
    ticks = round(seconds * eng.cfg.tick_hz)
    t0 = time.perf_counter()
    for k in range(ticks):
        for i, rid in enumerate(ids):
            rng = pw.ranges(rid)
            turn = 1.5 if rng[0] < 0.4 else 0.6 * math.sin(0.05 * k + i)
            pw.command(rid, 0.0 if rng[0] < 0.4 else 0.5, turn)
        eng.advance()
    return seconds / (time.perf_counter() - t0)


def _state(session, team: str) -> dict:
    for reply in session.get(keys.world_state(team), timeout=5):
        if reply.ok is not None:
            return msgpack.unpackb(reply.ok.payload.to_bytes(), raw=False)
    raise TimeoutError("no world-state reply")


def zenoh_rtf(world: str, n: int, wall: float) -> float:
    """Simulated seconds per wall second of the real process, unpaced, no agents."""
    port = free_ports(1)[0]
    ep, team = f"tcp/127.0.0.1:{port}", f"bench{port}"
    with Supervisor() as sup:
        child = sup.start("worldsim", python_cmd("worldsim", "--world", world, "--team", team,
                                                 "--listen", ep, "--rtf", "0", "--robots", str(n)))
        child.wait_ready(30)
        with open_session(ZenohArgs(team=team, connect=(ep,))) as s:
            a, wa = _state(s, team), time.monotonic()
            time.sleep(wall)
            b, wb = _state(s, team), time.monotonic()
        child.stop()
    return (b["t"] - a["t"]) / (wb - wa)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--world", default="paper-office")
    p.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per repetition")
    p.add_argument("--reps", type=int, default=5)
    p.add_argument("--zenoh-wall", type=float, default=3.0, help="wall seconds per Zenoh run")
    args = p.parse_args(argv)
    world = load_world(args.world)
    print(f"world {world.name}: 100 Hz physics, 20 Hz sensing, 8 sensors per robot; "
          f"median of {args.reps} x {args.seconds:g} simulated s")
    print(f"{'robots':>6}  {'physics+sensing RTF':>20}  {'min':>8}  {'max':>8}  {'Zenoh process RTF':>18}")
    for n in ROBOTS:
        runs = [physics_rtf(world, n, args.seconds) for _ in range(args.reps)]
        z = zenoh_rtf(args.world, n, args.zenoh_wall)
        print(f"{n:>6}  {statistics.median(runs):>19.1f}x  {min(runs):>7.1f}x  {max(runs):>7.1f}x"
              f"  {z:>17.1f}x", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
