"""ROS 2 bodies next to native ones: stage latency and worldsim's real-time factor.

    .venv/bin/python benchmarks/ros2.py [--robots 8] [--rooms 12] [--reps 1] [--timeout 150]

One run, both bodies, alternating (native, ROS 2, native, ...): `nashteam run` of a
generated office with N robots in lockstep, every agent on worldsim's body (team
Scans and Cmds) or on a ROS 2 body against `worldsim --ros2` (LaserScan, Odometry and
Twist over rmw_zenoh, paced by the sim clock; docs/ros2.md). From the children's
stdout lines, timed as they arrive:

- stage latency: a stage's first EVENT line (an agent reports done/failed) -> the last
  agent's ACT line for the stage that follows (every replica holds its new action);
- real-time factor: simulated seconds (the coordinator's STAGE tick / 20 Hz) per wall
  second between the first and the last STAGE line (lockstep: the world waits for every
  agent's answer each tick, so this is where the ROS path's cost shows), and per CPU
  second of the whole team (worldsim, coordinator, agents: /proc) over the same window,
  which other work on the machine disturbs far less than the wall clock.

Each run stops when the coordinator ends it or after --timeout wall seconds; both bodies
run the same world, seed and planner, so they simulate the same run (their stage
digests are compared). The table goes to stdout, and to benchmarks/results/ros2.md with
/proc/loadavg beside it.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

from shared.core.worldfile import load_world  # noqa: E402
from shared.tools.launch import TeamRun, run_team  # noqa: E402
from shared.wire.stagelog import replay  # noqa: E402

_FIELDS = re.compile(r"(\w+)=(\S+)")
TICK_HZ = 20


class _Lines:
    """Arrival times of the lines that matter: EVENT and ACT (agents), STAGE (coordinator)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.events: dict[str, float] = {}  # stage id -> first EVENT
        self.acts: dict[str, dict[str, float]] = {}  # stage id -> robot -> ACT
        self.stages: list[tuple[float, str, int, float]] = []  # (t, stage id, tick, team CPU s)
        self.pids: list[int] = []

    def __call__(self, name: str, text: str) -> None:
        t = time.perf_counter()
        head = text.split(" ", 1)[0]
        if head not in ("EVENT", "ACT", "STAGE"):
            return
        f = dict(_FIELDS.findall(text))
        with self.lock:
            if head == "EVENT":
                self.events.setdefault(f.get("stage", ""), t)
            elif head == "ACT":
                self.acts.setdefault(f.get("stage", ""), {})[f.get("robot", "")] = t
            elif name == "coordinator" and text.startswith("STAGE "):
                sid = text.split()[1]
                self.pids = self.pids or _children()
                self.stages.append((t, sid, int(f.get("tick", 0)), _cpu(self.pids)))


def _children() -> list[int]:
    """The pids of this process's children (worldsim, the coordinator, the agents)."""
    me, out = os.getpid(), []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == me:
                out.append(int(d.name))
    return out


def _cpu(pids: list[int]) -> float:
    """Their CPU seconds so far (user + system)."""
    tot = 0
    for pid in pids:
        try:
            f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            tot += int(f[11]) + int(f[12])
        except (OSError, IndexError, ValueError):
            pass
    return tot / os.sysconf("SC_CLK_TCK")


