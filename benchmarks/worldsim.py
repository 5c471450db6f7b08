"""Real-time factor of worldsim with robots that drive, next to robots that stand still.

    .venv/bin/python benchmarks/worldsim.py [--world paper-office] [--seconds 60] [--reps 3]
    (or: .venv/bin/python -m benchmarks.worldsim)

Physics + sensing, one core, no Zenoh: an `Engine` in lockstep (100 Hz physics, 20 Hz
control ticks, localisation), and every tick every robot's `Scan` (8 ranges) is read and
its `Cmd` for that very tick is handed to `Engine.accept`, as an agent does; a command
that is not accepted stops the benchmark. Two cases in one run:

- moving: each robot wanders: straight ahead at 0.5 m/s until it touches something (a
  range at or below 5 mm on one of its three forward rays, or no progress for 1 s),
  then backs off and turns on the spot for a while (direction and duration from a per-robot
  deterministic sequence) after backing off 0.3 s, and drives on. So robots run into walls, furniture, closed
  doors and each other.
- stationary: the same loop with every command (0, 0).

Every moving robot must drive at least 5 m and touch something (the run fails
otherwise); the table shows the distances and how many robot-ticks were spent touching a
wall, furniture or another robot (`PhysicsWorld.touching`, checked every tick, not
timed). RTF is simulated seconds per CPU second of this thread (one core, whatever else
runs on the machine); the wall-clock RTF is printed too. Zenoh: the real
`nashteam worldsim --rtf 0` process with no agents (bodies at rest), measured by the
simulated clock of two world-state queries against the wall clock.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

# this file is named like the package it measures: keep its own folder off the path
sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import msgpack  # noqa: E402

from shared.core.worldfile import load_world  # noqa: E402
from shared.wire import keys  # noqa: E402
from shared.wire.messages import Cmd  # noqa: E402
from shared.wire.supervise import Supervisor, free_ports, python_cmd  # noqa: E402
from shared.wire.transport import ZenohArgs, open_session  # noqa: E402
from worldsim.engine import Engine, EngineConfig  # noqa: E402

ROBOTS = (1, 3, 10, 20)
MIN_DISTANCE = 5.0  # metres every moving robot must drive
TARGET_RTF, TARGET_ROBOTS = 50.0, 20
_TOUCH = 0.005  # a forward range at or below this (m, from the rim) is a touch
_SPEED, _TURN = 0.5, 2.0


class _Wander:
    """Straight ahead until touching or stuck, back off, turn on the spot, on again."""

    def __init__(self, seed: int):
        self.state = seed * 2654435761 % 2**32 or 1
        self.back_left = 0  # ticks of backing off still to do
        self.turn_left = 0  # ticks of turning still to do
        self.omega = _TURN
        self.still = 0  # ticks without progress while driving
        self.last = None

    def _draw(self) -> int:
        self.state = (1103515245 * self.state + 12345) % 2**31
        return self.state

    def __call__(self, x: float, y: float, ranges) -> tuple[float, float]:
        if self.back_left > 0:
            self.back_left -= 1
            self.last = None
            return -_SPEED / 2, 0.0
        if self.turn_left > 0:
            self.turn_left -= 1
            self.last = None
            return 0.0, self.omega
        moved = self.last is None or abs(x - self.last[0]) + abs(y - self.last[1]) > 0.002
        self.still = 0 if moved else self.still + 1
        self.last = (x, y)
        if min(ranges[0], ranges[1], ranges[7]) <= _TOUCH or self.still >= 20:
            d = self._draw()
            self.omega = _TURN if d & 1 else -_TURN
            self.turn_left = 8 + (d >> 1) % 24  # 0.4 to 1.6 s: up to about 180 degrees
            self.back_left = 6  # first back off 0.3 s
            self.still = 0
            return 0.0, 0.0
        return _SPEED, 0.0


@dataclass
class Run:
    rtf: float  # simulated s per CPU s of this thread (one core)
    wall_rtf: float  # simulated s per wall s (lower while other work shares the core)
    distance: dict[int, float]
    touched: dict[int, dict[str, int]] = field(default_factory=dict)  # kind -> ticks

    def touched_any(self, rid: int) -> bool:
        return sum(self.touched[rid].values()) > 0


def physics_run(world, n: int, seconds: float, moving: bool) -> Run:
    """Simulated seconds per wall second for n robots, sensing and commanding every tick."""
    eng = Engine(world, EngineConfig(robots=n, lockstep=True))
    ids = eng.robot_ids
    pw = eng.physics
    policy = {rid: _Wander(rid) for rid in ids}
    dist = {rid: 0.0 for rid in ids}
    touched = {rid: {"wall": 0, "furniture": 0, "robot": 0} for rid in ids}
    last = {rid: pw.pose(rid)[:2] for rid in ids}
    ticks = round(seconds * eng.cfg.tick_hz)
    work = wall = 0.0
    for _ in range(ticks):
        t0, w0 = time.thread_time(), time.perf_counter()
        for rid in ids:
            scan = eng.scan_msg(rid)
            vel, omega = policy[rid](scan.x, scan.y, scan.ranges) if moving else (0.0, 0.0)
            why = eng.accept(rid, Cmd(sender=str(rid), robot=rid, tick=eng.tick, vel=vel,
                                      omega=omega))
            if why is not None:
                raise RuntimeError(f"robot {rid}'s command for tick {eng.tick} dropped: {why}")
        eng.advance()
        work += time.thread_time() - t0
        wall += time.perf_counter() - w0
        for rid in ids:  # bookkeeping, not timed
            x, y, _ = pw.pose(rid)
            dist[rid] += ((x - last[rid][0]) ** 2 + (y - last[rid][1]) ** 2) ** 0.5
            last[rid] = (x, y)
            for kind in pw.touching(rid):
                touched[rid][kind] += 1
    return Run(seconds / work, seconds / wall, dist, touched)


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
    p.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per repetition")
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--zenoh-wall", type=float, default=3.0, help="wall seconds per Zenoh run")
    p.add_argument("--no-zenoh", action="store_true", help="skip the Zenoh process column")
    args = p.parse_args(argv)
    world = load_world(args.world)
    t_start = time.monotonic()
    print(f"world {world.name}: 100 Hz physics, 20 Hz ticks, 8 ranges per robot read and one "
          f"accepted Cmd per robot every tick; median of {args.reps} x {args.seconds:g} simulated s")
    print(f"RTF = simulated s per CPU s of the benchmark's thread (one core); wall RTF = per "
          f"wall s, load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores at the start")
    head = (f"{'robots':>6}  {'stationary RTF':>14}  {'moving RTF':>10}  {'min':>7}  {'max':>7}  "
            f"{'moving wall RTF':>15}  "
            f"{'m driven min/median':>19}  {'touched':>7}  {'wall/furn/robot ticks':>21}")
    if not args.no_zenoh:
        head += f"  {'Zenoh, no agents':>16}"
    print(head)
    failures = []
    moving_at_target = None
    for n in ROBOTS:
        still = [physics_run(world, n, args.seconds, False) for _ in range(args.reps)]
        moving = [physics_run(world, n, args.seconds, True) for _ in range(args.reps)]
        for run in moving:
            for rid, d in run.distance.items():
                if d < MIN_DISTANCE:
                    failures.append(f"{n} robots: robot {rid} drove {d:.2f} m < {MIN_DISTANCE} m")
                if not run.touched_any(rid):
                    failures.append(f"{n} robots: robot {rid} touched nothing")
        for run in still:
            if max(run.distance.values()) > 0.01:
                failures.append(f"{n} robots standing still moved {max(run.distance.values()):.3f} m")
        m = moving[0]
        ds = sorted(m.distance.values())
        kinds = [sum(t[k] for t in m.touched.values()) for k in ("wall", "furniture", "robot")]
        rtf_m = statistics.median(r.rtf for r in moving)
        if n == TARGET_ROBOTS:
            moving_at_target = rtf_m
        line = (f"{n:>6}  {statistics.median(r.rtf for r in still):>13.1f}x  {rtf_m:>9.1f}x  "
                f"{min(r.rtf for r in moving):>6.1f}x  {max(r.rtf for r in moving):>6.1f}x  "
                f"{statistics.median(r.wall_rtf for r in moving):>14.1f}x  "
                f"{ds[0]:>9.2f} / {statistics.median(ds):>6.2f}  "
                f"{sum(m.touched_any(r) for r in m.distance):>3}/{n:<3}  "
                f"{'/'.join(str(k) for k in kinds):>21}")
        if not args.no_zenoh:
            line += f"  {zenoh_rtf(args.world, n, args.zenoh_wall):>15.1f}x"
        print(line, flush=True)
    if moving_at_target is not None:
        verdict = "met" if moving_at_target >= TARGET_RTF else "missed"
        print(f"target >= {TARGET_RTF:g}x with {TARGET_ROBOTS} moving robots: {verdict} "
              f"({moving_at_target:.1f}x)")
    print(f"run time {time.monotonic() - t_start:.0f} s")
    for f in failures:
        print("FAIL", f)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
