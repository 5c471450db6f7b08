"""Plan quality: every planner side by side on generated offices, against the optimum.

Run `python benchmarks/quality.py` (its wall time is the first lines of quality.md;
`--quick` for a smoke run). For offices from `shared.core.worldgen` (back doors on, as `nashteam worldgen`
makes them) of two sizes, `--seeds` seeds each, teams of 1..8 robots starting spread
out (distinct sectors) and all together (one room, the usual deployment), every planner
plays the logical simulator in event mode (`shared.core.logsim`, the paper's first-finisher
stages, equal speeds). Per run: team completion time (the event-mode makespan: metres at
unit speed until the last goal sector is first entered), total energy (eq. 2 weighted
length, all robots), stages, redundant entries (entries into goal sectors already
visited) and planning time per stage; for `route` also its route changes at quiet stages
(stages that bring no new visit, door belief or membership). `optimal` is the offline
minimum of the same completion time (shared.core.planners.optimal) on the small offices;
on the medium offices (too large for it) the `optimal` column holds a proven lower bound
instead (shared.core.planners.bounds.lower_bound, MILP part limited to `--bound-limit`
seconds: a bound whatever the limit), and every ratio to it is marked as a bound. Medians
with the interquartile range; ratios are medians of per-world ratios. `optimal` rows are
not runs: their status says whether the bound held (finite, and no planner's run of that
team finished sooner).

`--physical`: four planners (game, uncoordinated, greedy, route) on 5 generated offices
with 4 and 8 robots as real processes (`nashteam run`, lockstep, worldsim's doors drawn by
its seed), physical completion time next to the logical one (the logical simulator on the
same world with worldsim's true doors, at the agents' maximum speed); writes
quality_physical.md.

Writes benchmarks/results/quality.md, quality.png and the rows as quality_rows.json
(unless --no-write).
"""

from __future__ import annotations

import argparse
import json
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
from shared.core.planners import route as R  # noqa: E402
from shared.core.planners.bounds import lower_bound  # noqa: E402
from shared.core.planners.optimal import MAX_SECTORS, optimal_makespan  # noqa: E402
from shared.core.worldgen import generate  # noqa: E402

PLANNERS = ("game", "game-time", "uncoordinated", "greedy", "lookahead", "route")
SIZES = {"small": 5, "medium": 16}  # rooms
STARTS = ("spread", "together")
OUT = Path(__file__).resolve().parent / "results"
BOUND_TOL = 1e-5  # metres: a run beats the offline optimum only by more than this
BOUND_LIMIT = 3.0  # seconds for the lower bound's MILP (medium offices, 6+ robots)
_TRACE: list | None = None  # the route planner's routes of the stage being planned


def _traced_routes_of(*args, **kw):
    """`route.routes_of`, keeping each stage's routes (goal vertex indices, in order) for
    the route-change count; installed in the worker processes only."""
    p, routes, reaches = _ROUTES_OF(*args, **kw)
    if _TRACE is not None:
        _TRACE.append([[p.goals[g] for g in r] for r in routes])
    return p, routes, reaches


_ROUTES_OF = R.routes_of


class _Timed(Planner):
    """A planner that adds up its own planning time and keeps, per stage, what makes a
    stage quiet (visited set, door beliefs, members) and `route`'s routes."""

    spent = 0.0
    calls = 0

    def plan(self, stage):
        global _TRACE
        _TRACE = []
        t = time.perf_counter()
        try:
            return super().plan(stage)
        finally:
            self.spent += time.perf_counter() - t
            self.calls += 1
            key = (stage.visited, stage.beliefs, tuple(x.robot for x in stage.members))
            self.trace = getattr(self, "trace", []) + [(key, _TRACE[-1] if _TRACE else None)]
            _TRACE = None


def route_changes(trace) -> tuple[int, int]:
    """(route changes, quiet stages): a quiet stage has the stage before's visited set,
    door beliefs and members; a change is any robot's route differing from the one it had
    at the stage before."""
    changes = quiet = 0
    for (k0, r0), (k1, r1) in zip(trace, trace[1:]):
        if k0 == k1:
            quiet += 1
            changes += r0 != r1
    return changes, quiet