def _one(world_file: str, body: str, robots: int, timeout: float, d: Path) -> dict:
    lines = _Lines()
    world = load_world(world_file)
    cfg = TeamRun(world_arg=world_file, world=world, robots=tuple(r.id for r in world.robots[:robots]),
                  run_dir=d / body, quiet=True, record=False, report=False, timeout=timeout,
                  body=body)
    c0 = os.times()
    code = run_team(cfg, on_line=lines)
    c1 = os.times()
    cpu = (c1.children_user + c1.children_system) - (c0.children_user + c0.children_system)
    st = lines.stages
    lat = []
    order = [s[1] for s in st]
    for prev, nxt in zip(order, order[1:]):
        acts = lines.acts.get(nxt, {})
        if prev in lines.events and len(acts) == robots:
            lat.append((max(acts.values()) - lines.events[prev]) * 1000.0)
    sim = (st[-1][2] - st[0][2]) / TICK_HZ if len(st) > 1 else 0.0
    rtf = sim / (st[-1][0] - st[0][0]) if sim else 0.0
    cpu_rtf = sim / (st[-1][3] - st[0][3]) if sim and st[-1][3] > st[0][3] else 0.0
    digests = [r["digest"] for r in replay(d / body / "stages.log").records
               if r.get("type") == "stage"]
    return {"body": body, "code": code, "stages": len(st), "lat": lat, "rtf": rtf, "cpu": cpu,
            "cpu_rtf": cpu_rtf,
            "ticks": st[-1][2] if st else 0, "digests": digests}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=8)
    ap.add_argument("--rooms", type=int, default=12)
    ap.add_argument("--reps", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=150.0)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "ros2.md"))
    a = ap.parse_args()
    from shared.core.worldgen import generate, to_json

    with tempfile.TemporaryDirectory(prefix="ros2-bench-") as td:
        wf = Path(td) / "office.json"
        wf.write_text(json.dumps(to_json(generate(rooms=a.rooms, seed=1, robots=a.robots))))
        load0 = Path("/proc/loadavg").read_text().strip()
        runs = []
        for k in range(a.reps):
            for body in ("worldsim", "ros2"):
                runs.append(_one(str(wf), body, a.robots, a.timeout, Path(td) / f"{k}"))
        load1 = Path("/proc/loadavg").read_text().strip()
    text = _table(runs, a, load0, load1)
    print(text)
    Path(a.out).write_text(text + "\n", encoding="utf-8")


def _table(runs: list[dict], a, load0: str, load1: str) -> str:
    by = {b: [r for r in runs if r["body"] == b] for b in ("worldsim", "ros2")}
    med = {b: {k: statistics.median([r[k] for r in rs]) for k in ("rtf", "cpu_rtf")}
           for b, rs in by.items()}
    for b, rs in by.items():
        med[b]["p50"] = statistics.median([x for r in rs for x in r["lat"]] or [float("nan")])
    same = all(r["digests"] == by["worldsim"][0]["digests"] for r in runs)
    rows = ["| body | runs | stages | stage latency p50 (ms) | RTF, wall (median; each run) | "
            "RTF per team CPU s (median; each run) |", "|---|---|---|---|---|---|"]
    for b, rs in by.items():
        each = {k: "/".join(f"{r[k]:.2f}" for r in rs) for k in ("rtf", "cpu_rtf")}
        rows.append(f"| {b} | {len(rs)} | {'/'.join(str(r['stages']) for r in rs)} | "
                    f"{med[b]['p50']:.1f} | {med[b]['rtf']:.2f} ({each['rtf']}) | "
                    f"{med[b]['cpu_rtf']:.2f} ({each['cpu_rtf']}) |")
    x = {k: (med["ros2"][k] / med["worldsim"][k]) if k == "p50" else
         (med["worldsim"][k] / med["ros2"][k] if med["ros2"][k] else float("inf"))
         for k in ("p50", "rtf", "cpu_rtf")}
    ok = lambda v: "met" if v <= 1.2 else "MISSED"  # noqa: E731
    return "\n".join([
        f"# ROS 2 bodies vs native: {a.robots} robots, generated office ({a.rooms} rooms, seed 1)",
        "", *rows, "",
        f"ROS 2 / native (target <= 1.2): stage latency p50 x{x['p50']:.2f} ({ok(x['p50'])}); "
        f"wall time per simulated second x{x['rtf']:.2f} ({ok(x['rtf'])}); team CPU per "
        f"simulated second x{x['cpu_rtf']:.2f} ({ok(x['cpu_rtf'])}).",
        f"Same stage digests in every run: {same}; exit codes "
        + ", ".join(f"{r['body']}={r['code']}" for r in runs) + ".",
        f"/proc/loadavg before: {load0}; after: {load1}",
        "(python benchmarks/ros2.py " + " ".join(sys.argv[1:]) + ")"])


if __name__ == "__main__":
    main()
