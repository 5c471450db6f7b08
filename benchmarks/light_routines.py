"""The agent's geometry and path tables, numpy as before (tests/numpy_reference.py) next
to the pure-Python routines agents run now (issue 18), side by side in one process.

    python benchmarks/light_routines.py [--rooms 20 --seed 3 --robots 8] [--ticks 300]

1. Controller: every operator of a logical run of the world (each member's non-Wait
   action at each stage, from where it stood, and each waiting robot's parking drive) is
   driven for up to `--ticks` control ticks by a kinematic unicycle whose 8 ranges are the
   map's own; an old (`NumpyController`) and a new controller step on the same inputs,
   alternately first. Per tick: the median and mean of `Controller.step`, and of the ray
   cast alone (`expected_ranges`). Every command of the two must be identical.
2. plan_path: every waypoint search those drives made, old and new on the same input.
3. The all-pairs table: the numpy Floyd-Warshall (computed whole when first read), the
   whole table in pure Python, and the rows (computed when first read) the first stage
   of an agent's `game` replica reads from a fresh model.
4. Parking: `park_spots` of every stage with a waiting robot, old and new.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.controller import Controller  # noqa: E402
from agent.parking import park_spots  # noqa: E402
from shared.core.logsim import simulate  # noqa: E402
from shared.core.model import Model, PathTable  # noqa: E402
from shared.core.planners import DONE, UNREACHABLE, Planner  # noqa: E402
from shared.core.worldfile import load_world  # noqa: E402
from shared.core.worldgen import generate  # noqa: E402
from tests import numpy_reference as ref  # noqa: E402

_DT = 0.05


def _us(ns: list[int]) -> str:
    return f"{statistics.median(ns) / 1000:.1f} / {statistics.fmean(ns) / 1000:.1f}"


def _timed(calls: list, fn, *args):
    t0 = time.thread_time_ns()
    out = fn(*args)
    calls.append(time.thread_time_ns() - t0)
    return out


class _Recording:
    """Wraps a controller's `_plan` to keep each waypoint search's input and time."""

    def __init__(self, c: Controller):
        self.c, self.searches, self.ns = c, [], []
        plan = c._plan

        def _plan(p):
            self.searches.append((p, c._goal, c._obstacles, c._candidates))
            _timed(self.ns, plan, p)
        c._plan = _plan


def operators(world, planner: Planner):
    """(vertex, action, pose, park, bodies) of every operator a logical run starts."""
    run = simulate(world, "event", planner)
    m = planner.model()
    out = []
    for rec in run.stages:
        plan = planner.plan(rec.input)
        acts = plan.actions if plan.status not in (DONE, UNREACHABLE) else ()
        spots = park_spots(m, rec.input, acts) if acts else {}
        bodies = tuple(b.position for b in rec.input.bodies)
        for mem, a in zip(rec.input.members, acts):
            v = m.index[mem.vertex]
            p = mem.position
            if a.is_wait and spots.get(mem.robot) is None:
                continue
            tgt = spots.get(mem.robot) if a.is_wait else m.centres[m.result(v, a)]
            th = math.atan2(tgt[1] - p[1], tgt[0] - p[0])
            out.append((v, a, (p[0], p[1], th), spots.get(mem.robot), bodies))
    return out


def drive(m: Model, ops, ticks: int):
    new, old = Controller(m), ref.NumpyController(m)
    rn, ro = _Recording(new), _Recording(old)
    step_n, step_o, ray_n, ray_o = [], [], [], []
    for k, (v, a, pose, park, bodies) in enumerate(ops):
        new.set_operator(v, a, pose, 0.0, park=park, bodies=bodies)
        old.set_operator(v, a, pose, 0.0, park=park, bodies=bodies)
        vert = v
        for i in range(ticks):
            t = i * _DT
            ranges = _timed(ray_n, new.expected_ranges, pose)
            if _timed(ray_o, old.expected_ranges, pose) != ranges:
                raise SystemExit(f"operator {k} tick {i}: the ray casts differ")
            if (i + k) % 2:
                cn = _timed(step_n, new.step, t, pose, ranges, vert)
                co = _timed(step_o, old.step, t, pose, ranges, vert)
            else:
                co = _timed(step_o, old.step, t, pose, ranges, vert)
                cn = _timed(step_n, new.step, t, pose, ranges, vert)
            if cn != co or new.path != old.path:
                raise SystemExit(f"operator {k} tick {i}: the commands differ: {cn} {co}")
            if cn.state in ("done", "failed") or (cn.state == "idle" and new._park is None):
                break
            x, y, th = pose
            pose = (x + cn.vel * _DT * math.cos(th), y + cn.vel * _DT * math.sin(th),
                    th + cn.omega * _DT)
            vert = m.localise(pose[:2], vert)
            if vert is None:
                break
    return step_n, step_o, ray_n, ray_o, rn, ro


def searches(rn: _Recording, ro: _Recording, reps: int = 3):
    from agent.controller import plan_path

    tn, to = [], []
    for (p, g, obs, cand), (_, _, obs_o, cand_o) in zip(rn.searches, ro.searches):
        for _ in range(reps):
            a = _timed(tn, plan_path, p, g, obs, cand)
            b = _timed(to, ref.plan_path, p, g, obs_o, cand_o)
        if a != b:
            raise SystemExit(f"plan_path differs at {p} -> {g}")
    return tn, to


def tables(world, reps: int):
    """(Floyd-Warshall ms, whole Python table ms, the rows a first stage reads ms, how many)."""
    first = simulate(world, "event", Planner(world, bodies=True), max_stages=1).stages[0].input
    p = Planner(world, bodies=True)
    p.plan(first)
    m = p.model_for(first)
    read = [i for i in range(m.n) if m.dist._rows[i] is not None]
    weights = {e: x.weight for e, x in m.edges.items()}
    fw, full, rows = [], [], []
    for _ in range(reps):
        _timed(fw, ref.dist_table, m.n, weights)
        _timed(full, PathTable(m.n, weights).rows)
        t = PathTable(m.n, weights)
        _timed(rows, lambda: [t.row(i) for i in read])
    return fw, full, rows, len(read)


def parking(world, planner: Planner):
    run = simulate(world, "event", planner)
    m = planner.model()
    tn, to = [], []
    for rec in run.stages:
        plan = planner.plan(rec.input)
        if plan.status in (DONE, UNREACHABLE) or not any(a.is_wait for a in plan.actions):
            continue
        a = _timed(tn, park_spots, m, rec.input, plan.actions)
        b = _timed(to, ref.park_spots, m, rec.input, plan.actions)
        if a != b:
            raise SystemExit(f"park_spots differ at stage {rec.n}")
    return tn, to


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", help="a bundled world name or file (else one is generated)")
    ap.add_argument("--rooms", type=int, default=20)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--robots", type=int, default=8)
    ap.add_argument("--ticks", type=int, default=300)
    ap.add_argument("--table-rooms", type=int, nargs="*", default=[20, 40, 110])
    a = ap.parse_args()
    world = load_world(a.world) if a.world else generate(rooms=a.rooms, seed=a.seed,
                                                         robots=a.robots)
    planner = Planner(world, bodies=True)
    m = planner.model()
    ops = operators(world, planner)
    step_n, step_o, ray_n, ray_o, rn, ro = drive(m, ops, a.ticks)
    print(f"world {world.name}: {len(ops)} operators, {len(step_n)} ticks, "
          f"{len(Controller(m).walls)} map walls; all commands identical")
    print("\n| per call, us (median / mean) | numpy (before) | pure Python (now) |\n|---|---|---|")
    print(f"| Controller.step, a tick | {_us(step_o)} | {_us(step_n)} |")
    print(f"| ray cast (expected_ranges) | {_us(ray_o)} | {_us(ray_n)} |")
    tn, to = searches(rn, ro)
    print(f"| plan_path ({len(rn.searches)} searches) | {_us(to)} | {_us(tn)} |")
    print(f"| plan_path, max | {max(to) / 1000:.1f} | {max(tn) / 1000:.1f} |")
    pn, po = parking(world, planner)
    print(f"| park_spots ({len(pn)} stages, every waiting robot) | {_us(po)} | {_us(pn)} |")
    print("\n| world (8 robots) | vertices | whole table, numpy Floyd-Warshall ms (before) "
          "| whole table, Python Dijkstra ms | the rows a first stage reads: rows, ms (now) |"
          "\n|---|---|---|---|---|")
    for rooms in a.table_rooms:
        w = generate(rooms=rooms, seed=1, robots=8)
        fw, full, rows, k = tables(w, 5)
        print(f"| {rooms} rooms | {Model(w).n} | {statistics.median(fw) / 1e6:.2f} "
              f"| {statistics.median(full) / 1e6:.2f} | {k}, {statistics.median(rows) / 1e6:.2f} |")


if __name__ == "__main__":
    main()