def _reference(world, size, seed, start, n, ids, out, bound_limit) -> dict:
    """The `optimal` row of one team: the offline optimum when it is affordable (small
    offices), else the proven lower bound; its status says whether it held."""
    m = Planner(world).model()
    starts = [r for r in world.robots if r.id in ids]
    verts = [m.index[r.sector] for r in starts]
    pos = [r.position for r in starts]
    unexplored = frozenset(m.goal) - set(verts)
    t = time.perf_counter()
    if len(unexplored) <= MAX_SECTORS and size == "small":
        opt, kind = optimal_makespan(m, verts, pos, unexplored), "optimum"
    else:
        opt, kind = lower_bound(m, verts, pos, unexplored, time_limit=bound_limit).value, "bound"
    ms = 1e3 * (time.perf_counter() - t)
    # an offline bound, not a run: it holds if it is finite and no planner's run of this
    # very team finished sooner (by more than the runs' rounding: positions enter every
    # stage in micrometres, so makespans differ from the bound's exact arithmetic by up
    # to ~1e-6 m)
    runs = [r["time"] for r in out if (r["start"], r["n"]) == (start, n)
            and r["planner"] in PLANNERS and r["status"] == "complete"]
    status = ("infinite" if not math.isfinite(opt) else
              "beaten" if any(x < opt - BOUND_TOL for x in runs) else "bound")
    return dict(size=size, seed=seed, start=start, n=n, planner="optimal",
                status=status, time=opt, energy=None, stages=None, redundant=None, ms=ms,
                kind=kind, changes=None, quiet=None)


def _job(task) -> list[dict]:
    size, rooms, seed, teams, bound_limit = task
    R.routes_of = _traced_routes_of
    out = []
    for start in STARTS:
        world = generate(rooms, seed, robots=max(teams), same_sector=start == "together",
                         back_door=0.2)
        for n in teams:
            ids = tuple(range(1, n + 1))
            for name in PLANNERS:
                p = _Timed(world)
                run = simulate(world, "event", p, robots=ids, name=name)
                ch, qu = route_changes(p.trace) if name == "route" else (None, None)
                out.append(dict(size=size, seed=seed, start=start, n=n, planner=name,
                                status=run.status, time=run.makespan,
                                energy=sum(run.energy.values()), stages=len(run.stages),
                                redundant=run.redundant_entries,
                                ms=1e3 * p.spent / max(1, p.calls), kind="run",
                                changes=ch, quiet=qu))
            out.append(_reference(world, size, seed, start, n, ids, out, bound_limit))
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


def _sel(rows, **kw):
    return [r for r in rows if all(r[k] == v for k, v in kw.items())]


def _f(x) -> str:
    return "-" if x is None else f"{x:.2f}"


def _ref(size: str) -> str:
    """How ratios to the `optimal` column are named: a bound on the medium offices."""
    return "optimal" if size == "small" else "bound"


