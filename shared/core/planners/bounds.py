"""Proven lower bounds on the team's completion time, for worlds too large for `optimal`.

Completion time is `optimal`'s quantity: the logical simulator's event-mode clock (unit
speed along the operators' straight drives) until the last goal sector is first entered,
minimised over every operator sequence of every robot. Two bounds, both below it:

- `far`: some robot must enter the farthest goal sector, so T* >= max_g min_i c(i, g),
  c(i, g) the exact first-entry time of goal g from robot i's start (timegraph).
- `relaxed`: a min-max open routing problem over the goal sectors whose every arc is at
  most the time it stands for: start arcs c(i, g), and from goal g to goal h
  d(g, h) = min over every state e in g a robot can be in of the first-entry time of h
  from e. In any plan, between a robot's first entry into g (at some such state) and
  its next first entry (into h) at least d(g, h) passes, so the plan's completion time is
  a feasible value of the relaxation. The relaxation is a MILP (arcs x_gh, first goals
  y_ig, arrival times t_g >= sum_i c(i, g) y_ig and t_h >= t_g + d(g, h) - M (1 - x_gh),
  MTZ orders against zero-time cycles, minimise max t_g) solved by scipy's HiGHS; its
  dual bound is a lower bound whether or not the solve finishes in the time limit, and
  the relaxation's optimum itself when it does.

Times are in metres at unit speed, rounded down to the nanometre and lowered by
`SLACK` (stage inputs carry positions in micrometres). This module is for benchmarks and
tests: its answer depends on the time limit, the planners never call it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.core.model import Model
from shared.core.planners.timegraph import HOPS, UNREACHED, State, time_graph
from shared.core.quant import qpos

__all__ = ["Bound", "SLACK", "arcs", "far_bound", "relaxed_bound", "lower_bound"]

SLACK = 1e-5  # metres taken off every bound


@dataclass(frozen=True, slots=True)
class Bound:
    """A lower bound and how it was proven: `exact` when the relaxation was solved to
    optimality (it is still a bound, not the optimum)."""

    value: float
    far: float
    relaxed: float | None
    exact: bool
    per_robot: float = 0.0  # the path cover's total over the robots
    pigeon: float = 0.0


def _novel(tg, s: State) -> list[State]:
    """Every state reachable from s outside the closure (s included)."""
    seen, todo, out = {s}, [s], []
    while todo:
        u = todo.pop()
        out.append(u)
        for _, _, x in tg.moves(u):
            if x not in seen and x not in tg.index:
                seen.add(x)
                todo.append(x)
    return out


def arcs(m: Model, verts, positions, goals: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """(c, d) in metres: c[i, k] robot i's first-entry time of goals[k] (inf if none);
    d[k, l] the least first-entry time of goals[l] from a state of goals[k] at which a
    robot can enter goals[k] for the first time on its way to goals[l] next: reached by a
    move from a sector other than goals[k] and goals[l] (the sector it came from was
    entered before, so it is neither), or a robot's start (inf if none)."""
    tg = time_graph(m, expected=False)
    starts = [(v, qpos(p[0]), qpos(p[1])) for v, p in zip(verts, positions)]
    c = np.full((len(starts), len(goals)), np.inf)
    for i, s in enumerate(starts):
        r = tg.reach(s)
        for k, g in enumerate(goals):
            if r.first[g] != UNREACHED:
                c[i, k] = (r.first[g] // HOPS) / 1e9
    states = list(tg.states)
    for s in starts:
        states += [u for u in _novel(tg, s) if u not in tg.index]
    states = sorted(set(states))
    came: dict[State, set[int]] = {u: set() for u in states}
    for u in states:
        if m.is_door(u[0]):
            continue
        for _, _, x in tg.moves(u):
            if x[0] != u[0] and x in came:
                came[x].add(u[0])
    top = np.iinfo(np.int64).max
    d = np.full((len(goals), len(goals)), np.inf)
    col = {g: k for k, g in enumerate(goals)}
    for u in states:
        k = col.get(u[0])
        if k is None:
            continue
        j = tg.index.get(u)
        first = tg.first[j].tolist() if j is not None else list(tg.reach(u).first)
        start = u in starts
        for l, h in enumerate(goals):
            if l == k or first[h] == UNREACHED:
                continue
            if not start and not (came[u] - {h}):
                continue
            t = (first[h] // HOPS) / 1e9
            if t < d[k, l]:
                d[k, l] = t
    del top
    return c, d


def far_bound(c: np.ndarray) -> float:
    return float(c.min(axis=0).max()) if c.size else 0.0


def _feasible(c: np.ndarray, d: np.ndarray) -> float:
    """The relaxation's value of a list-scheduling plan (an upper bound on its optimum)."""
    n, G = c.shape
    t = [0.0] * n
    at: list[int | None] = [None] * n
    left = set(range(G))
    span = 0.0
    while left:
        best = None
        for i in range(n):
            for k in sorted(left):
                w = c[i, k] if at[i] is None else d[at[i], k]
                if np.isfinite(w) and (best is None or (t[i] + w, i, k) < best):
                    best = (t[i] + w, i, k)
        if best is None:
            return float("inf")
        v, i, k = best
        t[i], at[i] = v, k
        left.discard(k)
        span = max(span, v)
    return span


def relaxed_bound(c: np.ndarray, d: np.ndarray, time_limit: float = 60.0,
                  node_limit: int = 20_000) -> tuple[float, bool]:
    """The relaxation's MILP: (lower bound, solved to optimality). The node limit makes
    the bound reproducible; the time limit is a safety net."""
    from scipy.optimize import Bounds, LinearConstraint, milp
    from scipy.sparse import lil_matrix

    n, G = c.shape
    if G == 0:
        return 0.0, True
    arcs_ = [(k, l) for k in range(G) for l in range(G) if k != l and np.isfinite(d[k, l])]
    firsts = [(i, k) for i in range(n) for k in range(G) if np.isfinite(c[i, k])]
    nx, ny = len(arcs_), len(firsts)
    it, iu, iT = nx + ny, nx + ny + G, nx + ny + 2 * G
    nv = iT + 1
    upper = _feasible(c, d)  # the optimum is at most this: t_k <= upper costs nothing
    low = np.where(np.isfinite(c), c, np.inf).min(axis=0)
    rows: list[tuple[dict[int, float], float, float]] = []
    for k in range(G):  # one predecessor each
        row = {a: 1.0 for a, (_, l) in enumerate(arcs_) if l == k}
        row.update({nx + b: 1.0 for b, (_, kk) in enumerate(firsts) if kk == k})
        rows.append((row, 1.0, 1.0))
        rows.append(({a: 1.0 for a, (kk, _) in enumerate(arcs_) if kk == k}, 0.0, 1.0))
        # t_k >= sum_i c(i, k) y_ik
        row = {it + k: 1.0}
        row.update({nx + b: -c[i, kk] for b, (i, kk) in enumerate(firsts) if kk == k})
        rows.append((row, 0.0, np.inf))
        rows.append(({iT: 1.0, it + k: -1.0}, 0.0, np.inf))  # T >= t_k
    for i in range(n):  # one route each
        rows.append(({nx + b: 1.0 for b, (ii, _) in enumerate(firsts) if ii == i}, 0.0, 1.0))
    for a, (k, l) in enumerate(arcs_):
        # t_l - t_k - M x_kl >= d_kl - M with M = upper + d_kl - low_l;  MTZ orders
        big = upper + d[k, l] - low[l]
        rows.append(({it + l: 1.0, it + k: -1.0, a: -big}, d[k, l] - big, np.inf))
        rows.append(({iu + l: 1.0, iu + k: -1.0, a: -float(G)}, 1.0 - G, np.inf))
    A = lil_matrix((len(rows), nv))
    lo, hi = np.empty(len(rows)), np.empty(len(rows))
    for r, (row, a_, b_) in enumerate(rows):
        for j, v in row.items():
            A[r, j] = v
        lo[r], hi[r] = a_, b_
    cost = np.zeros(nv)
    cost[iT] = 1.0
    integrality = np.zeros(nv)
    integrality[:nx + ny] = 1
    lb = np.zeros(nv)
    ub = np.full(nv, np.inf)
    ub[:nx + ny] = 1.0
    lb[iu:iu + G], ub[iu:iu + G] = 1.0, float(G)
    ub[it:it + G] = upper
    ub[iT] = upper
    res = milp(cost, constraints=[LinearConstraint(A.tocsr(), lo, hi)], integrality=integrality,
               bounds=Bounds(lb, ub), options={"time_limit": time_limit, "node_limit": node_limit,
                                               "disp": False})
    exact = res.status == 0
    value = res.fun if exact else getattr(res, "mip_dual_bound", None)
    if value is None or not np.isfinite(value):
        return 0.0, False
    return float(value), exact


def _subtours(G: int, succ: dict[int, int], started: set[int]) -> list[list[int]]:
    """The goals' successor cycles that no robot's route reaches (empty: a path cover)."""
    on_route = set()
    for k in started:
        while k not in on_route:
            on_route.add(k)
            if k not in succ:
                break
            k = succ[k]
    cycles = []
    seen = set(on_route)
    for k in range(G):
        if k in seen:
            continue
        cyc = []
        while k not in seen:
            seen.add(k)
            cyc.append(k)
            k = succ[k]
        cycles.append(cyc)
    return cycles


def sum_bound(c: np.ndarray, d: np.ndarray, rounds: int = 60,
              time_limit: float = 60.0) -> tuple[float, bool]:
    """(least total time of routes covering every goal) / robots, and whether that least
    total was reached: a min-cost path cover (every goal one predecessor: a robot's start or
    a goal; at most one successor; one route per robot at most) solved by scipy's HiGHS
    with subtour cuts added round by round. Every round's optimum is a relaxation of the
    path cover, so the bound holds whichever round it stops at."""
    from scipy.optimize import Bounds, LinearConstraint, milp
    from scipy.sparse import csr_matrix

    n, G = c.shape
    if G == 0:
        return 0.0, True
    arcs_ = [(k, l) for k in range(G) for l in range(G) if k != l and np.isfinite(d[k, l])]
    firsts = [(i, k) for i in range(n) for k in range(G) if np.isfinite(c[i, k])]
    nx = len(arcs_)
    nv = nx + len(firsts)
    cost = np.asarray([d[k, l] for k, l in arcs_] + [c[i, k] for i, k in firsts])
    rows, cols, vals, lo, hi = [], [], [], [], []

    def add(entries, a, b):
        r = len(lo)
        for j, v in entries:
            rows.append(r)
            cols.append(j)
            vals.append(v)
        lo.append(a)
        hi.append(b)

    for k in range(G):
        add([(a, 1.0) for a, (_, l) in enumerate(arcs_) if l == k]
            + [(nx + b, 1.0) for b, (_, kk) in enumerate(firsts) if kk == k], 1.0, 1.0)
        add([(a, 1.0) for a, (kk, _) in enumerate(arcs_) if kk == k], 0.0, 1.0)
    for i in range(n):
        add([(nx + b, 1.0) for b, (ii, _) in enumerate(firsts) if ii == i], 0.0, 1.0)
    value, closed = 0.0, False
    for _ in range(rounds):
        A = csr_matrix((vals, (rows, cols)), shape=(len(lo), nv))
        res = milp(cost, constraints=[LinearConstraint(A, lo, hi)], integrality=np.ones(nv),
                   bounds=Bounds(0, 1), options={"time_limit": time_limit, "disp": False})
        if res.status != 0:
            break
        value = float(res.fun)
        succ = {k: l for a, (k, l) in enumerate(arcs_) if res.x[a] > 0.5}
        started = {k for b, (_, k) in enumerate(firsts) if res.x[nx + b] > 0.5}
        cycles = _subtours(G, succ, started)
        if not cycles:
            closed = True
            break
        for cyc in cycles:  # no route is a cycle: arcs inside it at most |S| - 1
            S = set(cyc)
            add([(a, 1.0) for a, (k, l) in enumerate(arcs_) if k in S and l in S], 0.0, len(S) - 1.0)
    return value / n, closed


def pigeon_bound(c: np.ndarray, d: np.ndarray, rounds: int = 6) -> float:
    """Pigeonhole: among any k*N + 1 goals some robot first-enters at least k + 1, so its
    time is at least the least walk of k steps through them, from a robot's start: c to
    the first, then shortest relaxed paths D (d closed under composition) between
    consecutive ones, a goal never next to itself. Goal sets: the k*N + 1 goals farthest
    from every robot, k = 1..rounds."""
    from scipy.sparse.csgraph import shortest_path

    n, G = c.shape
    if G == 0:
        return 0.0
    D = shortest_path(np.where(np.isfinite(d), d, 0.0) + 0.0, method="FW", directed=True)
    D[~np.isfinite(d) & ~np.isfinite(D)] = np.inf
    np.fill_diagonal(D, np.inf)
    start = c.min(axis=0)
    order = sorted(range(G), key=lambda k: (-start[k], k))
    best = 0.0
    for k in range(1, rounds + 1):
        size = k * n + 1
        if size > G:
            break
        S = order[:size]
        sub = D[np.ix_(S, S)]
        walk = start[S].copy()  # least time to be at each goal of S after j more steps
        for _ in range(k):
            walk = (walk[:, None] + sub).min(axis=0)
        best = max(best, float(walk.min()))
    return best


def lower_bound(m: Model, verts, positions, unexplored, time_limit: float = 60.0,
                milp_goals: int = 12, milp_robots: int = 6, node_limit: int = 5_000) -> Bound:
    """The best of `far`, `pigeon`, the path cover over the robots (`sum_bound`) and the
    min-max relaxation's MILP for at most `milp_goals` goals or at least `milp_robots`
    robots (with more goals and 2-5 robots its big-M dual bound stays near 0 within any
    affordable node budget: measured on medium offices)."""
    goals = sorted(unexplored)
    c, d = arcs(m, verts, positions, goals)
    f = far_bound(c)
    rel, exact = (None, False)
    per, closed = sum_bound(c, d, time_limit=time_limit) if goals else (0.0, True)
    if len(verts) == 1:  # one robot: min-max is the min-sum path
        rel, exact = per, closed
    elif 0 < len(goals) and (len(goals) <= milp_goals or len(verts) >= milp_robots) \
            and time_limit > 0:
        rel, exact = relaxed_bound(c, d, time_limit, node_limit)
    pig = pigeon_bound(c, d)
    value = max(f, rel or 0.0, per, pig) - SLACK
    return Bound(max(0.0, value), f, rel, exact, per, pig)
