"""Planning time of the `route` planner per stage: one replica alone on one core.

Plays generated offices with `route` in the logical simulator (event mode) to get every
stage input of whole runs, then feeds those inputs, in order, to one fresh replica
(`Planner`, as an agent keeps it across a run) in this process pinned to one core, and
times each `plan` call: CPU time of the process (what the replica needs from its core) and
wall time (inflated by everything else the shared box runs). The first stage of each run
includes building the world's time graph.

    python benchmarks/route_time.py [--seeds 10] [--rooms 16] [--robots 8 4] [--quick]

Writes benchmarks/results/route_time.md (unless --no-write).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from shared.core.logsim import simulate  # noqa: E402
from shared.core.planners import Planner  # noqa: E402
from shared.core.worldgen import generate  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def measure(rooms: int, seeds: int, n: int, together: bool) -> dict:
    cpu, wall, first_cpu, goals, fresh = [], [], [], [], []
    for seed in range(1, seeds + 1):
        world = generate(rooms, seed, robots=8, same_sector=together, back_door=0.2)
        run = simulate(world, "event", planner="route", robots=tuple(range(1, n + 1)))
        replica = Planner(world)
        for k, rec in enumerate(run.stages):
            c0, w0 = time.process_time(), time.perf_counter()
            replica.plan(rec.input)
            c, w = time.process_time() - c0, time.perf_counter() - w0
            cpu.append(1e3 * c)
            wall.append(1e3 * w)
            goals.append(len(set(rec.input.goal) - set(rec.input.visited)))
            if not any(m.route for m in rec.input.members):  # solved afresh, not carried
                fresh.append(1e3 * c)
            if k == 0:
                first_cpu.append(1e3 * c)
    return dict(cpu=cpu, wall=wall, first=first_cpu, goals=goals, fresh=fresh)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--rooms", type=int, default=16)
    ap.add_argument("--robots", type=int, nargs="+", default=[8, 4])
    ap.add_argument("--quick", action="store_true", help="3 seeds, 8 robots")
    ap.add_argument("--core", type=int, default=None, help="the core to pin to (default: the last)")
    ap.add_argument("--no-write", action="store_true")
    a = ap.parse_args(argv)
    seeds, teams = (3, [8]) if a.quick else (a.seeds, a.robots)
    core = a.core if a.core is not None else max(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})
    load0 = os.getloadavg()[0]
    L = ["# route: planning time per stage, one replica alone on one core", "",
         f"Command: `python benchmarks/route_time.py" + (" --quick" if a.quick else "")
         + (f" --seeds {a.seeds}" if a.seeds != 10 and not a.quick else "") + "`  ",
         f"Python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} cores; this "
         f"process pinned to core {core}; load average {load0:.1f} at the start (the box is shared: "
         "CPU time is the replica's own need, wall time includes waiting for the core).", "",
         f"Offices: `generate({a.rooms}, seed, back_door=0.2)`, seeds 1..{seeds}; every stage of "
         "each logical run (event mode) planned again in order by one fresh replica.", "",
         "Stages that carry the routes of the stage before (nothing new: `route.committed`) "
         "keep them and need no search; the `solved afresh` columns are the other stages alone.",
         "",
         "| robots | start | stages | CPU median ms | CPU p90 | CPU p99 | CPU max | first stage CPU (median) "
         "| wall median ms | wall p99 | solved afresh: stages, CPU median, p99 | target |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for n in teams:
        for together in (True, False):
            r = measure(a.rooms, seeds, n, together)
            c, w = r["cpu"], r["wall"]
            target = "median <= 20, p99 <= 100" if n == 8 else "-"
            L.append(f"| {n} | {'together' if together else 'spread'} | {len(c)} | "
                     f"{statistics.median(c):.1f} | {pct(c, 0.9):.1f} | {pct(c, 0.99):.1f} | "
                     f"{max(c):.1f} | {statistics.median(r['first']):.1f} | "
                     f"{statistics.median(w):.1f} | {pct(w, 0.99):.1f} | "
                     f"{len(r['fresh'])}, {statistics.median(r['fresh']):.1f}, "
                     f"{pct(r['fresh'], 0.99):.1f} | {target} |")
            print(L[-1], flush=True)
            by: dict[int, list[float]] = {}
            for g, x in zip(r["goals"], c):
                by.setdefault(g, []).append(x)
            L.append(f"|  | by unexplored sectors (CPU median ms) | "
                     + ", ".join(f"{g}: {statistics.median(v):.0f}" for g, v in sorted(by.items()))
                     + " | | | | | | | | | |")
    L.append("")
    L.append(f"Load average at the end: {os.getloadavg()[0]:.1f}.")
    text = "\n".join(L) + "\n"
    print(text)
    if not a.no_write:
        OUT.mkdir(exist_ok=True)
        (OUT / "route_time.md").write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