def report(rows: list[dict], teams, seeds: int, cmd: str, secs: float, loads=()) -> str:
    L = ["# Plan quality: planners side by side", "",
         f"Command: `{cmd}`  ", f"Python {platform.python_version()}, {platform.machine()}; "
         f"{seeds} seeds per size; {secs:.0f} s wall on 2 shared cores"
         + (f" (/proc/loadavg at the start: {loads[0]}; at the end: {loads[1]})" if loads else "")
         + ".", "",
         "Completion time = logical simulator, event mode: metres at unit speed until the last "
         "goal sector is first entered. `optimal` column: on small offices the offline minimum "
         f"of the same quantity (at most {MAX_SECTORS} unexplored sectors); on medium offices a "
         "**proven lower bound** (`bounds.lower_bound`: farthest goal, path cover, pigeonhole "
         "walks, min-max MILP relaxation), so every medium-office ratio to it (`/ bound`) is an "
         "upper bound on the ratio to the optimum. Cells: median (IQR). "
         "Offices: `generate(rooms, seed, back_door=0.2)`, small = 5 rooms (9 sectors), "
         "medium = 16 rooms (~26 sectors).", ""]
    runs = [r for r in rows if r["planner"] != "optimal"]
    bounds = [r for r in rows if r["planner"] == "optimal"]
    bad = [r for r in runs if r["status"] != "complete"]
    L.append(f"Planner runs: {len(runs)}; not complete: {len(bad)}"
             + (" (" + ", ".join(f"{r['planner']} {r['size']} s{r['seed']} {r['start']} N={r['n']}: "
                                 f"{r['status']}" for r in bad[:10]) + ")" if bad else "") + ".  ")
    beaten = [r for r in bounds if r["status"] != "bound"]
    L.append(f"Offline optima and lower bounds (`optimal`, not runs): {len(bounds)} "
             f"({sum(r['kind'] == 'optimum' for r in bounds)} optima, "
             f"{sum(r['kind'] == 'bound' for r in bounds)} bounds); not a valid lower bound "
             f"(infinite, or some planner's run of that team finished more than {BOUND_TOL:g} m "
             f"sooner): {len(beaten)}"
             + (" (" + ", ".join(f"{r['size']} s{r['seed']} {r['start']} N={r['n']}: {r['status']}"
                                 for r in beaten[:10]) + ")" if beaten else "") + ".")
    L += ["", "## Must show (issue #15), computed from the runs below", ""] + must_show(rows, teams)
    L += ["", "## Summary (computed from the tables below)", ""] + summary(rows, teams)
    L += _time_tables(rows, teams) + _energy_table(rows, teams) + _ratio_table(rows, teams)
    return "\n".join(L) + "\n"


def _time_tables(rows, teams) -> list[str]:
    names = PLANNERS + ("optimal",)
    L = ["", "## Completion time", ""]
    for size in SIZES:
        ref = _ref(size)
        for start in STARTS:
            L += [f"### {size} offices, robots {'starting spread out' if start == 'spread' else 'all starting in one room'}", "",
                  "| N | " + " | ".join(names[:-1]) + f" | {'optimal' if ref == 'optimal' else 'lower bound'} "
                  f"| game / uncoord. | best / uncoord. | route / greedy | route / {ref} "
                  f"| greedy / {ref} | game / {ref} |", "|---" * (len(names) + 7) + "|"]
            for n in teams:
                cells = [_fmt([r["time"] for r in _sel(rows, size=size, start=start, n=n, planner=p)])
                         for p in names]
                best = min(PLANNERS, key=lambda p: statistics.median(
                    [r["time"] for r in _sel(rows, size=size, start=start, n=n, planner=p)]))
                rt = lambda a, b: _f(_ratio(rows, size, start, n, a, b))  # noqa: E731
                L.append(f"| {n} | " + " | ".join(cells)
                         + f" | {rt('game', 'uncoordinated')}"
                         + f" | {rt(best, 'uncoordinated')} ({best})"
                         + f" | {rt('route', 'greedy')} | {rt('route', 'optimal')}"
                         + f" | {rt('greedy', 'optimal')} | {rt('game', 'optimal')} |")
            L.append("")
    return L


def _energy_table(rows, teams) -> list[str]:
    L = ["## Energy, stages, redundant entries, planning time, route changes (medium offices)", "",
         "| start | N | planner | total energy | stages | redundant entries | plan ms / stage "
         "| route changes at quiet stages (quiet stages) |", "|---|---|---|---|---|---|---|---|"]
    for start in STARTS:
        for n in (2, 4, 8):
            if n not in teams:
                continue
            for p in PLANNERS:
                rs = _sel(rows, size="medium", start=start, n=n, planner=p)
                ch = ("-" if p != "route" else
                      f"{sum(r['changes'] for r in rs)} ({sum(r['quiet'] for r in rs)})")
                L.append(f"| {start} | {n} | {p} | {_fmt([r['energy'] for r in rs])} | "
                         f"{_fmt([r['stages'] for r in rs], 0)} | {_fmt([r['redundant'] for r in rs], 0)} | "
                         f"{_fmt([r['ms'] for r in rs], 2)} | {ch} |")
    return L


