"""Plan quality: every planner side by side on generated offices, against the optimum.

Run `python benchmarks/quality.py` (its wall time is the first lines of quality.md;
`--quick` for a smoke run). For offices from `shared.core.worldgen` (back doors on, as `nashteam worldgen`
makes them) of two sizes, `--seeds` seeds each, teams of 1..8 robots starting spread
out (distinct sectors) and all together (one room, the usual deployment), every planner
plays the logical simulator in event mode (`shared.core.logsim`, the paper's first-finisher
stages, equal speeds). Per run: team completion time (the event-mode makespan: metres at
unit speed until the last goal sector is first entered), total energy (eq. 2 weighted
length, all robots), stages, redundant entries (entries into goal sectors already
visited) and planning time per stage. `optimal` is the offline minimum of the same
completion time (shared.core.planners.optimal) on the small offices. Medians with the
interquartile range; ratios are medians of per-world ratios. `optimal` rows are not runs:
their status says whether the bound held (finite, and no planner's run of that team
finished sooner).

Writes benchmarks/results/quality.md and quality.png (unless --no-write).
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from shared.core.logsim import simulate  # noqa: E402
from shared.core.planners import Planner  # noqa: E402
from shared.core.planners.optimal import MAX_SECTORS, optimal_makespan  # noqa: E402
from shared.core.worldgen import generate  # noqa: E402

PLANNERS = ("game", "game-time", "uncoordinated", "greedy", "lookahead")
SIZES = {"small": 5, "medium": 16}  # rooms
STARTS = ("spread", "together")
OUT = Path(__file__).resolve().parent / "results"
BOUND_TOL = 1e-5  # metres: a run beats the offline optimum only by more than this


class _Timed(Planner):
    """A planner that adds up its own planning time."""

    spent = 0.0
    calls = 0

    def plan(self, stage):
        t = time.perf_counter()
        try:
            return super().plan(stage)
        finally:
            self.spent += time.perf_counter() - t
            self.calls += 1


def _job(task) -> list[dict]:
    size, rooms, seed, teams = task
    out = []
    for start in STARTS:
        world = generate(rooms, seed, robots=max(teams), same_sector=start == "together",
                         back_door=0.2)
        for n in teams:
            ids = tuple(range(1, n + 1))
            for name in PLANNERS:
                p = _Timed(world)
                run = simulate(world, "event", p, robots=ids, name=name)
                out.append(dict(size=size, seed=seed, start=start, n=n, planner=name,
                                status=run.status, time=run.makespan,
                                energy=sum(run.energy.values()), stages=len(run.stages),
                                redundant=run.redundant_entries,
                                ms=1e3 * p.spent / max(1, p.calls)))
            m = Planner(world).model()
            starts = [r for r in world.robots if r.id in ids]
            verts = [m.index[r.sector] for r in starts]
            unexplored = frozenset(m.goal) - set(verts)
            if len(unexplored) <= MAX_SECTORS and size == "small":
                t = time.perf_counter()
                opt = optimal_makespan(m, verts, [r.position for r in starts], unexplored)
                ms = 1e3 * (time.perf_counter() - t)
                # an offline bound, not a run: it holds if it is finite and no planner's
                # run of this very team finished sooner (by more than the runs' rounding:
                # positions enter every stage in micrometres, so makespans differ from the
                # bound's exact arithmetic by up to ~1e-6 m)
                runs = [r["time"] for r in out if (r["start"], r["n"]) == (start, n)
                        and r["planner"] in PLANNERS and r["status"] == "complete"]
                status = ("infinite" if not math.isfinite(opt) else
                          "beaten" if any(x < opt - BOUND_TOL for x in runs) else "bound")
                out.append(dict(size=size, seed=seed, start=start, n=n, planner="optimal",
                                status=status, time=opt, energy=None, stages=None,
                                redundant=None, ms=ms))
    return out


def _q(xs):
    xs = sorted(xs)
    if len(xs) == 1:
        return xs[0], xs[0], xs[0]
    qs = statistics.quantiles(xs, n=4, method="inclusive")
    return qs[1], qs[0], qs[2]


def _fmt(xs, d=1):
    if not xs:
        return "-"
    med, lo, hi = _q(xs)
    return f"{med:.{d}f} ({lo:.{d}f}-{hi:.{d}f})"


def report(rows: list[dict], teams, seeds: int, cmd: str, secs: float) -> str:
    def sel(**kw):
        return [r for r in rows if all(r[k] == v for k, v in kw.items())]

    def ratio(size, start, n, a, b):
        ra = {r["seed"]: r["time"] for r in sel(size=size, start=start, n=n, planner=a)}
        rb = {r["seed"]: r["time"] for r in sel(size=size, start=start, n=n, planner=b)}
        xs = [ra[s] / rb[s] for s in ra if s in rb and rb[s] > 1e-9]
        return statistics.median(xs) if xs else None

    names = PLANNERS + ("optimal",)
    L = ["# Plan quality: planners side by side", "",
         f"Command: `{cmd}`  ", f"Python {platform.python_version()}, {platform.machine()}; "
         f"{seeds} seeds per size; {secs:.0f} s wall on 2 loaded cores.", "",
         "Completion time = logical simulator, event mode: metres at unit speed until the last "
         "goal sector is first entered (`optimal`: the offline minimum of the same quantity, "
         f"small offices only, at most {MAX_SECTORS} unexplored sectors). Cells: median (IQR). "
         "Offices: `generate(rooms, seed, back_door=0.2)`, small = 5 rooms (9 sectors), "
         "medium = 16 rooms (~26 sectors).", ""]
    runs = [r for r in rows if r["planner"] != "optimal"]
    bounds = [r for r in rows if r["planner"] == "optimal"]
    bad = [r for r in runs if r["status"] != "complete"]
    L.append(f"Planner runs: {len(runs)}; not complete: {len(bad)}"
             + (" (" + ", ".join(f"{r['planner']} {r['size']} s{r['seed']} {r['start']} N={r['n']}: "
                                 f"{r['status']}" for r in bad[:10]) + ")" if bad else "") + ".  ")
    beaten = [r for r in bounds if r["status"] != "bound"]
    L.append(f"Offline optima (`optimal`, not runs): {len(bounds)}; not a valid lower bound "
             f"(infinite, or some planner's run of that team finished more than {BOUND_TOL:g} m "
             f"sooner): {len(beaten)}"
             + (" (" + ", ".join(f"{r['size']} s{r['seed']} {r['start']} N={r['n']}: {r['status']}"
                                 for r in beaten[:10]) + ")" if beaten else "") + ".")
    L += ["", "## Summary (computed from the tables below)", ""] + summary(rows, teams)
    L += ["", "## Completion time", ""]
    for size in SIZES:
        for start in STARTS:
            L += [f"### {size} offices, robots {'starting spread out' if start == 'spread' else 'all starting in one room'}", "",
                  "| N | " + " | ".join(names) + " | game / uncoord. | best / uncoord. | game / optimal | lookahead / optimal |",
                  "|---" * (len(names) + 5) + "|"]
            for n in teams:
                cells = [_fmt([r["time"] for r in sel(size=size, start=start, n=n, planner=p)])
                         for p in names]
                best = min(PLANNERS, key=lambda p: statistics.median(
                    [r["time"] for r in sel(size=size, start=start, n=n, planner=p)]))
                f = lambda x: "-" if x is None else f"{x:.2f}"  # noqa: E731
                L.append(f"| {n} | " + " | ".join(cells)
                         + f" | {f(ratio(size, start, n, 'game', 'uncoordinated'))}"
                         + f" | {f(ratio(size, start, n, best, 'uncoordinated'))} ({best})"
                         + f" | {f(ratio(size, start, n, 'game', 'optimal'))}"
                         + f" | {f(ratio(size, start, n, 'lookahead', 'optimal'))} |")
            L.append("")
    L += ["## Energy, stages, redundant entries, planning time (medium offices)", "",
          "| start | N | planner | total energy | stages | redundant entries | plan ms / stage |",
          "|---|---|---|---|---|---|---|"]
    for start in STARTS:
        for n in (2, 4, 8):
            if n not in teams:
                continue
            for p in PLANNERS:
                rs = sel(size="medium", start=start, n=n, planner=p)
                L.append(f"| {start} | {n} | {p} | {_fmt([r['energy'] for r in rs])} | "
                         f"{_fmt([r['stages'] for r in rs], 0)} | {_fmt([r['redundant'] for r in rs], 0)} | "
                         f"{_fmt([r['ms'] for r in rs], 2)} |")
    L += ["", "## Ratios of completion time (median over worlds of per-world ratios)", "",
          "| size | start | N | game/uncoord. | game-time/uncoord. | greedy/uncoord. | lookahead/uncoord. "
          "| game/greedy | game-time/optimal | greedy/optimal | lookahead/optimal |", "|---" * 11 + "|"]
    f = lambda x: "-" if x is None else f"{x:.2f}"  # noqa: E731
    for size in SIZES:
        for start in STARTS:
            for n in (2, 4, 8):
                if n in teams:
                    L.append(f"| {size} | {start} | {n} | " + " | ".join(f(ratio(size, start, n, a, b)) for a, b in (
                        ("game", "uncoordinated"), ("game-time", "uncoordinated"), ("greedy", "uncoordinated"),
                        ("lookahead", "uncoordinated"), ("game", "greedy"), ("game-time", "optimal"),
                        ("greedy", "optimal"), ("lookahead", "optimal"))) + " |")
    return "\n".join(L) + "\n"


def _ratio(rows, size, start, n, a, b):
    ra = {r["seed"]: r["time"] for r in rows if (r["size"], r["start"], r["n"], r["planner"])
          == (size, start, n, a)}
    rb = {r["seed"]: r["time"] for r in rows if (r["size"], r["start"], r["n"], r["planner"])
          == (size, start, n, b)}
    xs = [ra[s] / rb[s] for s in ra if s in rb and rb[s] > 1e-9]
    return statistics.median(xs) if xs else None


def _median(rows, key, **kw):
    xs = [r[key] for r in rows if all(r[k] == v for k, v in kw.items())]
    return statistics.median(xs) if xs else None


def summary(rows, teams) -> list[str]:
    """The claims the README makes, each computed over every cell it covers."""
    cells = [(size, start, n) for size in SIZES for start in STARTS for n in teams]
    out = []
    g = {c: _ratio(rows, *c, "game", "uncoordinated") for c in cells}
    lo, hi = min(g.values()), max(g.values())
    near = [f"{c[0]} {c[1]} N={c[2]}: {v:.2f}" for c, v in g.items() if v < 1.10]
    out.append(f"- `game` / `uncoordinated` completion time, all {len(cells)} cells: "
               f"{lo:.2f}-{hi:.2f}; cells below 1.10: {len(near)}"
               + (f" ({'; '.join(near)})" if near else "") + ".")
    best = {c: min(PLANNERS, key=lambda p: _median(rows, "time", size=c[0], start=c[1], n=c[2],
                                                   planner=p)) for c in cells}
    counts = {p: sum(1 for b in best.values() if b == p) for p in PLANNERS}
    out.append("- planner with the least median completion time, per cell (ties: first in "
               f"{', '.join(PLANNERS)}): " + ", ".join(f"{p} {k}" for p, k in counts.items() if k)
               + f" of {len(cells)}.")
    for size in SIZES:
        for start in STARTS:
            gr = [_ratio(rows, size, start, n, "greedy", "uncoordinated") for n in teams if n >= 2]
            out.append(f"- `greedy` / `uncoordinated`, {size} offices, robots {start}, N = 2-"
                       f"{max(teams)}: {min(gr):.2f}-{max(gr):.2f}.")
    for p in ("greedy", "lookahead", "game"):
        rs = [_ratio(rows, "small", start, n, p, "optimal") for start in STARTS for n in teams]
        rs = [x for x in rs if x is not None]
        if rs:
            out.append(f"- `{p}` / `optimal`, small offices, all N and starts: "
                       f"{min(rs):.2f}-{max(rs):.2f}.")
    for start in STARTS:
        parts = []
        for n in teams:
            if n < 2:
                continue
            e = {p: _median(rows, "energy", size="medium", start=start, n=n, planner=p)
                 for p in PLANNERS}
            least = min(e, key=e.get)
            parts.append(f"N={n} {least} ({e[least]:.1f}; game {e['game']:.1f})")
        out.append(f"- least median total energy, medium offices, robots {start}: "
                   + "; ".join(parts) + ".")
    for size in SIZES:
        parts = []
        for n in teams:
            if n < 4:
                continue
            b = min(PLANNERS, key=lambda p: _median(rows, "time", size=size, start="together",
                                                    n=n, planner=p))
            r = _ratio(rows, size, "together", n, b, "uncoordinated")
            parts.append(f"N={n} {b} {100 * (1 - r):.0f} % less ({'met' if r <= 0.70 else 'missed'})")
        out.append(f"- target >= 30 % less completion time than `uncoordinated`, 4+ robots "
                   f"starting together, {size} offices: " + "; ".join(parts) + ".")
    return out


def plot(rows, teams, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(SIZES), len(STARTS), figsize=(11, 8), squeeze=False)
    for i, size in enumerate(SIZES):
        for j, start in enumerate(STARTS):
            ax = axes[i][j]
            for p in PLANNERS + ("optimal",):
                xs, ys = [], []
                for n in teams:
                    v = [r["time"] for r in rows if r["size"] == size and r["start"] == start
                         and r["n"] == n and r["planner"] == p]
                    if v:
                        xs.append(n)
                        ys.append(statistics.median(v))
                if xs:
                    ax.plot(xs, ys, marker="o", label=p, linestyle="--" if p == "optimal" else "-")
            ax.set_title(f"{size} offices, robots {start}")
            ax.set_xlabel("robots")
            ax.set_ylabel("completion time (m at unit speed, median)")
            ax.grid(alpha=0.3)
    axes[0][0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--quick", action="store_true", help="5 seeds, teams of 1, 2, 4, 8")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    seeds = 5 if args.quick else args.seeds
    teams = (1, 2, 4, 8) if args.quick else tuple(range(1, 9))
    tasks = [(size, rooms, seed, teams) for size, rooms in SIZES.items() for seed in range(1, seeds + 1)]
    t0 = time.perf_counter()
    with multiprocessing.Pool(args.jobs) as pool:
        rows = [r for part in pool.imap_unordered(_job, tasks) for r in part]
    secs = time.perf_counter() - t0
    cmd = "python benchmarks/quality.py" + (" --quick" if args.quick else "") + (
        f" --seeds {args.seeds}" if args.seeds != 30 and not args.quick else "")
    text = report(rows, teams, seeds, cmd, secs)
    print(text)
    if not args.no_write:
        OUT.mkdir(exist_ok=True)
        (OUT / "quality.md").write_text(text)
        plot(rows, teams, OUT / "quality.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
