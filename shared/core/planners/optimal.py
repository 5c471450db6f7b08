"""`optimal`: the offline minimum of the team completion time, for small worlds.

Completion time is what `shared.core.logsim` measures in event mode: robots drive at unit
speed along the straight drives of their operators (FindDoor to the door disc, TraverseDoor
to the exit point on the far side, GoTo to the nearest point of the shared wall, from
wherever the robot is), and the run is complete at the instant the last goal sector is
first entered. Distances are metres; time is metres at unit speed.

For one robot, a Dijkstra over (entered-set, vertex, position) states gives T(X), the
least time to have entered at least the unexplored goal sectors X (positions are kept in
micrometres as stage inputs carry them, so the states are finite). The team minimum is
min over covers X_1 u ... u X_N = G of max_i T_i(X_i), a DP over subsets (3^|G| per
robot). It is the minimum over uninterrupted operator sequences from the stage's state;
`plan_optimal` replans it every stage and sends each robot along the first operator of
its part, so a logical event-mode run of `optimal` takes exactly that time (up to the
micrometre rounding of positions). Worlds with more than MAX_SECTORS unexplored goal
sectors raise `TooLarge`.
"""

from __future__ import annotations

import heapq
import math

from shared.core.actions import WAIT, Action
from shared.core.model import INF, Model
from shared.core.planners.base import Choice, Context, PlanError
from shared.core.quant import qpos, unqpos
from shared.core.world import Point

__all__ = ["MAX_SECTORS", "TooLarge", "robot_table", "team_optimum", "optimal_actions", "plan_optimal",
           "optimal_makespan"]

MAX_SECTORS = 12


class TooLarge(Exception):
    """More unexplored goal sectors than the exact optimum handles."""


def _moves(m: Model, v: int, xy: tuple[int, int], cache: dict) -> list:
    key = (v, xy)
    out = cache.get(key)
    if out is None:
        p = Point(unqpos(xy[0]), unqpos(xy[1]))
        out = []
        for a in m.actions(v):
            if a.is_wait:
                continue
            e = m.end_point(v, a, p)
            out.append((math.hypot(e[0] - p[0], e[1] - p[1]), a, a.target, (qpos(e[0]), qpos(e[1]))))
        cache[key] = out
    return out


def robot_table(m: Model, v0: int, p0: Point, goals: list[int],
                cache: dict | None = None) -> tuple[list[float], list[Action | None]]:
    """Per subset X of `goals` (bit i = goals[i]): the least time to have entered at least
    X from (v0, p0), and the first operator of such a drive (None for X = {})."""
    cache = {} if cache is None else cache
    bit = {g: 1 << i for i, g in enumerate(goals)}
    full = 1 << len(goals)
    inf = math.inf
    best = [inf] * full
    first: list[Action | None] = [None] * full
    start = (0, v0, (qpos(p0[0]), qpos(p0[1])))
    dist = {start: 0.0}
    heap = [(0.0, 0, v0, start[2], -1)]
    acts: list[Action] = []  # first operators, by index
    while heap:
        t, mask, v, xy, f = heapq.heappop(heap)
        if dist.get((mask, v, xy), inf) < t:
            continue
        if t < best[mask]:
            best[mask] = t
            first[mask] = None if f < 0 else acts[f]
        if mask == full - 1:
            continue
        for dt, a, w, xy2, in _moves(m, v, xy, cache):
            m2 = mask | bit.get(w, 0)
            node = (m2, w, xy2)
            t2 = t + dt
            if t2 < dist.get(node, inf):
                dist[node] = t2
                if f < 0:
                    acts.append(a)
                    f2 = len(acts) - 1
                else:
                    f2 = f
                heapq.heappush(heap, (t2, m2, w, xy2, f2))
    # at least X: the minimum over supersets of X
    for i in range(len(goals)):
        b = 1 << i
        for x in range(full):
            if not x & b and best[x | b] < best[x]:
                best[x], first[x] = best[x | b], first[x | b]
    return best, first


def team_optimum(tables: list[list[float]], n_goals: int) -> tuple[float, list[int]]:
    """min over covers of max_i T_i(X_i), and the sets X_i (disjoint, as bit masks)."""
    full = (1 << n_goals) - 1
    inf = math.inf
    F = [0.0] + [inf] * full
    choice: list[list[int]] = []
    for T in tables:
        G = [inf] * (full + 1)
        ch = [0] * (full + 1)
        for y in range(full + 1):
            x = y
            while True:  # every subset x of y, y itself first
                v = max(F[y ^ x], T[x])
                if v < G[y]:
                    G[y], ch[y] = v, x
                if x == 0:
                    break
                x = (x - 1) & y
        F = G
        choice.append(ch)
    parts = [0] * len(tables)
    y = full
    for k in range(len(tables) - 1, -1, -1):
        parts[k] = choice[k][y]
        y ^= parts[k]
    return F[full], parts


def _goals(m: Model, verts, unexplored) -> list[int]:
    goals = sorted(u for u in unexplored if any(m.dist[v, u] != INF for v in verts))
    if len(goals) > MAX_SECTORS:
        raise TooLarge(f"optimal: {len(goals)} unexplored goal sectors, at most {MAX_SECTORS} "
                       "can be solved exactly")
    return goals


def optimal_actions(m: Model, verts: list[int], positions, unexplored: frozenset[int]) -> list[Action]:
    """Every robot's first operator of an optimal completion from this stage's state."""
    goals = _goals(m, verts, unexplored)
    cache: dict = {}
    tabs = [robot_table(m, v, p, goals, cache) for v, p in zip(verts, positions)]
    _, parts = team_optimum([t[0] for t in tabs], len(goals))
    return [WAIT if x == 0 or first[x] is None else first[x]
            for (_, first), x in zip(tabs, parts)]


def optimal_makespan(m: Model, verts: list[int], positions, unexplored: frozenset[int]) -> float:
    """The least completion time from this state (metres at unit speed)."""
    goals = _goals(m, verts, unexplored)
    if not goals:
        return 0.0
    cache: dict = {}
    tabs = [robot_table(m, v, p, goals, cache)[0] for v, p in zip(verts, positions)]
    return team_optimum(tabs, len(goals))[0]


def plan_optimal(ctx: Context) -> Choice:
    try:
        acts = tuple(optimal_actions(ctx.model, list(ctx.verts),
                                     [x.position for x in ctx.stage.members], ctx.unexplored))
    except TooLarge as e:
        raise PlanError(str(e)) from None
    return Choice(acts, None, all(a.is_wait for a in acts))