def _ratio_table(rows, teams) -> list[str]:
    pairs = (("game", "uncoordinated"), ("game-time", "uncoordinated"),
             ("greedy", "uncoordinated"), ("lookahead", "uncoordinated"),
             ("route", "uncoordinated"), ("game", "greedy"), ("route", "greedy"),
             ("game-time", "optimal"), ("greedy", "optimal"), ("lookahead", "optimal"),
             ("route", "optimal"))
    L = ["", "## Ratios of completion time (median over worlds of per-world ratios; "
         "`optimal` = the lower bound on medium offices)", "",
         "| size | start | N | " + " | ".join(f"{a}/{b[:7] + '.' if b == 'uncoordinated' else b}"
                                         for a, b in pairs) + " |",
         "|---" * (len(pairs) + 3) + "|"]
    for size in SIZES:
        for start in STARTS:
            for n in (2, 4, 8):
                if n in teams:
                    L.append(f"| {size} | {start} | {n} | "
                             + " | ".join(_f(_ratio(rows, size, start, n, a, b)) for a, b in pairs)
                             + " |")
    return L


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


def _vs(rows, size, start, n, a, b) -> tuple[float, float]:
    """(median of per-world ratios a/b, ratio of the medians): a verdict on a ratio
    target holds only if both do."""
    ma = _median(rows, "time", size=size, start=start, n=n, planner=a)
    mb = _median(rows, "time", size=size, start=start, n=n, planner=b)
    return _ratio(rows, size, start, n, a, b), ma / mb if mb and mb > 1e-9 else math.inf


def _verdict(ok: bool) -> str:
    return "**met**" if ok else "**missed**"


