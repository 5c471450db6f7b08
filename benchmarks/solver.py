"""Solver benchmark: brute force vs the exact assignment solver, then the exact one at scale.

Run `python benchmarks/solver.py` (about a minute); it prints Markdown tables.

1. Paper office, N = 1..8 robots at distinct sector centres: for the first stages of a
   synchronous run, the median time of `solve_brute` and `solve_exact` on the same
   `StageGame`, measured side by side (interleaved) in one run; their ratio; whether the
   answers are identical on every stage.
2. Generated offices of about 100, 1000 and 2000 vertices, N = 10, 100, 1000 robots: the
   one-off precompute (eq. 2 graph and the whole all-pairs path table: `Planner.model()`
   and `dist.rows()`; a replica computes only the rows it reads, when it reads them), then
   per stage the median of the whole replica step `Planner.plan` and of `solve_exact`
   alone on the built game, over several stages of a synchronous run.

Targets printed next to the figures: N = 100 on a 1000-vertex world under 10 ms per
stage; exact at least 1000x faster than brute force at N = 8.
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from shared.core.game import StageGame, nash_violations  # noqa: E402
from shared.core.logsim import simulate  # noqa: E402
from shared.core.planners import Planner  # noqa: E402
from shared.core.solvers import solve_brute, solve_exact  # noqa: E402
from shared.core.stage import StageInput  # noqa: E402
from shared.core.world import World  # noqa: E402
from shared.core.worldfile import load_world  # noqa: E402
from shared.core.worldgen import generate, rooms_for_vertices, vertex_count  # noqa: E402

PAPER_ORDER = ("s4", "s9", "s2", "s5", "s1", "s12", "s7", "s10", "s3", "s6", "s8", "s11")
ROTATIONS = (0, 4, 8)  # three start configurations per N: distinct sectors, at their centres


def _stages(world: World, planner: Planner, starts: dict | None, k: int) -> list[StageInput]:
    """The first k stage inputs of a synchronous run (as a coordinator would send them)."""
    return [rec.input for rec in simulate(world, "sync", planner, starts=starts, max_stages=k).stages]


def _time(fn, *args) -> tuple[float, object]:
    t = time.perf_counter_ns()
    r = fn(*args)
    return (time.perf_counter_ns() - t) / 1e6, r


def _ms(x: float) -> str:
    return f"{x:.3f}" if x < 10 else f"{x:.1f}"


def brute_vs_exact(max_n: int, stages: int, budget_s: float) -> list[str]:
    world = load_world("paper-office")
    planner = Planner(world)
    lines = ["## Brute force vs exact: paper office", "",
             "| N | stages | joint actions (median) | brute ms (median) | exact ms (median) "
             "| brute / exact | identical | target |",
             "|---|---|---|---|---|---|---|---|"]
    for n in range(1, max_n + 1):
        inputs = []
        for rot in ROTATIONS:
            order = PAPER_ORDER[rot:] + PAPER_ORDER[:rot]
            starts = {i + 1: (s, world.sector(s).centre) for i, s in enumerate(order[:n])}
            inputs += _stages(world, planner, starts, stages)
        games = [planner.game(s)[1] for s in inputs]
        games = [g for g in games if isinstance(g, StageGame)]
        bt, et, same = [], [], True
        t_end = time.perf_counter() + budget_s
        rounds = 0
        while rounds < 2 or (time.perf_counter() < t_end and rounds < 5):
            for g in games:  # side by side: each brute run next to exact runs of the same game
                b_ms, b = _time(solve_brute, g)
                reps = [_time(solve_exact, g) for _ in range(5)]
                bt.append(b_ms)
                et += [r[0] for r in reps]
                same &= all(r[1] == b for r in reps)
            rounds += 1
        profiles = statistics.median(math.prod(len(o) for o in g.options) for g in games)
        b, e = statistics.median(bt), statistics.median(et)
        target = ""
        if n == max_n:
            target = f">= 1000x: {'met' if b / e >= 1000 else 'MISSED'}"
        lines.append(f"| {n} | {len(games)} | {profiles:,.0f} | {_ms(b)} | {_ms(e)} | {b / e:,.0f}x "
                     f"| {'yes' if same else 'NO'} | {target} |")
    return lines


def exact_at_scale(sizes: tuple[int, ...], robots: tuple[int, ...], stages: int,
                   reps: int) -> list[str]:
    lines = ["## Exact solver at scale: generated offices", "",
             "| vertices (sectors + doors) | N | precompute s (once) | first plan ms "
             "| plan ms (median) | game build ms | solve_exact ms (median) | Nash (12) check "
             "| target |",
             "|---|---|---|---|---|---|---|---|---|"]
    for v in sizes:
        for n in robots:
            world = generate(rooms_for_vertices(v), 1, robots=n)
            start = "spread"
            if 2 * n > len(world.sectors):  # spread out they would see (nearly) everything
                world = generate(rooms_for_vertices(v), 1, robots=n, same_sector=True)
                start = "clustered"
            inputs = _stages(world, Planner(world), None, stages)
            if not inputs:
                lines.append(f"| {vertex_count(world)} | {n} ({start}) | - | - | - | - | - | - "
                             "| every sector visited at the start |")
                continue
            planner = Planner(world)  # fresh: time the precompute and the first plan honestly
            pre, m = _time(planner.model, inputs[0].beliefs)  # the stage's beliefs: its model
            pre += _time(m.dist.rows)[0]  # the whole table (rows are computed when first read)
            first, _ = _time(planner.plan, inputs[0])
            pt, gt, et = [], [], []
            nash = "ok"
            for s in inputs:
                g_ms, (_, g, _) = _time(planner.game, s)
                gt.append(g_ms)
                for _ in range(reps):
                    pt.append(_time(planner.plan, s)[0])
                    et.append(_time(solve_exact, g)[0])
                if n <= 100 and nash_violations(g, solve_exact(g), "team"):
                    nash = "VIOLATED"
            if n > 100:
                nash = "(skipped)"
            p, e = statistics.median(pt), statistics.median(et)
            target = ""
            if n == 100 and 900 <= vertex_count(world) <= 1100:
                target = (f"< 10 ms: plan {'met' if p < 10 else 'MISSED'}, "
                          f"solve_exact {'met' if e < 10 else 'MISSED'}")
            lines.append(f"| {vertex_count(world)} | {n} ({start}) | {pre / 1e3:.3f} | {_ms(first)} | {_ms(p)} "
                         f"| {_ms(statistics.median(gt))} | {_ms(e)} | {nash} | {target} |")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-robots", type=int, default=8, help="brute force up to this N")
    ap.add_argument("--stages", type=int, default=4, help="stages per configuration")
    ap.add_argument("--quick", action="store_true", help="a smoke run: fewer sizes and stages")
    args = ap.parse_args()
    t0 = time.perf_counter()
    print(f"# nashteam solver benchmark\n\nPython {platform.python_version()}, "
          f"{platform.machine()}, {platform.system()}; times are wall-clock medians.\n")
    if args.quick:
        out = brute_vs_exact(min(args.max_robots, 4), 2, 0.5)
        out += [""] + exact_at_scale((100,), (10, 100), 2, 2)
    else:
        out = brute_vs_exact(args.max_robots, args.stages, 4.0)
        out += [""] + exact_at_scale((100, 1000, 2000), (10, 100, 1000), args.stages, 5)
    print("\n".join(out))
    print(f"\ntotal benchmark time {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