def must_show(rows, teams) -> list[str]:
    """The issue's "Must show" targets that this benchmark measures, each met or missed
    with its figures (the planning-time target: benchmarks/results/route_time.md)."""
    out = []
    for start in STARTS:
        cells = {n: _vs(rows, "small", start, n, "route", "optimal") for n in teams}
        worst = max(cells, key=lambda n: max(cells[n]))
        out.append(f"- small offices, robots {start}: `route` median completion time <= 1.05x "
                   f"the optimum at every team size: {_verdict(all(max(v) <= 1.05 for v in cells.values()))}; "
                   f"worst N={worst}: {cells[worst][0]:.3f} (median of per-world ratios), "
                   f"{cells[worst][1]:.3f} (ratio of medians); per N: "
                   + ", ".join(f"{n}: {max(v):.3f}" for n, v in cells.items()) + ".")
    parts, oks = [], []
    for n in (n for n in teams if n >= 4):
        _, less = _vs(rows, "medium", "together", n, "route", "greedy")
        gb = _ratio(rows, "medium", "together", n, "greedy", "optimal")
        rb = max(_vs(rows, "medium", "together", n, "route", "optimal"))
        ok = less <= 0.85 or (gb <= 1.2 and rb <= 1.05)
        oks.append(ok)
        e = {p: _median(rows, "energy", size="medium", start="together", n=n, planner=p)
             for p in ("route", "greedy")}
        parts.append(f"N={n}: route/greedy {less:.3f} ({100 * (1 - less):.0f} % less), greedy/bound "
                     f"{gb:.2f}, route/bound {rb:.2f} -> {'met' if ok else 'missed'}; total energy "
                     f"route {e['route']:.1f}, greedy {e['greedy']:.1f}")
    out.append("- medium offices, robots together, N >= 4: `route` median >= 15 % less than "
               "`greedy`, or <= 1.05x the bound where greedy is within 1.2x of it: "
               f"{_verdict(all(oks))} ({sum(oks)} of {len(oks)} team sizes). " + "; ".join(parts) + ".")
    for size in SIZES:
        for start in STARTS:
            # above by more than BOUND_TOL m: stage inputs carry micrometre positions, so
            # two planners driving the same plan differ by rounding (up to ~1e-6 m)
            gap = {n: _median(rows, "time", size=size, start=start, n=n, planner="route")
                   - _median(rows, "time", size=size, start=start, n=n, planner="greedy")
                   for n in teams}
            above = [(n, gap[n]) for n in teams if gap[n] > BOUND_TOL]
            tied = [n for n in teams if 0 < gap[n] <= BOUND_TOL]
            tag = " (the issue's target)" if (size, start) == ("medium", "together") else ""
            out.append(f"- {size} offices, robots {start}{tag}: `route` median never above "
                       f"`greedy`'s (by more than {BOUND_TOL:g} m) at any team size: "
                       f"{_verdict(not above)}"
                       + (" (within rounding at " + ", ".join(f"N={n}: +{gap[n]:.1e} m"
                                                             for n in tied) + ")" if tied else "")
                       + (" (above at " + ", ".join(f"N={n}: +{m:.4f} m" for n, m in above) + ")"
                          if above else f" (largest route/greedy of medians "
                          f"{max(_vs(rows, size, start, n, 'route', 'greedy')[1] for n in teams):.3f})") + ".")
    rr = [r for r in rows if r["planner"] == "route"]
    ch, qu = sum(r["changes"] for r in rr), sum(r["quiet"] for r in rr)
    out.append(f"- route changes at stages that bring no new visit, door belief or membership "
               f"(target 0): {_verdict(ch == 0)}: {ch} changes at {qu} quiet stages over "
               f"{len(rr)} `route` runs ("
               + ", ".join(f"{size}: {sum(r['changes'] for r in rr if r['size'] == size)}"
                           for size in SIZES) + ").")
    opt = [r for r in rows if r["planner"] == "optimal"]
    beat = [r for r in opt if r["status"] == "beaten" and any(
        x["planner"] == "route" and x["time"] < r["time"] - BOUND_TOL
        for x in _sel(rows, size=r["size"], seed=r["seed"], start=r["start"], n=r["n"]))]
    out.append(f"- `route` never beats the optimum (or a bound): {_verdict(not beat)} "
               f"({len(beat)} of {len(opt)} teams beaten by more than {BOUND_TOL:g} m); "
               f"`route` runs not complete: {sum(r['status'] != 'complete' for r in rr)} of {len(rr)}.")
    return out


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
    for size in SIZES:
        for p in ("route", "greedy", "lookahead", "game"):
            rs = [_ratio(rows, size, start, n, p, "optimal") for start in STARTS for n in teams]
            rs = [x for x in rs if x is not None]
            if rs:
                out.append(f"- `{p}` / `{_ref(size)}`, {size} offices, all N and starts: "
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
    """Burgard-style: median completion time (IQR shaded) against team size, one line per
    planner, one panel per office size and start mode; the optimum (small offices) or the
    proven lower bound (medium offices) in black."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(SIZES), len(STARTS), figsize=(12, 9), squeeze=False)
    for i, size in enumerate(SIZES):
        for j, start in enumerate(STARTS):
            ax = axes[i][j]
            for p in PLANNERS + ("optimal",):
                xs, ys, lo, hi = [], [], [], []
                for n in teams:
                    v = [r["time"] for r in _sel(rows, size=size, start=start, n=n, planner=p)]
                    if v:
                        med, q1, q3 = _q(v)
                        xs.append(n), ys.append(med), lo.append(q1), hi.append(q3)
                if not xs:
                    continue
                ref = p == "optimal"
                label = ("optimum" if size == "small" else "lower bound") if ref else p
                line, = ax.plot(xs, ys, marker="o", label=label, linestyle="--" if ref else "-",
                                color="black" if ref else None, linewidth=2.2 if p == "route" else 1.3)
                ax.fill_between(xs, lo, hi, alpha=0.10, color=line.get_color())
            ax.set_title(f"{size} offices ({SIZES[size]} rooms), robots {start}")
            ax.set_xlabel("robots")
            ax.set_ylabel("completion time (m at unit speed, median, IQR)")
            ax.set_xticks(list(teams))
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


PHYS_PLANNERS = ("game", "uncoordinated", "greedy", "route")
PHYS_ROOMS = 10  # rooms of the --physical offices
PHYS_SEEDS = (1, 2, 3, 4, 5)
PHYS_TEAMS = (4, 8)


def physical(timeout: float, folder: Path) -> list[dict]:
    """Every (office, team, planner) of --physical as real processes, one at a time."""
    from benchmarks.completion import Cell, expected_outcome, make_world, run_cell

    out = []
    for seed in PHYS_SEEDS:
        path = make_world("gen", PHYS_ROOMS, seed, max(PHYS_TEAMS), folder)
        for k in PHYS_TEAMS:
            for p in PHYS_PLANNERS:
                cell = Cell(path.name, PHYS_ROOMS, seed, k)
                cell.expected, cell.expected_unreachable, cell.logical_s = expected_outcome(
                    str(path), k, 0, p)
                try:
                    run_cell(cell, str(path), 0, timeout, folder, p)
                except Exception as e:  # noqa: BLE001 - a run that hangs is a result too
                    cell.status, cell.timed_out = f"error: {type(e).__name__}", True
                row = dict(seed=seed, world=path.name, k=k, planner=p, expected=cell.expected,
                           status="timeout" if cell.timed_out else cell.status,
                           logical=cell.logical_s, sim=cell.sim_s, stages=cell.stages,
                           failed=cell.failed, wall=cell.wall_s, ok=cell.ok and not cell.timed_out)
                print(row, flush=True)
                out.append(row)
    return out


def physical_report(rows: list[dict], timeout: float, secs: float, loads) -> str:
    L = ["# Plan quality, physical: real teams, physical next to logical completion time", "",
         f"Command: `python benchmarks/quality.py --physical --phys-timeout {timeout:g}`  ",
         f"Python {platform.python_version()}, {platform.machine()}; {secs:.0f} s wall on 2 shared "
         f"cores (/proc/loadavg at the start: {loads[0]}; at the end: {loads[1]}).", "",
         f"Offices: `nashteam worldgen --rooms {PHYS_ROOMS} --seed S --robots 8`, S in "
         f"{', '.join(map(str, PHYS_SEEDS))}; teams of the first 4 and all 8 robots; every run "
         f"`nashteam run WORLD --robots K --planner P --seed 0 --timeout {timeout:g}` (lockstep "
         "worldsim, its seed draws some doors closed; the agents find them out). Logical s: the "
         "logical simulator (event mode, same planner) on the same world with worldsim's true "
         "doors only, at the agents' maximum speed (0.5 m/s). Physical s: the simulated time "
         "the coordinator reports. Runs ended by the wall timeout are listed as `timeout`.", "",
         "| K | planner | complete (physical) | as expected | timeouts | physical s, median | "
         "logical s, median (same worlds) | physical / logical, median |", "|---" * 8 + "|"]
    for k in PHYS_TEAMS:
        for p in PHYS_PLANNERS:
            rs = [r for r in rows if (r["k"], r["planner"]) == (k, p)]
            done = [r for r in rs if r["status"] == "complete" and r["logical"] > 0]
            med = lambda xs: f"{statistics.median(xs):.1f}" if xs else "-"  # noqa: E731
            rat = [r["sim"] / r["logical"] for r in done]
            L.append(f"| {k} | {p} | {len(done)} of {len(rs)} | {sum(r['ok'] for r in rs)} | "
                     f"{sum(r['status'] == 'timeout' for r in rs)} | {med([r['sim'] for r in done])} | "
                     f"{med([r['logical'] for r in done])} | {_f(statistics.median(rat)) if rat else '-'} |")
    L += ["", _rankings(rows), "", "| world | K | planner | expected | physical | logical s | "
          "physical s | ratio | stages | failed stages | wall s |", "|---" * 11 + "|"]
    for r in rows:
        ratio = r["sim"] / r["logical"] if r["status"] == "complete" and r["logical"] > 0 else None
        L.append(f"| {r['world']} | {r['k']} | {r['planner']} | {r['expected']} | {r['status']} | "
                 f"{r['logical']:.1f} | {r['sim']:.1f} | {_f(ratio)} | {r['stages']} | "
                 f"{r['failed']} | {r['wall']:.1f} |")
    return "\n".join(L) + "\n"


def _rankings(rows) -> str:
    """Per team size, the planners ranked by median logical and by median physical time
    over the worlds every planner completed physically."""
    out = []
    for k in PHYS_TEAMS:
        seeds = [s for s in PHYS_SEEDS if all(
            r["status"] == "complete" for r in rows if (r["k"], r["seed"]) == (k, s))]
        if not seeds:
            out.append(f"- K={k}: no world completed by every planner.")
            continue
        med = {key: {p: statistics.median(r[key] for r in rows if (r["k"], r["planner"]) == (k, p)
                                          and r["seed"] in seeds) for p in PHYS_PLANNERS}
               for key in ("logical", "sim")}
        rank = {key: sorted(PHYS_PLANNERS, key=lambda p: (v[p], p)) for key, v in med.items()}
        out.append(f"- K={k}, {len(seeds)} worlds every planner completed: logical ranking "
                   + " < ".join(f"{p} ({med['logical'][p]:.1f})" for p in rank["logical"])
                   + "; physical ranking " + " < ".join(f"{p} ({med['sim'][p]:.1f})" for p in rank["sim"])
                   + f"; same order: {'yes' if rank['logical'] == rank['sim'] else 'no'}.")
    return "\n".join(out)


def _loadavg() -> str:
    return Path("/proc/loadavg").read_text().strip()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--quick", action="store_true", help="5 seeds, teams of 1, 2, 4, 8")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--bound-limit", type=float, default=BOUND_LIMIT,
                    help="seconds for the lower bound's MILP per medium-office team")
    ap.add_argument("--physical", action="store_true",
                    help="real processes: 4 planners, 5 offices, 4 and 8 robots")
    ap.add_argument("--phys-timeout", type=float, default=150.0,
                    help="wall seconds per physical run before it counts as a timeout")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    loads = [_loadavg()]
    t0 = time.perf_counter()
    if args.physical:
        import tempfile

        with tempfile.TemporaryDirectory(prefix="quality-phys-") as d:
            rows = physical(args.phys_timeout, Path(d))
        loads.append(_loadavg())
        text = physical_report(rows, args.phys_timeout, time.perf_counter() - t0, loads)
        print(text)
        if not args.no_write:
            (OUT / "quality_physical.md").write_text(text)
        return 0
    seeds = 5 if args.quick else args.seeds
    teams = (1, 2, 4, 8) if args.quick else tuple(range(1, 9))
    tasks = [(size, rooms, seed, teams, args.bound_limit) for size, rooms in SIZES.items()
             for seed in range(1, seeds + 1)]
    with multiprocessing.Pool(args.jobs) as pool:
        rows = [r for part in pool.imap_unordered(_job, tasks) for r in part]
    secs = time.perf_counter() - t0
    loads.append(_loadavg())
    cmd = "python benchmarks/quality.py" + (" --quick" if args.quick else "") + (
        f" --seeds {args.seeds}" if args.seeds != 30 and not args.quick else "") + (
        f" --bound-limit {args.bound_limit:g}" if args.bound_limit != BOUND_LIMIT else "")
    text = report(rows, teams, seeds, cmd, secs, loads)
    print(text)
    if not args.no_write:
        OUT.mkdir(exist_ok=True)
        (OUT / "quality.md").write_text(text)
        (OUT / "quality_rows.json").write_text(json.dumps(rows))  # to re-render without rerunning
        plot(rows, teams, OUT / "quality.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
